#pragma once
/// @file imu_fusion.hpp
/// Several IMUs combined into one body-frame sample for the ESKF: each sample is rotated out of
/// its mounting frame and moved from its lever arm to the CoG (rigid body, a_cog = a_imu -
/// omega_dot x l - omega x (omega x l)), then the latest fresh sample of every unit is averaged
/// with its weight (inverse noise variance). The filter propagates at every arriving sample.
#include <Eigen/Core>
#include <array>
#include <cmath>
#include <optional>

#include "ars/core/error.hpp"
#include "ars/core/range_check.hpp"
#include "ars/estimation/eskf.hpp"

namespace ars::estimation {

template <typename T>
struct ImuMount {
  Mat3<T> R_body_imu = Mat3<T>::Identity();  ///< rotation from the IMU frame to the body frame
  Vec3<T> lever_arm = Vec3<T>::Zero();       ///< IMU position from the CoG, body frame [m]
  T weight = T(1);                           ///< relative weight in the average [-]
};

template <typename T, int N>
class ImuFusion {
 public:
  struct Settings {
    double max_age = 0.012;  ///< a unit's sample older than this is left out of the average [s]

    /// The range table, into rc. It had to be > 0; 0.1 ms .. 1 s is assumed (IMUs sample at
    /// 100 Hz .. 1 kHz; a sample a second old is not fresh).
    void check(RangeCheck& rc) const { rc("max_age", max_age, 1e-4, 1.0, "s"); }
    /// Throws InputError naming every field outside its range.
    void validate() const {
      RangeCheck rc;
      check(rc);
      if (!rc.ok()) throw InputError("ImuFusion::Settings: " + rc.errors());
    }
  };

  explicit ImuFusion(const std::array<ImuMount<T>, N>& mounts, const Settings& s = {}) : m_(mounts), s_(s) {
    for (const auto& m : mounts)
      if (!(m.weight > T(0)) || !m.R_body_imu.allFinite() || !m.lever_arm.allFinite())
        throw InputError("ImuFusion: every mount needs a finite rotation and lever arm and a weight > 0");
    s.validate();
  }

  /// Adds a raw sample of unit i (its own frame). Returns the fused body sample stamped t, or
  /// nothing when the sample is rejected (counted) or no unit is fresh.
  std::optional<ImuSample<T>> add(int i, double t, const Vec3<T>& gyro_imu, const Vec3<T>& accel_imu) {
    if (i < 0 || i >= N) throw InputError("ImuFusion::add: unit index out of range");
    Unit& u = u_[static_cast<std::size_t>(i)];
    if (!std::isfinite(t) || !gyro_imu.allFinite() || !accel_imu.allFinite()) {
      ++rejected_[static_cast<int>(Reject::NonFinite)];
      return std::nullopt;
    }
    if (u.valid && t < u.t) {
      ++rejected_[static_cast<int>(Reject::TimeBackwards)];
      return std::nullopt;
    }
    if (u.valid && t == u.t) {
      ++rejected_[static_cast<int>(Reject::Duplicate)];
      return std::nullopt;
    }
    const ImuMount<T>& m = m_[static_cast<std::size_t>(i)];
    const Vec3<T> w = m.R_body_imu * gyro_imu;
    Vec3<T> wdot = Vec3<T>::Zero();
    if (u.valid && t - u.t <= s_.max_age) wdot = (w - u.gyro) / T(t - u.t);
    const Vec3<T> l = m.lever_arm;
    u.accel = m.R_body_imu * accel_imu - wdot.cross(l) - w.cross(w.cross(l));
    u.gyro = w;
    u.t = t;
    u.valid = true;
    ImuSample<T> out;
    out.t = t;
    T wsum = T(0);
    for (int k = 0; k < N; ++k) {
      const Unit& v = u_[static_cast<std::size_t>(k)];
      if (!v.valid || t - v.t > s_.max_age) continue;
      const T wk = m_[static_cast<std::size_t>(k)].weight;
      out.gyro += wk * v.gyro;
      out.accel += wk * v.accel;
      wsum += wk;
    }
    if (!(wsum > T(0))) return std::nullopt;
    out.gyro /= wsum;
    out.accel /= wsum;
    return out;
  }

  [[nodiscard]] long long rejected(Reject r) const { return rejected_[static_cast<int>(r)]; }

 private:
  struct Unit {
    double t = 0.0;
    Vec3<T> gyro = Vec3<T>::Zero(), accel = Vec3<T>::Zero();
    bool valid = false;
  };
  std::array<ImuMount<T>, N> m_;
  Settings s_;
  std::array<Unit, N> u_{};
  std::array<long long, static_cast<int>(Reject::Count)> rejected_{};
};

}  // namespace ars::estimation
