# libFuzzer targets, shared by every fuzzed reader (clang only; skipped with a note otherwise).
#
#   ars_add_fuzzer(NAME SOURCES src... [OBJECTS objlib...] [LIBS lib...] CORPUS dir... [SECONDS n])
#
# The target is built with -fsanitize=fuzzer,address,undefined. Code it exercises must be
# compiled with coverage too: pass it as an OBJECT library made with ars_fuzz_objects(), not as
# the normal static library, or the fuzzer runs blind. CTest gets fuzz:NAME, a time-boxed pass
# from the seed corpora (new inputs go to a scratch folder in the build tree, never the source).
option(ARS_BUILD_FUZZERS "Build the libFuzzer targets and their short CTest passes (clang only)" OFF)
set(ARS_FUZZ_SECONDS 3 CACHE STRING "seconds each fuzz:* CTest pass runs")
set(_ars_fuzz_flags -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all)

function(ars_fuzz_objects name)
  if(NOT ARS_BUILD_FUZZERS OR NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    return()
  endif()
  add_library(${name} OBJECT ${ARGN})
  target_compile_options(${name} PRIVATE -fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=all)
endfunction()

function(ars_add_fuzzer name)
  cmake_parse_arguments(ARG "" "SECONDS" "SOURCES;OBJECTS;LIBS;CORPUS;DEFINITIONS" ${ARGN})
  if(NOT ARS_BUILD_FUZZERS)
    return()
  endif()
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(STATUS "ars: fuzzer ${name} needs clang's libFuzzer, not built with ${CMAKE_CXX_COMPILER_ID}")
    return()
  endif()
  add_executable(${name} ${ARG_SOURCES})
  foreach(o IN LISTS ARG_OBJECTS)
    target_sources(${name} PRIVATE $<TARGET_OBJECTS:${o}>)
  endforeach()
  target_compile_options(${name} PRIVATE ${_ars_fuzz_flags})
  target_link_options(${name} PRIVATE ${_ars_fuzz_flags})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS})
  target_compile_definitions(${name} PRIVATE ${ARG_DEFINITIONS})
  ars_set_warnings(${name})
  if(NOT ARG_SECONDS)
    set(ARG_SECONDS ${ARS_FUZZ_SECONDS})
  endif()
  if(ARS_BUILD_TESTS)
    set(_scratch ${CMAKE_CURRENT_BINARY_DIR}/${name}_corpus)
    # -rss_limit_mb and -timeout make an input that eats memory or hangs a failure, as a crash is.
    add_test(NAME fuzz:${name} COMMAND ${CMAKE_COMMAND} -E env ASAN_OPTIONS=detect_leaks=1
      $<TARGET_FILE:${name}> -max_total_time=${ARG_SECONDS} -timeout=5 -rss_limit_mb=1024 -print_final_stats=1
      ${_scratch} ${ARG_CORPUS})
    set_tests_properties(fuzz:${name} PROPERTIES FIXTURES_REQUIRED ${name}_scratch)
    add_test(NAME fuzz:${name}:scratch COMMAND ${CMAKE_COMMAND} -E make_directory ${_scratch})
    set_tests_properties(fuzz:${name}:scratch PROPERTIES FIXTURES_SETUP ${name}_scratch)
  endif()
endfunction()
