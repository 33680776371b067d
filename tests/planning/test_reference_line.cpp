// Reference-line preparation: the Whittaker smoother against its transfer function on a noisy
// circle, edges kept in place, and the identity when smoothing is off.
#include <catch2/catch.hpp>

#include <cmath>

#include "ars/core/rng.hpp"
#include "ars/planning/min_curvature.hpp"
#include "ars/planning/reference_line.hpp"

using namespace ars;

namespace {

// Circle of radius R sampled every `step` metres with radial survey noise of sigma metres.
track::Track noisy_circle(double R, double width, double sigma, double step, std::uint64_t seed) {
  Rng rng(seed);
  const int n = static_cast<int>(std::lround(2 * kPi * R / step));
  std::vector<track::Station> st;
  for (int i = 0; i < n; ++i) {
    const double t = 2 * kPi * i / n, r = R + sigma * rng.normal();
    st.push_back({r * std::cos(t), r * std::sin(t), 0.5 * width, 0.5 * width, 0.0});
  }
  return track::Track(st, "noisy circle");
}

double rms_curvature_error(const track::Track& t, double R) {
  double sum = 0.0;
  const int m = 2000;
  for (int i = 0; i < m; ++i) {
    const double e = t.curvature(t.length() * i / m) - 1.0 / R;
    sum += e * e;
  }
  return std::sqrt(sum / m);
}

}  // namespace

TEST_CASE("smoothing removes survey noise and keeps the radius", "[planning][reference]") {
  const double R = 150.0, sigma = 0.05;  // 5 cm noise on 5 m samples, as a GPS survey
  const track::Track raw = noisy_circle(R, 12.0, sigma, 5.0, 7);
  planning::ReferenceSettings rs;
  rs.smoothing_length = 5.0;
  const track::Track ref = planning::prepare_reference(raw, rs);
  // Noise of 5 cm at 5 m spacing puts ~ sigma * 6 / h^2 ~ 0.01 1/m of curvature noise on the
  // interpolating spline; a 5 m smoother damps wavelengths under ~30 m by > 10x.
  const double before = rms_curvature_error(raw, R), after = rms_curvature_error(ref, R);
  INFO("rms curvature error before " << before << " after " << after);
  CHECK(after < 0.1 * before);
  // Whittaker's transfer function at the circle's own frequency: the radius shrinks by
  // ~ R (l/R)^4 = 0.2 um here, far below the noise's own 5 cm / sqrt(n) mean-radius scatter.
  double mean_r = 0.0;
  const int m = 1000;
  for (int i = 0; i < m; ++i) mean_r += ref.position(ref.length() * i / m).norm() / m;
  CHECK(mean_r == Approx(R).margin(0.02));
  // The edges stay put: centreline + width along the normal lands on the raw edge within the
  // noise (the smoothed line moved by up to a few sigma, the widths took it up).
  for (int i = 0; i < 50; ++i) {
    const double s = ref.length() * i / 50;
    const Eigen::Vector2d left = ref.to_cartesian(s, ref.width_left(s));
    const auto f = raw.project(left);
    CHECK(f.d == Approx(raw.width_left(f.s)).margin(4 * sigma));
  }
}

TEST_CASE("no smoothing reproduces the centreline", "[planning][reference]") {
  const track::Track raw = noisy_circle(80.0, 10.0, 0.0, 2.0, 1);
  const track::Track ref = planning::prepare_reference(raw, {});
  CHECK(ref.length() == Approx(raw.length()).epsilon(1e-6));
  for (int i = 0; i < 40; ++i) {
    const double s = ref.length() * i / 40;
    // 1e-4 m: the 1 m resampling and the refit of an interpolating spline (Track's own
    // kSpeedTolerance keeps the arc-length parametrisation to 1e-4).
    CHECK((ref.position(s) - raw.position(raw.project(ref.position(s)).s)).norm() < 1e-4);
    CHECK(ref.width_left(s) == Approx(5.0).margin(1e-6));
  }
}

TEST_CASE("a smoothed reference lowers the raceline's curvature on a noisy track", "[planning][reference]") {
  const track::Track raw = noisy_circle(120.0, 14.0, 0.05, 5.0, 3);
  planning::MinCurvatureSettings s;
  const auto plain = planning::optimise_min_curvature(raw, s);
  s.reference.smoothing_length = 5.0;
  const auto smooth = planning::optimise_min_curvature(raw, s);
  REQUIRE(plain.status == planning::MinCurvatureStatus::Ok);
  REQUIRE(smooth.status == planning::MinCurvatureStatus::Ok);
  // The optimum on a circle is the inner arc at R - w/2 + width_opt/2 (see test_min_curvature);
  // its sum kappa^2 ds = 2 pi / R_in. Noise can only add to it: the smoothed run is closer.
  const double R_in = 120.0 - 7.0 + 1.7, ideal = 2 * kPi / R_in;
  INFO("ideal " << ideal << " plain " << plain.kappa_sq_integral << " smoothed " << smooth.kappa_sq_integral);
  CHECK(smooth.kappa_sq_integral < plain.kappa_sq_integral);
  CHECK(smooth.kappa_sq_integral == Approx(ideal).epsilon(0.02));
}

TEST_CASE("bad reference settings name the problem", "[planning][reference]") {
  const track::Track raw = noisy_circle(50.0, 3.6, 0.0, 2.0, 1);
  planning::ReferenceSettings rs;
  rs.step_prep = 0.0;
  CHECK_THROWS_WITH(planning::prepare_reference(raw, rs), Catch::Contains("step_prep"));
  rs = {};
  rs.smoothing_length = -1.0;
  CHECK_THROWS_WITH(planning::prepare_reference(raw, rs), Catch::Contains("smoothing_length"));
}
