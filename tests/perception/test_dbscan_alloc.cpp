// Dbscan keeps its buffers: repeated calls on clouds no larger than before allocate nothing.
#include <catch2/catch.hpp>

#include <vector>

#include "alloc_counter.hpp"
#include "ars/core/rng.hpp"
#include "ars/perception/dbscan.hpp"

namespace {
std::vector<ars::perception::RadarPoint> frame(ars::Rng& rng, int n) {
  std::vector<ars::perception::RadarPoint> pts;
  for (int i = 0; i < n; ++i) {
    if (i < n / 4) {  // a few tight clusters
      const double cx = 20.0 * (i % 4);
      pts.push_back({cx + rng.normal(0, 0.7), rng.normal(0, 0.4), rng.normal(0, 0.2),
                     10.0 * (i % 4) + rng.normal(0, 0.2)});
    } else {
      pts.push_back({rng.uniform(0, 200), rng.uniform(-15, 15), rng.uniform(0, 2), rng.uniform(-40, 10)});
    }
  }
  return pts;
}
}  // namespace

TEST_CASE("dbscan does not allocate once its buffers are sized", "[perception][dbscan][alloc]") {
  ars::Rng rng(21);
  ars::perception::DbscanSettings s;
  s.scale = Eigen::Vector4d(2.0, 2.0, 2.0, 1.0);
  ars::perception::Dbscan db(s);
  const auto first = frame(rng, 800);
  std::vector<std::vector<ars::perception::RadarPoint>> later;
  for (int n : {800, 799, 500, 3, 0, 800}) later.push_back(frame(rng, n));
  // A pathological frame too: every point identical (one cell, one cluster).
  later.emplace_back(800, ars::perception::RadarPoint{1.0, 2.0, 0.0, 3.0});

  CHECK(db.run(first).num_clusters() > 0);  // sizes the buffers for 800 points
  const long long before = ars::test::allocation_count();
  int clusters = 0;
  for (const auto& f : later) clusters += db.run(f).num_clusters();
  const long long after = ars::test::allocation_count();
  CHECK(after - before == 0);
  CHECK(clusters > 0);

  SECTION("reserve() sizes the buffers up front") {
    ars::perception::Dbscan fresh(s);
    fresh.reserve(800);
    const long long b0 = ars::test::allocation_count();
    for (const auto& f : later) fresh.run(f);
    CHECK(ars::test::allocation_count() - b0 == 0);
  }
  SECTION("the counter does see allocations") {
    const long long b0 = ars::test::allocation_count();
    ars::perception::Dbscan fresh(s);
    fresh.run(first);
    CHECK(ars::test::allocation_count() - b0 > 0);
  }
}
