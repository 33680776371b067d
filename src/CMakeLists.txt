# Compiled components. Each one is optional: a build without its dependency still works.

# ars::io: YAML vehicle parameters and scenario files (yaml-cpp).
if(ARS_WITH_YAML)
  find_package(yaml-cpp QUIET)
  if(yaml-cpp_FOUND)
    add_library(ars_io io/params_yaml.cpp)
    add_library(ars::io ALIAS ars_io)
    set_target_properties(ars_io PROPERTIES EXPORT_NAME io POSITION_INDEPENDENT_CODE ON)
    target_include_directories(ars_io PUBLIC
      $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/io/include>
      $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
    target_link_libraries(ars_io PUBLIC ars::core PRIVATE yaml-cpp)
    ars_set_warnings(ars_io)
    install(DIRECTORY io/include/ars DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
    ars_export_component(io TARGETS ars_io DEPENDENCIES yaml-cpp)
  else()
    message(STATUS "ars: yaml-cpp not found, ars::io (YAML files) is not built")
  endif()
endif()

# Plot writer (SVG, no dependencies) used by the demo and ars-sim.
add_library(ars_plot STATIC plot/svg_plot.cpp)
target_include_directories(ars_plot PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/plot)
target_link_libraries(ars_plot PUBLIC ars::core)
ars_set_warnings(ars_plot)
