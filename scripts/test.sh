#!/usr/bin/env bash
# The full test suite: installs what is missing, builds the asan preset (ASan + UBSan, warnings
# as errors), runs every test with CTest, then installs ars into a temporary prefix and builds and
# runs tests/consumer, a separate project that imports it with find_package(ars) and compiles
# every installed header alone and all of them together. Ends with a table of seconds per phase.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
jobs=$(nproc)

phases=()
t_last=$SECONDS
t_start=$SECONDS
phase_done() {  # records the seconds since the last phase ended under the name $1
  phases+=("$1 $((SECONDS - t_last))")
  t_last=$SECONDS
}
print_phases() {
  echo "== phase table (seconds, $jobs jobs)"
  printf '  %-10s %6s\n' phase seconds
  for p in "${phases[@]}"; do
    printf '  %-10s %6s\n' ${p}
  done
  printf '  %-10s %6s\n' total $((SECONDS - t_start))
}

scripts/install-deps.sh
phase_done apt

echo "== configure (asan preset)"
cmake --preset asan >/dev/null
phase_done configure

echo "== build (asan preset)"
cmake --build --preset asan -j "$jobs"
phase_done build

# The find_package consumer needs only the installed tree, not the tests: it is built in the
# background while CTest runs (its all-headers GCC check is ~50 s of one core, and CTest leaves
# gaps), and run after. Its output goes to a log, printed when it fails.
echo "== install + find_package consumer (built in the background)"
prefix=$(mktemp -d)
consumer_build=$(mktemp -d)
consumer_log=$(mktemp)
trap 'rm -rf "$prefix" "$consumer_build" "$consumer_log"' EXIT
cmake --install build/asan --prefix "$prefix" >/dev/null
# The installed libraries carry the test build's sanitizers, so the consumer links their runtimes.
cmake -S tests/consumer -B "$consumer_build" -G Ninja -DCMAKE_PREFIX_PATH="$prefix" -DCMAKE_BUILD_TYPE=Release \
  "-DARS_CONSUMER_LINK_FLAGS=-fsanitize=address,undefined" >"$consumer_log" 2>&1 || { cat "$consumer_log" >&2; exit 1; }
nice -n 5 cmake --build "$consumer_build" -j 1 >>"$consumer_log" 2>&1 &
consumer_pid=$!
phase_done install

echo "== unit tests, scenarios, examples (ctest)"
ctest_rc=0
ctest --preset asan -j "$jobs" || ctest_rc=$?
phase_done ctest

echo "== find_package consumer"
consumer_rc=0
wait "$consumer_pid" || consumer_rc=$?
if [ "$consumer_rc" -ne 0 ]; then
  cat "$consumer_log" >&2
  echo "consumer build failed" >&2
fi
if [ "$ctest_rc" -ne 0 ] || [ "$consumer_rc" -ne 0 ]; then
  exit 1
fi
tail -n 3 "$consumer_log"
"$consumer_build/ars_consumer"
phase_done consumer

print_phases
echo "== all tests passed"
