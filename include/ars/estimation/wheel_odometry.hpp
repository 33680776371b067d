#pragma once
/// @file wheel_odometry.hpp
/// Single-track wheel odometry (the paper's ARS2 "vehicle dynamics odometry"): four wheel speeds
/// and the road-wheel angle give the CoG velocity in the heading frame. Longitudinal: the
/// free-rolling front axle, u_f = vx cos(delta) + (vy + lf r) sin(delta) (Rajamani 2011,
/// eq. 2.29-2.30), solved for vx. Lateral: the rear axle's slip angle from its share of the
/// lateral force in steady state, Fy_r = m a_y lf / L, alpha_r = Fy_r / C_r, and
/// vy = lr r - vx tan(alpha_r). Vertical: zero (planar model).
#include <Eigen/Core>
#include <array>
#include <cmath>

#include "ars/core/error.hpp"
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
};

/// Body (heading-frame) velocity from wheel speeds FL, FR, RL, RR [m/s], road-wheel angle
/// delta [rad], yaw rate r [rad/s] and lateral specific force a_y [m/s^2] at time t.
template <typename T>
[[nodiscard]] BodyVelocityMeasurement<T> wheel_odometry(const WheelOdometrySettings<T>& s, double t,
                                                        const std::array<T, 4>& wheel_speed, T delta, T r,
                                                        T a_y) {
  using std::abs;
  using std::cos;
  using std::sin;
  using std::tan;
  const T u_f = T(0.5) * (wheel_speed[0] + wheel_speed[1]);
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
  m.stddev = Vec3<T>(s.std_vx + s.std_vx_rel * abs(vx), s.std_vy + s.std_vy_rel * abs(vx * tan(alpha_r)), s.std_vz);
  return m;
}

}  // namespace ars::estimation
