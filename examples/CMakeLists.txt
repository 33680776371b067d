add_executable(ars-race-demo race_demo/main.cpp)
target_link_libraries(ars-race-demo PRIVATE ars_apps)
ars_set_warnings(ars-race-demo)
ars_use_apps_code_at_o1(ars-race-demo)

# One small program per capability, each a single file that uses only the public headers (what a
# user copies); each exits non-zero when its result is physically wrong, so CTest runs them as
# smoke tests.
set(ARS_EXAMPLES eskf_from_csv radar_tracking raceline lmpc_step abs_brake)
foreach(ex IN LISTS ARS_EXAMPLES)
  add_executable(example_${ex} ${ex}/main.cpp)
  target_link_libraries(example_${ex} PRIVATE ars::core)
  ars_set_warnings(example_${ex})
  # The test build only smoke-tests the examples, at -O0, with the scenario runner's -O1 code
  # linked first (cmake/ArsHelpers.cmake; the sources still use only the public headers): the
  # raceline and LMPC examples ran 10x longer at -O0 on their own (22 and 33 s).
  ars_use_apps_code_at_o1(example_${ex})
endforeach()

if(ARS_BUILD_TESTS)
  enable_testing()
  # ARS_SHARED_DATA_DIR: defined in tests/CMakeLists.txt, which is configured first.

  # The sensor data of the ESKF and radar examples: written by ars-sim before they run.
  set(_sensors "${CMAKE_CURRENT_BINARY_DIR}/sensors")
  add_test(NAME example:export_sensors
    COMMAND ars-sim export-sensors radar_h2h_lvms --duration 12 --out "${_sensors}")
  set_tests_properties(example:export_sensors PROPERTIES FIXTURES_SETUP example_sensors)

  add_test(NAME example:eskf_from_csv COMMAND example_eskf_from_csv
    "${_sensors}/imu.csv" "${_sensors}/gnss.csv" "${CMAKE_CURRENT_BINARY_DIR}/eskf_estimate.csv" "${_sensors}/truth.csv")
  add_test(NAME example:radar_tracking COMMAND example_radar_tracking
    lvms "${_sensors}/radar.csv" "${_sensors}/ego.csv" "${_sensors}/opponents.csv")
  set_tests_properties(example:eskf_from_csv example:radar_tracking PROPERTIES FIXTURES_REQUIRED example_sensors)

  # Bad input: a clear message naming the file and the line (files written here at configure time).
  set(_bad "${CMAKE_CURRENT_BINARY_DIR}/bad_input")
  set(_imu_header "t,gx,gy,gz,ax,ay,az")
  file(WRITE "${_bad}/imu.csv" "${_imu_header}\n0.008,0,0,0,0,0,9.81\n")
  file(WRITE "${_bad}/imu_bad_number.csv" "${_imu_header}\n0.008,0,0,0,0,0,9.81\n0.016,0,0,x1,0,0,9.81\n")
  file(WRITE "${_bad}/gnss_short_row.csv"
    "t,t_arrival,x,y,z,sx,sy,sz,vx,vy,vz,svx,svy,svz,heading,heading_std,lever_x,lever_y,lever_z\n0,0.03,1,2,3\n")
  add_test(NAME example:eskf_from_csv:missing_file COMMAND example_eskf_from_csv
    "${_bad}/no_such_file.csv" "${_bad}/gnss_short_row.csv" "${_bad}/out.csv")
  set_tests_properties(example:eskf_from_csv:missing_file PROPERTIES
    PASS_REGULAR_EXPRESSION "cannot open CSV file '[^']*no_such_file\\.csv': no such file")
  add_test(NAME example:eskf_from_csv:bad_number COMMAND example_eskf_from_csv
    "${_bad}/imu_bad_number.csv" "${_bad}/gnss_short_row.csv" "${_bad}/out.csv")
  set_tests_properties(example:eskf_from_csv:bad_number PROPERTIES
    PASS_REGULAR_EXPRESSION "imu_bad_number\\.csv:3: column 4: not a finite number: 'x1'")
  add_test(NAME example:eskf_from_csv:column_count COMMAND example_eskf_from_csv
    "${_bad}/imu.csv" "${_bad}/gnss_short_row.csv" "${_bad}/out.csv")
  set_tests_properties(example:eskf_from_csv:column_count PROPERTIES
    PASS_REGULAR_EXPRESSION "gnss_short_row\\.csv:2: expected 19 columns, got 5")

  # The raceline runs on real circuit data; without the shared data folder the test is
  # registered disabled, so CTest lists it as not run instead of failing.
  set(_track "${ARS_SHARED_DATA_DIR}/tracks/Monza.csv")
  add_test(NAME example:raceline COMMAND example_raceline "${_track}")
  if(NOT EXISTS "${_track}")
    set_tests_properties(example:raceline PROPERTIES DISABLED TRUE)
  endif()

  add_test(NAME example:lmpc_step COMMAND example_lmpc_step ims 45 30)
  add_test(NAME example:abs_brake COMMAND example_abs_brake 250 50)
endif()
