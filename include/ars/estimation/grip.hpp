#pragma once
/// @file grip.hpp
/// Online estimate of the road's friction relative to the tyre model: the ratio of the tyre forces
/// the car's motion shows to the forces the nominal Magic Formula gives at the same slips and
/// loads. A real car's tyres never match their model (temperature, wear, the surface); planning
/// a speed profile at the model's peak then overdrives every corner by the difference. The race
/// driver plans at grip_scale() times its margin instead (sim/race_driver.hpp).
///
/// Measured forces come from the body accelerations (what an IMU gives, less gravity's in-plane
/// share on a bank, as in model/dynamic_single_track.hpp):
///   lateral, both axles:  F_y = m (a_y - g_y),  g_y = -g sin(bank)
///   longitudinal, driven rear axle under throttle: F_x,r = m a_x + drag + rolling resistance
/// and the nominal ones from the slips of the state estimate (alpha_f, alpha_r from v_y, r and
/// delta; kappa_r from the wheel speed) on the model's axle loads (gravity on the bank, the
/// conical-surface term, load transfer, downforce). A sample counts only when the tyres are
/// excited enough to tell grip from stiffness: normalised slip >= min_excitation; the estimate
/// is a first-order low-pass of the ratios over time_constant. Below the peak a ratio mixes the
/// peak with the cornering stiffness; both falling is what matters for the plan, so the estimate
/// errs low. No allocation; O(1) per step.
#include <algorithm>
#include <cmath>

#include "ars/core/error.hpp"
#include "ars/core/range_check.hpp"
#include "ars/model/params.hpp"
#include "ars/model/tyre.hpp"

namespace ars::estimation {

struct GripEstimatorSettings {
  double min_excitation = 0.35;  ///< normalised slip a sample needs [-] (0.05 .. 1)
  double min_force_share = 0.25; ///< and a nominal force of at least this share of m g [-] (0 .. 2)
  double time_constant = 1.0;    ///< low-pass over the excited samples [s] (0.01 .. 10)
  double floor = 0.6;            ///< the estimate never goes below this [-] (0.1 .. 1)

  /// The range table (the ranges above), into rc (names prefixed by `prefix` where a larger
  /// struct holds this one).
  void check(RangeCheck& rc, const std::string& prefix = {}) const {
    const auto n = [&](const char* f) { return prefix + f; };
    rc(n("min_excitation").c_str(), min_excitation, 0.05, 1.0)(n("min_force_share").c_str(), min_force_share, 0.0, 2.0)(
        n("time_constant").c_str(), time_constant, 0.01, 10.0, "s")(n("floor").c_str(), floor, 0.1, 1.0);
  }
  /// Throws InputError naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    if (!rc.ok()) throw InputError("GripEstimatorSettings: " + rc.errors());
  }
};

/// What one control cycle shows the estimator (SI units; body frame x forward, y left).
struct GripSample {
  double vx = 0.0;        ///< [m/s]
  double ax = 0.0;        ///< longitudinal acceleration [m/s^2]
  double ay = 0.0;        ///< lateral acceleration, v_y' + v_x r [m/s^2]
  double yaw_rate = 0.0;  ///< [rad/s]
  double alpha_f = 0.0, alpha_r = 0.0;  ///< slip angles [rad]
  double kappa_r = 0.0;   ///< rear slip ratio, SAE sign (> 0 driving) [-]
  double bank = 0.0;      ///< road bank, ISO sign [rad]
  double delta = 0.0;     ///< road-wheel angle [rad]
  bool throttle = false;  ///< the driven axle is under drive (no brake)
};

class GripEstimator {
 public:
  explicit GripEstimator(const model::VehicleParams& p, const GripEstimatorSettings& s = {})
      : p_(p), s_(s), front_(p.tyre_lon_front, p.tyre_lat_front), rear_(p.tyre_lon_rear, p.tyre_lat_rear) {
    s.validate();
  }

  /// One cycle of dt seconds. Non-finite samples are ignored (and counted).
  void update(const GripSample& x, double dt) {
    const double vals[] = {x.vx, x.ax, x.ay, x.yaw_rate, x.alpha_f, x.alpha_r, x.kappa_r, x.bank, x.delta, dt};
    for (double v : vals)
      if (!std::isfinite(v)) {
        ++rejected_;
        return;
      }
    if (!(dt > 0) || x.vx < 10.0) return;
    const double L = p_.wheelbase(), m = p_.mass, g = kGravity;
    const double cb = std::cos(x.bank), tb = std::tan(x.bank);
    const double q = 0.5 * p_.rho_air * x.vx * x.vx;
    const double a_n = g * cb - x.vx * x.yaw_rate * tb;
    const double transfer = m * x.ax * p_.h_cog / L;
    const double fz_f = std::max(m * a_n * p_.lr / L - transfer + q * p_.cl_a_front, 0.0);
    const double fz_r = std::max(m * a_n * p_.lf / L + transfer + q * p_.cl_a_rear, 0.0);
    // The model's combined-slip forces (the front rolls free under drive; under braking the
    // front's slip is unknown here, so only drive and coast samples count).
    if (!x.throttle) return;
    const model::AxleForces<double> ff = front_.forces(0.0, x.alpha_f, fz_f);
    const model::AxleForces<double> fr = rear_.forces(x.kappa_r, x.alpha_r, fz_r);
    // Lateral: the whole car's side force against the two axles' nominal ones.
    const double an = std::max(std::abs(x.alpha_f) / front_.alpha_peak, std::abs(x.alpha_r) / rear_.alpha_peak);
    const double fy_nom = ff.Fy + fr.Fy;
    if (an >= s_.min_excitation && std::abs(fy_nom) >= s_.min_force_share * m * g) {
      const double fy = m * (x.ay + g * std::sin(x.bank));
      add(fy / fy_nom, dt);
    }
    // Longitudinal: the driven rear axle, against drag, rolling resistance and the front's
    // cornering drag.
    const double kn = x.kappa_r / rear_.kappa_peak;
    if (kn >= s_.min_excitation && fr.Fx >= s_.min_force_share * m * g) {
      const double fx = m * x.ax + q * p_.cd_a + p_.c_rr * (fz_f + fz_r) + ff.Fy * std::sin(x.delta);
      add(fx / fr.Fx, dt);
    }
  }

  /// The estimated friction relative to the model's [floor, 1]: 1 until the first excited sample.
  [[nodiscard]] double grip_scale() const { return std::clamp(estimate_, s_.floor, 1.0); }
  /// The raw low-passed ratio (may exceed 1 on a surface grippier than the model).
  [[nodiscard]] double ratio() const { return estimate_; }
  [[nodiscard]] long samples() const { return samples_; }
  [[nodiscard]] long rejected() const { return rejected_; }

 private:
  void add(double ratio, double dt) {
    if (!std::isfinite(ratio)) return;
    ratio = std::clamp(ratio, 0.0, 2.0);
    const double w = 1.0 - std::exp(-dt / s_.time_constant);
    estimate_ += w * (ratio - estimate_);
    ++samples_;
  }
  model::VehicleParams p_;
  GripEstimatorSettings s_;
  model::AxleTyre front_, rear_;
  double estimate_ = 1.0;
  long samples_ = 0, rejected_ = 0;
};

}  // namespace ars::estimation
