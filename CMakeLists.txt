cmake_minimum_required(VERSION 3.25)
project(ars VERSION 0.1.0 DESCRIPTION "Autonomous Race Stack algorithms library" LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake")
include(ArsHelpers)
include(ArsFuzz)

# Tests, benchmarks and examples are for ars's own developers; a parent project that pulls ars in
# with add_subdirectory or FetchContent gets only the libraries unless it asks.
set(ARS_TOP_LEVEL ${PROJECT_IS_TOP_LEVEL})
option(ARS_BUILD_TESTS "Build the unit tests" ${ARS_TOP_LEVEL})
option(ARS_BUILD_BENCHMARKS "Build the Google Benchmark programs" ${ARS_TOP_LEVEL})
option(ARS_BUILD_EXAMPLES "Build the examples and the ars-sim tool" ${ARS_TOP_LEVEL})
option(ARS_WARNINGS_AS_ERRORS "Treat compiler warnings as errors" OFF)
option(ARS_WITH_YAML "Build ars::io (YAML parameter and scenario files, needs yaml-cpp)" ON)
option(ARS_UNITY_BUILD "Build each test program and the scenario runner as one translation unit" ON)
option(ARS_UNIT_TESTS_AT_O0 "The asan preset: tests, tools and the fast examples at -O0, with the scenario runner's -O1 code linked first" OFF)
# Declared here, not in adapters/: src/ (configured first) links the scenario runner to it.
option(ARS_WITH_CAN "Build ars::can (DBC codec, SocketCAN transport, DBW watchdogs) and ars-dbw-node (Linux)" ON)
option(ARS_WITH_CERES "Enable ceres::Jet checks in the tests (needs Ceres)" ON)
option(ARS_WITH_SMOOTHER "Build ars::smoother (the fixed-lag smoother, needs Ceres)" ON)
option(ARS_WITH_TUNE "Build ars::tune (derivative-free tuning on NLopt) and ars-tune" ON)
option(ARS_USE_LLD "Link ars's own programs with lld where the compiler is clang and lld is installed" ON)

# The test build (clang) links about 90 sanitizer-instrumented programs; lld links the largest,
# test_closed_loop, in 1.6 s against GNU ld's 7.1 s. Only ars's own programs: a directory
# property, not part of the exported targets.
if(ARS_USE_LLD AND CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  include(CheckLinkerFlag)
  check_linker_flag(CXX "-fuse-ld=lld" ARS_HAVE_LLD)
  if(ARS_HAVE_LLD)
    add_link_options(-fuse-ld=lld)
  endif()
endif()

find_package(Eigen3 3.3 REQUIRED NO_MODULE)

# ---- ars::core: header-only, Eigen only -------------------------------------------------------
add_library(ars_core INTERFACE)
add_library(ars::core ALIAS ars_core)
set_target_properties(ars_core PROPERTIES EXPORT_NAME core)
target_include_directories(ars_core INTERFACE
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(ars_core INTERFACE Eigen3::Eigen)
target_compile_features(ars_core INTERFACE cxx_std_20)
ars_export_component(core TARGETS ars_core)

# ---- optional compiled components (src/) -----------------------------------------------------
if(ARS_BUILD_TESTS)
  enable_testing()  # before adapters/, whose fuzz passes are tests
endif()
add_subdirectory(src)
add_subdirectory(adapters)

# Tests before examples: Ninja 1.11 starts ready jobs in the order the build file declares
# them, and the test programs hold the build's longest compile (test_estimation).
if(ARS_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(ARS_BUILD_EXAMPLES)
  add_subdirectory(examples)
endif()
if(ARS_BUILD_BENCHMARKS)
  add_subdirectory(benchmarks)
endif()

# ---- packaging --------------------------------------------------------------------------------
install(DIRECTORY include/ars DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
ars_install_package()
