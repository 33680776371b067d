#!/usr/bin/env bash
# The find_package(ars) check as a CTest test (consumer:find_package): installs the build tree
# BUILD_DIR into WORK/prefix, configures tests/consumer against it with the default compiler
# (GCC on Debian, whatever the build tree used), builds it on one core and runs it.
#   run.sh BUILD_DIR WORK [LINK_FLAGS]
# LINK_FLAGS: the build tree's sanitizer link flags, which the consumer's program needs because
# it links the installed, instrumented libraries.
# It is a test rather than a step after ctest so that CTest runs its 60 s single-threaded GCC
# compile of all the headers beside the other tests instead of on an otherwise idle second core.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
build=${1:?run.sh needs the build folder to install}
work=${2:?run.sh needs a work folder}
link_flags=${3:-}
rm -rf "$work"
mkdir -p "$work"
cmake --install "$build" --prefix "$work/prefix" >/dev/null
# The environment of a CTest run can name the build tree's compiler; the consumer uses the default.
unset CXX CC
cmake -S "$here" -B "$work/build" -G Ninja -DCMAKE_PREFIX_PATH="$work/prefix" -DCMAKE_BUILD_TYPE=Release \
  "-DARS_CONSUMER_LINK_FLAGS=$link_flags"
cmake --build "$work/build" -j 1
"$work/build/ars_consumer"
