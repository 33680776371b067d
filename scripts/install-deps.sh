#!/usr/bin/env bash
# Installs the Debian packages ars builds and tests with. Idempotent: packages already present
# are skipped, and nothing is asked of the network when all are there. Runs as root or via sudo.
set -euo pipefail

# Core build: compiler, CMake, Ninja, Eigen. Tests: Catch2 v2, and clang 14 with its sanitizer
# runtimes (the asan preset: it compiles the test build in less than half GCC's time), and lld
# (it links the test build's programs in a quarter of GNU ld's time).
# Components: yaml-cpp (ars::io), Ceres (ceres::Jet checks of the models), NLopt (ars::tune).
# Benchmarks: Google Benchmark. DDS nodes: Cyclone DDS (C API, and idlc to generate the message types).
packages=(g++ clang libclang-rt-14-dev lld cmake ninja-build pkg-config libeigen3-dev catch2 libyaml-cpp-dev libceres-dev
  libnlopt-cxx-dev libbenchmark-dev cyclonedds-dev cyclonedds-tools)

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#packages[@]} packages present"
  exit 0
fi

if [ "$(id -u)" -eq 0 ]; then
  SUDO=()
elif command -v sudo >/dev/null 2>&1; then
  SUDO=(sudo)
else
  echo "install-deps: need root or sudo to install: ${missing[*]}" >&2
  exit 1
fi

echo "install-deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
# apt and dpkg print a line per package and a progress bar; keep that in a log, shown on failure.
log=$(mktemp)
trap 'rm -f "$log"' EXIT
if ! { "${SUDO[@]}" apt-get update -qq && \
       "${SUDO[@]}" apt-get install -y -qq --no-install-recommends -o Dpkg::Use-Pty=0 "${missing[@]}"; } >"$log" 2>&1; then
  cat "$log" >&2
  echo "install-deps: apt-get failed (log above)" >&2
  exit 1
fi
echo "install-deps: installed ${#missing[@]} packages"
