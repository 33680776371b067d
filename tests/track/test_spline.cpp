// Centreline spline and Track construction, checked against closed-form geometry.
#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "ars/core/error.hpp"
#include "ars/core/scalar.hpp"
#include "ars/track/spline.hpp"
#include "ars/track/track.hpp"

using ars::kPi;
using ars::track::Station;
using ars::track::Track;

namespace {

/// n stations on a counter-clockwise circle of radius r about c, starting at angle 0.
std::vector<Station> circle(double r, int n, Eigen::Vector2d c = Eigen::Vector2d::Zero(),
                            double w_right = 3.0, double w_left = 2.0) {
  std::vector<Station> out;
  for (int i = 0; i < n; ++i) {
    const double a = 2.0 * kPi * i / n;
    out.push_back({c.x() + r * std::cos(a), c.y() + r * std::sin(a), w_right, w_left, -0.1});
  }
  return out;
}

}  // namespace

/// Hall & Meyer (1976) bounds for cubic spline interpolation of a curve whose fourth derivative
/// is at most f4, on knots h apart: position 5/384 h^4 f4, tangent h^3 f4 / 24, second
/// derivative 3/8 h^2 f4. For a circle of radius R in arc length, f4 = 1 / R^3. The relative
/// length error falls as (h/R)^4 (1.4e-3 (h/R)^4 measured here); (h/R)^4 / 100 allows 7x that.
struct SplineBounds {
  double position, tangent, curvature, length;
  SplineBounds(double r, int n) {
    const double h = 2.0 * kPi * r / n;
    const double f4 = 1.0 / (r * r * r);
    position = 5.0 / 384.0 * h * h * h * h * f4;
    tangent = h * h * h * f4 / 24.0;
    curvature = 3.0 / 8.0 * h * h * f4;
    length = std::pow(h / r, 4) / 100.0;
  }
};

TEST_CASE("a circle given as stations has the circle's length and curvature and frame", "[track]") {
  // 60 stations on R = 50 m are 5.2 m apart, the racetrack-database spacing; the tolerances are
  // the spline's interpolation bounds (7.8e-5 m, 4.8e-5 rad, 8.2e-5 1/m).
  constexpr double kR = 50.0;
  constexpr int kN = 60;
  const SplineBounds tol(kR, kN);
  const Eigen::Vector2d centre(100.0, -20.0);
  const Track track(circle(kR, kN, centre), "circle");
  CHECK(track.name() == "circle");
  CHECK(track.length() == Approx(2.0 * kPi * kR).epsilon(tol.length));
  for (int i = 0; i < 500; ++i) {
    const double s = track.length() * i / 500.0;
    // arc length = R * angle on the true circle (scaled by the tiny length error checked above)
    const double angle = 2.0 * kPi * s / track.length();
    CHECK(std::abs(track.curvature(s) - 1.0 / kR) < tol.curvature);
    CHECK(std::abs((track.position(s) - centre).norm() - kR) < tol.position);
    // s is arc length: position at s is the circle point at angle s / R
    const Eigen::Vector2d expect = centre + kR * Eigen::Vector2d(std::cos(angle), std::sin(angle));
    CHECK((track.position(s) - expect).norm() < tol.position);
    CHECK(std::abs(ars::wrap_angle(track.heading(s) - (angle + 0.5 * kPi))) < tol.tangent);
    CHECK(track.tangent(s).norm() == Approx(1.0).epsilon(1e-12));
    // |dp/ds| = 1 as specified for the arc-length parametrisation
    CHECK(std::abs(track.centreline().eval(s).dp.norm() - 1.0) < 1e-4);
    // the left normal points at the centre on a left-hand circle
    CHECK(std::abs((track.to_cartesian(s, 2.0) - centre).norm() - (kR - 2.0)) < tol.position);
    CHECK(track.width_right(s) == Approx(3.0));
    CHECK(track.width_left(s) == Approx(2.0));
    CHECK(track.bank(s) == Approx(-0.1));
  }
  // left boundary (inside) and right boundary (outside) are concentric circles
  for (const auto& p : track.left_boundary())
    CHECK(std::abs((p - centre).norm() - (kR - 2.0)) < tol.position);
  for (const auto& p : track.right_boundary())
    CHECK(std::abs((p - centre).norm() - (kR + 3.0)) < tol.position);
  CHECK(&track.outer_boundary() == &track.right_boundary());
  CHECK(&track.inner_boundary() == &track.left_boundary());
}

TEST_CASE("curvature converges to 1/R as stations get denser", "[track]") {
  // the bound shrinks with the square of the spacing: from 0.9 % of 1/R at 40 stations to 1e-5
  // at 1200
  for (int n : {40, 120, 360, 1200}) {
    const SplineBounds tol(100.0, n);
    const Track track(circle(100.0, n));
    INFO("n = " << n);
    for (int i = 0; i < 200; ++i)
      CHECK(std::abs(track.curvature(track.length() * i / 200.0) - 0.01) < tol.curvature);
    CHECK(track.length() == Approx(200.0 * kPi).epsilon(tol.length));
  }
}

TEST_CASE("a clockwise circle turns right and its left boundary is outside", "[track]") {
  std::vector<Station> st = circle(30.0, 40);
  std::reverse(st.begin(), st.end());
  const Track track(st);
  const SplineBounds tol(30.0, 40);
  for (int i = 0; i < 100; ++i)
    CHECK(std::abs(track.curvature(i * 1.7) + 1.0 / 30.0) < tol.curvature);
  CHECK(&track.outer_boundary() == &track.left_boundary());
}

TEST_CASE("wrap_s and wrap_ds fold arc lengths onto the loop", "[track]") {
  const Track track(circle(10.0, 32));
  const double len = track.length();
  CHECK(track.wrap_s(0.0) == 0.0);
  CHECK(track.wrap_s(len) == Approx(0.0).margin(1e-12));
  CHECK(track.wrap_s(-1.0) == Approx(len - 1.0));
  CHECK(track.wrap_s(2.0 * len + 3.0) == Approx(3.0));
  CHECK(track.wrap_ds(len - 1.0) == Approx(-1.0));
  CHECK(track.wrap_ds(1.0) == Approx(1.0));
  // evaluation is periodic: same point one lap later
  CHECK((track.position(5.0) - track.position(5.0 + len)).norm() < 1e-9);
}

TEST_CASE("station arc lengths are the spline's own", "[track]") {
  // Stations up to 0.9 rad (18 m) apart on R = 20 m: the spline is then up to
  // 5/384 h^4 / R^3 = 0.17 m off the circle, so its arc lengths are not R * angle; they must
  // be its own, measured here by a chord sum at 1 cm steps (chord error (h/R)^2 / 24 ~ 1e-8).
  std::vector<Station> st;
  const std::vector<double> angles{0.0, 0.3, 0.5, 1.2, 1.9, 2.1, 3.0, 3.9, 4.4, 5.0, 5.6, 6.0};
  for (double a : angles) st.push_back({20.0 * std::cos(a), 20.0 * std::sin(a), 1.0, 1.0});
  const Track track(st);
  CHECK(track.length() == Approx(2.0 * kPi * 20.0).epsilon(0.01));
  CHECK(track.station_s(0) == 0.0);
  for (std::size_t i = 0; i < angles.size(); ++i) {
    // the spline passes through the stations (to the 1 m resampling's ~1e-5 m)
    CHECK((track.position(track.station_s(i)) - Eigen::Vector2d(st[i].x, st[i].y)).norm() < 1e-4);
    const double s0 = track.station_s(i);
    const double s1 = i + 1 < angles.size() ? track.station_s(i + 1) : track.length();
    double chords = 0.0;
    const int steps = static_cast<int>((s1 - s0) / 0.01) + 1;
    for (int k = 0; k < steps; ++k)
      chords += (track.position(s0 + (s1 - s0) * (k + 1) / steps) -
                 track.position(s0 + (s1 - s0) * k / steps))
                    .norm();
    CHECK(s1 - s0 == Approx(chords).epsilon(1e-6));
  }
}

TEST_CASE("Track rejects bad stations with a message naming the problem", "[track]") {
  using Catch::Matchers::Contains;
  std::vector<Station> st = circle(20.0, 8);
  CHECK_THROWS_WITH(Track(std::vector<Station>(st.begin(), st.begin() + 3), "tiny"),
                    Contains("at least 4 stations") && Contains("tiny"));
  auto bad = st;
  bad[2].x = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_WITH(Track(bad), Contains("station 2") && Contains("non-finite"));
  bad = st;
  bad[3].bank = std::numeric_limits<double>::infinity();
  CHECK_THROWS_WITH(Track(bad), Contains("station 3") && Contains("non-finite"));
  bad = st;
  bad[4].w_left = 0.0;
  CHECK_THROWS_WITH(Track(bad), Contains("station 4") && Contains("width"));
  bad = st;
  bad[5].w_right = -1.0;
  CHECK_THROWS_AS(Track(bad), ars::InputError);
  bad = st;
  bad[6] = bad[5];
  CHECK_THROWS_WITH(Track(bad), Contains("station 5") && Contains("coincides"));
}

TEST_CASE("a duplicated closing station is dropped", "[track]") {
  std::vector<Station> st = circle(20.0, 8);
  const Track open_loop(st);
  st.push_back(st.front());
  const Track closed(st);
  CHECK(closed.stations().size() == 8);
  CHECK(closed.length() == Approx(open_loop.length()).epsilon(1e-12));
}

TEST_CASE("PeriodicSpline2d interpolates its points and is C2 across the seam", "[track]") {
  std::vector<Eigen::Vector2d> pts{{0, 0}, {4, -1}, {7, 2}, {5, 6}, {1, 5}};
  std::vector<double> knots{0.0, 1.0, 2.5, 3.0, 4.2};
  const ars::track::PeriodicSpline2d sp(pts, knots, 5.0);
  for (std::size_t i = 0; i < pts.size(); ++i)
    CHECK((sp.position(knots[i]) - pts[i]).norm() < 1e-12);
  // continuity of value, first and second derivative at every knot including t = period
  for (double t : {1.0, 2.5, 3.0, 4.2, 5.0}) {
    const auto a = sp.eval(t - 1e-9);
    const auto b = sp.eval(t + 1e-9);
    CHECK((a.p - b.p).norm() < 1e-7);
    CHECK((a.dp - b.dp).norm() < 1e-6);
    CHECK((a.ddp - b.ddp).norm() < 1e-5);
  }
}
