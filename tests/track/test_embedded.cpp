// Generated tracks against their public dimensions, and the loop builder they come from.
#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <string>
#include <vector>

#include "ars/core/error.hpp"
#include "ars/core/scalar.hpp"
#include "ars/track/embedded.hpp"
#include "test_support.hpp"

using ars::kPi;
using ars::test::kMile;
using ars::track::Track;

namespace {

constexpr double kFoot = 0.3048;    // [m]
constexpr double kDeg = kPi / 180.0;

/// First s in [lo, hi] where the heading passes `target` (bisection on the wrapped difference,
/// which must change sign from negative to positive over the interval).
double s_at_heading(const Track& t, double target, double lo, double hi) {
  const auto f = [&](double s) { return ars::wrap_angle(t.heading(s) - target); };
  REQUIRE(f(lo) < 0.0);
  REQUIRE(f(hi) > 0.0);
  for (int i = 0; i < 60; ++i) {
    const double mid = 0.5 * (lo + hi);
    (f(mid) < 0.0 ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

double max_abs_curvature(const Track& t) {
  double k = 0.0;
  for (double s = 0.0; s < t.length(); s += 0.25) k = std::max(k, std::abs(t.curvature(s)));
  return k;
}

/// Largest | |dp/ds| - 1 | sampled every 0.1 m.
double max_speed_error(const Track& t) {
  double e = 0.0;
  for (double s = 0.0; s < t.length(); s += 0.1)
    e = std::max(e, std::abs(t.centreline().eval(s).dp.norm() - 1.0));
  return e;
}

double signed_area(const std::vector<Eigen::Vector2d>& poly) {
  double a = 0.0;
  for (std::size_t i = 0, j = poly.size() - 1; i < poly.size(); j = i++)
    a += 0.5 * (poly[j].x() * poly[i].y() - poly[i].x() * poly[j].y());
  return a;
}

bool proper_cross(const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& c,
                  const Eigen::Vector2d& d) {
  const auto o = [](const Eigen::Vector2d& p, const Eigen::Vector2d& q, const Eigen::Vector2d& r) {
    return (q - p).x() * (r - p).y() - (q - p).y() * (r - p).x();
  };
  return (o(a, b, c) > 0) != (o(a, b, d) > 0) && (o(c, d, a) > 0) != (o(c, d, b) > 0);
}

/// Crossings among the edges of closed polylines, neighbouring edges of one polyline excepted:
/// a sweep over edges sorted by their smallest x, comparing only those whose x ranges overlap.
int crossings(const std::vector<const std::vector<Eigen::Vector2d>*>& lines) {
  struct E {
    Eigen::Vector2d a, b;
    std::size_t line, index;
  };
  std::vector<E> edges;
  for (std::size_t l = 0; l < lines.size(); ++l) {
    const auto& p = *lines[l];
    for (std::size_t i = 0; i < p.size(); ++i) edges.push_back({p[i], p[(i + 1) % p.size()], l, i});
  }
  const auto xmin = [](const E& e) { return std::min(e.a.x(), e.b.x()); };
  std::sort(edges.begin(), edges.end(), [&](const E& u, const E& v) { return xmin(u) < xmin(v); });
  int count = 0;
  for (std::size_t i = 0; i < edges.size(); ++i) {
    const E& u = edges[i];
    const double xmax = std::max(u.a.x(), u.b.x());
    for (std::size_t j = i + 1; j < edges.size() && xmin(edges[j]) <= xmax; ++j) {
      const E& v = edges[j];
      if (u.line == v.line) {
        const std::size_t n = lines[u.line]->size();
        if ((u.index + 1) % n == v.index || (v.index + 1) % n == u.index) continue;
      }
      if (std::max(u.a.y(), u.b.y()) < std::min(v.a.y(), v.b.y()) ||
          std::max(v.a.y(), v.b.y()) < std::min(u.a.y(), u.b.y()))
        continue;
      count += proper_cross(u.a, u.b, v.a, v.b) ? 1 : 0;
    }
  }
  return count;
}

void check_simple_loop(const Track& t) {
  INFO(t.name());
  // neither boundary crosses itself or the other
  CHECK(crossings({&t.left_boundary(), &t.right_boundary()}) == 0);
  // counter-clockwise: positive area enclosed by the centreline, right edge outside
  CHECK(signed_area(t.right_boundary()) > signed_area(t.left_boundary()));
  CHECK(signed_area(t.left_boundary()) > 0.0);
}

}  // namespace

TEST_CASE("the crossing counter sees crossings", "[track]") {
  // guards check_simple_loop against passing vacuously: a bow tie crosses once, a square never
  const std::vector<Eigen::Vector2d> bow{{0, 0}, {1, 1}, {1, 0}, {0, 1}};
  const std::vector<Eigen::Vector2d> square{{0, 0}, {1, 0}, {1, 1}, {0, 1}};
  const std::vector<Eigen::Vector2d> shifted{{0.5, 0.5}, {1.5, 0.5}, {1.5, 1.5}, {0.5, 1.5}};
  CHECK(crossings({&bow}) == 1);
  CHECK(crossings({&square}) == 0);
  CHECK(crossings({&square, &shifted}) == 2);
}

TEST_CASE("embedded names list the three generated tracks", "[track]") {
  CHECK(ars::track::embedded_names() == std::vector<std::string>{"ims", "lvms", "road"});
  for (const auto& name : ars::track::embedded_names()) {
    CHECK(ars::track::embedded(name).name() == name);
    CHECK(ars::track::load(name).name() == name);
  }
  CHECK(ars::track::embedded("IMS").name() == "ims");
}

TEST_CASE("an unknown embedded name throws listing the valid ones", "[track]") {
  using Catch::Matchers::Contains;
  CHECK_THROWS_AS(ars::track::embedded("nope"), ars::InputError);
  CHECK_THROWS_WITH(ars::track::embedded("nope"),
                    Contains("nope") && Contains("ims") && Contains("lvms") && Contains("road"));
  CHECK_THROWS_WITH(ars::track::load("no/such/track.csv"),
                    Contains("ims") && Contains("no/such/track.csv"));
}

TEST_CASE("ims matches the Indianapolis Motor Speedway's public dimensions", "[track]") {
  const Track t = ars::track::embedded("ims");
  // 2.5 mi within the 0.5 % the generator is specified to
  CHECK(t.length() == Approx(2.5 * kMile).epsilon(0.005));
  // s = 0 mid front straight: flat and 50 ft wide, split equally
  CHECK(t.bank(0.0) == Approx(0.0).margin(1e-12));
  CHECK(t.curvature(0.0) == Approx(0.0).margin(1e-6));
  CHECK(t.width_left(0.0) + t.width_right(0.0) == Approx(50.0 * kFoot).epsilon(1e-9));
  CHECK(t.width_left(0.0) == Approx(t.width_right(0.0)));
  // mid turn 1 is where the heading is half way through the 90 degree turn (symmetry)
  const double h0 = t.heading(0.0);
  const double mid1 = s_at_heading(t, h0 + 0.25 * kPi, 0.0, 0.25 * t.length());
  // a quarter-mile 90 degree arc has radius 402.336 / (pi/2) = 256.1 m; 0.2 % covers the
  // spline's curvature error on 2 m samples of an exact arc (~1e-5) with room to spare
  CHECK(1.0 / t.curvature(mid1) == Approx(0.25 * kMile / (0.5 * kPi)).epsilon(0.002));
  // banking 9 deg 12 min, right (outside) edge up: negative ISO 8855 roll
  CHECK(t.bank(mid1) == Approx(-(9.0 + 12.0 / 60.0) * kDeg).epsilon(1e-9));
  CHECK(t.width_left(mid1) + t.width_right(mid1) == Approx(60.0 * kFoot).epsilon(1e-9));
  // the four turns are alike: mid turn 3 is half a lap on (two-fold symmetry)
  CHECK(t.curvature(mid1 + 0.5 * t.length()) == Approx(t.curvature(mid1)).epsilon(1e-4));
  // never tighter than the turn radius but for the spline's ringing where spirals meet arcs
  CHECK(max_abs_curvature(t) < 1.01 / 256.1);
  CHECK(max_speed_error(t) < 1e-4);
  check_simple_loop(t);
}

TEST_CASE("lvms matches the Las Vegas Motor Speedway's public dimensions", "[track]") {
  const Track t = ars::track::embedded("lvms");
  CHECK(t.length() == Approx(1.5 * kMile).epsilon(0.005));
  // front stretch (s = 0): 9 degree banking, 55 ft wide
  CHECK(t.bank(0.0) == Approx(-9.0 * kDeg).epsilon(1e-9));
  CHECK(t.width_left(0.0) + t.width_right(0.0) == Approx(55.0 * kFoot).epsilon(1e-9));
  // the curved front stretch ("dogleg") turns left gently
  CHECK(t.curvature(0.0) > 1.0 / 1000.0);
  CHECK(t.curvature(0.0) < 1.0 / 400.0);
  // mid turns 1-2 and 3-4 (headings pi/2 and -pi/2 from the start): 20 degree banking
  const double h0 = t.heading(0.0);
  const double mid12 = s_at_heading(t, h0 + 0.5 * kPi, 0.0, 0.5 * t.length());
  const double mid34 = s_at_heading(t, h0 - 0.5 * kPi, 0.5 * t.length(), t.length());
  for (double s : {mid12, mid34}) {
    CHECK(t.bank(s) == Approx(-20.0 * kDeg).epsilon(1e-9));
    // a 1.5 mi D-oval's turns are ~230-240 m radius (TUM ltpl LVMS line: 1/0.0044 = 227 m on
    // the inner-lane reference, ~4 m inside the centreline); 10 % band
    CHECK(1.0 / t.curvature(s) == Approx(235.0).epsilon(0.1));
  }
  // mid back straight: by symmetry half way between the points heading 0.99 pi and 1.01 pi
  // from the start, on the turn exit and entry spirals
  const double back = 0.5 * (s_at_heading(t, h0 + 0.99 * kPi, mid12, mid34) +
                             s_at_heading(t, h0 + 1.01 * kPi, mid12, mid34));
  CHECK(t.curvature(back) == Approx(0.0).margin(1e-6));
  CHECK(t.bank(back) == Approx(-9.0 * kDeg).epsilon(1e-9));
  // banking is never steeper than the turns' 20 degrees nor flatter than the straights' 9
  for (double s = 0.0; s < t.length(); s += 1.0) {
    CHECK(t.bank(s) >= -20.0 * kDeg - 1e-12);
    CHECK(t.bank(s) <= -9.0 * kDeg + 1e-12);
  }
  CHECK(max_abs_curvature(t) < 1.0 / 220.0);
  CHECK(max_speed_error(t) < 1e-4);
  check_simple_loop(t);
}

TEST_CASE("road is a 4 km simple counter-clockwise loop with a 15 m hairpin", "[track]") {
  const Track t = ars::track::embedded("road");
  CHECK(t.length() >= 3800.0);
  CHECK(t.length() <= 4200.0);
  const double kmax = max_abs_curvature(t);
  CHECK(kmax <= 1.0 / 12.0);
  // the hairpin is the tightest corner: radius ~15 m (spline overshoot < 2 %)
  CHECK(1.0 / kmax == Approx(15.0).epsilon(0.02));
  // a chicane means right-hand curvature somewhere on a left-hand loop
  double kmin = 0.0;
  for (double s = 0.0; s < t.length(); s += 1.0) kmin = std::min(kmin, t.curvature(s));
  CHECK(kmin < -1.0 / 60.0);
  for (double s = 0.0; s < t.length(); s += 5.0) {
    CHECK(t.bank(s) == 0.0);
    CHECK(t.width_left(s) + t.width_right(s) == Approx(13.0));
  }
  CHECK(max_speed_error(t) < 1e-4);
  check_simple_loop(t);
}

TEST_CASE("build_loop closes a layout and rejects impossible ones", "[track]") {
  using namespace ars::track;
  using Catch::Matchers::Contains;
  const RoadSection sec{5.0, 0.0};
  // a stadium: two 100 m straights, two 180 degree turns of radius 40 m; one straight free, set
  // deliberately wrong, must come back to 100 m (the other closes it by symmetry)
  const std::vector<Piece> stadium{
      straight(170.0, sec, true), spiral(20.0), arc(40.0, kPi, sec), spiral(20.0),
      straight(100.0, sec),       spiral(20.0), arc(40.0, kPi, sec), spiral(20.0)};
  const Track t(build_loop(stadium));
  // The piece convention gives the length in closed form: each arc is shortened by half of
  // each adjacent spiral's turn, i.e. by 20 m of arc per corner, so
  // L = 2 x 100 + 2 x (40 pi - 20) + 4 x 20 = 240 + 80 pi (free straight back to 100 m).
  CHECK(t.length() == Approx(240.0 + 80.0 * kPi).epsilon(1e-6));
  // and independently of the spline, the stations' polyline: chords <= 2 m on R >= 40 m fall
  // short of the arc by at most (h/R)^2 / 24 = 1e-4 relative
  const auto& st = t.stations();
  double poly = 0.0;
  for (std::size_t i = 0; i < st.size(); ++i) {
    const auto& a = st[i];
    const auto& b = st[(i + 1) % st.size()];
    poly += std::hypot(b.x - a.x, b.y - a.y);
  }
  CHECK(t.length() == Approx(poly).epsilon(1e-4));
  CHECK(t.length() > poly);
  CHECK(st.front().x == 0.0);
  CHECK(st.front().y == 0.0);
  // target length scales the geometry, not the widths
  const Track scaled(build_loop(stadium, {.target_length = 1000.0}));
  CHECK(scaled.length() == Approx(1000.0).epsilon(1e-6));
  CHECK(scaled.width_left(10.0) == Approx(5.0));

  // corners that do not add up to a full turn
  std::vector<Piece> bad = stadium;
  bad[2] = arc(40.0, 0.9 * kPi, sec);
  CHECK_THROWS_WITH(build_loop(bad), Contains("full turn"));
  // spirals longer than the corner allows
  bad = stadium;
  bad[1] = spiral(300.0);
  CHECK_THROWS_WITH(build_loop(bad), Contains("piece 2") && Contains("spirals"));
  // no free straight and unequal straights: the loop cannot close
  bad = stadium;
  bad[0] = straight(170.0, sec);
  CHECK_THROWS_WITH(build_loop(bad), Contains("does not close"));
}
