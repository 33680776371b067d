// Control: LMPC N = 40 warm-started step (model linearisation along the path, condensing, dense
// factorisation, QP), a pure-pursuit step, an ABS step and a control-manager step, on LVMS at
// racing speed with a moving reference (the path advances every step as in closed loop).
#include <benchmark/benchmark.h>

#include <cmath>

#include "ars/control/abs.hpp"
#include "ars/control/control_manager.hpp"
#include "ars/control/lmpc.hpp"
#include "ars/control/pure_pursuit.hpp"
#include "ars/model/params.hpp"
#include "ars/track/embedded.hpp"

namespace {
using namespace ars;

const track::Track& lvms() {
  static const track::Track t = track::lvms();
  return t;
}

void BM_LmpcStepWarm(benchmark::State& state) {
  control::LmpcSettings s;
  s.horizon = static_cast<int>(state.range(0));
  control::LateralMpc mpc(model::av24(), s);
  const track::Track& tr = lvms();
  control::LmpcObservation o;
  o.vx = 70.0;
  o.s = 600.0;  // entering turn 1 on 20 deg banking
  int i = 0, optimal = 0, iters = 0;
  for (auto _ : state) {
    o.s = 600.0 + 0.7 * (i % 400);
    o.e_y = 0.01 * static_cast<double>(state.range(1)) * std::sin(0.05 * i);
    o.r = 70.0 * tr.curvature(o.s);
    const auto& r = mpc.step(tr, o, [](double) { return 70.0; });
    benchmark::DoNotOptimize(r.delta);
    optimal += r.status == control::LmpcStatus::Optimal;
    iters += r.iterations;
    ++i;
  }
  state.counters["optimal_share"] = benchmark::Counter(optimal, benchmark::Counter::kAvgIterations);
  state.counters["qp_iterations"] = benchmark::Counter(iters, benchmark::Counter::kAvgIterations);
}
// Args: N, e_y amplitude [cm]. 20 cm stays unconstrained; 300 cm drives the steering onto its
// rate bounds, so the warm-started active set matters.
BENCHMARK(BM_LmpcStepWarm)->Args({20, 20})->Args({40, 20})->Args({40, 300})->Unit(benchmark::kMicrosecond);

void BM_PurePursuitStep(benchmark::State& state) {
  const control::PurePursuit pp{};
  const track::Track& tr = lvms();
  int i = 0;
  for (auto _ : state) {
    const double s = 600.0 + 0.7 * (i % 400);
    const Eigen::Vector2d p = tr.to_cartesian(s, 0.3);
    const auto r = pp.step(tr, p, tr.heading(s), 70.0, s);
    benchmark::DoNotOptimize(r.delta);
    ++i;
  }
}
BENCHMARK(BM_PurePursuitStep)->Unit(benchmark::kNanosecond);

void BM_AbsStep(benchmark::State& state) {
  const model::VehicleParams p = model::av24();
  control::AbsController abs(p);
  control::AbsInput in;
  int i = 0;
  for (auto _ : state) {
    in.v = 60.0 - 0.001 * (i % 1000);
    in.omega_f = in.v * (1.0 - 0.1 - 0.02 * std::sin(0.1 * i)) / p.wheel_radius;
    in.omega_r = in.v * 0.95 / p.wheel_radius;
    in.brake_request = 5e6;
    in.ax = -15.0;
    const auto c = abs.step(in, 0.01);
    benchmark::DoNotOptimize(c.brake);
    ++i;
  }
}
BENCHMARK(BM_AbsStep)->Unit(benchmark::kNanosecond);

void BM_ManagerStep(benchmark::State& state) {
  control::ControlManager m;
  int i = 0;
  for (auto _ : state) {
    const bool fail = (i % 500) > 480;
    const control::PrimaryReport r{0.01 * std::sin(0.01 * i), !fail, fail, 2e-5};
    const auto o = m.step(0.01 * i, r, 0.011);
    benchmark::DoNotOptimize(o.delta);
    ++i;
  }
}
BENCHMARK(BM_ManagerStep)->Unit(benchmark::kNanosecond);

}  // namespace
