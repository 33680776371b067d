add_executable(ars-race-demo race_demo/main.cpp)
target_link_libraries(ars-race-demo PRIVATE ars_apps)
ars_set_warnings(ars-race-demo)
