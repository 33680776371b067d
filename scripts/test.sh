#!/usr/bin/env bash
# The full test suite: installs what is missing, builds the asan preset (ASan + UBSan, warnings
# as errors), runs every test with CTest, then installs ars into a temporary prefix and builds and
# runs tests/consumer, a separate project that imports it with find_package(ars).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
jobs=$(nproc)

scripts/install-deps.sh

echo "== build (asan preset)"
cmake --preset asan
cmake --build --preset asan -j "$jobs"

echo "== unit tests"
ctest --preset asan -j "$jobs"

echo "== scenario smoke run (ars-sim, sanitized build)"
./build/asan/src/ars-sim list
./build/asan/src/ars-sim run demo_lvms --json

echo "== install + find_package consumer"
prefix=$(mktemp -d)
consumer_build=$(mktemp -d)
trap 'rm -rf "$prefix" "$consumer_build"' EXIT
cmake --install build/asan --prefix "$prefix" >/dev/null
cmake -S tests/consumer -B "$consumer_build" -G Ninja -DCMAKE_PREFIX_PATH="$prefix" -DCMAKE_BUILD_TYPE=Release
cmake --build "$consumer_build" -j "$jobs"
"$consumer_build/ars_consumer"
echo "== all tests passed"
