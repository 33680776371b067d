// Track queries on the real paths a car drives: Frenet projection with and without a hint.
#include <benchmark/benchmark.h>

#include "ars/track/embedded.hpp"

namespace {
const ars::track::Track& road() {
  static const ars::track::Track t = ars::track::embedded("road");
  return t;
}

void BM_ProjectWithHint(benchmark::State& st) {
  const auto& t = road();
  double s = 0.0, hint = 0.0;
  for (auto _ : st) {
    s += 0.06;  // a car at 60 m/s seen every 1 ms
    if (s >= t.length()) s -= t.length();
    const Eigen::Vector2d p = t.to_cartesian(s, 1.5);
    const auto f = t.project(p, 0.0, hint);
    hint = f.s;
    benchmark::DoNotOptimize(f);
  }
}
BENCHMARK(BM_ProjectWithHint);

void BM_ProjectGlobal(benchmark::State& st) {
  const auto& t = road();
  double s = 0.0;
  for (auto _ : st) {
    s += 37.3;
    if (s >= t.length()) s -= t.length();
    const auto f = t.project(t.to_cartesian(s, -2.0));
    benchmark::DoNotOptimize(f);
  }
}
BENCHMARK(BM_ProjectGlobal);

void BM_Contains(benchmark::State& st) {
  const auto& t = road();
  double s = 0.0;
  for (auto _ : st) {
    s += 13.7;
    if (s >= t.length()) s -= t.length();
    benchmark::DoNotOptimize(t.contains(t.to_cartesian(s, 3.0)));
  }
}
BENCHMARK(BM_Contains);
}  // namespace
