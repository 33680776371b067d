// Dynamic single-track model: one derivative, one with Jacobians, one RK4 and one implicit step.
#include <benchmark/benchmark.h>

#include "ars/model/dynamic_single_track.hpp"
#include "ars/model/integrators.hpp"

namespace {
using namespace ars::model;
const DynamicSingleTrack kModel{av24()};

DynamicSingleTrack::State<double> state() {
  auto x = kModel.rolling_state(0, 0, 0.3, 60.0);
  x[DynState::vy] = 0.3;
  x[DynState::r] = 0.2;
  x[DynState::delta] = 0.01;
  return x;
}
const DynamicSingleTrack::Input<double> kU(0.012, 0.6, 0.0);
const Road kRoad{-0.3, 0.0, 1.0, 0.3};

void BM_DynamicDerivative(benchmark::State& st) {
  auto x = state();
  for (auto _ : st) {
    benchmark::DoNotOptimize(x);
    auto xd = kModel.derivative(x, kU, 4, kRoad);
    benchmark::DoNotOptimize(xd);
  }
}
BENCHMARK(BM_DynamicDerivative);

void BM_DynamicDerivativeWithJacobians(benchmark::State& st) {
  auto x = state();
  Eigen::Matrix<double, 10, 10> Jx;
  Eigen::Matrix<double, 10, 3> Ju;
  for (auto _ : st) {
    benchmark::DoNotOptimize(x);
    auto xd = kModel.derivative(x, kU, 4, kRoad, &Jx, &Ju);
    benchmark::DoNotOptimize(xd);
    benchmark::DoNotOptimize(Jx);
  }
}
BENCHMARK(BM_DynamicDerivativeWithJacobians);

void BM_Rk4Step1ms(benchmark::State& st) {
  auto x = state();
  for (auto _ : st) {
    x = Rk4::step(kModel, x, kU, 1e-3, 4, kRoad);
    benchmark::DoNotOptimize(x);
  }
}
BENCHMARK(BM_Rk4Step1ms);

void BM_LinearlyImplicitEulerStep1ms(benchmark::State& st) {
  auto x = state();
  for (auto _ : st) {
    x = LinearlyImplicitEuler::step(kModel, x, kU, 1e-3, 4, kRoad);
    benchmark::DoNotOptimize(x);
  }
}
BENCHMARK(BM_LinearlyImplicitEulerStep1ms);
}  // namespace
