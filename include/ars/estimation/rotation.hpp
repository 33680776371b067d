#pragma once
/// @file rotation.hpp
/// SO(3) helpers for the error-state filter: skew matrix, exponential map of a rotation vector
/// and ZYX Euler angles, templated on the scalar (Sola 2017, "Quaternion kinematics for the
/// error-state Kalman filter", sec. 2.4 and 4.4).
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cmath>

namespace ars::estimation {

template <typename T>
using Vec3 = Eigen::Matrix<T, 3, 1>;
template <typename T>
using Mat3 = Eigen::Matrix<T, 3, 3>;

/// [a]x, so that skew(a) * b == a.cross(b) (Sola 2017, eq. (9)).
template <typename T>
[[nodiscard]] Mat3<T> skew(const Vec3<T>& a) {
  Mat3<T> S;
  S << T(0), -a.z(), a.y(), a.z(), T(0), -a.x(), -a.y(), a.x(), T(0);
  return S;
}

/// Quaternion of the rotation vector theta, q = Exp(theta) (Sola 2017, eq. (101)); the Taylor
/// branch keeps it exact to rounding for tiny angles, where theta/|theta| is ill-defined.
template <typename T>
[[nodiscard]] Eigen::Quaternion<T> quat_exp(const Vec3<T>& theta) {
  using std::cos;
  using std::sin;
  using std::sqrt;
  const T a2 = theta.squaredNorm();
  if (a2 < T(1e-12)) {
    Eigen::Quaternion<T> q(T(1) - a2 / T(8), theta.x() / T(2), theta.y() / T(2), theta.z() / T(2));
    q.normalize();
    return q;
  }
  const T a = sqrt(a2);
  const T s = sin(a / T(2)) / a;
  return Eigen::Quaternion<T>(cos(a / T(2)), s * theta.x(), s * theta.y(), s * theta.z());
}

/// Rotation vector of a unit quaternion, theta = Log(q) (Sola 2017, eq. (105)), with the
/// shortest-path sign.
template <typename T>
[[nodiscard]] Vec3<T> quat_log(const Eigen::Quaternion<T>& q_in) {
  using std::atan2;
  Eigen::Quaternion<T> q = q_in;
  if (q.w() < T(0)) q.coeffs() = -q.coeffs();
  const Vec3<T> v = q.vec();
  const T n = v.norm();
  if (n < T(1e-9)) return T(2) * v;
  return (T(2) * atan2(n, q.w()) / n) * v;
}

/// ZYX Euler angles (roll, pitch, yaw) of R_map_body, map ENU, body x forward / z up.
template <typename T>
[[nodiscard]] Vec3<T> euler_zyx(const Mat3<T>& R) {
  using std::asin;
  using std::atan2;
  T sp = -R(2, 0);
  if (sp > T(1)) sp = T(1);
  if (sp < T(-1)) sp = T(-1);
  return {atan2(R(2, 1), R(2, 2)), asin(sp), atan2(R(1, 0), R(0, 0))};
}

/// R_map_body = Rz(yaw) Ry(pitch) Rx(roll).
template <typename T>
[[nodiscard]] Mat3<T> rotation_zyx(T roll, T pitch, T yaw) {
  return (Eigen::AngleAxis<T>(yaw, Vec3<T>::UnitZ()) * Eigen::AngleAxis<T>(pitch, Vec3<T>::UnitY()) *
          Eigen::AngleAxis<T>(roll, Vec3<T>::UnitX()))
      .toRotationMatrix();
}

/// Yaw of R_map_body and its derivative with respect to a global (map-frame) rotation error
/// dtheta, R <- Exp(dtheta) R: d yaw = J * dtheta. Derived from yaw = atan2(R10, R00) with
/// dR = [dtheta]x R; the roll/pitch rows couple into yaw only through R20 = -sin(pitch).
template <typename T>
[[nodiscard]] T yaw_of(const Mat3<T>& R, Eigen::Matrix<T, 1, 3>* J_yaw_theta = nullptr) {
  using std::atan2;
  if (J_yaw_theta != nullptr) {
    const T n = R(0, 0) * R(0, 0) + R(1, 0) * R(1, 0);
    (*J_yaw_theta) << -R(2, 0) * R(0, 0) / n, -R(2, 0) * R(1, 0) / n, T(1);
  }
  return atan2(R(1, 0), R(0, 0));
}

}  // namespace ars::estimation
