// DBSCAN on synthetic radar frames: ~3 vehicles of 10-40 detections plus clutter spread over
// 200 m x 30 m with a wide radial-velocity spread. Arg = points per frame.
#include <benchmark/benchmark.h>

#include <vector>

#include "ars/core/rng.hpp"
#include "ars/perception/dbscan.hpp"

namespace {

using ars::perception::RadarPoint;

std::vector<RadarPoint> radar_frame(int n, std::uint64_t seed) {
  ars::Rng rng(seed);
  std::vector<RadarPoint> pts;
  pts.reserve(static_cast<std::size_t>(n));
  // Vehicles: returns spread over a ~4.5 m x 2 m body, v_r within ~0.3 m/s of the car's.
  const int sizes[3] = {12, 25, 40};
  for (int c = 0; c < 3 && static_cast<int>(pts.size()) + sizes[c] <= n; ++c) {
    const double cx = rng.uniform(20, 180), cy = rng.uniform(-10, 10), vr = rng.uniform(-20, 20);
    for (int i = 0; i < sizes[c]; ++i)
      pts.push_back({cx + rng.normal(0, 1.2), cy + rng.normal(0, 0.5), rng.normal(0.6, 0.3),
                     vr + rng.normal(0, 0.3)});
  }
  // Clutter: ground, walls, multipath; static returns see -ego speed times a cosine.
  while (static_cast<int>(pts.size()) < n)
    pts.push_back({rng.uniform(0, 200), rng.uniform(-15, 15), rng.uniform(-0.5, 2.5), rng.uniform(-50, 10)});
  return pts;
}

ars::perception::DbscanSettings radar_settings() {
  ars::perception::DbscanSettings s;
  s.eps = 1.0;
  s.scale = Eigen::Vector4d(2.0, 2.0, 2.0, 1.0);  // 2 m in space, 1 m/s in radial velocity
  s.min_points = 4;
  return s;
}

void BM_DbscanRadarFrame(benchmark::State& st) {
  const int n = static_cast<int>(st.range(0));
  // Several frames so the branch predictor does not learn one.
  std::vector<std::vector<RadarPoint>> frames;
  for (std::uint64_t f = 0; f < 8; ++f) frames.push_back(radar_frame(n, 100 + f));
  ars::perception::Dbscan db(radar_settings());
  db.reserve(static_cast<std::size_t>(n));
  std::size_t k = 0;
  int clusters = 0;
  for (auto _ : st) {
    const auto& r = db.run(frames[k++ % frames.size()]);
    clusters += r.num_clusters();
    benchmark::DoNotOptimize(r.labels.data());
  }
  st.counters["clusters/frame"] = static_cast<double>(clusters) / static_cast<double>(st.iterations());
  st.counters["grid_dims"] = db.grid_dimensions();
  st.SetItemsProcessed(st.iterations() * n);
}
BENCHMARK(BM_DbscanRadarFrame)->Arg(200)->Arg(800)->Arg(3000)->Unit(benchmark::kMicrosecond);

}  // namespace
