#!/usr/bin/env bash
# Software in the loop over real Cyclone DDS on the loopback interface: the simulator bridge and
# the three ars nodes as separate processes, lock-stepped, for N laps of a track.
#
#   scripts/sil.sh [--laps N] [--track NAME | --scenario NAME] [--acc] [--domain ID] [--bin-dir DIR] [--realtime]
#                  [--can [--can-log FILE] [--dbc FILE]]
#
# --can puts the car's CAN bus in the loop: control node -> DDS -> ars-dbw-node ->
# CAN (a socketpair) -> the bridge as the DBW (can::DbwEmulator) -> the plant, and the DBW's
# reports back the same way. --can-log records every frame, both ways, in candump -L format.
# The DBC defaults to ../shared/data/can/CAN1-INDY-V14.dbc beside the checkout.
#
# --scenario runs a built-in scenario or scenario file (its opponents included) instead of the
# track's default; --acc lets the control node follow the radar-tracked leader (ACC).
#
# Prints one JSON line: the bridge's race summary (laps, CTE range, localisation RMSE, counts)
# and each node's message counts and rejections. Exits non-zero if any process failed, hung or
# did not report. Builds the release binaries first when --bin-dir is not given and they are
# missing (installing the Debian packages it needs).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
laps=2
track=lvms
domain=${ROS_DOMAIN_ID:-42}
bin=""
mode=()
scenario=""
acc=false
can=false
can_log=""
dbc="$root/../shared/data/can/CAN1-INDY-V14.dbc"
while [ $# -gt 0 ]; do
  case "$1" in
    --laps) laps=${2:?--laps needs a value}; shift 2 ;;
    --track) track=${2:?--track needs a value}; shift 2 ;;
    --domain) domain=${2:?--domain needs a value}; shift 2 ;;
    --bin-dir) bin=${2:?--bin-dir needs a value}; shift 2 ;;
    --scenario) scenario=${2:?--scenario needs a value}; shift 2 ;;
    --acc) acc=true; shift ;;
    --realtime) mode=(--realtime); shift ;;
    --can) can=true; shift ;;
    --can-log) can_log=${2:?--can-log needs a file}; shift 2 ;;
    --dbc) dbc=${2:?--dbc needs a file}; shift 2 ;;
    *) echo "sil.sh: unknown option '$1' (--laps N --track NAME --scenario NAME --acc --domain ID --bin-dir DIR --realtime --can --can-log FILE --dbc FILE)" >&2; exit 2 ;;
  esac
done
[[ "$laps" =~ ^[0-9]+$ ]] && [ "$laps" -ge 1 ] && [ "$laps" -le 100 ] || { echo "sil.sh: --laps must be an integer in [1, 100]" >&2; exit 2; }
[[ "$domain" =~ ^[0-9]+$ ]] && [ "$domain" -le 232 ] || { echo "sil.sh: --domain must be an integer in [0, 232]" >&2; exit 2; }
[[ "$track" =~ ^[A-Za-z0-9_./-]+$ ]] || { echo "sil.sh: --track '$track' has characters other than [A-Za-z0-9_./-]" >&2; exit 2; }
[[ -z "$scenario" || "$scenario" =~ ^[A-Za-z0-9_./-]+$ ]] || { echo "sil.sh: --scenario '$scenario' has characters other than [A-Za-z0-9_./-]" >&2; exit 2; }

[ -z "$can_log" ] || $can || { echo "sil.sh: --can-log needs --can" >&2; exit 2; }
if [ -z "$bin" ]; then
  bin="$root/build/release/adapters/dds"
  if [ ! -x "$bin/ars-sim-bridge" ] || { $can && [ ! -x "$bin/../can/ars-dbw-node" ]; }; then
    "$root/scripts/install-deps.sh" >&2
    cmake --preset release -S "$root" >/dev/null
    cmake --build "$root/build/release" --target ars-sim-bridge ars-localization-node ars-perception-node ars-control-node ars-dbw-node >&2
  fi
fi
for b in ars-sim-bridge ars-localization-node ars-perception-node ars-control-node; do
  [ -x "$bin/$b" ] || { echo "sil.sh: $bin/$b not found" >&2; exit 2; }
done
can_args=()
if $can; then
  dbw_node="$bin/../can/ars-dbw-node"
  [ -x "$dbw_node" ] || { echo "sil.sh: $dbw_node not found" >&2; exit 2; }
  [ -f "$dbc" ] || { echo "sil.sh: the DBC '$dbc' is not there (--dbc FILE)" >&2; exit 2; }
  can_args=(--can "$dbw_node" --dbc "$dbc")
  [ -z "$can_log" ] || can_args+=(--can-log "$can_log")
fi

tmp=$(mktemp -d)
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill -KILL "$p" 2>/dev/null || true; done
  rm -rf "$tmp"
}
trap cleanup EXIT

# Loopback only, unicast discovery: nothing leaves the host, and other domain ids never meet.
export CYCLONEDDS_URI="file://$root/adapters/dds/config/cyclonedds-loopback.xml"
# LVMS runs the demo's scenario with the estimator in the loop; another track a scenario file.
if [ -n "$scenario" ]; then
  :  # as given; the perception node gets the track below
elif [ "$track" = lvms ]; then
  scenario=demo_lvms_estimated
else
  scenario="$tmp/sil_scenario.yaml"
  printf 'name: sil\ntrack: %s\nlaps: %s\nvmax_kph: 200\nline: centre\nestimator: true\n' "$track" "$laps" > "$scenario"
fi
printf 'track: %s\nscenario: %s\n' "$track" "$scenario" > "$tmp/perception.yaml"
printf 'scenario: %s\nacc:\n  enabled: %s\n' "$scenario" "$acc" > "$tmp/control.yaml"
lock="true"
[ ${#mode[@]} -gt 0 ] && lock="false"
for n in localization perception control; do printf 'lockstep: %s\n' "$lock" >> "$tmp/$n.yaml"; done

start() {  # name, then the command
  local name=$1; shift
  "$@" >"$tmp/$name.out" 2>"$tmp/$name.err" &
  pids+=($!)
  eval "pid_$name=$!"
}
start localization "$bin/ars-localization-node" --domain "$domain" --config "$tmp/localization.yaml"
start perception "$bin/ars-perception-node" --domain "$domain" --config "$tmp/perception.yaml"
start control "$bin/ars-control-node" --domain "$domain" --config "$tmp/control.yaml"

bridge_rc=0
"$bin/ars-sim-bridge" --domain "$domain" --scenario "$scenario" --laps "$laps" "${mode[@]}" "${can_args[@]}" \
  --summary "$tmp/bridge.json" >"$tmp/bridge.out" 2>"$tmp/bridge.err" || bridge_rc=$?

# Stop the nodes (SIGINT, as a user would), then give each 10 s to exit cleanly.
failed=()
[ $bridge_rc -eq 0 ] || failed+=("bridge(rc=$bridge_rc)")
for n in localization perception control; do
  p=$(eval echo "\$pid_$n")
  kill -INT "$p" 2>/dev/null || true
done
for n in localization perception control; do
  p=$(eval echo "\$pid_$n")
  rc=0
  for _ in $(seq 100); do kill -0 "$p" 2>/dev/null || break; sleep 0.1; done
  if kill -0 "$p" 2>/dev/null; then
    kill -KILL "$p" 2>/dev/null || true
    failed+=("$n(hung)")
  fi
  wait "$p" || rc=$?
  [ $rc -eq 0 ] || failed+=("$n(rc=$rc)")
  grep -q '^{"node"' "$tmp/$n.out" || failed+=("$n(no report)")
done

nodes=""
for n in localization perception control; do
  line=$(grep '^{"node"' "$tmp/$n.out" | tail -n 1 || true)
  nodes="$nodes${nodes:+,}\"$n\":${line:-null}"
done
summary=$(cat "$tmp/bridge.json" 2>/dev/null || echo null)
status=ok
[ ${#failed[@]} -eq 0 ] || status="failed: ${failed[*]}"
echo "{\"sil\":$summary,\"nodes\":{$nodes},\"domain\":$domain,\"result\":\"$status\"}"
if [ ${#failed[@]} -ne 0 ]; then
  for f in bridge localization perception control; do
    echo "--- $f (last lines of stderr)" >&2
    tail -n 5 "$tmp/$f.err" >&2 || true
  done
  exit 1
fi
