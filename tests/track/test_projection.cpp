// Frenet projection and the on-track test, against to_cartesian and a brute-force
// crossing-number test.
#include <catch2/catch.hpp>
#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "ars/core/scalar.hpp"
#include "ars/track/csv.hpp"
#include "ars/track/embedded.hpp"
#include "test_support.hpp"

using ars::kPi;
using ars::track::Station;
using ars::track::Track;

namespace {

constexpr double kMm = 1e-3;  // [m] the projection's specified accuracy

/// Random (s, d) with |d| up to `fraction` of the local width -> to_cartesian -> project must
/// give back s and d to 1 mm, with and without a hint. Valid wherever |d| stays below the local
/// radius of curvature and no other part of the track comes nearer than |d|, which holds for
/// any point on the road of a track whose edges do not overlap.
void check_round_trips(const Track& t, int n, double fraction, unsigned seed) {
  INFO(t.name());
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  for (int i = 0; i < n; ++i) {
    const double s = unit(rng) * t.length();
    const double side = unit(rng) < 0.5 ? -1.0 : 1.0;
    const double d = side * fraction * unit(rng) * (side > 0 ? t.width_left(s) : t.width_right(s));
    const double psi = t.heading(s) + 0.3;
    const Eigen::Vector2d p = t.to_cartesian(s, d);
    INFO("s = " << s << ", d = " << d);

    const auto global = t.project(p, psi);
    CHECK(std::abs(t.wrap_ds(global.s - s)) < kMm);
    CHECK(std::abs(global.d - d) < kMm);
    CHECK(global.heading_error == Approx(0.3).margin(1e-6));
    CHECK(global.s >= 0.0);
    CHECK(global.s < t.length());

    // a hint as a tracker would have it: the previous s, up to 20 m behind or ahead
    const double hint = t.wrap_s(s + 40.0 * (unit(rng) - 0.5));
    const auto local = t.project(p, psi, hint);
    CHECK(std::abs(t.wrap_ds(local.s - s)) < kMm);
    CHECK(std::abs(local.d - d) < kMm);
    // the foot point is exact: p lies on the normal through it
    CHECK((t.to_cartesian(local.s, local.d) - p).norm() < kMm);
  }
}

/// A polygon as plain coordinate arrays, for the brute-force test below.
struct Polygon {
  std::vector<double> x, y;
  explicit Polygon(const std::vector<Eigen::Vector2d>& pts) {
    for (const auto& p : pts) {
      x.push_back(p.x());
      y.push_back(p.y());
    }
  }
};

/// Crossing number of the ray from (px, py) towards +x, written out independently of the library.
bool inside_brute_force(const Polygon& poly, double px, double py) {
  bool in = false;
  for (std::size_t i = 0, j = poly.x.size() - 1; i < poly.x.size(); j = i++) {
    if ((poly.y[i] > py) != (poly.y[j] > py) &&
        px < (poly.x[j] - poly.x[i]) * (py - poly.y[i]) / (poly.y[j] - poly.y[i]) + poly.x[i])
      in = !in;
  }
  return in;
}

void check_contains(const Track& t, int n, unsigned seed) {
  INFO(t.name());
  Eigen::Vector2d lo = t.outer_boundary().front(), hi = lo;
  for (const auto& p : t.outer_boundary()) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  lo -= Eigen::Vector2d::Constant(20.0);
  hi += Eigen::Vector2d::Constant(20.0);
  const Polygon outer(t.outer_boundary()), inner(t.inner_boundary());
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> ux(lo.x(), hi.x()), uy(lo.y(), hi.y()), unit(0.0, 1.0);
  // The brute force costs O(edges) a point, so a few thousand points; half of them fall within a
  // road width of an edge, where a wrong cell list or reference parity would show.
  int on_track = 0;
  for (int i = 0; i < n; ++i) {
    // half uniform over the bounding box, half near the road where the edges are
    Eigen::Vector2d p(ux(rng), uy(rng));
    if (i % 2 == 1) {
      const double s = unit(rng) * t.length();
      p = t.to_cartesian(s, (unit(rng) - 0.5) * 2.4 * (t.width_left(s) + t.width_right(s)));
    }
    const bool expect =
        inside_brute_force(outer, p.x(), p.y()) && !inside_brute_force(inner, p.x(), p.y());
    INFO("p = " << p.transpose());
    CHECK(t.contains(p) == expect);
    on_track += expect ? 1 : 0;
  }
  CHECK(on_track > n / 10);  // the sample did exercise both answers
  CHECK(on_track < n);
}

}  // namespace

TEST_CASE("Frenet round trips on the embedded tracks", "[track]") {
  for (const auto& name : ars::track::embedded_names())
    check_round_trips(ars::track::embedded(name), 300, 1.0, 7u);
}

TEST_CASE("Frenet round trips on a racetrack-database circuit (Monza)", "[track][data]") {
  ARS_REQUIRE_DATA("tracks/Monza.csv");
  // Monza's tightest corner (first chicane) has a ~9 m centreline radius in the 5 m survey
  // points, above its ~6 m half widths: every on-road point has a unique foot point.
  check_round_trips(ars::track::load_track_csv(ars::test::shared_data_dir() / "tracks/Monza.csv"),
                    300, 1.0, 11u);
}

TEST_CASE("Frenet round trips on the ltpl LVMS reference line", "[track][data]") {
  ARS_REQUIRE_DATA("tracks/ltpl/traj_ltpl_cl_LVMS_GPS.csv");
  check_round_trips(ars::track::load_track_csv(ars::test::shared_data_dir() /
                                               "tracks/ltpl/traj_ltpl_cl_LVMS_GPS.csv"),
                    300, 1.0, 13u);
}

TEST_CASE("projection with a hint keeps to the hinted branch where the track doubles back",
          "[track]") {
  // A thin loop: two 200 m straights 10 m apart joined by 5 m radius half circles, stations
  // every ~1 m (analytic, not from the library's builder). A point 6 m left of the lower
  // straight is 4 m from the upper one.
  std::vector<Station> st;
  for (int i = 0; i < 200; ++i) st.push_back({double(i), 0.0, 2.0, 2.0});
  for (int i = 0; i < 16; ++i) {
    const double a = -0.5 * kPi + kPi * i / 16.0;
    st.push_back({200.0 + 5.0 * std::cos(a), 5.0 + 5.0 * std::sin(a), 2.0, 2.0});
  }
  for (int i = 0; i < 200; ++i) st.push_back({200.0 - i, 10.0, 2.0, 2.0});
  for (int i = 0; i < 16; ++i) {
    const double a = 0.5 * kPi + kPi * i / 16.0;
    st.push_back({5.0 * std::cos(a), 5.0 + 5.0 * std::sin(a), 2.0, 2.0});
  }
  const Track t(st, "hairpin");
  const Eigen::Vector2d p(100.0, 6.0);
  const double s_lower = 100.0;  // x along the lower straight from the start at the origin
  const auto hinted = t.project(p, 0.0, s_lower + 3.0);
  CHECK(hinted.s == Approx(s_lower).margin(kMm));
  CHECK(hinted.d == Approx(6.0).margin(kMm));
  CHECK(hinted.heading_error == Approx(0.0).margin(1e-6));
  // without a hint the nearest branch wins: the upper straight, heading west, p 4 m to its left
  const auto nearest = t.project(p, 0.0);
  CHECK(nearest.d == Approx(4.0).margin(kMm));
  CHECK(std::abs(nearest.heading_error) == Approx(kPi).margin(1e-6));
  CHECK((t.position(nearest.s) - Eigen::Vector2d(100.0, 10.0)).norm() < kMm);
  // a hint on the upper branch goes there too
  const auto upper = t.project(p, 0.0, nearest.s - 5.0);
  CHECK(upper.s == Approx(nearest.s).margin(kMm));
  // a stale hint far away still ends on a true foot point (the window widens)
  const auto stale = t.project(p, 0.0, t.wrap_s(s_lower + 0.5 * t.length()));
  CHECK((t.to_cartesian(stale.s, stale.d) - p).norm() < kMm);
}

TEST_CASE("projection of points beyond the road and across the start line", "[track]") {
  const Track t = ars::track::embedded("ims");
  // 100 m outside the oval and across the s = 0 seam, with a hint on the other side of it
  for (double s : {0.0, 0.2, t.length() - 0.3}) {
    const Eigen::Vector2d p = t.to_cartesian(s, -30.0);
    for (double hint : {t.length() - 2.0, 1.5}) {
      const auto f = t.project(p, 0.0, hint);
      CHECK(std::abs(t.wrap_ds(f.s - s)) < kMm);
      CHECK(f.d == Approx(-30.0).margin(kMm));
    }
  }
}

TEST_CASE("contains equals a brute-force crossing-number test", "[track]") {
  unsigned seed = 1;
  for (const auto& name : ars::track::embedded_names())
    check_contains(ars::track::embedded(name), 2000, seed++);
}

TEST_CASE("contains equals a brute-force crossing-number test on a real circuit", "[track][data]") {
  ARS_REQUIRE_DATA("tracks/Spa.csv");
  check_contains(ars::track::load_track_csv(ars::test::shared_data_dir() / "tracks/Spa.csv"), 2000,
                 99u);
}

TEST_CASE("contains is true on the road and false off it", "[track]") {
  const Track t = ars::track::embedded("road");
  for (double s = 0.0; s < t.length(); s += 7.3) {
    CHECK(t.contains(t.position(s)));
    CHECK(t.contains(t.to_cartesian(s, 0.95 * t.width_left(s))));
    CHECK(t.contains(t.to_cartesian(s, -0.95 * t.width_right(s))));
    CHECK_FALSE(t.contains(t.to_cartesian(s, -1.05 * t.width_right(s) - 0.1)));
  }
  CHECK_FALSE(t.contains(Eigen::Vector2d(1e6, 1e6)));
}
