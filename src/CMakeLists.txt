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

# ars::smoother: ARS3's fixed-lag smoother on Ceres (its public header needs Eigen only).
if(ARS_WITH_SMOOTHER)
  find_package(Ceres QUIET)
  if(Ceres_FOUND)
    add_library(ars_smoother smoother/fixed_lag_smoother.cpp)
    add_library(ars::smoother ALIAS ars_smoother)
    set_target_properties(ars_smoother PROPERTIES EXPORT_NAME smoother POSITION_INDEPENDENT_CODE ON)
    target_link_libraries(ars_smoother PUBLIC ars::core PRIVATE Ceres::ceres)
    ars_set_warnings(ars_smoother)
    ars_export_component(smoother TARGETS ars_smoother DEPENDENCIES Ceres)
  else()
    message(STATUS "ars: Ceres not found, ars::smoother (fixed-lag smoother) is not built")
  endif()
endif()

# ars::lidar: PCL's GICP and NDT against the prior map, for measuring them beside the library's
# own registration (its public header, ars/estimation/pcl_registration.hpp, needs Eigen only; PCL
# is compiled here once, in src/lidar/, and its headers are SYSTEM includes).
option(ARS_WITH_LIDAR_PCL "Build ars::lidar (PCL's GICP and NDT map registration, needs PCL)" ON)
if(ARS_WITH_LIDAR_PCL)
  # Debian's PCLConfig looks for VTK (an optional dependency of PCL's visualisation side, none
  # of which is used here), and Debian's VTK config then fails generation when MPI's CMake
  # targets are absent (VTK::mpi links MPI::MPI_C). The search is switched off for this one call.
  set(_ars_no_vtk "${CMAKE_DISABLE_FIND_PACKAGE_VTK}")
  set(CMAKE_DISABLE_FIND_PACKAGE_VTK TRUE)
  find_package(PCL QUIET COMPONENTS common registration)
  set(CMAKE_DISABLE_FIND_PACKAGE_VTK "${_ars_no_vtk}")
  if(PCL_FOUND)
    add_library(ars_lidar lidar/pcl_registration.cpp)
    add_library(ars::lidar ALIAS ars_lidar)
    set_target_properties(ars_lidar PROPERTIES EXPORT_NAME lidar POSITION_INDEPENDENT_CODE ON)
    target_include_directories(ars_lidar SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
    target_compile_definitions(ars_lidar PRIVATE ${PCL_DEFINITIONS})
    target_link_libraries(ars_lidar PUBLIC ars::core PRIVATE ${PCL_LIBRARIES})
    ars_set_warnings(ars_lidar)
    # GCC 12's middle end warns (-Warray-bounds, -Wmaybe-uninitialized) inside PCL's inlined Eigen code
    # (TransformationEstimationSVD's 4-float load from a 3-vector, NDT's JacobiSVD: known false
    # positives); SYSTEM includes do not silence warnings raised after inlining.
    target_compile_options(ars_lidar PRIVATE $<$<CXX_COMPILER_ID:GNU>:-Wno-array-bounds -Wno-maybe-uninitialized>)
    if(ARS_UNIT_TESTS_AT_O0)
      # PCL's NDT and GICP are instantiated here, in the test build under the sanitizers: at -O1
      # Eigen's small products stay out of line and test_lidar's registration case took 20.5 s.
      target_compile_options(ars_lidar PRIVATE -O2)
    endif()
    ars_export_component(lidar TARGETS ars_lidar DEPENDENCIES PCL)
  else()
    message(STATUS "ars: PCL not found, ars::lidar (PCL GICP/NDT registration) is not built")
  endif()
endif()

# ars::tune: derivative-free tuning (BOBYQA, SBPLX) on NLopt (its public header needs std only).
if(ARS_WITH_TUNE)
  # Debian's libnlopt-dev and libnlopt-cxx-dev each install an NLoptConfig.cmake (cmake/nlopt:
  # NLopt::nlopt, cmake/nlopt_cxx: NLopt::nlopt_cxx); which one an unsorted search finds first
  # depends on the directory order. Sorted by name, it is the C library's, as in arsConfig.cmake.
  set(_ars_sort_order "${CMAKE_FIND_PACKAGE_SORT_ORDER}")
  set(_ars_sort_direction "${CMAKE_FIND_PACKAGE_SORT_DIRECTION}")
  set(CMAKE_FIND_PACKAGE_SORT_ORDER NAME)
  set(CMAKE_FIND_PACKAGE_SORT_DIRECTION ASC)
  find_package(NLopt QUIET)
  set(CMAKE_FIND_PACKAGE_SORT_ORDER "${_ars_sort_order}")
  set(CMAKE_FIND_PACKAGE_SORT_DIRECTION "${_ars_sort_direction}")
  if(TARGET NLopt::nlopt)
    add_library(ars_tune tune/tune.cpp)
    add_library(ars::tune ALIAS ars_tune)
    set_target_properties(ars_tune PROPERTIES EXPORT_NAME tune POSITION_INDEPENDENT_CODE ON)
    target_link_libraries(ars_tune PUBLIC ars::core PRIVATE NLopt::nlopt)
    ars_set_warnings(ars_tune)
    ars_export_component(tune TARGETS ars_tune DEPENDENCIES NLopt)
  else()
    message(STATUS "ars: NLopt not found, ars::tune (tuning) and ars-tune are not built")
  endif()
endif()

# Plot writer (SVG, no dependencies) used by the demo and ars-sim.
add_library(ars_plot STATIC plot/svg_plot.cpp)
target_include_directories(ars_plot PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/plot)
target_link_libraries(ars_plot PUBLIC ars::core)
ars_set_warnings(ars_plot)

# Scenario runner shared by ars-sim and the race demo.
if(ARS_BUILD_EXAMPLES OR ARS_BUILD_TESTS)
  # The runners that include the LiDAR simulation and registration (perception, lidar,
  # smoother) sit in one unity batch (8 files), so those headers are compiled once.
  add_library(ars_apps STATIC apps/scenario_runner.cpp apps/control_runs.cpp apps/estimation_runs.cpp apps/sweep.cpp
    apps/h2h_runs.cpp apps/perception_runs.cpp apps/lidar_runs.cpp apps/smoother_runs.cpp apps/can_runs.cpp
    apps/tool_args.cpp apps/range_page.cpp)
  target_include_directories(ars_apps PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/apps)
  # The four runners all instantiate the simulator, the race driver and the controllers.
  set_target_properties(ars_apps PROPERTIES UNITY_BUILD ${ARS_UNITY_BUILD})
  # Its own object in the archive: the CLI fuzzer (tests/) links a coverage-instrumented copy
  # ahead of ars_apps, which must then not pull this one in with the unity blob.
  set_source_files_properties(apps/tool_args.cpp PROPERTIES SKIP_UNITY_BUILD_INCLUSION ON)
  target_link_libraries(ars_apps PUBLIC ars::core ars_plot)
  if(TARGET ars_io)
    target_link_libraries(ars_apps PUBLIC ars_io)
    target_compile_definitions(ars_apps PRIVATE ARS_HAVE_IO=1)
  endif()
  if(TARGET ars_smoother)
    target_link_libraries(ars_apps PUBLIC ars_smoother)
    target_compile_definitions(ars_apps PRIVATE ARS_HAVE_SMOOTHER=1)
  endif()
  ars_set_warnings(ars_apps)
  if(ARS_UNIT_TESTS_AT_O0)
    # The test build's hot code: every scenario test, test_closed_loop and the DDS nodes run the
    # simulator, the filters and the LMPC from these objects (cmake/ArsHelpers.cmake). Under the
    # sanitizers -O1 leaves Eigen's product kernels out of line: time_trial_road took 29.0 s at
    # -O1 and 20.7 s at -O2, for 17 s more compile of the unity batch (116 -> 133 s).
    target_compile_options(ars_apps PRIVATE -O2)
  endif()
  # ars_can is defined after src/ (adapters/); CMake resolves the link at generation time.
  if(ARS_WITH_CAN AND CMAKE_SYSTEM_NAME STREQUAL "Linux")
    target_link_libraries(ars_apps PUBLIC ars_can)
    target_compile_definitions(ars_apps PRIVATE ARS_HAVE_CAN=1 ARS_APPS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  endif()
  add_executable(ars-sim apps/ars_sim.cpp)
  target_link_libraries(ars-sim PRIVATE ars_apps)
  ars_set_warnings(ars-sim)
  add_executable(ars-raceline apps/ars_raceline.cpp)
  target_link_libraries(ars-raceline PRIVATE ars_apps)
  ars_set_warnings(ars-raceline)
  # The test build: the command lines at -O0, what they run from ars_apps's -O1 objects.
  ars_use_apps_code_at_o1(ars-sim)
  ars_use_apps_code_at_o1(ars-raceline)
  install(TARGETS ars-sim ars-raceline RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
  # The LiDAR map builder (issue 17): a race scenario with the simulated LiDARs, the scans on the
  # ground-truth poses, voxel-filtered, written as PCD.
  add_executable(ars-lidar-map apps/ars_lidar_map.cpp)
  target_link_libraries(ars-lidar-map PRIVATE ars_apps)
  ars_set_warnings(ars-lidar-map)
  ars_use_apps_code_at_o1(ars-lidar-map)
  install(TARGETS ars-lidar-map RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endif()

# ars-tune: the scenario runner's knobs tuned on ars::tune (needs ars::io for its YAML files).
# ars_tune_app (src/tune/tune_app.cpp) holds its job file, objective and result file, for the
# tool and tests/tune; it is not installed.
if(TARGET ars_tune AND TARGET ars_io AND TARGET ars_apps)
  add_library(ars_tune_app STATIC tune/tune_app.cpp)
  target_include_directories(ars_tune_app PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/tune)
  target_link_libraries(ars_tune_app PUBLIC ars_tune ars_apps PRIVATE ars_io yaml-cpp)
  ars_set_warnings(ars_tune_app)
  add_executable(ars-tune apps/ars_tune.cpp)
  target_link_libraries(ars-tune PRIVATE ars_tune_app)
  ars_set_warnings(ars-tune)
  ars_use_apps_code_at_o1(ars-tune)
  install(TARGETS ars-tune RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endif()
