#pragma once
/// @file wheel_odometry.hpp
/// Single-track wheel odometry (the paper's ARS2 "vehicle dynamics odometry"): four wheel speeds
/// and the road-wheel angle give the CoG velocity in the heading frame. Longitudinal: the
/// free-rolling front axle, u_f = vx cos(delta) + (vy + lf r) sin(delta) (Rajamani 2011,
/// eq. 2.29-2.30), solved for vx. Lateral: the rear axle's slip angle from its share of the
/// lateral force in steady state, Fy_r = m a_y lf / L, alpha_r = Fy_r / C_r, and
/// vy = lr r - vx tan(alpha_r). Vertical: zero (planar model). The front axle's longitudinal
/// slip, the one error that does not average out, is corrected (spin-up) or sized into the std
/// dev (braking), and the wheel-speed scale is calibrated online against the GNSS-aided speed.
#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>

#include "ars/core/error.hpp"
#include "ars/core/range_check.hpp"
#include "ars/estimation/eskf.hpp"

namespace ars::estimation {

template <typename T>
struct WheelOdometrySettings {
  T lf = T(1.7238);             ///< CoG to front axle [m]
  T lr = T(1.2762);             ///< CoG to rear axle [m]
  T rear_cornering_stiffness = T(2.0e5);  ///< C_r [N/rad], the rear axle's at its static load
  T mass = T(800);              ///< [kg]
  T std_vx = T(0.05);           ///< [m/s] quantisation, radius and rolling slip
  T std_vx_rel = T(0.002);      ///< plus this fraction of the speed [-]
  T std_vy = T(0.15);           ///< [m/s] lateral velocity from the linear-tyre slip angle
  T std_vy_rel = T(0.3);        ///< plus this fraction of the slip term |vx tan(alpha_r)| [-]
  T std_vz = T(0.05);           ///< [m/s]
  T min_speed = T(3.0);         ///< below this the slip relation is not used [m/s]
  /// Braking slips the front wheels (the drive is on the rear): 0.2 % of the speed at 3 m/s^2
  /// of deceleration, 2 % at 7 m/s^2 and 6 % at 16 m/s^2 in the simulator's tyre model, always
  /// reading slow, and a locked wheel reads zero. Beyond brake_free_decel the vx std dev grows
  /// by std_vx_brake * excess^2 * speed (the slip curve is convex in the deceleration), so that
  /// slip is weighed as the error it is instead of pulling the speed estimate down; a locked
  /// wheel's residual is then far outside its std dev and the IMQ weight discards it.
  T brake_free_decel = T(2.5);  ///< [m/s^2]
  T std_vx_brake = T(1e-3);     ///< [s^4/m^2]
  /// Spinning the free-rolling front wheels up takes a tyre force F = I_w a_x / R^2, hence a
  /// slip kappa = -F / C_kappa (reads slow: ~0.1 % at 3.5 m/s^2, 0.06 m/s at 60 m/s, which
  /// adds up to 0.3 m in a 6 s GNSS gap). It is removed when a_x > 0; C_kappa = 0 disables.
  T front_spin_inertia = T(0);    ///< both front wheels [kg m^2]
  T wheel_radius = T(0.3);        ///< [m]
  T front_slip_stiffness = T(0);  ///< C_kappa of the front axle at its present load [N]

  /// The range table, into rc. Nothing was checked (the localizer fills these from the
  /// vehicle per sample, and wheel_odometry() is a per-sample function that does not throw);
  /// the bounds are assumed: geometry, mass, inertia and radius as the vehicle table's, a
  /// stiffness of 1 .. 1e8 N/rad (0 .. 1e8 N for C_kappa, 0 disabling it), std devs of 1 um/s ..
  /// 10 m/s with relative parts up to 1 (10 for the slip term), thresholds up to 100 m/s and
  /// 100 m/s^2, and std_vx_brake up to 1 s^4/m^2.
  void check(RangeCheck& rc) const {
    const auto d = [](T v) { return static_cast<double>(v); };
    rc("lf", d(lf), 0.05, 5.0, "m")("lr", d(lr), 0.05, 5.0, "m")(
        "rear_cornering_stiffness", d(rear_cornering_stiffness), 1.0, 1e8, "N/rad")("mass", d(mass), 1.0, 5000.0, "kg")(
        "std_vx", d(std_vx), 1e-6, 10.0, "m/s")("std_vx_rel", d(std_vx_rel), 0.0, 1.0)("std_vy", d(std_vy), 1e-6, 10.0, "m/s")(
        "std_vy_rel", d(std_vy_rel), 0.0, 10.0)("std_vz", d(std_vz), 1e-6, 10.0, "m/s")(
        "min_speed", d(min_speed), 0.0, 100.0, "m/s")("brake_free_decel", d(brake_free_decel), 0.0, 100.0, "m/s^2")(
        "std_vx_brake", d(std_vx_brake), 0.0, 1.0, "s^4/m^2")("front_spin_inertia", d(front_spin_inertia), 0.0, 50.0, "kg m^2")(
        "wheel_radius", d(wheel_radius), 0.02, 1.0, "m")("front_slip_stiffness", d(front_slip_stiffness), 0.0, 1e8, "N");
  }
  /// Throws InputError naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    if (!rc.ok()) throw InputError("WheelOdometrySettings: " + rc.errors());
  }
};

/// What the filter knows when a wheel sample arrives (its IMU and its own speed).
template <typename T>
struct OdometryInputs {
  T yaw_rate = T(0);  ///< r [rad/s]
  T a_y = T(0);       ///< lateral specific force [m/s^2]
  T a_x = T(0);       ///< longitudinal specific force [m/s^2]: spin-up correction, braking std dev
  /// The filter's forward speed [m/s]: the braking std dev scales with the larger of it and the
  /// wheels' speed, so a locked wheel reading ~0 is not reported as a precise 0.
  T v_ref = T(0);
};

/// Body (heading-frame) velocity from wheel speeds FL, FR, RL, RR [m/s] and the road-wheel
/// angle delta [rad] at time t.
template <typename T>
[[nodiscard]] BodyVelocityMeasurement<T> wheel_odometry(const WheelOdometrySettings<T>& s, double t,
                                                        const std::array<T, 4>& wheel_speed, T delta,
                                                        const OdometryInputs<T>& in) {
  using std::abs;
  using std::cos;
  using std::sin;
  using std::tan;
  T u_f = T(0.5) * (wheel_speed[0] + wheel_speed[1]);
  const T r = in.yaw_rate, a_y = in.a_y, a_x = in.a_x;
  if (s.front_slip_stiffness > T(0) && a_x > T(0)) {
    // kappa = (omega R - u) / u, so u = omega R / (1 + kappa).
    const T kappa = -s.front_spin_inertia * a_x / (s.wheel_radius * s.wheel_radius * s.front_slip_stiffness);
    u_f /= T(1) + kappa;
  }
  const T L = s.lf + s.lr;
  T alpha_r = T(0);
  T vx = u_f;
  // Two fixed-point passes: vy enters vx through sin(delta) only (a few mm/s at racing angles).
  T vy = s.lr * r;
  for (int it = 0; it < 2; ++it) {
    vx = (u_f - (vy + s.lf * r) * sin(delta)) / cos(delta);
    if (abs(vx) > s.min_speed) {
      alpha_r = s.mass * a_y * s.lf / L / s.rear_cornering_stiffness;
      vy = s.lr * r - vx * tan(alpha_r);
    } else {
      vy = s.lr * r;
    }
  }
  BodyVelocityMeasurement<T> m;
  m.t = t;
  m.v_body = Vec3<T>(vx, vy, T(0));
  using std::max;
  const T brake_excess = max(T(0), -a_x - s.brake_free_decel);
  m.stddev = Vec3<T>(s.std_vx + s.std_vx_rel * abs(vx) + s.std_vx_brake * brake_excess * brake_excess * max(abs(vx), abs(in.v_ref)),
                     s.std_vy + s.std_vy_rel * abs(vx * tan(alpha_r)), s.std_vz);
  return m;
}

/// Online calibration of the wheel-speed scale (effective rolling radius over the nominal one,
/// times the free-rolling axle's slip): the CAN wheel speeds are spin times the nominal radius,
/// but tyre growth with speed, wear, pressure and the rolling-resistance slip leave a scale
/// error of a few 1e-3, i.e. 0.1-0.3 m/s at 260 km/h. Fused as white noise, that bias is
/// averaged into the velocity and becomes the dominant drift once GNSS is lost (~0.4 m over a
/// 6 s denial at 72 m/s for 1e-3). So the ratio of the GNSS-aided forward speed to the
/// odometry's is low-pass filtered while GNSS is good, and held while it is not (the usual
/// effective-rolling-radius calibration of wheel-speed odometry). Measured in closed loop with
/// a 0.4 % radius error: 6 s denial 1.46 m without it, 0.15 m with it.
struct WheelScaleSettings {
  double tau = 3.0;             ///< low-pass time constant of the ratio [s]
  double min_speed = 15.0;      ///< below this the ratio is not learnt [m/s]
  double max_deviation = 0.03;  ///< the scale stays within 1 +- this [-]
  double max_accel = 2.5;       ///< only |a_x| below this teaches it (braking slip beyond) [m/s^2]

  /// The range table, into rc (names prefixed by `prefix` where a larger struct holds this one).
  /// The estimator checked signs and max_deviation in (0, 1); the bounds are assumed: a time
  /// constant of 10 ms .. 1e4 s, a speed floor of 0.1 .. 100 m/s, a deviation of 1e-4 .. 0.5
  /// (a radius off by half is no calibration), |a_x| up to 0.01 .. 100 m/s^2.
  void check(RangeCheck& rc, const std::string& prefix = {}) const {
    const auto n = [&](const char* f) { return prefix + f; };
    rc(n("tau").c_str(), tau, 1e-2, 1e4, "s")(n("min_speed").c_str(), min_speed, 0.1, 100.0, "m/s")(
        n("max_deviation").c_str(), max_deviation, 1e-4, 0.5)(n("max_accel").c_str(), max_accel, 0.01, 100.0, "m/s^2");
  }
  /// Throws InputError naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    if (!rc.ok()) throw InputError("WheelScaleSettings: " + rc.errors());
  }
};

class WheelScaleEstimator {
 public:
  explicit WheelScaleEstimator(const WheelScaleSettings& s = {}) : s_(s) { s.validate(); }

  /// Learns from one sample: v_ref the GNSS-aided forward speed and v_wheel the odometry's
  /// unscaled forward speed [m/s] over dt [s] at longitudinal specific force a_x [m/s^2].
  /// Returns false (and learns nothing) when the sample is not usable: slow, braking or
  /// accelerating hard (wheel slip is not a radius error), non-finite, dt <= 0.
  bool learn(double dt, double v_ref, double v_wheel, double a_x) {
    if (!(dt > 0) || !std::isfinite(v_ref) || !std::isfinite(v_wheel) || !(std::abs(a_x) <= s_.max_accel) ||
        std::abs(v_wheel) < s_.min_speed || std::abs(v_ref) < s_.min_speed)
      return false;
    const double ratio = std::clamp(v_ref / v_wheel, 1.0 - s_.max_deviation, 1.0 + s_.max_deviation);
    const double a = std::min(1.0, dt / s_.tau);
    scale_ += a * (ratio - scale_);
    ++samples_;
    return true;
  }

  [[nodiscard]] double scale() const { return scale_; }
  [[nodiscard]] long long samples() const { return samples_; }

 private:
  WheelScaleSettings s_;
  double scale_ = 1.0;
  long long samples_ = 0;
};

}  // namespace ars::estimation
