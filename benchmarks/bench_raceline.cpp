// The whole raceline pipeline on Monza: minimum-curvature QP (one-shot and iterative, 3 m) and
// the speed profile on its result.
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <filesystem>
#include <optional>
#include <string>

#include "ars/planning/min_curvature.hpp"
#include "ars/track/csv.hpp"

namespace {

// Benchmarks get no ARS_SHARED_DATA_DIR: the data sit beside the checkout, ../shared/data from
// the repository root, i.e. from this file's folder's parent.
std::filesystem::path data_dir() {
  if (const char* env = std::getenv("ARS_DATA_DIR")) return env;
  // __FILE__ is absolute under CMake; a relative one is taken from the working directory.
  const auto src = std::filesystem::absolute(std::filesystem::path(__FILE__)).lexically_normal();
  return src.parent_path().parent_path().parent_path() / "shared" / "data";
}

const std::optional<ars::track::Track>& monza() {
  static const std::optional<ars::track::Track> t = []() -> std::optional<ars::track::Track> {
    const auto p = data_dir() / "tracks" / "Monza.csv";
    if (!std::filesystem::exists(p)) return std::nullopt;
    return ars::track::load_track_csv(p);
  }();
  return t;
}

void run(benchmark::State& state, bool iterative, bool reuse) {
  const auto& trk = monza();
  if (!trk) {
    state.SkipWithError("Monza.csv not found (set ARS_DATA_DIR)");
    return;
  }
  ars::planning::MinCurvatureSettings s;
  s.step_opt = 3.0;
  s.iterative = iterative;
  const auto vs = ars::planning::tum_default_settings();
  double lap = 0.0;
  int its = 0;
  ars::planning::MinCurvatureWorkspace ws;
  for (auto _ : state) {
    const auto rl = reuse ? ars::planning::optimise_min_curvature(*trk, s, ws)
                          : ars::planning::optimise_min_curvature(*trk, s);
    if (rl.status != ars::planning::MinCurvatureStatus::Ok) {
      state.SkipWithError(ars::planning::to_string(rl.status));
      return;
    }
    const auto sp = ars::planning::raceline_speed_profile(rl, vs);
    lap = sp.lap_time;
    its = rl.iterations;
    benchmark::DoNotOptimize(lap);
  }
  state.counters["lap_s"] = lap;
  state.counters["qps"] = its;
}

void BM_RacelineMonzaOneShot(benchmark::State& state) { run(state, false, false); }
void BM_RacelineMonzaIterative(benchmark::State& state) { run(state, true, false); }
// Replanning with a kept workspace: no first-touch of the QP's n x n matrices.
void BM_RacelineMonzaOneShotWarmWorkspace(benchmark::State& state) { run(state, false, true); }
void BM_RacelineMonzaIterativeWarmWorkspace(benchmark::State& state) { run(state, true, true); }
BENCHMARK(BM_RacelineMonzaOneShot)->Unit(benchmark::kMillisecond)->MinTime(2.0);
BENCHMARK(BM_RacelineMonzaIterative)->Unit(benchmark::kMillisecond)->MinTime(2.0);
BENCHMARK(BM_RacelineMonzaOneShotWarmWorkspace)->Unit(benchmark::kMillisecond)->MinTime(2.0);
BENCHMARK(BM_RacelineMonzaIterativeWarmWorkspace)->Unit(benchmark::kMillisecond)->MinTime(2.0);

}  // namespace
