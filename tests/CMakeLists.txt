find_package(Catch2 2 REQUIRED)
include(Catch)

# Real circuit data lives beside the checkout (../shared/data); tests that need it skip when absent.
set(ARS_SHARED_DATA_DIR "${PROJECT_SOURCE_DIR}/../shared/data" CACHE PATH "shared test data folder")

add_library(ars_test_main OBJECT test_main.cpp)
# Catch2's runner is 30 s of optimiser time under the sanitizers and never hot: build it at -O0.
set_source_files_properties(test_main.cpp PROPERTIES COMPILE_OPTIONS -O0)
target_link_libraries(ars_test_main PUBLIC Catch2::Catch2 ars::core)
target_include_directories(ars_test_main PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})

if(ARS_WITH_CERES)
  find_package(Ceres QUIET)
endif()

# Compile definitions every test program shares (a reused precompiled header needs them equal).
set(ARS_TEST_DEFINITIONS ARS_SHARED_DATA_DIR="${ARS_SHARED_DATA_DIR}" ARS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
if(Ceres_FOUND)
  list(APPEND ARS_TEST_DEFINITIONS ARS_HAVE_CERES=1)
endif()

# Precompiled headers: Catch2, Eigen and the standard library are parsed once, not once per test
# file (about 3 s of clang front-end time each). Two hosts, because the control tests
# configure Eigen before including it (eigen_malloc_guard.hpp: EIGEN_RUNTIME_NO_MALLOC and a
# counting eigen_assert), and that configuration must be in the header before Eigen is.
set(_ars_pch_headers <catch2/catch.hpp> <Eigen/Dense> <algorithm> <array> <cmath> <cstdint> <filesystem>
  <fstream> <functional> <iostream> <limits> <map> <memory> <optional> <sstream> <string> <utility> <vector>)
set(_ars_pch_hosts ars_test_pch)
if(NOT ARS_UNIT_TESTS_AT_O0)
  list(APPEND _ars_pch_hosts ars_test_pch_eigen_guard)  # the test build has no use for it (below)
endif()
foreach(_host IN LISTS _ars_pch_hosts)
  add_library(${_host} OBJECT pch_host.cpp)
  target_link_libraries(${_host} PRIVATE Catch2::Catch2 ars::core)
  target_compile_definitions(${_host} PRIVATE ${ARS_TEST_DEFINITIONS})
  ars_set_warnings(${_host})
endforeach()
target_precompile_headers(ars_test_pch PRIVATE ${_ars_pch_headers})
if(ARS_UNIT_TESTS_AT_O0)
  target_compile_options(ars_test_pch PRIVATE -O0)  # its programs are -O0 (ars_use_apps_code_at_o1)
endif()
if(TARGET ars_test_pch_eigen_guard)
  target_precompile_headers(ars_test_pch_eigen_guard PRIVATE
    "${CMAKE_CURRENT_SOURCE_DIR}/optim/eigen_malloc_guard.hpp" ${_ars_pch_headers})
endif()

# The test build compiles the test programs at -O0 and links the scenario runner's -O1 code
# first (ars_use_apps_code_at_o1, cmake/ArsHelpers.cmake): the simulator, filters, planners and
# controllers the tests drive run at -O1 while the tests themselves cost only -O0 to compile.
# The control program configures Eigen its own way (eigen_malloc_guard.hpp, for the allocation
# tests of the QP, the LMPC and MPPI), so it cannot share ars_apps's copies: it is
# simulation-free and runs in a second at -O0 on its own, in one unity file (no precompiled
# header: one translation unit has nothing to share it with). The files listed stay outside their unity files (their helpers
# share names).
set(ARS_UNIT_TESTS_O0_SOURCES estimation/test_eskf.cpp estimation/test_ukf.cpp estimation/test_imq_failover.cpp
  perception/test_tracker.cpp model/test_dynamic_model.cpp)
if(ARS_UNIT_TESTS_AT_O0)
  set_source_files_properties(${ARS_UNIT_TESTS_O0_SOURCES} PROPERTIES SKIP_UNITY_BUILD_INCLUSION ON)
endif()

# The closed-loop tests (every file that runs the simulator, the race driver or the estimator in
# the loop) form one program of their own, test_closed_loop: its unity file instantiates the
# simulator, the sensor models, the ESKF and the race driver once instead of once per module
# (at -O1: 49 s of compile for the one against 85 s for the three module files they came from).
set(ARS_CLOSED_LOOP_SOURCES estimation/test_closed_loop.cpp perception/test_radar_closed_loop.cpp
  perception/test_prediction.cpp perception/test_dbscan_alloc.cpp perception/test_radar_geometry.cpp
  sim/test_race_driver_line.cpp sim/test_simulator.cpp sim/test_sensors.cpp control/test_lmpc_closed_loop.cpp
  estimation/test_lidar_closed_loop.cpp)
list(TRANSFORM ARS_CLOSED_LOOP_SOURCES PREPEND ${CMAKE_CURRENT_SOURCE_DIR}/)
# Declared first: it holds the build's longest compile (see the top-level CMakeLists.txt).
ars_add_test(test_closed_loop ${ARS_CLOSED_LOOP_SOURCES} ${CMAKE_CURRENT_SOURCE_DIR}/alloc_counter.cpp)
ars_use_apps_code_at_o1(test_closed_loop)
if(Ceres_FOUND)
  target_include_directories(test_closed_loop SYSTEM PRIVATE $<TARGET_PROPERTY:Ceres::ceres,INTERFACE_INCLUDE_DIRECTORIES>)
endif()


# One program per module: every other .cpp in tests/<module>/ belongs to test_<module>.
# Longest compiles first (see the top-level CMakeLists.txt on the job order).
foreach(module estimation perception optim sim control planning model track core plot io can dds smoother tune lidar)
  if(module STREQUAL "io" AND NOT TARGET ars_io)
    message(STATUS "ars: no ars::io (yaml-cpp), its tests are not built")
    continue()
  endif()
  if(module STREQUAL "can" AND NOT TARGET ars_can)
    continue()
  endif()
  if(module STREQUAL "dds" AND NOT TARGET ars_dds)
    continue()
  endif()
  if(module STREQUAL "smoother" AND NOT TARGET ars_smoother)
    continue()
  endif()
  if(module STREQUAL "tune" AND NOT TARGET ars_tune)
    continue()
  endif()
  if(module STREQUAL "lidar" AND NOT TARGET ars_lidar)
    continue()
  endif()
  file(GLOB _srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/*.cpp)
  list(REMOVE_ITEM _srcs ${ARS_CLOSED_LOOP_SOURCES})
  if(module MATCHES "^(control|estimation|perception|planning)$")
    list(APPEND _srcs ${CMAKE_CURRENT_SOURCE_DIR}/alloc_counter.cpp)  # its allocation tests count
  endif()
  if(_srcs)
    set(_pch ars_test_pch)
    if(module STREQUAL "control")
      set(_pch ars_test_pch_eigen_guard)
    endif()
    set(_own_eigen OFF)
    if(_pch STREQUAL "ars_test_pch_eigen_guard" AND ARS_UNIT_TESTS_AT_O0)
      set(_own_eigen ON)
      set(_pch NONE)
    endif()
    ars_add_test(test_${module} PCH ${_pch} ${_srcs})
    if(_pch STREQUAL "ars_test_pch")
      ars_use_apps_code_at_o1(test_${module})
    elseif(_own_eigen)
      target_compile_options(test_${module} PRIVATE -O0)
    endif()
    if(Ceres_FOUND)
      # Only the Jet header is used; Ceres's include directories come with its target.
      target_include_directories(test_${module} SYSTEM PRIVATE
        $<TARGET_PROPERTY:Ceres::ceres,INTERFACE_INCLUDE_DIRECTORIES>)
    endif()
  endif()
endforeach()

if(TARGET test_io)
  # test_bad_inputs.cpp drives the tools' parsers and the scenario lookup (ars_apps).
  target_link_libraries(test_io PRIVATE ars::io ars_apps)
endif()
if(TARGET test_can)
  target_link_libraries(test_can PRIVATE ars::can)
  target_compile_definitions(test_can PRIVATE ARS_DBW_NODE="$<TARGET_FILE:ars-dbw-node>")
  add_dependencies(test_can ars-dbw-node)
  # The node is a process of its own: every bad argument exits non-zero and names the option.
  foreach(_case "run --fd 3" "run --dbc x --fd 3 --rate 5000" "run --dbc x --can can0 --fd 3" "replay --dbc x"
                "run --dbc x --fd 3 --stop-brake-kpa nan" "frobnicate")
    string(REPLACE " " ";" _args "${_case}")
    add_test(NAME "dbw_node:bad_args:${_case}" COMMAND ars-dbw-node ${_args})
    set_tests_properties("dbw_node:bad_args:${_case}" PROPERTIES WILL_FAIL ON)
  endforeach()
  add_test(NAME dbw_node:bad_dbc COMMAND ars-dbw-node run --dbc /dev/null --fd 0)
  set_tests_properties(dbw_node:bad_dbc PROPERTIES PASS_REGULAR_EXPRESSION "/dev/null:0: DBC file '/dev/null' is not a regular file")
endif()
if(TARGET test_dds)
  target_link_libraries(test_dds PRIVATE ars_dds)
  if(TARGET ars-dbw-node)  # the DBW node's DDS side, as a process (test_dbw_node.cpp)
    target_link_libraries(test_dds PRIVATE ars_can)
    target_compile_definitions(test_dds PRIVATE ARS_DBW_NODE="$<TARGET_FILE:ars-dbw-node>")
    add_dependencies(test_dds ars-dbw-node)
  else()
    set_source_files_properties(dds/test_dbw_node.cpp PROPERTIES HEADER_FILE_ONLY ON)
  endif()
endif()
# The DDS nodes (issue 15). Bad configs exit non-zero naming the file and key; the SIL runs the
# bridge and the three nodes as processes over Cyclone DDS on loopback (domain 101, its own)
# against the in-process run of the same scenario (tests/dds/sil_compare.sh).
if(TARGET ars-sim-bridge AND TARGET ars-sim)
  set(_cfg ${CMAKE_CURRENT_SOURCE_DIR}/dds/configs)
  add_test(NAME dds:bad_config:range COMMAND ars-control-node --config ${_cfg}/bad_range.yaml)
  set_tests_properties(dds:bad_config:range PROPERTIES PASS_REGULAR_EXPRESSION "bad_range.yaml: odometry_timeout_s: -1 is outside")
  add_test(NAME dds:bad_config:unknown_key COMMAND ars-control-node --config ${_cfg}/unknown_key.yaml)
  set_tests_properties(dds:bad_config:unknown_key PROPERTIES PASS_REGULAR_EXPRESSION "unknown key\\(s\\): odometry_timeout[\r\n]")
  add_test(NAME dds:bad_config:topic COMMAND ars-localization-node --config ${_cfg}/bad_topic.yaml)
  set_tests_properties(dds:bad_config:topic PROPERTIES PASS_REGULAR_EXPRESSION "topics.odometry: topic 'odometry/filtered': a ROS topic is absolute")
  add_test(NAME dds:bad_domain COMMAND ars-perception-node)
  set_tests_properties(dds:bad_domain PROPERTIES ENVIRONMENT "ROS_DOMAIN_ID=233" PASS_REGULAR_EXPRESSION "ROS_DOMAIN_ID '233' is not an integer in \\[0, 232\\]")
  add_test(NAME dds:bad_args COMMAND ars-sim-bridge --laps 0)
  set_tests_properties(dds:bad_args PROPERTIES PASS_REGULAR_EXPRESSION "--laps must be in \\[1, 100\\]")
  add_test(NAME dds:sil_lvms COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/dds/sil_compare.sh
    $<TARGET_FILE_DIR:ars-sim-bridge> $<TARGET_FILE:ars-sim> 101)
  # The two longest tests of the suite (about 60 s and 35 s under ASan): a high COST starts
  # them first, beside the rest, instead of last, on a fresh clone with no timing history.
  set_tests_properties(dds:sil_lvms PROPERTIES TIMEOUT 900 COST 1000)
  # The same SIL with the CAN bus in the loop (issue 16): control node -> DDS -> ars-dbw-node ->
  # CAN -> the bridge as the DBW, lock-stepped on the simulator's clock, the same bounds, for one
  # lap (CI time: 37 s under ASan for two; dds:sil_lvms drives two).
  if(TARGET ars-dbw-node AND EXISTS "${ARS_SHARED_DATA_DIR}/can/CAN1-INDY-V14.dbc")
    add_test(NAME dds:sil_can COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/dds/sil_compare.sh
      $<TARGET_FILE_DIR:ars-sim-bridge> $<TARGET_FILE:ars-sim> 103 --can 1 ${ARS_SHARED_DATA_DIR}/can/CAN1-INDY-V14.dbc)
    set_tests_properties(dds:sil_can PROPERTIES TIMEOUT 600 COST 900)
  endif()
  # Head to head over DDS: the radar lists through the perception node, the opponent list to the
  # control node's behaviour planner and ACC (the in-process h2h_follow_lvms keeps >= 30.4 m):
  # no contact, no track-limit violation, the true gap never under d_0 - 1 m = 29 m.
  add_test(NAME dds:sil_h2h_follow COMMAND bash ${PROJECT_SOURCE_DIR}/scripts/sil.sh --scenario h2h_follow_lvms --acc
    --laps 1 --domain 102 --bin-dir $<TARGET_FILE_DIR:ars-sim-bridge>)
  set_tests_properties(dds:sil_h2h_follow PROPERTIES TIMEOUT 900 COST 900 PASS_REGULAR_EXPRESSION
    "\"collisions\":0,\"track_limit_violations\":0,.*\"min_gap_m\":(29\\.[0-9]*|[3-9][0-9](\\.[0-9]*)?),.*\"result\":\"ok\"")
endif()
if(TARGET test_plot)
  target_link_libraries(test_plot PRIVATE ars_plot)
endif()
if(TARGET test_smoother)
  target_link_libraries(test_smoother PRIVATE ars::smoother)
  # The test build's -O0 program takes the library's -O1 copies of the Eigen kernels both use
  # (its objects first, as ars_use_apps_code_at_o1 does for the scenario runner): 3 s, not 17.
  if(ARS_UNIT_TESTS_AT_O0)
    target_link_options(test_smoother PRIVATE $<TARGET_OBJECTS:ars_smoother>)
  endif()
endif()

if(TARGET test_lidar)
  target_link_libraries(test_lidar PRIVATE ars::lidar)
endif()
if(TARGET test_tune)
  # ars::tune on analytic objectives; with ars-tune's job library (ars::io and the scenario
  # runner) also its YAML reader and one short closed-loop tuning.
  target_link_libraries(test_tune PRIVATE ars::tune)
  if(TARGET ars_tune_app)
    target_link_libraries(test_tune PRIVATE ars_tune_app)
  else()
    set_source_files_properties(tune/test_tune_app.cpp PROPERTIES HEADER_FILE_ONLY ON)
  endif()
endif()
if(TARGET ars-tune)
  # The tool refuses a bad tune file before any run, naming the file, the key and its line.
  add_test(NAME tune:bad_job COMMAND ars-tune ${CMAKE_CURRENT_SOURCE_DIR}/tune/bad_job.yaml
    --out ${CMAKE_CURRENT_BINARY_DIR}/tune_bad_job_result.yaml)
  set_tests_properties(tune:bad_job PROPERTIES PASS_REGULAR_EXPRESSION "bad_job.yaml: unknown key 'algoritm' \\(line 3\\)")
endif()

# Closed-loop regression runs: every built-in scenario must complete (exit 0) in the test build.
if(TARGET ars-sim)
  # One list per module; a scenario whose expected outcome is a failure (a spin to show) sets
  # its own properties below its module's list.
  set(_race_scenarios demo_lvms ims_time_trial road_lap lvms_follow)
  set(_control_scenarios pp_ims_205 lmpc_lvms_260 lmpc_road abs_straight lvrc_spin_ars2 lvrc_spin_ars mpc_failover
      time_trial_road time_trial_lvms)
  set(_estimation_scenarios localize_lvms gnss_denial_straight gnss_denial_turn gnss_outliers gnss_outliers_plain gnss_failover
    localize_road gnss_denial_road_straight gnss_denial_road_turn gnss_outliers_road gnss_failover_road)
  set(_perception_scenarios radar_h2h_lvms radar_h2h_fast radar_h2h_road radar_fov_gap radar_opponent_stop
    acc_follow_road h2h_follow_lvms)
  foreach(sc ${_race_scenarios} ${_control_scenarios} ${_estimation_scenarios} ${_perception_scenarios})
    add_test(NAME scenario:${sc} COMMAND ars-sim run ${sc} --json)
  endforeach()
  # Control (issue 6): the closed-loop figures on the JSON, one ordered regex per scenario (a
  # pass regex replaces the exit-code check, so it starts with the completed status). _f1 is a
  # number with |x| < 1, _f04 |x| < 0.4, _f05 |x| < 0.5; tiny values may print as 1e-05.
  set(_e "|-?[0-9.]+e-[0-9]+")
  set(_f1 "(-?0\\.[0-9]+${_e})")
  set(_f04 "(-?0\\.[0-3][0-9]*${_e})")
  set(_f05 "(-?0\\.[0-4][0-9]*${_e})")
  set(_ok "\"status\":\"completed\"")
  set_tests_properties(scenario:pp_ims_205 PROPERTIES PASS_REGULAR_EXPRESSION
    "${_ok}.*\"cte_min_m\":${_f1},\"cte_max_m\":${_f1},")
  set_tests_properties(scenario:lmpc_lvms_260 PROPERTIES PASS_REGULAR_EXPRESSION
    "${_ok}.*\"cte_min_m\":${_f04},\"cte_max_m\":${_f04},\"heading_err_max_deg\":${_f1},")
  set_tests_properties(scenario:lmpc_road PROPERTIES PASS_REGULAR_EXPRESSION
    "${_ok}.*\"top_speed_kph\":(19[0-9]|2[0-9][0-9])[.,].*\"cte_min_m\":${_f05},\"cte_max_m\":${_f05},")
  set_tests_properties(scenario:abs_straight PROPERTIES PASS_REGULAR_EXPRESSION
    "${_ok}.*\"stop_distance_ratio_bias_limited\":(1\\.0[0-4][0-9]*|0\\.9[89][0-9]*),\"max_slip_ratio\":(0\\.[0-2][0-9]*${_e}),\"slip_rms_err\":(0\\.0[0-2][0-9]*|0\\.03,${_e})")
  set_tests_properties(scenario:mpc_failover PROPERTIES PASS_REGULAR_EXPRESSION
    "${_ok}.*\"controller_switches\":[1-9][0-9]*,\"max_cte_step_m\":(0\\.[0-2][0-9]*${_e}),")
  set_tests_properties(scenario:lvrc_spin_ars2 PROPERTIES PASS_REGULAR_EXPRESSION "${_ok}.*\"spun\":true")
  # MPPI (issue 14): the dynamic MPPI's closed-loop runs, 1024 rollouts at 100 Hz, take minutes
  # under the sanitizers, so they are registered in an optimised build only (label mppi:
  # `ctest --test-dir build/release -L mppi`); the test build covers the MPPI in closed loop in
  # test_closed_loop (512 rollouts, 7 s of LVMS). Road: completed, peak >= 200 km/h, no
  # violation, the lap within 2 % of the LMPC's on the same line and profile; LVMS: |CTE| <
  # 0.5 m; failover: a handover with a CTE step < 0.3 m; the kinematic MPPI at the paper's
  # 72 km/h on LVMS: completed, |CTE| < 0.5 m, no contact, no violation.
  if(NOT ARS_UNIT_TESTS_AT_O0)
    foreach(sc mppi_road mppi_lvms_260 mppi_failover mppi_kinematic_lvms)
      add_test(NAME scenario:${sc} COMMAND ars-sim run ${sc} --json)
      set_tests_properties(scenario:${sc} PROPERTIES LABELS mppi)
    endforeach()
    set_tests_properties(scenario:mppi_road PROPERTIES PASS_REGULAR_EXPRESSION
      "${_ok}.*\"top_speed_kph\":(2[0-9][0-9])[.,].*\"track_limit_violations\":0,.*\"lap_time_ratio\":(0\\.9[89][0-9]*|1\\.0[01][0-9]*|1\\.02|1),")
    set_tests_properties(scenario:mppi_lvms_260 PROPERTIES PASS_REGULAR_EXPRESSION
      "${_ok}.*\"cte_min_m\":${_f05},\"cte_max_m\":${_f05},.*\"track_limit_violations\":0,")
    set_tests_properties(scenario:mppi_failover PROPERTIES PASS_REGULAR_EXPRESSION
      "${_ok}.*\"controller_switches\":[1-9][0-9]*,\"max_cte_step_m\":(0\\.[0-2][0-9]*${_e}),")
    set_tests_properties(scenario:mppi_kinematic_lvms PROPERTIES PASS_REGULAR_EXPRESSION
      "${_ok}.*\"cte_min_m\":${_f05},\"cte_max_m\":${_f05},.*\"collisions\":0,\"track_limit_violations\":0,")
  endif()
  # LiDAR localisation (issue 17): 30 s of GNSS denial at race speed on LiDAR map registration,
  # IMU and wheels (lateral <= 0.3 m, along-track <= 1 m, yaw <= 0.2 deg, the no-LiDAR run
  # reported), and the GNSS heading jumps with the LiDAR in the fusion (yaw <= 0.3 deg). 8-18 s
  # each in Release, minutes under the sanitizers: optimised builds only (label lidar, `ctest
  # --test-dir build/release -L lidar`); the test build runs a 10 s denial in test_closed_loop.
  if(NOT ARS_UNIT_TESTS_AT_O0)
    foreach(sc lidar_localize_lvms lidar_localize_road gnss_yaw_jumps_road)
      add_test(NAME scenario:${sc} COMMAND ars-sim run ${sc} --json)
      set_tests_properties(scenario:${sc} PROPERTIES LABELS lidar)
    endforeach()
    foreach(sc lidar_localize_lvms lidar_localize_road)
      set_tests_properties(scenario:${sc} PROPERTIES PASS_REGULAR_EXPRESSION
        "${_ok}.*\"max_lat_err_m\":(0\\.[0-2][0-9]*${_e}|0\\.3),\"max_lon_err_m\":${_f1},\"max_yaw_err_deg\":(0\\.[01][0-9]*${_e}|0\\.2),.*\"lidar_fused\":[1-9][0-9]*,.*\"no_lidar_max_lat_err_m\":[0-9.e-]+,\"no_lidar_max_lon_err_m\":[0-9.e-]+,")
    endforeach()
    # Both estimators on the LiDAR poses through lidar_localize_lvms's 30 s denial (driven on the
    # truth): every fused pose reaches the smoother too, both within 10 cm RMSE.
    if(TARGET ars_smoother)
      add_test(NAME scenario:smoother_vs_eskf_lidar COMMAND ars-sim run smoother_vs_eskf_lidar --json)
      set_tests_properties(scenario:smoother_vs_eskf_lidar PROPERTIES LABELS lidar PASS_REGULAR_EXPRESSION
        "${_ok}.*\"eskf_pos_rmse_m\":(0\\.0[0-9]*${_e}),.*\"smoother_pos_rmse_m\":(0\\.0[0-9]*${_e}),.*\"smoother_failed_updates\":0,\"smoother_lidar_poses\":[1-9][0-9][0-9]+,")
    endif()
    set_tests_properties(scenario:gnss_yaw_jumps_road PROPERTIES PASS_REGULAR_EXPRESSION
      "${_ok}.*\"max_yaw_err_deg\":(0\\.[0-2][0-9]*${_e}|0\\.3),.*\"lidar_fused\":[1-9][0-9]*,.*\"no_lidar_max_yaw_err_deg\":[0-9.e-]+,")
  endif()
  # Radar-LiDAR fusion (issue 17, part 2; docs/lidar_detection.md): the three LiDARs' boxes in
  # the radar's tracker, a radar-only reference tracker beside it. Head to head on the road
  # course: distance error mean <= 0.3 m, velocity error sigma <= 0.3 m/s, track latency
  # |lag| <= 50 ms, the radar-only figures reported. A car stopped beyond the hairpin: first
  # box at >= 120 m (32 lines), the radar-only tracker never tracks it, the ego stops behind it
  # (< 0.5 m/s at the end) with no contact. 2-4 s each in Release, over the CI's budget under
  # the sanitizers: optimised builds only (label lidar); the test build runs the cheap
  # closed-loop form in test_closed_loop ("radar-LiDAR fusion in closed loop").
  if(NOT ARS_UNIT_TESTS_AT_O0)
    foreach(sc fusion_h2h_road lidar_static_obstacle_road)
      add_test(NAME scenario:${sc} COMMAND ars-sim run ${sc} --json)
      set_tests_properties(scenario:${sc} PROPERTIES LABELS lidar)
    endforeach()
    set(_fus03 "(0\\.[0-2][0-9]*${_e}|0\\.3)")
    set_tests_properties(scenario:fusion_h2h_road PROPERTIES PASS_REGULAR_EXPRESSION
      "${_ok}.*\"collisions\":0,.*\"opp_dist_err_mean_m\":${_fus03},.*\"opp_vel_err_std_mps\":${_fus03},.*\"false_tracks_confirmed\":0,\"track_losses\":0,.*\"track_latency_s\":(-?0\\.0[0-4][0-9]*${_e}|-?0\\.05),\"lidar_lines\":32,.*\"lidar_false_detections\":0,.*\"radar_only_opp_dist_err_mean_m\":[0-9.e-]+,.*\"radar_only_opp_vel_err_std_mps\":[0-9.e-]+,")
    set_tests_properties(scenario:lidar_static_obstacle_road PROPERTIES PASS_REGULAR_EXPRESSION
      "${_ok}.*\"collisions\":0,\"track_limit_violations\":0,.*\"lidar_lines\":32,.*\"lidar_first_detection_range_m\":(1[2-9][0-9]|2[0-4][0-9])(\\.[0-9]*)?,.*\"radar_only_detected\":false,\"final_speed_mps\":(0\\.[0-4][0-9]*${_e}|0),")
  endif()
  # The fixed-lag smoother beside the ESKF on the same sensor streams (issue 17, part 3): both
  # scored, no failed update, the ESKF within its RTK bound (5 cm RMSE), the smoother within
  # 0.4 m (it has no lateral wheel odometry through the 6 s denial; docs/estimation.md).
  if(TARGET ars_smoother)
    add_test(NAME scenario:smoother_vs_eskf COMMAND ars-sim run smoother_vs_eskf --json)
    set_tests_properties(scenario:smoother_vs_eskf PROPERTIES PASS_REGULAR_EXPRESSION
      "${_ok}.*\"eskf_pos_rmse_m\":(0\\.0[0-4][0-9]*${_e}),.*\"smoother_pos_rmse_m\":${_f04},.*\"smoother_nees_mean\":[0-9.e+-]+,.*\"scored_keyframes\":[1-9][0-9]*,\"smoother_failed_updates\":0,.*\"eskf_ms_per_keyframe_interval\":[0-9.e-]+,.*\"smoother_update_ms_mean\":[0-9.e-]+,")
    # The driver on the smoother's estimate (the output type the localizer publishes): 30 s at
    # up to 260 km/h within the track, the smoother's RMSE under 5 cm, 2,500+ ticks on it.
    # Optimised builds only (label smoother; 9 s under the sanitizers, which run smoother_vs_eskf).
    if(NOT ARS_UNIT_TESTS_AT_O0)
      add_test(NAME scenario:smoother_drives_lvms COMMAND ars-sim run smoother_drives_lvms --json)
      set_tests_properties(scenario:smoother_drives_lvms PROPERTIES LABELS smoother PASS_REGULAR_EXPRESSION
        "${_ok}.*\"top_speed_kph\":2[5-9][0-9][.,].*\"track_limit_violations\":0,.*\"smoother_pos_rmse_m\":(0\\.0[0-4][0-9]*${_e}),.*\"smoother_failed_updates\":0,.*\"ticks_on_smoother\":(2[5-9][0-9][0-9]|[3-9][0-9][0-9][0-9])[,}]")
    endif()
  endif()
  # Time trials (issue 12): the flying lap within 3 % of the ideal lap on the same line at the
  # plant's tyre peak, no track-limit violation, no spin, estimator in the loop.
  # time_trial_ims and time_trial_road_mismatch run the same time-trial runner as the two above on
  # other inputs (IMS; the plant overrides, which sweep:lvms_seed4 also draws under the
  # sanitizers): 11 and 22 s in the test build, whose CI time is over budget, so optimised builds
  # only (label time_trial: `ctest --test-dir build/release -L time_trial`).
  if(NOT ARS_UNIT_TESTS_AT_O0)
    foreach(sc time_trial_ims time_trial_road_mismatch)
      add_test(NAME scenario:${sc} COMMAND ars-sim run ${sc} --json)
      set_tests_properties(scenario:${sc} PROPERTIES LABELS time_trial)
    endforeach()
  endif()
  foreach(sc time_trial_road time_trial_lvms time_trial_ims)
    if(NOT TEST scenario:${sc})
      continue()
    endif()
    set_tests_properties(scenario:${sc} PROPERTIES PASS_REGULAR_EXPRESSION
      "${_ok}.*\"track_limit_violations\":0,.*\"line\":\"[a-z]+ raceline\".*\"lap_ratio\":(1\\.0[0-2][0-9]*|1\\.03),\"spun\":false,")
  endforeach()
  # The plant the controllers do not know (issue 12): no violation, |CTE| <= 1 m, the flying lap
  # within 6 % of the plant's own ideal, no spin.
  if(TEST scenario:time_trial_road_mismatch)
    set_tests_properties(scenario:time_trial_road_mismatch PROPERTIES PASS_REGULAR_EXPRESSION
      "${_ok}.*\"cte_min_m\":${_f1},\"cte_max_m\":${_f1},.*\"track_limit_violations\":0,.*\"lap_ratio\":(1\\.0[0-5][0-9]*|1\\.06),\"spun\":false,")
  endif()
  # ACC (issue 13), the leader from the radar tracker, scored on the truth: no collision or
  # track-limit violation, the gap never below d_0 - 1 m (29 m; centre to centre along the
  # track), and after settling an RMS gap error under 2 m behind the steady 42 km/h road leader
  # and under 6 m behind the LVMS leader, whose speed swings with its profile (2 laps).
  set(_gap29 "\"min_gap_m\":(29\\.[0-9]*|[3-9][0-9](\\.[0-9]*)?|[1-9][0-9][0-9]+(\\.[0-9]*)?),")
  set_tests_properties(scenario:acc_follow_road PROPERTIES PASS_REGULAR_EXPRESSION
    "${_ok}.*\"collisions\":0,\"track_limit_violations\":0,.*\"acc_d0_m\":30,${_gap29}\"gap_rms_err_m\":([01](\\.[0-9]*)?${_e}),")
  set_tests_properties(scenario:h2h_follow_lvms PROPERTIES PASS_REGULAR_EXPRESSION
    "${_ok}.*\"lap_times_s\":\\[[0-9.]+,[0-9.]+\\].*\"collisions\":0,\"track_limit_violations\":0,.*\"acc_d0_m\":30,${_gap29}\"gap_rms_err_m\":([0-5](\\.[0-9]*)?${_e}),")
  # The race demo's scenario stays inside the track (pure pursuit on the raceline did not).
  set_tests_properties(scenario:demo_lvms PROPERTIES PASS_REGULAR_EXPRESSION
    "${_ok}.*\"collisions\":0,\"track_limit_violations\":0,")
  # The race through the CAN bus (issue 16): every command through the CAN1-INDY DBC, a
  # socketpair and the emulated DBW reproduces demo_lvms's laps within 50 ms, with no fault,
  # stale counter, lost heartbeat or counter gap, and the commands and wheel speeds within half
  # a count of their signals (0.5 deg of motor / 15 = 2.9e-4 rad; 0.1 km/h = 0.0139 m/s).
  if(TARGET ars_can AND EXISTS "${ARS_SHARED_DATA_DIR}/can/CAN1-INDY-V14.dbc")
    add_test(NAME scenario:dbw_can_lvms COMMAND ars-sim run dbw_can_lvms --json)
    set_tests_properties(scenario:dbw_can_lvms PROPERTIES ENVIRONMENT "ARS_CAN_DBC=${ARS_SHARED_DATA_DIR}/can/CAN1-INDY-V14.dbc"
      PASS_REGULAR_EXPRESSION "${_ok}.*\"track_limit_violations\":0,.*\"max_lap_time_diff_s\":(0\\.0[0-4][0-9]*${_e}|0),\"can_frames\":[1-9][0-9]*,\"can_io_faults\":0,\"can_refused_commands\":0,\"can_clamped_signals\":0,\"dbw_stale_commands\":0,\"dbw_heartbeat_lost\":0,\"report_counter_gaps\":0,\"max_steer_err_rad\":(0\\.000[0-2][0-9]*${_e}|0),\"max_throttle_err\":(0\\.0000[0-9]*${_e}|0),\"max_brake_err_pa\":([0-4]?[0-9]?[0-9](\\.[0-9]*)?${_e}),\"max_wheel_speed_err_mps\":(0\\.01[0-3][0-9]*${_e}|0)}")
  endif()
  set_tests_properties(scenario:lvrc_spin_ars PROPERTIES PASS_REGULAR_EXPRESSION
    "${_ok}.*\"spun\":false,\"left_track\":false")
  # Perception (issue 5): every radar run is on the ego estimate ("ego_source":"estimate"); the
  # bounds are the issue's, checked against the simulator's ground truth (the JSON errors are
  # track minus true opponent state): head-to-head mean distance error < 0.5 m and velocity
  # error sigma < 0.5 m/s, no false confirmed track, no track loss, no off-track ghost through
  # the boundary gate, and the issue's 5-200 m / 7-80 m/s window covered across the runs
  # (ranges: min in [5, 10) m, max >= 150 m; speeds: the road run reaches below 13 m/s, the
  # fast run above 79 m/s, the hairpin run below 8 m/s). The FOV gap: the longest coast is
  # 1.5-2.05 s (the issue's "up to 2 s" plus one 20 Hz cycle), the track survives (0 losses) and
  # no stop is flagged while the leader brakes for the hairpin. The stop: flagged within 0.5 s
  # of the brake (0.05 s steps print as 0.x) with no false flag before it. Seeds 0-5 all meet
  # these (README.md); the tests run seed 0.
  set(_p_h2h "\"false_tracks_confirmed\":0,\"track_losses\":0,.*\"false_stop_flags\":0,.*\"opp_range_min_m\":[5-9]\\.[0-9]*,\"opp_range_max_m\":1[5-9][0-9][.0-9]*,")
  set(_p_est "\"ego_source\":\"estimate\"")
  set(_p_err "\"opp_dist_err_mean_m\":${_f05},\"opp_dist_err_std_m\":[^,]+,\"opp_vel_err_mean_mps\":[^,]+,\"opp_vel_err_std_mps\":")
  set_tests_properties(scenario:radar_h2h_lvms PROPERTIES PASS_REGULAR_EXPRESSION
    "${_ok}.*${_p_est}.*${_p_err}${_f05},.*${_p_h2h}.*\"ghosts_outside_track_kept\":0,")
  set_tests_properties(scenario:radar_h2h_road PROPERTIES PASS_REGULAR_EXPRESSION
    "${_ok}.*${_p_est}.*${_p_err}${_f05},.*${_p_h2h}\"opp_speed_min_mps\":([7-9]|1[0-2])\\.[0-9]*,.*\"ghosts_outside_track_kept\":0,")
  set_tests_properties(scenario:radar_h2h_fast PROPERTIES PASS_REGULAR_EXPRESSION
    "${_ok}.*${_p_est}.*${_p_err}${_f05},.*${_p_h2h}.*\"opp_speed_max_mps\":(79|8[0-9])\\.[0-9]*,.*\"ghosts_outside_track_kept\":0,")
  set_tests_properties(scenario:radar_fov_gap PROPERTIES PASS_REGULAR_EXPRESSION
    "${_ok}.*${_p_est}.*\"false_tracks_confirmed\":0,\"track_losses\":0,.*\"false_stop_flags\":0,.*\"max_update_gap_s\":(1\\.[5-9][0-9]*|2|2\\.0[0-5][0-9]*),.*\"opp_speed_min_mps\":7\\.[0-9]*,.*\"ghosts_outside_track_kept\":0,")
  set_tests_properties(scenario:radar_opponent_stop PROPERTIES PASS_REGULAR_EXPRESSION
    "${_ok}.*${_p_est}.*\"false_tracks_confirmed\":0,\"track_losses\":0,\"stop_detect_delay_s\":(0|0\\.[0-4][0-9]*|0\\.5),\"false_stop_flags\":0,.*\"opp_speed_min_mps\":0,.*\"ghosts_outside_track_kept\":0,")
  # Estimation (issue 4): the localisation figures on the JSON, as the control block above.
  # _f005 is a number below 0.05, _f03 below 0.3, _f01 below 0.1.
  set(_f005 "(0\\.0[0-4][0-9]*${_e})")
  set(_f03 "(0\\.[0-2][0-9]*${_e})")
  set(_f01 "(0\\.0[0-9]*${_e})")
  foreach(sc gnss_outliers localize_road gnss_outliers_road)
    # RTK: position RMSE <= 5 cm, and the filter's position covariance no worse than 0.9 of
    # its samples in the 95% chi^2 band on one run (the Monte-Carlo test checks E[NEES] = 3).
    set_tests_properties(scenario:${sc} PROPERTIES PASS_REGULAR_EXPRESSION
      "${_ok}.*\"pos_rmse_m\":${_f005},.*\"nees_in_band_fraction\":(0\\.9[0-9]*|1),")
  endforeach()
  foreach(sc gnss_denial_straight gnss_denial_turn gnss_denial_road_straight gnss_denial_road_turn)
    # 6 s total denial: max deviation <= 0.3 m, no step over 5 cm between 10 ms ticks.
    set_tests_properties(scenario:${sc} PROPERTIES PASS_REGULAR_EXPRESSION
      "${_ok}.*\"max_pos_dev_m\":${_f03},\"max_pos_step_10ms_m\":${_f005},")
  endforeach()
  # LVMS runs are at >= 250 km/h.
  set_tests_properties(scenario:localize_lvms PROPERTIES PASS_REGULAR_EXPRESSION
    "${_ok}.*\"top_speed_kph\":(2[5-9][0-9])[.,].*\"pos_rmse_m\":${_f005},.*\"nees_in_band_fraction\":(0\\.9[0-9]*|1),")
  # Plain Kalman updates (w == 1) under the same outliers: RMSE of 0.1 m or more (x8 the clean run).
  set_tests_properties(scenario:gnss_outliers_plain PROPERTIES PASS_REGULAR_EXPRESSION
    "${_ok}.*\"pos_rmse_m\":(0\\.[1-9][0-9]*|[1-9][0-9.]*),")
  # Top -> Side -> Top: two events and no position step over 0.1 m, in the controller's
  # (smoothed) view and in the filter's own estimate (the IMQ and std-dev inflation alone).
  foreach(sc gnss_failover gnss_failover_road)
    set_tests_properties(scenario:${sc} PROPERTIES PASS_REGULAR_EXPRESSION
      "${_ok}.*\"failover_events\":2,.*\"failover_step_m\":${_f01},\"max_raw_step_10ms_m\":[^,]*,\"failover_raw_step_m\":${_f01},")
  endforeach()
  # Race control (issue 13): yellow, red, green on LVMS; the bounds compare the run's own
  # figures (the cap's lateness against the braking limit, the stop against the braking
  # distance), so a script reads them from the JSON.
  add_test(NAME scenario:race_control_flags COMMAND ${CMAKE_COMMAND} -DTOOL=$<TARGET_FILE:ars-sim>
    -P ${PROJECT_SOURCE_DIR}/cmake/CheckRaceControl.cmake)
  # Passing (issue 13): the Frenet planner in the loop on the tracker's opponents; the bounds
  # need the JSON's nulls and a per-track speed bound, so a script reads them.
  foreach(sc h2h_pass_lvms h2h_pass_road)
    add_test(NAME scenario:${sc} COMMAND ${CMAKE_COMMAND} -DTOOL=$<TARGET_FILE:ars-sim> -DSCENARIO=${sc}
      -P ${PROJECT_SOURCE_DIR}/cmake/CheckH2h.cmake)
  endforeach()
  # Sweeps (issue 12): one seed whose drawn plant the stack keeps on track (seed 4 on LVMS, the
  # cheapest track), its summary line, and the bad arguments refused.
  add_test(NAME sweep:lvms_seed4 COMMAND ars-sim sweep time_trial_lvms --seeds 4 --threads 2 --shard 0/1 --json)
  set_tests_properties(sweep:lvms_seed4 PROPERTIES PASS_REGULAR_EXPRESSION
    "\"seed\":4,\"scenario\":\"time_trial_lvms\",\"status\":\"completed\".*\n{\"summary\":true,\"runs\":1,\"not_completed\":0,\"track_limit_violations\":0,")
  # The head-to-head sweep (issue 13): seed 2, two cars on LVMS with passing allowed, on a drawn
  # plant, with perception and estimation in the loop: both passed, no contact, no violation.
  add_test(NAME sweep:h2h_seed2 COMMAND ars-sim sweep h2h --seeds 2 --threads 1)
  set_tests_properties(sweep:h2h_seed2 PROPERTIES PASS_REGULAR_EXPRESSION
    "\"runs\":1,\"not_completed\":0,\"collisions\":0,\"track_limit_violations\":0,\"attack_allowed\":1,\"passed_within_2_laps\":1,")
  add_test(NAME sweep:bad_seeds COMMAND ars-sim sweep time_trial --seeds 9-1)
  add_test(NAME sweep:bad_shard COMMAND ars-sim sweep time_trial --seeds 1-3 --shard 3/3)
  add_test(NAME sweep:not_time_trial COMMAND ars-sim sweep abs_straight --seeds 1)
  # The message names what was wrong (a regex, not WILL_FAIL: a crash must not pass).
  set_tests_properties(sweep:bad_seeds PROPERTIES PASS_REGULAR_EXPRESSION "range '9-1' runs backwards")
  set_tests_properties(sweep:bad_shard PROPERTIES PASS_REGULAR_EXPRESSION "'3/3' is not I/N")
  set_tests_properties(sweep:not_time_trial PROPERTIES PASS_REGULAR_EXPRESSION "'abs_straight' is of kind 'abs', not a time trial")
  # docs/ranges.md is `ars-sim ranges`, generated from the code's range tables (issue 18); the
  # page lists the CAN kind and the YAML limits, so it is compared in the full build only.
  if(TARGET ars_io AND ARS_WITH_CAN)
    add_test(NAME docs:ranges_up_to_date COMMAND ${CMAKE_COMMAND} -DTOOL=$<TARGET_FILE:ars-sim>
      -DPAGE=${PROJECT_SOURCE_DIR}/docs/ranges.md -P ${PROJECT_SOURCE_DIR}/cmake/CheckRangePage.cmake)
  endif()
  add_test(NAME scenario:list COMMAND ars-sim list)
  set_tests_properties(scenario:list PROPERTIES PASS_REGULAR_EXPRESSION "demo_lvms")
  add_test(NAME scenario:bad_name COMMAND ars-sim run no_such_scenario)
  set_tests_properties(scenario:bad_name PROPERTIES WILL_FAIL ON)
  if(TARGET ars_io)
    add_test(NAME scenario:yaml_example COMMAND ars-sim run ${PROJECT_SOURCE_DIR}/examples/scenarios/ims_follow.yaml --json)
  endif()
endif()

# The raceline tool end to end on an embedded oval, and its bad-input path.
if(TARGET ars-raceline)
  add_test(NAME raceline:lvms_tum_default COMMAND ars-raceline lvms -o ${CMAKE_CURRENT_BINARY_DIR}/raceline_lvms.csv)
  set_tests_properties(raceline:lvms_tum_default PROPERTIES PASS_REGULAR_EXPRESSION "status +Ok")
  add_test(NAME raceline:bad_track COMMAND ars-raceline no_such_track -o ${CMAKE_CURRENT_BINARY_DIR}/x.csv)
  set_tests_properties(raceline:bad_track PROPERTIES WILL_FAIL ON)
  # Bad options are refused by name and range before any work (issue 18): --step-out 1e-6 ran
  # out of memory and --step 1e-4 ran for minutes before. (A ';' would split the case, so the
  # regexes match it with '.'.) The derived-size checks behind them: tests/planning/test_input_bounds.cpp.
  set(_rl_out -o ${CMAKE_CURRENT_BINARY_DIR}/x.csv)
  foreach(_case "width|--width;-5|option --width = -5 is outside \\[0.1, 20\\] m"
                "mu_no_vehicle|--mu;0.9|--mu needs --vehicle"
                "mu_and_margin|--vehicle;av24;--mu;0.9;--margin;0.9|--mu and --margin exclude each other"
                "step_out|--step-out;1e-6|option --step-out = 1e-06 is outside \\[0.05, 100\\] m"
                "step|--step;1e-4|option --step = 0.0001 is outside \\[0.1, 100\\] m"
                "step_prep|--smooth;10;--step-prep;1e-5|option --step-prep = 1e-05 is outside"
                "kappa|--kappa-max;0.001;--step;20|the centreline's curvature reaches")
    string(REPLACE "|" ";" _parts "${_case}")
    list(GET _parts 0 _name)
    list(GET _parts -1 _regex)
    list(REMOVE_AT _parts 0 -1)
    add_test(NAME raceline:bad_option:${_name} COMMAND ars-raceline ims ${_rl_out} ${_parts})
    set_tests_properties(raceline:bad_option:${_name} PROPERTIES PASS_REGULAR_EXPRESSION "${_regex}" TIMEOUT 20)
  endforeach()
endif()
# The LiDAR map builder (issue 17): 0.3 s of the road course with 8-line sensors writes a map
# (0.4 s under the sanitizers); a bad option is refused by name and range.
if(TARGET ars-lidar-map)
  add_test(NAME lidar_map:road_short COMMAND ars-lidar-map --track road --duration 0.3 --lines 8
    --out ${CMAKE_CURRENT_BINARY_DIR}/lidar_map_road_short.pcd)
  set_tests_properties(lidar_map:road_short PROPERTIES PASS_REGULAR_EXPRESSION
    "map points   [1-9][0-9]* at a 0.250 m voxel.*written .*lidar_map_road_short.pcd \\(PCD v0.7, DATA binary")
  add_test(NAME lidar_map:bad_voxel COMMAND ars-lidar-map --voxel 0)
  set_tests_properties(lidar_map:bad_voxel PROPERTIES PASS_REGULAR_EXPRESSION "option --voxel = 0 is outside \\[0.05, 5\\] m")
endif()
add_subdirectory(fp_contract)

# The MPPI kernels once more, compiled for AVX2 + FMA: the packs switch to 32-byte vectors there
# (ars/control/mppi_kernels.hpp), a path the baseline build never compiles. Registered only
# where the build machine can run it.
include(CheckCXXSourceRuns)
include(CheckCXXCompilerFlag)
check_cxx_compiler_flag(-march=x86-64-v3 ARS_CXX_HAS_MARCH_V3)
if(ARS_CXX_HAS_MARCH_V3)
  check_cxx_source_runs("int main() { __builtin_cpu_init(); return __builtin_cpu_supports(\"avx2\") && __builtin_cpu_supports(\"fma\") ? 0 : 1; }"
    ARS_HOST_RUNS_AVX2)
endif()
if(ARS_CXX_HAS_MARCH_V3 AND ARS_HOST_RUNS_AVX2)
  ars_add_test(test_mppi_avx2 PCH NONE ${CMAKE_CURRENT_SOURCE_DIR}/control/test_mppi.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/alloc_counter.cpp)
  target_compile_options(test_mppi_avx2 PRIVATE -march=x86-64-v3)
  if(ARS_UNIT_TESTS_AT_O0)
    target_compile_options(test_mppi_avx2 PRIVATE -O0)
  endif()
endif()
# And for AVX-512 (64-byte vectors, the 16-lane record gather): in the optimised builds only, not
# the sanitizer test build, whose compile time is CI's budget; `ctest -L mppi` runs it there.
check_cxx_compiler_flag(-march=x86-64-v4 ARS_CXX_HAS_MARCH_V4)
if(ARS_CXX_HAS_MARCH_V4 AND NOT ARS_UNIT_TESTS_AT_O0)
  check_cxx_source_runs("int main() { __builtin_cpu_init(); return __builtin_cpu_supports(\"avx512f\") && __builtin_cpu_supports(\"avx512dq\") && __builtin_cpu_supports(\"avx512bw\") && __builtin_cpu_supports(\"avx512vl\") ? 0 : 1; }"
    ARS_HOST_RUNS_AVX512)
endif()
if(ARS_CXX_HAS_MARCH_V4 AND ARS_HOST_RUNS_AVX512 AND NOT ARS_UNIT_TESTS_AT_O0)
  ars_add_test(test_mppi_avx512 PCH NONE ${CMAKE_CURRENT_SOURCE_DIR}/control/test_mppi.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/alloc_counter.cpp)
  # GCC 12 warns on its own AVX-512 intrinsics' undefined-register idiom (__Y = __Y) in Eigen and here.
  target_compile_options(test_mppi_avx512 PRIVATE -march=x86-64-v4 "$<$<CXX_COMPILER_ID:GNU>:-Wno-maybe-uninitialized;-Wno-uninitialized>")
endif()

# Header hygiene: every public header compiles alone (a translation unit that includes only it,
# twice). Parsing is all it takes, so -fsyntax-only, here in the clang test build where it costs
# half of GCC's time; tests/consumer compiles all the installed headers together with GCC.
set(_ars_include_roots ${PROJECT_SOURCE_DIR}/include)
file(GLOB_RECURSE _ars_headers RELATIVE ${PROJECT_SOURCE_DIR}/include CONFIGURE_DEPENDS
  ${PROJECT_SOURCE_DIR}/include/ars/*.hpp)
if(TARGET ars_io)
  file(GLOB_RECURSE _io_headers RELATIVE ${PROJECT_SOURCE_DIR}/src/io/include CONFIGURE_DEPENDS
    ${PROJECT_SOURCE_DIR}/src/io/include/ars/*.hpp)
  list(APPEND _ars_headers ${_io_headers})
  list(APPEND _ars_include_roots ${PROJECT_SOURCE_DIR}/src/io/include)
endif()
if(TARGET ars_can)
  file(GLOB_RECURSE _can_headers RELATIVE ${PROJECT_SOURCE_DIR}/adapters/can/include CONFIGURE_DEPENDS
    ${PROJECT_SOURCE_DIR}/adapters/can/include/ars/*.hpp)
  list(APPEND _ars_headers ${_can_headers})
  list(APPEND _ars_include_roots ${PROJECT_SOURCE_DIR}/adapters/can/include)
endif()
# Parsing <Eigen/Core> is 0.5 s of the 0.7 s a header costs, so it is precompiled, but only for
# the headers that reach Eigen anyway (directly or through the ars headers they include): for
# those a prefix of <Eigen/Core> hides nothing that a user's translation unit would miss. The
# others (no Eigen on any include path) are checked with nothing in front. The include graph is
# read off the #include lines here, at configure time.
foreach(_h IN LISTS _ars_headers)
  string(MAKE_C_IDENTIFIER "${_h}" _id)
  foreach(_root IN LISTS _ars_include_roots)
    if(EXISTS "${_root}/${_h}")
      file(STRINGS "${_root}/${_h}" _incs REGEX "^#include [<\"](ars|Eigen)/")
    endif()
  endforeach()
  set(_reach_${_id} OFF)
  set(_deps_${_id} "")
  foreach(_line IN LISTS _incs)
    string(REGEX REPLACE "^#include [<\"]([^>\"]+)[>\"].*" "\\1" _inc "${_line}")
    if(_inc MATCHES "^Eigen/")
      set(_reach_${_id} ON)
    else()
      string(MAKE_C_IDENTIFIER "${_inc}" _dep)
      list(APPEND _deps_${_id} ${_dep})
    endif()
  endforeach()
endforeach()
set(_changed ON)
while(_changed)
  set(_changed OFF)
  foreach(_h IN LISTS _ars_headers)
    string(MAKE_C_IDENTIFIER "${_h}" _id)
    if(NOT _reach_${_id})
      foreach(_dep IN LISTS _deps_${_id})
        if(_reach_${_dep})
          set(_reach_${_id} ON)
          set(_changed ON)
          break()
        endif()
      endforeach()
    endif()
  endforeach()
endwhile()
set(_alone_eigen "")
set(_alone_plain "")
foreach(_h IN LISTS _ars_headers)
  string(MAKE_C_IDENTIFIER "${_h}" _id)
  set(_src "${CMAKE_CURRENT_BINARY_DIR}/header_alone/${_id}.cpp")
  file(CONFIGURE OUTPUT "${_src}" CONTENT "#include <${_h}>\n#include <${_h}>  // and twice: include guards\n")
  if(_reach_${_id})
    list(APPEND _alone_eigen "${_src}")
  else()
    list(APPEND _alone_plain "${_src}")
  endif()
endforeach()
if(CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  add_library(ars_headers_eigen_pch OBJECT pch_host.cpp)
  target_link_libraries(ars_headers_eigen_pch PRIVATE ars::core)
  target_precompile_headers(ars_headers_eigen_pch PRIVATE <Eigen/Core>)
endif()
foreach(_kind eigen plain)
  add_library(ars_headers_alone_${_kind} OBJECT ${_alone_${_kind}})
  target_link_libraries(ars_headers_alone_${_kind} PRIVATE ars::core)
  if(TARGET ars_io)
    target_link_libraries(ars_headers_alone_${_kind} PRIVATE ars::io)
  endif()
  if(TARGET ars_can)
    target_link_libraries(ars_headers_alone_${_kind} PRIVATE ars::can)
  endif()
  ars_set_warnings(ars_headers_alone_${_kind})
  target_compile_options(ars_headers_alone_${_kind} PRIVATE -fsyntax-only)
endforeach()
# GCC does not use a precompiled header in a -fsyntax-only compile (-Winvalid-pch): clang only.
if(CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  target_precompile_headers(ars_headers_alone_eigen REUSE_FROM ars_headers_eigen_pch)
endif()
list(LENGTH _alone_eigen _n_eigen)
list(LENGTH _alone_plain _n_plain)
message(STATUS "ars: header check: ${_n_eigen} headers after a precompiled <Eigen/Core>, ${_n_plain} with nothing in front")

# The find_package(ars) consumer (tests/consumer): this build tree installed into a folder of its
# own, then imported, compiled with the default compiler (GCC: every installed header in one
# translation unit with strict warnings, about 60 s on one core) and run. A high COST starts it
# first, beside the rest of the suite (RUN_SERIAL is not needed: it builds on one core).
find_program(ARS_NINJA_PROGRAM ninja)
if(ARS_NINJA_PROGRAM)
  add_test(NAME consumer:find_package COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run.sh
    ${PROJECT_BINARY_DIR} ${CMAKE_CURRENT_BINARY_DIR}/consumer "${CMAKE_EXE_LINKER_FLAGS}")
  set_tests_properties(consumer:find_package PROPERTIES TIMEOUT 600 COST 950)
endif()

# libFuzzer targets for the readers users hand files to (issue 18): the track CSV reader with the
# Track it builds, and the vehicle and scenario YAML loaders (ars::io compiled again with coverage,
# as cmake/ArsFuzz.cmake asks). Seeds: small files here, the shared circuits and the example
# scenario. CTest runs a short pass of each (ARS_FUZZ_SECONDS).
set(_track_corpus ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/corpus_track)
if(EXISTS "${ARS_SHARED_DATA_DIR}/tracks")
  list(APPEND _track_corpus "${ARS_SHARED_DATA_DIR}/tracks")
endif()
ars_add_fuzzer(fuzz_track_csv SOURCES fuzz/fuzz_track_csv.cpp LIBS ars::core CORPUS ${_track_corpus})
if(TARGET ars_io)
  ars_fuzz_objects(ars_io_fuzz_objects ${PROJECT_SOURCE_DIR}/src/io/params_yaml.cpp)
  if(TARGET ars_io_fuzz_objects)
    target_include_directories(ars_io_fuzz_objects PUBLIC ${PROJECT_SOURCE_DIR}/src/io/include)
    target_link_libraries(ars_io_fuzz_objects PUBLIC ars::core yaml-cpp)
    ars_add_fuzzer(fuzz_yaml SOURCES fuzz/fuzz_yaml.cpp LIBS ars_io_fuzz_objects
      CORPUS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/corpus_yaml ${PROJECT_SOURCE_DIR}/examples/scenarios)
  endif()
endif()
# The command lines of ars-raceline, ars-race-demo and ars-sim (tool_args.cpp, compiled again with
# coverage; its own object in ars_apps, not in the unity blob, so that the archive's copy is not
# pulled in). The rest (the scenario runner's knob tables, parse_seeds) comes from ars_apps.
if(TARGET ars_apps)
  ars_fuzz_objects(ars_cli_fuzz_objects ${PROJECT_SOURCE_DIR}/src/apps/tool_args.cpp)
  if(TARGET ars_cli_fuzz_objects)
    target_compile_definitions(ars_cli_fuzz_objects PRIVATE $<TARGET_PROPERTY:ars_apps,COMPILE_DEFINITIONS>)
    target_link_libraries(ars_cli_fuzz_objects PUBLIC ars_apps)
    ars_add_fuzzer(fuzz_cli SOURCES fuzz/fuzz_cli.cpp LIBS ars_cli_fuzz_objects
      CORPUS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/corpus_cli)
  endif()
endif()
