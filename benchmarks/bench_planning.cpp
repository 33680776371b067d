// Race behaviour (issue 13): one ACC step, one behaviour-planner step against three tracked
// cars, one opponent prediction over the 4 s horizon with each motion model, and one Frenet
// plan over the candidate count against three predicted cars on LVMS. Inputs move every
// iteration, as in closed loop, so nothing is cached between them.
#include <benchmark/benchmark.h>

#include <array>
#include <cmath>
#include <memory>

#include "ars/control/acc.hpp"
#include "ars/perception/prediction.hpp"
#include "ars/planning/behaviour.hpp"
#include "ars/planning/frenet.hpp"
#include "ars/track/embedded.hpp"

namespace {
using namespace ars;

void BM_AccStep(benchmark::State& state) {
  control::Acc acc;
  acc.reset(60.0);
  int i = 0;
  for (auto _ : state) {
    const double gap = 40.0 + 10.0 * std::sin(0.01 * i);  // a leader at 30-50 m, 55-57 m/s
    const auto r = acc.step(gap, 56.0 + std::sin(0.02 * i), 60.0, 70.0, true, 0.01);
    benchmark::DoNotOptimize(r.v_des);
    ++i;
  }
}
BENCHMARK(BM_AccStep);

void BM_BehaviourStep(benchmark::State& state) {
  planning::BehaviourPlanner planner;
  planning::RaceControl rc;
  rc.attack_allowed = true;
  std::array<planning::OpponentFrenet, 3> cars{};
  int i = 0;
  for (auto _ : state) {
    // A leader on the racing line closing and opening around the attack gap, one car on the
    // passing line ahead, one behind: every rule of the step is evaluated.
    cars[0] = {0, 80.0 + 30.0 * std::sin(0.001 * i), 0.0, 60.0};
    cars[1] = {1, 150.0, 4.0, 62.0};
    cars[2] = {2, -30.0 + 5.0 * std::sin(0.002 * i), 0.0, 64.0};
    const auto d = planner.step(0.01 * i, 0.0, 4.0, 65.0, cars, rc);
    benchmark::DoNotOptimize(d.speed_cap);
    ++i;
  }
}
BENCHMARK(BM_BehaviourStep);

void BM_Predict(benchmark::State& state) {
  const auto model = state.range(0) == 0 ? perception::PredictionModel::ConstantSpeed
                                         : perception::PredictionModel::ConstantAcceleration;
  perception::PredictionSettings s;  // 4 s at 0.1 s: 40 samples with their covariances
  perception::Prediction out;
  perception::FrenetMotion m;
  m.v = 60.0;
  m.a = -2.0;
  m.d = 1.0;
  m.P_sva = Eigen::Matrix3d::Identity() * 0.25;
  int i = 0;
  for (auto _ : state) {
    m.s = 100.0 + 0.6 * (i % 1000);
    perception::predict(m, model, s, out);
    benchmark::DoNotOptimize(out.n);
    ++i;
  }
  state.SetLabel(state.range(0) == 0 ? "constant speed" : "constant acceleration");
}
BENCHMARK(BM_Predict)->Arg(0)->Arg(1);

/// range(0): candidates (n_lateral x 5 durations x 10 speeds); range(1): 1 = check every
/// candidate (the worst case: nothing feasible before the last), 0 = stop at the first feasible
/// in cost order (the planner's mode). Three cars ahead on LVMS's front stretch at 220 km/h:
/// one on the ego's line 60 m ahead, one on the passing line 120 m ahead, one beside.
void BM_FrenetPlan(benchmark::State& state) {
  static const track::Track trk = track::lvms();
  planning::FrenetSettings fs;
  fs.n_lateral = static_cast<int>(state.range(0) / 50);
  fs.check_all = state.range(1) != 0;
  fs.ggv.ay_max = planning::SpeedTable::constant(20.0);
  auto planner = std::make_unique<planning::FrenetPlanner<track::Track>>(trk, fs);
  perception::PredictionSettings ps;
  std::array<perception::Prediction, 3> opp{};
  const std::array<double, 3> ds{60.0, 120.0, 5.0}, d{0.0, 4.5, -4.5};
  int i = 0, ok = 0;
  for (auto _ : state) {
    const double s0 = 100.0 + 0.5 * (i % 200);
    for (std::size_t k = 0; k < 3; ++k) {
      perception::FrenetMotion m;
      m.s = s0 + ds[k];
      m.d = d[k];
      m.v = 55.0;
      m.P_sva = Eigen::Matrix3d::Identity() * 0.1;
      perception::predict(m, perception::PredictionModel::ConstantSpeed, ps, opp[k]);
    }
    const planning::FrenetStart x0{s0, 61.0, 0.0, 0.1 * std::sin(0.01 * i), 0.0, 0.0};
    const auto r = planner->plan(x0, {4.5, 66.0}, opp);
    ok += r.status == planning::FrenetStatus::Ok;
    benchmark::DoNotOptimize(r.cost);
    ++i;
  }
  state.counters["feasible_share"] = benchmark::Counter(double(ok) / std::max(i, 1));
  state.SetLabel(fs.check_all ? "check all" : "first feasible");
}
BENCHMARK(BM_FrenetPlan)->Args({100, 1})->Args({250, 1})->Args({500, 1})->Args({1000, 1})->Args({500, 0})->Unit(benchmark::kMicrosecond);

}  // namespace
