#!/usr/bin/env bash
# The SIL test: scripts/sil.sh (the bridge and the three nodes as processes over Cyclone DDS on
# loopback) against the in-process run of the same scenario, demo_lvms_estimated (ars-sim).
#   sil_compare.sh BIN_DIR ARS_SIM DOMAIN [--can LAPS DBC]
# Passes when every process exits cleanly and reports, both runs complete with no track-limit
# violation, each lap time and the CTE minimum and maximum are within 10 % of the in-process
# figures, the localisation RMSE is no worse than 10 % above the in-process one, and it is within
# 2 % (over CAN: 10 %) of the bridge's reference: the library's localizer fed the same samples in the bridge's
# process (reference_pos_rmse_m), so the wire, the node and the lock-step lose nothing. The
# in-process run starts as the SIL does (demo_lvms_estimated's coast_until_fix): driving on the
# truth before the first fix instead made its RMSE 21 % higher, all of it in the first 25 s.
# --can LAPS: the same bounds with the CAN bus in the loop (sil.sh --can) for LAPS laps, against
# the in-process run of LAPS laps; and the CAN link clean: the DBW node armed and never in the
# safe stop, no lost heartbeat, no stale command, no bad frame.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
bin=$1 sim=$2 domain=$3
nlaps=2
sil_args=()
if [ "${4:-}" = --can ]; then
  nlaps=${5:?--can needs the lap count}
  sil_args=(--can --dbc "${6:?--can needs the DBC file}")
fi
if [ "$nlaps" = 2 ]; then
  ref=$("$sim" run demo_lvms_estimated --json)
else
  # demo_lvms_estimated (src/apps/scenario_runner.cpp) for another lap count: its CTE range and
  # RMSE are over the whole run, so the reference must stop where the SIL does.
  ref_file=$(mktemp --suffix=.yaml)
  trap 'rm -f "$ref_file"' EXIT
  printf 'name: demo_lvms_estimated_%s\ntrack: lvms\nlaps: %s\nvmax_kph: 250\nline: centre\nestimator: true\nparams:\n  coast_until_fix: 1\n' \
    "$nlaps" "$nlaps" >"$ref_file"
  ref=$("$sim" run "$ref_file" --json)
fi
sil=$("$here/../../scripts/sil.sh" --laps "$nlaps" --domain "$domain" --bin-dir "$bin" "${sil_args[@]}")
echo "in-process: $ref"
echo "sil: $sil"
field() { echo "$1" | grep -o "\"$2\":[^,}]*" | head -n 1 | cut -d: -f2; }
laps() { echo "$1" | grep -o '"lap_times_s":\[[^]]*\]' | head -n 1 | sed 's/.*\[//; s/\]//' | tr ',' ' '; }
fail=0
check() {  # name, sil value, reference value, relative tolerance[, the reference's name]
  local what=${5:-in-process}
  if awk -v a="$2" -v b="$3" -v t="$4" 'BEGIN { d = a - b; if (d < 0) d = -d; m = b < 0 ? -b : b; exit !(d <= t * m) }'; then
    echo "ok   $1: sil $2, $what $3 (within $4)"
  else
    echo "FAIL $1: sil $2, $what $3 (outside $4)"; fail=1
  fi
}
[ "$(field "$sil" result)" = '"ok"' ] || { echo "FAIL result $(field "$sil" result)"; fail=1; }
for run in "$ref" "$sil"; do
  [ "$(field "$run" track_limit_violations)" = 0 ] || { echo "FAIL track limits"; fail=1; }
done
read -r -a lr <<<"$(laps "$ref")"
read -r -a ls <<<"$(laps "$sil")"
[ ${#ls[@]} -eq "$nlaps" ] && [ ${#lr[@]} -ge "$nlaps" ] || { echo "FAIL: need $nlaps laps (sil ${#ls[@]}, in-process ${#lr[@]})"; exit 1; }
for ((k = 0; k < nlaps; ++k)); do check "lap $((k + 1)) [s]" "${ls[$k]}" "${lr[$k]}" 0.10; done
if [ ${#sil_args[@]} -gt 0 ]; then
  for kv in '"armed":true' '"safe_stop":false' '"heartbeat_lost":false' '"stale_commands":0' '"unknown_frames":0' \
            '"frames_tx_failed":0' '"unknown_id":0' '"wrong_length":0' '"counter_gap":0' '"malformed":0' '"rejected_commands":0'; do
    if echo "$sil" | grep -q "$kv"; then echo "ok   can $kv"; else echo "FAIL can: not $kv"; fail=1; fi
  done
fi
check "cte_min_m" "$(field "$sil" cte_min_m)" "$(field "$ref" cte_min_m)" 0.10
check "cte_max_m" "$(field "$sil" cte_max_m)" "$(field "$ref" cte_max_m)" 0.10
rmse_s=$(field "$sil" pos_rmse_m) rmse_r=$(field "$ref" pos_rmse_m)
if awk -v a="$rmse_s" -v b="$rmse_r" 'BEGIN { exit !(a > 0 && a <= 1.10 * b) }'; then
  echo "ok   pos_rmse_m: sil $rmse_s, in-process $rmse_r (no worse than +10 %)"
else
  echo "FAIL pos_rmse_m: sil $rmse_s, in-process $rmse_r"; fail=1
fi
# 2 %: the node outputs at every IMU instant, the reference once per control step, and the output
# smoother's bleed steps differ by that (0.6 % measured). Over CAN the wheel reports reach the
# node stamped with the latest /clock, up to one control step ahead of the filter, which refuses
# about one in nine as from the future (counted: filter_rejected.future); 6 % measured, the node
# lower: 10 %.
tol=0.02
[ ${#sil_args[@]} -gt 0 ] && tol=0.10
check "pos_rmse_m" "$rmse_s" "$(field "$sil" reference_pos_rmse_m)" "$tol" "the bridge's reference localizer"
exit $fail
