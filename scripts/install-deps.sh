#!/usr/bin/env bash
# Installs the Debian packages ars builds and tests with. Idempotent: packages already present
# are skipped, and nothing is asked of the network when all are there. Runs as root or via sudo.
set -euo pipefail

# Core build: compiler, CMake, Ninja, Eigen. Tests: Catch2 v2. Components: yaml-cpp (ars::io),
# Ceres (ceres::Jet checks of the models). Benchmarks: Google Benchmark.
packages=(g++ cmake ninja-build pkg-config libeigen3-dev catch2 libyaml-cpp-dev libceres-dev libbenchmark-dev)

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
"${SUDO[@]}" apt-get update -qq
"${SUDO[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}"
