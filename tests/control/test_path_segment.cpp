// The online path segment against the closed-form geometry of a circle, and no allocation per
// update.
#include "optim/eigen_malloc_guard.hpp"  // first in every file of test_control (see test_lmpc.cpp)
#include <catch2/catch.hpp>

#include <cmath>

#include "alloc_counter.hpp"
#include "ars/control/path_segment.hpp"
#include "ars/track/track.hpp"
#include "track_fixtures.hpp"

using namespace ars;

namespace {
track::Track segment_circle(double R) { return test::circle_track(R, 6.0, 2000); }
}  // namespace

TEST_CASE("path segment on a circle matches the closed form in the vehicle frame", "[control][segment]") {
  const double R = 200.0;
  const track::Track trk = segment_circle(R);
  control::PathSegmentSettings ps;
  ps.step = 3.0;
  control::PathSegmenter seg(ps);
  control::PathSegment<40> out;
  for (const double d : {0.0, 1.5, -2.0}) {
    for (const double e : {0.0, 0.05, -0.1}) {
      const double s0 = 700.0;
      const Eigen::Vector2d p = trk.to_cartesian(s0, d);
      const double psi = trk.heading(s0) + e;
      seg.update(trk, p, psi, out, s0);
      // The foot point, offset and heading error are the pose we built.
      CHECK(out.s_foot == Approx(s0).margin(1e-6));
      CHECK(out.cross_track == Approx(d).margin(1e-6));
      CHECK(out.heading_error == Approx(e).margin(1e-6));
      for (int i = 0; i < 40; ++i) {
        // Counter-clockwise circle: a point Delta s ahead on the centreline, seen from a car at
        // offset d (towards the centre) with heading error e, is (in the path-aligned frame at the
        // foot point) (R sin(phi), R (1 - cos(phi)) - d), phi = Delta s / R; rotate by -e.
        const double phi = ps.step * i / R;
        const Eigen::Vector2d q(R * std::sin(phi), R * (1 - std::cos(phi)) - d);
        const Eigen::Vector2d expect(std::cos(e) * q.x() + std::sin(e) * q.y(), -std::sin(e) * q.x() + std::cos(e) * q.y());
        // 1 mm: the track's arc-length spline reproduces a 200 m circle from 2000 chords to
        // ~1e-5 relative in position.
        const auto k = static_cast<std::size_t>(i);
        CHECK((out.p_vehicle[k] - expect).norm() < 1e-3);
        CHECK(out.heading_vehicle[k] == Approx(phi - e).margin(1e-5));
      }
    }
  }
}

TEST_CASE("path segment update allocates nothing and rejects a non-finite pose", "[control][segment][alloc]") {
  const track::Track trk = segment_circle(150.0);
  control::PathSegmenter seg;
  control::PathSegment<25> out;
  seg.update(trk, trk.to_cartesian(10.0, 0.5), trk.heading(10.0), out);
  const long long n0 = test::allocation_count();
  for (int i = 0; i < 100; ++i) {
    const double s = 10.0 + 0.8 * i;
    seg.update(trk, trk.to_cartesian(s, 0.5), trk.heading(s), out);
  }
  CHECK(test::allocation_count() == n0);
  CHECK(out.s_foot == Approx(10.0 + 0.8 * 99).margin(1e-6));
  CHECK_THROWS_AS(seg.update(trk, Eigen::Vector2d(std::nan(""), 0.0), 0.0, out), InputError);
  CHECK_THROWS_AS(control::PathSegmenter(control::PathSegmentSettings{0.0, 0.0}), InputError);
}
