#!/usr/bin/env bash
# The race demo: installs what is missing, builds Release, runs two laps of the embedded LVMS oval
# in closed loop and writes the log and plots. Extra arguments go to ars-race-demo.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"

scripts/install-deps.sh
cmake --preset release >/dev/null
cmake --build --preset release --target ars-race-demo ars-sim -j "$(nproc)"

out="$root/out"
./build/release/examples/ars-race-demo --out "$out" "$@"
echo "plots: $out/track_speed.svg $out/speed_vs_s.svg $out/cte_vs_speed.svg $out/gg.svg (log: $out/log.csv)"
