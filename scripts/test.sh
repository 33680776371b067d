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

echo "== unit tests, scenarios, examples (ctest)"
ctest --preset asan -j "$jobs"
phase_done ctest

echo "== install + find_package consumer"
prefix=$(mktemp -d)
consumer_build=$(mktemp -d)
trap 'rm -rf "$prefix" "$consumer_build"' EXIT
cmake --install build/asan --prefix "$prefix" >/dev/null
# The installed libraries carry the test build's sanitizers, so the consumer links their runtimes.
cmake -S tests/consumer -B "$consumer_build" -G Ninja -DCMAKE_PREFIX_PATH="$prefix" -DCMAKE_BUILD_TYPE=Release \
  "-DARS_CONSUMER_LINK_FLAGS=-fsanitize=address,undefined" >/dev/null
cmake --build "$consumer_build" -j "$jobs"
"$consumer_build/ars_consumer"
phase_done consumer

print_phases
echo "== all tests passed"
