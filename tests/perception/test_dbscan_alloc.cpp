// Dbscan keeps its buffers: repeated calls on clouds no larger than before allocate nothing.
#include <catch2/catch.hpp>

#include <new>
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
    // The object lives in storage from a direct ::operator new call (never elided) and its
    // address escapes through an empty asm that clobbers memory: a compiler that sees a local
    // object's whole lifetime may elide its vectors' new/delete pairs (clang 14 at -O1 does:
    // libstdc++'s allocator calls __builtin_operator_new, which it may drop), and the count
    // would stay 0. Only the object's own buffers are counted, not its storage.
    void* storage = ::operator new(sizeof(ars::perception::Dbscan));
    const long long b0 = ars::test::allocation_count();
    auto* fresh = new (storage) ars::perception::Dbscan(s);
    asm volatile("" : : "g"(fresh) : "memory");
    fresh->run(first);
    asm volatile("" : : "g"(fresh) : "memory");
    const long long seen = ars::test::allocation_count() - b0;
    fresh->~Dbscan();
    ::operator delete(storage);
    CHECK(seen > 0);
  }
}

// The whole radar pipeline and the tracker: one 800-detection frame after another without a
// heap allocation once constructed (the alloc counter lives in this file for the whole program).
#include "ars/perception/pipeline.hpp"
#include "ars/perception/tracker.hpp"
#include "ars/sim/race_driver.hpp"
#include "ars/sim/radar.hpp"
#include "ars/track/embedded.hpp"

TEST_CASE("radar model, pipeline and tracker do not allocate per frame", "[perception][pipeline][alloc]") {
  using namespace ars;
  const track::Track trk = track::embedded("lvms");
  const model::DynamicSingleTrack model{model::av24()};
  planning::SpeedProfileSettings ps;
  ps.v_max = 60.0;
  const auto profile = sim::centreline_speed_profile(trk, model.params(), ps);
  sim::Simulator s(trk, model);
  for (double s0 : {130.0, 180.0, 260.0}) {
    sim::OpponentSpec o;
    o.s0 = s0;
    o.lateral_offset = s0 > 200 ? -3.0 : 3.0;
    s.add_opponent(o, profile);
  }
  const Eigen::Vector2d p = trk.position(100.0);
  s.set_ego(model.rolling_state(p.x(), p.y(), trk.heading(100.0), 45.0), 3);
  sim::RadarModelSettings rs;
  rs.wall_points = 2000;  // more than fit: every frame is full (800)
  rs.false_alarm_mean = 60.0;
  sim::RadarModel radar({perception::front_radar(), perception::rear_radar()}, rs);
  perception::RadarPipeline<track::Track> pipe(radar.mounts(), {}, &trk);
  perception::OpponentTracker tracker(radar.mounts());
  // The expected-braking hook the radar scenarios give the tracker: it runs inside step() when a
  // track decelerates hard, so it must not allocate either (called directly below).
  const perception::ExpectedBraking braking = sim::profile_braking(trk, profile);
  tracker.set_expected_braking(braking);
  const auto& x = s.ego();
  using S = model::DynState;
  const perception::EgoKinematics ego{x[S::X], x[S::Y], x[S::psi], x[S::vx], x[S::vy], x[S::r]};
  perception::RadarFrame f;
  radar.measure(s, 0, f);  // sizes the frame
  REQUIRE(f.detections.size() == 800);
  (void)pipe.process(f, ego);
  const long long before = ars::test::allocation_count();
  int clusters = 0;
  for (int k = 0; k < 20; ++k) {
    radar.measure(s, k % 2, f);
    const auto& meas = pipe.process(f, ego);
    clusters += static_cast<int>(meas.size());
    tracker.step(0.05 * k, meas, k % 2, ego);
    for (const auto& o : s.opponents()) (void)braking(o.p, 50.0 * trk.tangent(o.s));
  }
  CHECK(ars::test::allocation_count() - before == 0);
  CHECK(clusters >= 20);  // the opponents are seen in (nearly) every front frame
  CHECK(tracker.counts().updates > 0);  // the tracker did its work on the frames
}
