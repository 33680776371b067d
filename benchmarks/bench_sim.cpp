// End to end: the simulator with the ego car only, pure pursuit + PID driver, 1 ms physics.
// The counter sim_s_per_wall_s is the real-time factor (goal: >= 500).
#include <benchmark/benchmark.h>

#include "ars/sim/race_driver.hpp"
#include "ars/track/embedded.hpp"

namespace {
void BM_SimulatorLvmsEgoOnly(benchmark::State& st) {
  const ars::track::Track track = ars::track::embedded("lvms");
  const ars::model::DynamicSingleTrack model(ars::model::av24());
  ars::planning::SpeedProfileSettings ps;
  ps.v_max = 250.0 / 3.6;
  const auto profile = ars::sim::centreline_speed_profile(track, model.params(), ps);
  double simulated = 0.0;
  for (auto _ : st) {
    ars::sim::SimSettings ss;
    ss.laps = 0;
    ss.t_max = 20.0;
    ars::sim::Simulator sim(track, model, ss);
    const double s0 = track.length() - 1.0;
    const auto p = track.position(s0);
    sim.set_ego(model.rolling_state(p.x(), p.y(), track.heading(s0), 50.0), 3);
    ars::sim::RaceDriver<ars::track::Track> driver(track, profile, model.params());
    benchmark::DoNotOptimize(sim.run(driver));
    simulated += sim.time();
  }
  st.counters["sim_s_per_wall_s"] = benchmark::Counter(simulated, benchmark::Counter::kIsRate);
}
BENCHMARK(BM_SimulatorLvmsEgoOnly)->Unit(benchmark::kMillisecond)->MinTime(2.0);
}  // namespace
