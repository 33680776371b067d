// The grip estimator against forces from a tyre of known peak: with the peak scaled and the
// shape kept, every excited sample's force ratio is exactly that scale.
#include <catch2/catch.hpp>

#include <cmath>

#include "ars/estimation/grip.hpp"
#include "ars/model/tyre.hpp"

using namespace ars;

namespace {
// The sample a car on a tyre `plant` shows at these slips, built from the same load formulas the
// estimator uses (steady: no yaw acceleration, level ground or a bank).
estimation::GripSample sample(const model::VehicleParams& nominal, const model::VehicleParams& plant, double vx,
                              double alpha_f, double alpha_r, double kappa_r, double bank) {
  const double L = nominal.wheelbase(), m = nominal.mass;
  const model::AxleTyre front(plant.tyre_lon_front, plant.tyre_lat_front), rear(plant.tyre_lon_rear, plant.tyre_lat_rear);
  // Fixed point on the lateral acceleration (it sets the bank's extra load) and a_x (transfer).
  double ay = 0.0, ax = 0.0, r = 0.0;
  for (int it = 0; it < 200; ++it) {
    r = ay / vx;
    const double q = 0.5 * nominal.rho_air * vx * vx;
    const double a_n = kGravity * std::cos(bank) - vx * r * std::tan(bank);
    const double tr = m * ax * nominal.h_cog / L;
    const double fzf = m * a_n * nominal.lr / L - tr + q * nominal.cl_a_front;
    const double fzr = m * a_n * nominal.lf / L + tr + q * nominal.cl_a_rear;
    const auto ff = front.forces(0.0, alpha_f, fzf);
    const auto fr = rear.forces(kappa_r, alpha_r, fzr);
    ay = (ff.Fy + fr.Fy) / m - kGravity * std::sin(bank);
    ax = (fr.Fx - q * nominal.cd_a - nominal.c_rr * (fzf + fzr)) / m;
  }
  estimation::GripSample s;
  s.vx = vx;
  s.ax = ax;
  s.ay = ay;
  s.yaw_rate = r;
  s.alpha_f = alpha_f;
  s.alpha_r = alpha_r;
  s.kappa_r = kappa_r;
  s.bank = bank;
  s.throttle = true;
  return s;
}
}  // namespace

TEST_CASE("grip estimate: the plant's peak scale, on the flat and on a bank, in corners and under drive",
          "[estimation][grip]") {
  const model::VehicleParams nominal = model::av24();
  for (const double scale : {1.0, 0.9, 0.8}) {
    model::VehicleParams plant = nominal;
    for (model::MagicFormula* mf : {&plant.tyre_lat_front, &plant.tyre_lat_rear, &plant.tyre_lon_front, &plant.tyre_lon_rear})
      mf->D0 *= scale;
    for (const double bank : {0.0, -0.35}) {
      estimation::GripEstimator est(nominal);
      CHECK(est.grip_scale() == 1.0);  // no evidence yet
      for (int i = 0; i < 600; ++i) {  // 6 s at 100 Hz: corners, then a straight under drive
        const bool corner = i < 300;
        est.update(sample(nominal, plant, 50.0, corner ? 0.05 : 0.0, corner ? 0.045 : 0.0, corner ? 0.01 : 0.07, bank), 0.01);
      }
      INFO("scale " << scale << ", bank " << bank);
      REQUIRE(est.samples() > 300);
      // The fixed point converges to ~1e-12; the low-pass has settled (6 time constants): 1e-3.
      CHECK(est.ratio() == Approx(scale).margin(1e-3));
      CHECK(est.grip_scale() == Approx(std::min(scale, 1.0)).margin(1e-3));
    }
  }
}

TEST_CASE("grip estimate: unexcited and non-finite samples leave it alone", "[estimation][grip]") {
  const model::VehicleParams p = model::av24();
  estimation::GripEstimator est(p);
  estimation::GripSample s;
  s.vx = 60.0;
  s.ay = 0.3;  // nearly straight, tyres hardly loaded
  s.alpha_f = s.alpha_r = 0.002;
  s.throttle = true;
  for (int i = 0; i < 100; ++i) est.update(s, 0.01);
  CHECK(est.samples() == 0);
  s.ay = std::nan("");
  est.update(s, 0.01);
  CHECK(est.rejected() == 1);
  CHECK(est.grip_scale() == 1.0);
  estimation::GripEstimatorSettings bad;
  bad.time_constant = 0.0;
  CHECK_THROWS_AS(estimation::GripEstimator(p, bad), InputError);
}
