#!/usr/bin/env bash
# The full test suite: installs what is missing, builds the asan preset (ASan + UBSan, warnings
# as errors) and runs every test with CTest. One of the tests (consumer:find_package,
# tests/consumer/run.sh) installs ars into a folder of the build tree and builds and runs
# tests/consumer, a separate project that imports it with find_package(ars) and compiles every
# installed header together with GCC. Ends with a table of seconds per phase.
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

echo "== unit tests, scenarios, examples, the find_package consumer (ctest)"
ctest --preset asan -j "$jobs"
phase_done ctest

print_phases
echo "== all tests passed"
