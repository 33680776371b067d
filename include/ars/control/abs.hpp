#pragma once
/// @file abs.hpp
/// Anti-lock braking of ARS2 (paper, sec. ARS2 longitudinal control): per-wheel slip ratio
/// lambda = (V - omega R) / V from the wheel speeds and the ego velocity, and a PID on the brake
/// line pressure that tracks the optimal slip, the Magic Formula peak (model::
/// magic_formula_peak_slip). The single-track car has one brake line with a fixed front bias, so
/// the loop regulates the wheel nearest to locking (the larger lambda). Additions to the paper's
/// description, each for a reason:
///  - a model feed-forward: the pressure that holds the critical axle at its friction peak under
///    the current load (static + aero + the measured deceleration's load transfer, Rajamani
///    eq. 4.22-4.23), so the PID only trims the error;
///  - gain scheduling kp ~ V: the slip's sensitivity to wheel torque grows as 1/V;
///  - a safe release: when lambda runs away past lambda_runaway the pressure drops to a fraction
///    of the feed-forward and the integrator resets, letting the wheel spin up again;
///  - the ABS never brakes harder than requested: it only reduces the request.
#include <algorithm>
#include <cmath>

#include "ars/control/longitudinal.hpp"
#include "ars/core/error.hpp"
#include "ars/core/range_check.hpp"
#include "ars/core/scalar.hpp"
#include "ars/model/params.hpp"
#include "ars/model/tyre.hpp"

namespace ars::control {

struct AbsSettings {
  double lambda_target = -1.0;   ///< tracked slip [-]; < 0: the front tyre's Magic Formula peak
  double kp_per_speed = 1.0e5;   ///< kp = this * V [Pa / (unit slip) / (m/s)]
  double ti = 0.15;              ///< integral time [s]
  double td = 0.0;               ///< derivative time [s]
  double i_limit = 3.0e6;        ///< |integral contribution| [Pa]
  double lambda_runaway = 0.25;  ///< safe release above this slip [-]
  double release_fraction = 0.3; ///< pressure during a release, times the feed-forward [-]
  double v_min = 3.0;            ///< below this speed the ABS passes the request through [m/s]
  double request_min = 1.0e4;    ///< requests below this pass through [Pa]
  bool feed_forward = true;

  /// The range table, into rc (names prefixed by `prefix` where a larger struct holds this one).
  /// The controller enforced only signs and the slip ordering; the bounds beyond those are
  /// assumed, each wide of every tuning in use: kp_per_speed 0..1e7 Pa/(m/s) (1e5 default,
  /// 2e4 in the scenarios), ti 1e-3..100 s, td 0..10 s, i_limit and request_min 0..5e7 Pa (the
  /// vehicle table's largest line pressure), v_min 0.1..50 m/s. lambda_target -1..0.99 takes
  /// the default -1 (any negative: the tyre's peak, resolved by AbsController before it checks).
  void check(RangeCheck& rc, const std::string& prefix = {}) const {
    const auto n = [&](const char* f) { return prefix + f; };
    rc(n("lambda_target").c_str(), lambda_target, -1.0, 0.99)(
        n("kp_per_speed").c_str(), kp_per_speed, 0.0, 1e7, "Pa/(m/s)")(n("ti").c_str(), ti, 1e-3, 100.0, "s")(
        n("td").c_str(), td, 0.0, 10.0, "s")(n("i_limit").c_str(), i_limit, 0.0, 5e7, "Pa")(
        n("lambda_runaway").c_str(), lambda_runaway, 0.01, 0.99)(n("release_fraction").c_str(), release_fraction, 0.0, 1.0)(
        n("v_min").c_str(), v_min, 0.1, 50.0, "m/s")(n("request_min").c_str(), request_min, 0.0, 5e7, "Pa");
    if (lambda_target >= 0.0 && !(lambda_target > 0.0 && lambda_target < lambda_runaway))
      rc.fail(n("lambda_target") + " = " + std::to_string(lambda_target) + " must be in (0, " + n("lambda_runaway") +
              " = " + std::to_string(lambda_runaway) + ")");
  }
  /// Throws InputError naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    if (!rc.ok()) throw InputError("AbsSettings: " + rc.errors());
  }
};

struct AbsInput {
  double v = 0.0;              ///< ego longitudinal velocity [m/s]
  double omega_f = 0.0;        ///< front wheel speed [rad/s]
  double omega_r = 0.0;        ///< rear wheel speed [rad/s]
  double brake_request = 0.0;  ///< line pressure the longitudinal controller wants [Pa]
  double ax = 0.0;             ///< measured longitudinal acceleration (for load transfer) [m/s^2]
};

struct AbsOutput {
  double brake = 0.0;     ///< line pressure to apply [Pa], in [0, request]
  double lambda_f = 0.0;  ///< front slip ratio [-]
  double lambda_r = 0.0;  ///< rear slip ratio [-]
  bool active = false;    ///< the ABS reduced the request
  bool released = false;  ///< safe release this step
};

class AbsController {
 public:
  explicit AbsController(const model::VehicleParams& p, const AbsSettings& s = {}) : p_(p), s_(s) {
    p_.validate();
    // Resolved first, so the table checks the slip actually tracked against lambda_runaway.
    if (s_.lambda_target < 0) s_.lambda_target = model::magic_formula_peak_slip(p_.tyre_lon_front);
    s_.validate();
    mu_f_ = p_.tyre_lon_front.D0 / p_.tyre_lon_front.Fz0;
    mu_r_ = p_.tyre_lon_rear.D0 / p_.tyre_lon_rear.Fz0;
  }

  [[nodiscard]] const AbsSettings& settings() const { return s_; }
  void reset() {
    integral_ = 0.0;
    prev_err_ = 0.0;
    have_prev_ = false;
  }
  [[nodiscard]] long releases() const { return releases_; }

  /// Slip ratio lambda = (V - omega R) / V (paper, ARS2), 0 below v_min.
  [[nodiscard]] double slip(double v, double omega) const {
    return v > s_.v_min ? (v - omega * p_.wheel_radius) / v : 0.0;
  }

  /// Pressure that holds the locking-critical axle at its friction peak [Pa] (feed-forward).
  [[nodiscard]] double peak_pressure(double v, double ax) const {
    const double L = p_.wheelbase();
    const double q = 0.5 * p_.rho_air * v * v;
    const double transfer = p_.mass * std::max(-ax, 0.0) * p_.h_cog / L;  // braking loads the front
    const double Fzf = p_.mass * kGravity * p_.lr / L + q * p_.cl_a_front + transfer;
    const double Fzr = std::max(p_.mass * kGravity * p_.lf / L + q * p_.cl_a_rear - transfer, 0.0);
    const double tpp = p_.brakes.torque_per_pa;
    const double pf = mu_f_ * Fzf * p_.wheel_radius / (p_.brakes.bias_front * tpp);
    const double pr = p_.brakes.bias_front < 1 ? mu_r_ * Fzr * p_.wheel_radius / ((1 - p_.brakes.bias_front) * tpp) : pf;
    return std::min(pf, pr);
  }

  [[nodiscard]] AbsOutput step(const AbsInput& in, double dt) {
    AbsOutput o;
    const bool finite = std::isfinite(in.v) && std::isfinite(in.omega_f) && std::isfinite(in.omega_r) &&
                        std::isfinite(in.brake_request) && std::isfinite(in.ax);
    const double request = finite ? std::clamp(in.brake_request, 0.0, p_.brakes.pressure_max) : 0.0;
    if (!finite) {
      // Unknown wheel state: a moderate fixed pressure is safer than the raw request or none.
      o.brake = 0.3 * p_.brakes.pressure_max;
      reset();
      return o;
    }
    o.lambda_f = slip(in.v, in.omega_f);
    o.lambda_r = slip(in.v, in.omega_r);
    if (in.v <= s_.v_min || request < s_.request_min) {
      o.brake = request;
      reset();
      return o;
    }
    const double lam = std::max(o.lambda_f, o.lambda_r);
    const double ff = s_.feed_forward ? peak_pressure(in.v, in.ax) : 0.0;
    if (lam > s_.lambda_runaway) {
      ++releases_;
      o.released = true;
      o.active = true;
      integral_ = 0.0;
      have_prev_ = false;
      o.brake = std::min(request, s_.release_fraction * ff);
      return o;
    }
    const double e = s_.lambda_target - lam;  // > 0: room for more pressure
    const double kp = s_.kp_per_speed * in.v;
    const double de = have_prev_ ? (e - prev_err_) / dt : 0.0;
    prev_err_ = e;
    have_prev_ = true;
    const double pre = ff + kp * e + integral_ + kp * s_.td * de;
    // Conditional integration: not while the request caps the output and e pushes further up,
    // nor while the output sits at zero and e pushes down.
    if (!((pre >= request && e > 0) || (pre <= 0 && e < 0)))
      integral_ = std::clamp(integral_ + kp / s_.ti * e * dt, -s_.i_limit, s_.i_limit);
    const double cmd = std::clamp(ff + kp * e + integral_ + kp * s_.td * de, 0.0, p_.brakes.pressure_max);
    o.active = cmd < request;
    o.brake = std::min(cmd, request);
    return o;
  }

 private:
  model::VehicleParams p_;
  AbsSettings s_;
  double mu_f_ = 1.0, mu_r_ = 1.0;
  double integral_ = 0.0, prev_err_ = 0.0;
  bool have_prev_ = false;
  long releases_ = 0;
};

}  // namespace ars::control
