find_package(benchmark REQUIRED)

function(ars_add_benchmark name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE ars::core benchmark::benchmark benchmark::benchmark_main)
  ars_set_warnings(${name})
endfunction()

ars_add_benchmark(bench_model bench_model.cpp)
ars_add_benchmark(bench_track bench_track.cpp)
ars_add_benchmark(bench_sim bench_sim.cpp)
