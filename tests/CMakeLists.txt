find_package(Catch2 2 REQUIRED)
include(Catch)

# Real circuit data lives beside the checkout (../shared/data); tests that need it skip when absent.
set(ARS_SHARED_DATA_DIR "${PROJECT_SOURCE_DIR}/../shared/data" CACHE PATH "shared test data folder")

add_library(ars_test_main OBJECT test_main.cpp)
target_link_libraries(ars_test_main PUBLIC Catch2::Catch2 ars::core)
target_include_directories(ars_test_main PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})

if(ARS_WITH_CERES)
  find_package(Ceres QUIET)
endif()

# One program per module: every .cpp in tests/<module>/ belongs to test_<module>.
foreach(module core model track sim control planning plot)
  file(GLOB _srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/*.cpp)
  if(_srcs)
    ars_add_test(test_${module} ${_srcs})
    if(Ceres_FOUND)
      # Only the Jet header is used; Ceres's include directories come with its target.
      target_include_directories(test_${module} SYSTEM PRIVATE
        $<TARGET_PROPERTY:Ceres::ceres,INTERFACE_INCLUDE_DIRECTORIES>)
      target_compile_definitions(test_${module} PRIVATE ARS_HAVE_CERES=1)
    endif()
  endif()
endforeach()

foreach(module sim)
  if(TARGET test_${module} AND TARGET ars_io)
    target_link_libraries(test_${module} PRIVATE ars::io)
  endif()
endforeach()
if(TARGET test_plot)
  target_link_libraries(test_plot PRIVATE ars_plot)
endif()
