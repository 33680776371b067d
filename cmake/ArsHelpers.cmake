# Helpers shared by the ars build: warnings, components and the package export.

set(ARS_COMPONENTS "" CACHE INTERNAL "components built in this tree")

# Warnings for every target of the project itself (never forced on consumers).
function(ars_set_warnings target)
  if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Wshadow -Wconversion
      -Wno-sign-conversion -Wnon-virtual-dtor -Wold-style-cast -Woverloaded-virtual)
    if(ARS_WARNINGS_AS_ERRORS)
      target_compile_options(${target} PRIVATE -Werror)
    endif()
  endif()
endfunction()

# The test build (ARS_UNIT_TESTS_AT_O0) compiles a program at -O0 and still runs the library's hot
# code at -O1: the scenario runner's objects (ars_apps, -O1) go first on the link line, where
# the linker keeps the first copy of each inline function and template instantiation that
# several objects define (COMDAT groups). The program's own -O0 code calls the simulator, the
# filters, the planners and the controllers out of line, so those calls reach the -O1 copies;
# only what ars_apps does not instantiate runs at -O0. The copies come from the same headers
# under the same flags but for -O1, so this is what a normal link of the two would pick if the
# order were reversed: nothing but the speed depends on it. A program whose Eigen is
# configured differently (tests/optim/eigen_malloc_guard.hpp) must not use it.
# test_closed_loop: 55 s of compile at -O1, 20 s at -O0 this way, the same 18 s of run time
# (270 s with its own -O0 copies).
function(ars_use_apps_code_at_o1 target)
  if(ARS_UNIT_TESTS_AT_O0 AND TARGET ars_apps)
    target_compile_options(${target} PRIVATE -O0)
    target_link_options(${target} PRIVATE $<TARGET_OBJECTS:ars_apps>)
    target_link_libraries(${target} PRIVATE ars_apps)
  endif()
endfunction()

# Registers a component: its targets go into their own export set, so that
# find_package(ars COMPONENTS name) loads exactly what was built and installed.
function(ars_export_component name)
  cmake_parse_arguments(ARG "" "" "TARGETS;DEPENDENCIES" ${ARGN})
  install(TARGETS ${ARG_TARGETS} EXPORT ars-${name}-targets
    ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
    LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
    RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR}
    INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
  install(EXPORT ars-${name}-targets NAMESPACE ars::
    DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/ars)
  set(ARS_COMPONENTS ${ARS_COMPONENTS} ${name} CACHE INTERNAL "components built in this tree")
  set(ARS_COMPONENT_DEPS_${name} "${ARG_DEPENDENCIES}" CACHE INTERNAL "find_dependency lines")
endfunction()

function(ars_install_package)
  set(ARS_COMPONENT_DEPENDENCY_BLOCK "")
  foreach(c IN LISTS ARS_COMPONENTS)
    string(APPEND ARS_COMPONENT_DEPENDENCY_BLOCK "set(_ars_deps_${c} \"${ARS_COMPONENT_DEPS_${c}}\")\n")
  endforeach()
  set(ARS_INSTALLED_COMPONENTS "${ARS_COMPONENTS}")
  configure_package_config_file(${PROJECT_SOURCE_DIR}/cmake/arsConfig.cmake.in
    ${PROJECT_BINARY_DIR}/arsConfig.cmake
    INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/ars)
  # The core is header-only, but compiled components make the installed tree architecture
  # dependent, so ARCH_INDEPENDENT is only claimed when none was built.
  set(_arch "")
  if(ARS_COMPONENTS STREQUAL "core")
    set(_arch ARCH_INDEPENDENT)
  endif()
  write_basic_package_version_file(${PROJECT_BINARY_DIR}/arsConfigVersion.cmake
    VERSION ${PROJECT_VERSION} COMPATIBILITY SameMajorVersion ${_arch})
  install(FILES ${PROJECT_BINARY_DIR}/arsConfig.cmake ${PROJECT_BINARY_DIR}/arsConfigVersion.cmake
    DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/ars)
endfunction()

# One Catch2 test program, registered test case by test case with CTest:
#   ars_add_test(name [PCH host|NONE] sources...)
# It reuses the precompiled headers of target `host` (default ars_test_pch, see tests/), which
# needs the same compile definitions and flags; a source built with other flags (say another
# -march) takes PCH NONE.
function(ars_add_test name)
  cmake_parse_arguments(ARG "" "PCH" "" ${ARGN})
  add_executable(${name} ${ARG_UNPARSED_ARGUMENTS})
  # One translation unit per test program: the files of a module instantiate the same Eigen
  # kernels and ars templates, and a unity build compiles and optimises them once.
  set_target_properties(${name} PROPERTIES UNITY_BUILD ${ARS_UNITY_BUILD} UNITY_BUILD_BATCH_SIZE 0)
  target_link_libraries(${name} PRIVATE ars::core ars_test_main)
  ars_set_warnings(${name})
  target_compile_definitions(${name} PRIVATE ${ARS_TEST_DEFINITIONS})
  if(NOT ARG_PCH)
    set(ARG_PCH ars_test_pch)
  endif()
  if(NOT ARG_PCH STREQUAL "NONE" AND TARGET ${ARG_PCH})
    target_precompile_headers(${name} REUSE_FROM ${ARG_PCH})
  endif()
  catch_discover_tests(${name} TEST_PREFIX "${name}:" PROPERTIES SKIP_RETURN_CODE 4)
endfunction()
