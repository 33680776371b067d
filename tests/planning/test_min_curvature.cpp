// Minimum-curvature raceline against closed-form geometry, symmetry, the dense reference
// formulation and the real circuits.
#include <catch2/catch.hpp>

#include <chrono>
#include <cmath>
#include <string>

#include "ars/planning/min_curvature.hpp"
#include "ars/track/csv.hpp"
#include "ars/track/embedded.hpp"
#include "test_support.hpp"

using namespace ars;
using planning::MinCurvatureSettings;
using planning::MinCurvatureStatus;

namespace {

track::Track circle_track(double R, double width, double step = 1.0) {
  const int n = static_cast<int>(std::lround(2 * kPi * R / step));
  std::vector<track::Station> st;
  for (int i = 0; i < n; ++i) {
    const double t = 2 * kPi * i / n;
    st.push_back({R * std::cos(t), R * std::sin(t), 0.5 * width, 0.5 * width, 0.0});
  }
  return track::Track(st, "circle");
}

// Counter-clockwise stadium centred on the origin, starting mid-way along the lower straight.
// Symmetric under x -> -x and y -> -y.
track::Track oval_track(double straight, double R, double width, int n) {
  const double L = 2 * straight + 2 * kPi * R;
  std::vector<track::Station> st;
  for (int i = 0; i < n; ++i) {
    double s = L * i / n;
    Eigen::Vector2d p;
    const double half = 0.5 * straight, arc = kPi * R;
    if (s < half) {
      p = {s, -R};
    } else if ((s -= half) < arc) {
      p = {half + R * std::sin(s / R), -R * std::cos(s / R)};
    } else if ((s -= arc) < straight) {
      p = {half - s, R};
    } else if ((s -= straight) < arc) {
      p = {-half - R * std::sin(s / R), R * std::cos(s / R)};
    } else {
      s -= arc;
      p = {-half + s, -R};
    }
    st.push_back({p.x(), p.y(), 0.5 * width, 0.5 * width, 0.0});
  }
  return track::Track(st, "oval");
}

planning::VelocityProfileSettings constant_ay(double ay) {
  planning::VelocityProfileSettings v;
  v.ggv.ay_max = planning::SpeedTable::constant(ay);
  v.drag_per_mass = 0.0;
  v.engine_ax = {};
  v.v_max = 1e3;
  return v;
}

}  // namespace

TEST_CASE("circle: the innermost feasible arc, and its analytic lap time", "[planning][mincurv]") {
  const double R = 100.0, w = 12.0, wv = 2.0;
  const auto trk = circle_track(R, w);
  MinCurvatureSettings s;
  s.width_opt = wv;
  const auto rl = planning::optimise_min_curvature(trk, s);
  REQUIRE(rl.status == MinCurvatureStatus::Ok);
  CHECK(rl.banded);
  const double R_in = R - (0.5 * w - 0.5 * wv);
  // The frozen-derivative linearisation rewards the shorter path (see the header): every station
  // sits on its inner (left) bound. 1e-6 m: the QP's feasibility tolerance plus the Tikhonov shift.
  for (std::size_t i = 0; i < rl.alpha.size(); ++i) CHECK(rl.alpha[i] == Approx(rl.alpha_max[i]).margin(1e-6));
  // The nodes lie on the circle R_in to ~1e-8 m, but the track's arc-length parametrisation is
  // exact only to | |dp/ds| - 1 | <= 1e-4 (its fitting tolerance), so the stations are unevenly
  // spaced at about that level, and a uniform-parameter spline through unevenly spaced points on
  // a circle has curvature errors of the same relative order (measured: 8e-5). Hence 2e-4.
  for (double k : rl.kappa) CHECK(k == Approx(1.0 / R_in).epsilon(2e-4));
  CHECK(rl.length == Approx(2 * kPi * R_in).epsilon(1e-6));
  const double ay = 12.0;
  const auto sp = planning::raceline_speed_profile(rl, constant_ay(ay));
  // The lap time averages those curvature errors (measured 2e-5 relative).
  CHECK(sp.lap_time == Approx(2 * kPi * R_in / std::sqrt(ay * R_in)).epsilon(1e-4));
}

TEST_CASE("symmetric oval: a symmetric raceline", "[planning][mincurv]") {
  const double straight = 200.0, R = 60.0, w = 12.0;
  const auto trk = oval_track(straight, R, w, 800);
  MinCurvatureSettings s;
  s.width_opt = 2.0;
  s.kappa_max = 0.1;
  // An even station count puts the mirror images of stations on stations.
  s.step_opt = trk.length() / 260.0;
  const auto rl = planning::optimise_min_curvature(trk, s);
  REQUIRE(rl.status == MinCurvatureStatus::Ok);
  const std::size_t n = rl.alpha.size();
  REQUIRE(n == 260);
  // x -> -x maps station i to n - i (direction reversed, so left stays left); the half turn maps
  // i to i + n/2. The data are symmetric to the track spline's fitting error (~1e-9 m); the QP's
  // sensitivity along the nearly free straights magnifies that, hence 1e-6 m.
  double worst = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    worst = std::max(worst, std::abs(rl.alpha[i] - rl.alpha[(n - i) % n]));
    worst = std::max(worst, std::abs(rl.alpha[i] - rl.alpha[(i + n / 2) % n]));
  }
  CHECK(worst < 1e-6);
  // And it does use the track: apex on the inside, out wide on the straights.
  CHECK(rl.alpha[n / 4] == Approx(rl.alpha_max[n / 4]).margin(1e-6));
}

TEST_CASE("the raceline keeps half the vehicle width from the edges", "[planning][mincurv]") {
  const auto trk = track::embedded("road");
  MinCurvatureSettings s;
  s.step_opt = 5.0;  // the QP is O(n^2) per active-set change: 5 m keeps the sanitizer build quick
  const auto rl = planning::optimise_min_curvature(trk, s);
  REQUIRE(rl.status == MinCurvatureStatus::Ok);
  for (std::size_t i = 0; i < rl.alpha.size(); ++i) {
    CHECK(rl.alpha[i] >= rl.alpha_min[i] - 1e-8);  // QP feasibility tolerance is 1e-10
    CHECK(rl.alpha[i] <= rl.alpha_max[i] + 1e-8);
  }
  // Between the nodes the raceline is a cubic and the edges are linear in the width: measured
  // overshoot is a few mm where alpha leaves a bound; 2 cm bounds the interpolation error
  // (~h^2 |alpha''| / 8 with h = 5 m).
  double worst = -1e9;
  double hint = 0.0;
  for (std::size_t j = 0; j < rl.x.size(); ++j) {
    const auto fp = trk.project({rl.x[j], rl.y[j]}, 0.0, hint);
    hint = fp.s;
    const double lim = fp.d >= 0 ? trk.width_left(fp.s) : trk.width_right(fp.s);
    worst = std::max(worst, std::abs(fp.d) - (lim - 0.5 * s.width_opt));
  }
  INFO("worst edge overshoot " << worst << " m");
  CHECK(worst < 0.02);
  for (double k : rl.kappa) CHECK(std::abs(k) <= s.kappa_max + 0.01);  // kappa limit on the nodes, lin. error between
}

TEST_CASE("iterative Sum kappa^2 ds is no worse than one-shot", "[planning][mincurv]") {
  const auto trk = track::embedded("road");
  MinCurvatureSettings s;
  s.step_opt = 5.0;  // as above: runtime under the sanitizers
  const auto one = planning::optimise_min_curvature(trk, s);
  s.iterative = true;
  const auto itr = planning::optimise_min_curvature(trk, s);
  REQUIRE(one.status == MinCurvatureStatus::Ok);
  REQUIRE(itr.status == MinCurvatureStatus::Ok);
  INFO("one-shot " << one.kappa_sq_integral << " (lin err " << one.linearisation_error << "), iterative "
                   << itr.kappa_sq_integral << " after " << itr.iterations << " (lin err " << itr.linearisation_error << ")");
  CHECK(itr.linearisation_error < s.iter_tol);
  CHECK(itr.kappa_sq_integral <= one.kappa_sq_integral * (1 + 1e-9));
}

TEST_CASE("banded and dense formulations agree", "[planning][mincurv]") {
  const auto trk = oval_track(80.0, 30.0, 10.0, 400);
  MinCurvatureSettings s;
  s.width_opt = 2.0;
  s.kappa_max = 0.05;  // active somewhere: the raw turn is 1/30
  s.step_opt = 2.0;
  const auto band = planning::optimise_min_curvature(trk, s);
  s.structure = MinCurvatureSettings::Structure::Dense;
  const auto dense = planning::optimise_min_curvature(trk, s);
  REQUIRE(band.status == MinCurvatureStatus::Ok);
  REQUIRE(dense.status == MinCurvatureStatus::Ok);
  CHECK(band.banded);
  CHECK_FALSE(dense.banded);
  double worst = 0.0;
  for (std::size_t i = 0; i < band.alpha.size(); ++i) worst = std::max(worst, std::abs(band.alpha[i] - dense.alpha[i]));
  // The banded path is solved by the interior-point method (optim/banded_ipm.hpp), the dense one
  // by Goldfarb-Idnani's exact vertex. The IPM stops at relative residuals and complementarity of
  // 1e-10; a weakly active curvature row can then keep a slack ~1e-5 (slack x multiplier ~1e-10),
  // and the nearly free directions (regularisation 1e-9) pass that on to alpha: a tenth of a
  // millimetre is the honest bound, the objective agrees to 1e-5 relative.
  CHECK(band.ipm_solves == 1);
  CHECK(worst < 1e-4);
  CHECK(band.kappa_sq_integral == Approx(dense.kappa_sq_integral).epsilon(1e-5));
}

TEST_CASE("bad input names the problem", "[planning][mincurv]") {
  const auto trk = circle_track(50.0, 6.0);
  MinCurvatureSettings s;
  s.step_opt = 0.0;
  CHECK_THROWS_WITH(planning::optimise_min_curvature(trk, s), Catch::Contains("step_opt"));
  s.step_opt = -1.0;
  CHECK_THROWS_AS(planning::optimise_min_curvature(trk, s), InputError);
  s = {};
  s.width_opt = 6.0;
  CHECK_THROWS_WITH(planning::optimise_min_curvature(trk, s), Catch::Contains("station 0") && Catch::Contains("width_opt"));
  s = {};
  s.step_out = 0.0;
  CHECK_THROWS_WITH(planning::optimise_min_curvature(trk, s), Catch::Contains("step_out"));
  s = {};
  s.kappa_max = 0.0;
  CHECK_THROWS_WITH(planning::optimise_min_curvature(trk, s), Catch::Contains("kappa_max"));
}

namespace {
void real_circuit(const std::string& file, double step) {
  const auto trk = track::load_track_csv(test::shared_data_dir() / "tracks" / file);
  MinCurvatureSettings s;  // tum_default: width 3.4 m, kappa_max 0.12
  s.step_opt = step;
  const auto t0 = std::chrono::steady_clock::now();
  const auto rl = planning::optimise_min_curvature(trk, s);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  REQUIRE(rl.status == MinCurvatureStatus::Ok);
  const auto sp = planning::raceline_speed_profile(rl, planning::tum_default_settings());
  WARN(file << " at " << step << " m: lap " << sp.lap_time << " s, sum k^2 ds " << rl.kappa_sq_integral
            << " 1/m, max|k| " << rl.max_abs_kappa << " 1/m, lin err " << rl.linearisation_error << ", "
            << rl.alpha.size() << " stations, " << secs << " s");
  CHECK(rl.max_abs_kappa < s.kappa_max + 0.02);  // limit on the nodes, linearisation error between
  CHECK(sp.lap_time > 0);
}
}  // namespace

// 6 m keeps these under a few seconds in the sanitizer build; the benchmark runs 3 m.
TEST_CASE("Monza optimises", "[planning][mincurv][data]") {
  ARS_REQUIRE_DATA("tracks/Monza.csv");
  real_circuit("Monza.csv", 6.0);
}
TEST_CASE("Berlin 2018 optimises", "[planning][mincurv][data]") {
  ARS_REQUIRE_DATA("tracks/berlin_2018.csv");
  real_circuit("berlin_2018.csv", 3.0);
}
TEST_CASE("IMS optimises", "[planning][mincurv][data]") {
  ARS_REQUIRE_DATA("tracks/IMS.csv");
  real_circuit("IMS.csv", 6.0);
}

TEST_CASE("a kept workspace gives the same raceline across sizes", "[planning][mincurv]") {
  const auto a = oval_track(80.0, 30.0, 10.0, 400);
  const auto b = oval_track(150.0, 40.0, 10.0, 600);
  MinCurvatureSettings s;
  s.width_opt = 2.0;
  planning::MinCurvatureWorkspace ws;
  const auto fresh = planning::optimise_min_curvature(a, s);
  const auto first = planning::optimise_min_curvature(a, s, ws);
  const auto other = planning::optimise_min_curvature(b, s, ws);
  const auto again = planning::optimise_min_curvature(a, s, ws);
  REQUIRE(other.status == MinCurvatureStatus::Ok);
  REQUIRE(again.status == MinCurvatureStatus::Ok);
  // Same arithmetic on the same data: bit-identical.
  CHECK(first.alpha == fresh.alpha);
  CHECK(again.alpha == fresh.alpha);
}
