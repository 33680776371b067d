find_package(benchmark REQUIRED)

function(ars_add_benchmark name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE ars::core benchmark::benchmark benchmark::benchmark_main)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/tests)  # shared scene fixtures
  ars_set_warnings(${name})
endfunction()

# One program per primitive (bench_<name>.cpp) plus the end-to-end runs.
file(GLOB _benches CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench_*.cpp)
if(NOT TARGET ars_can)
  list(FILTER _benches EXCLUDE REGEX "bench_can\\.cpp$")
endif()
if(NOT TARGET ars_dds)
  list(FILTER _benches EXCLUDE REGEX "bench_dds\\.cpp$")
endif()
if(NOT TARGET ars_smoother)
  list(FILTER _benches EXCLUDE REGEX "bench_smoother\\.cpp$")
endif()
foreach(src IN LISTS _benches)
  get_filename_component(name ${src} NAME_WE)
  ars_add_benchmark(${name} ${src})
endforeach()

if(TARGET bench_dds)
  target_link_libraries(bench_dds PRIVATE ars_dds)
endif()
if(TARGET bench_can)
  target_link_libraries(bench_can PRIVATE ars::can)
  target_compile_definitions(bench_can PRIVATE ARS_SHARED_DATA_DIR="${PROJECT_SOURCE_DIR}/../shared/data")
endif()
if(TARGET bench_smoother)
  target_link_libraries(bench_smoother PRIVATE ars::smoother)
endif()

# The MPPI benchmark once more, compiled for AVX2 + FMA (x86-64-v3): the packs switch to 32-byte
# vectors there (ars/control/mppi_kernels.hpp). It runs only on a CPU with those extensions.
include(CheckCXXCompilerFlag)
check_cxx_compiler_flag(-march=x86-64-v3 ARS_HAVE_MARCH_X86_64_V3)
if(ARS_HAVE_MARCH_X86_64_V3 AND TARGET bench_mppi)
  ars_add_benchmark(bench_mppi_avx2 ${CMAKE_CURRENT_SOURCE_DIR}/bench_mppi.cpp)
  target_compile_options(bench_mppi_avx2 PRIVATE -march=x86-64-v3)
endif()
