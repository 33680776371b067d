# ars::can: the IAC car's drive-by-wire bus. No dependency beyond the C++ library and Linux's
# socket headers; the DBC is read at run time (../shared/data/can/CAN1-INDY-V14.dbc in tests).
add_library(ars_can STATIC src/dbc.cpp src/codec.cpp src/frame.cpp src/transport.cpp src/dbw.cpp)
add_library(ars::can ALIAS ars_can)
set_target_properties(ars_can PROPERTIES EXPORT_NAME can POSITION_INDEPENDENT_CODE ON)
target_include_directories(ars_can PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_compile_features(ars_can PUBLIC cxx_std_20)
# The core's Eigen-free headers: ars/core/range_check.hpp in the public dbw.hpp (the settings'
# range tables), ars/core/bounded_io.hpp and ars/model/params.hpp (the steering ranges) in the
# sources. Installed beside the core's, under the same include root.
target_include_directories(ars_can PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include>)
ars_set_warnings(ars_can)
install(DIRECTORY include/ars DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
ars_export_component(can TARGETS ars_can)

add_executable(ars-dbw-node ars_dbw_node.cpp)
target_include_directories(ars-dbw-node PRIVATE ${PROJECT_SOURCE_DIR}/src/apps)  # cli.hpp
target_link_libraries(ars-dbw-node PRIVATE ars_can)
ars_set_warnings(ars-dbw-node)
install(TARGETS ars-dbw-node RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# Fuzzing (clang, ARS_BUILD_FUZZERS): the DBC reader and the frame decoders, from seed corpora.
ars_fuzz_objects(ars_can_fuzz_objects src/dbc.cpp src/codec.cpp src/frame.cpp src/dbw.cpp)
if(TARGET ars_can_fuzz_objects)
  target_include_directories(ars_can_fuzz_objects PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include ${PROJECT_SOURCE_DIR}/include)
  set(_can_shared "${PROJECT_SOURCE_DIR}/../shared/data/can")
  set(_dbc_corpus ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/corpus_dbc)
  if(EXISTS ${_can_shared}/CAN1-INDY-V14.dbc)
    list(APPEND _dbc_corpus ${_can_shared})
  endif()
  ars_add_fuzzer(fuzz_dbc SOURCES fuzz/fuzz_dbc.cpp
    LIBS ars_can_fuzz_objects CORPUS ${_dbc_corpus})
  ars_add_fuzzer(fuzz_can_frame SOURCES fuzz/fuzz_frame.cpp
    LIBS ars_can_fuzz_objects CORPUS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/corpus_log
    DEFINITIONS ARS_SHARED_DATA_DIR="${PROJECT_SOURCE_DIR}/../shared/data")
endif()
