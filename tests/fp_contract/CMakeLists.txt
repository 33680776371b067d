# DBSCAN compiled the way a user may compile the header-only library: -ffp-contract=fast and
# -march=native, so that GCC and Clang fuse multiply-adds wherever the CPU has FMA. The test
# checks that the labels are still those of IEEE double arithmetic without fusing (issue 11).
# Its own program, so that no other translation unit's copy of the inline functions is linked
# in its place.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  message(STATUS "ars: test_fp_contract needs GCC or Clang flags, not built")
  return()
endif()

include(CheckCXXSourceRuns)
set(_fp_flags -ffp-contract=fast -march=native)
# -O2 for GCC: it forms FMAs only with -fexpensive-optimizations (on from -O2), and the test
# build may be -O1. Clang contracts at -O1 already, and its -O2 vectorises the sum of squares
# into a multiply and a horizontal add instead (measured with clang 14), which fuses nothing.
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  list(APPEND _fp_flags -O2)
endif()
# -march=native only fuses on a CPU with FMA. If the native target has none, try -mfma as
# well, but only where a program built with it runs (it would fault on a CPU without FMA).
set(CMAKE_REQUIRED_FLAGS "-march=native")
check_cxx_source_runs("
#if !defined(__FMA__) && !defined(__ARM_FEATURE_FMA)
#error no fused multiply-add in the native target
#endif
int main() { return 0; }" ARS_NATIVE_HAS_FMA)
if(NOT ARS_NATIVE_HAS_FMA)
  set(CMAKE_REQUIRED_FLAGS "-march=native -mfma")
  check_cxx_source_runs("
#include <cmath>
int main() { volatile double a = 0.1; return std::fma(a, a, -0.01) == 0.0; }" ARS_MFMA_RUNS)
  if(ARS_MFMA_RUNS)
    list(APPEND _fp_flags -mfma)
  endif()
endif()
unset(CMAKE_REQUIRED_FLAGS)

# PCH NONE: the shared precompiled headers were built without -march=native.
ars_add_test(test_fp_contract PCH NONE test_dbscan_fp_contract.cpp)
set_source_files_properties(test_dbscan_fp_contract.cpp PROPERTIES COMPILE_OPTIONS "${_fp_flags}")
