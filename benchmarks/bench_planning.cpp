// Race behaviour (issue 13): one ACC step, one behaviour-planner step against three tracked
// cars, and one opponent prediction over the 4 s horizon with each motion model. Inputs move
// every iteration, as in closed loop, so nothing is cached between them.
#include <benchmark/benchmark.h>

#include <array>
#include <cmath>

#include "ars/control/acc.hpp"
#include "ars/perception/prediction.hpp"
#include "ars/planning/behaviour.hpp"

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

}  // namespace
