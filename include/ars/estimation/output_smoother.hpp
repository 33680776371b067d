#pragma once
/// @file output_smoother.hpp
/// Keeps the pose handed to the controller continuous when the filter corrects in a step (GNSS
/// back after a denial, a receiver switch): each correction is absorbed into an offset that then
/// bleeds off exponentially, at most at a rate limit. The filter itself stays unsmoothed, so its
/// covariance and consistency are untouched; only the consumer's view is rate-limited.
#include <Eigen/Core>
#include <algorithm>
#include <cmath>

#include "ars/core/error.hpp"
#include "ars/core/range_check.hpp"
#include "ars/core/scalar.hpp"

namespace ars::estimation {

struct OutputSmootherSettings {
  double tau = 0.3;            ///< offset time constant [s]
  double max_rate_pos = 2.0;   ///< largest position offset change [m/s]
  double max_rate_yaw = 0.2;   ///< largest yaw offset change [rad/s]

  /// The range table, into rc (names prefixed by `prefix` where a larger struct holds this one).
  /// Each had to be > 0; the bounds are assumed: a time constant of 1 ms .. 100 s, rate limits
  /// of 1 mm/s .. 100 m/s and 1e-4 .. 10 rad/s (beyond, the offset is gone in one cycle).
  void check(RangeCheck& rc, const std::string& prefix = {}) const {
    const auto n = [&](const char* f) { return prefix + f; };
    rc(n("tau").c_str(), tau, 1e-3, 100.0, "s")(n("max_rate_pos").c_str(), max_rate_pos, 1e-3, 100.0, "m/s")(
        n("max_rate_yaw").c_str(), max_rate_yaw, 1e-4, 10.0, "rad/s");
  }
  /// Throws InputError naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    if (!rc.ok()) throw InputError("OutputSmootherSettings: " + rc.errors());
  }
};

class OutputSmoother {
 public:
  explicit OutputSmoother(const OutputSmootherSettings& s = {}) : s_(s) { s.validate(); }

  /// The filter just moved by (dp, dyaw): keep the output where it was.
  void absorb(const Eigen::Vector2d& dp, double dyaw) {
    off_p_ -= dp;
    off_yaw_ = wrap_angle(off_yaw_ - dyaw);
  }

  /// Bleeds the offset over dt.
  void step(double dt) {
    const double k = 1.0 - std::exp(-dt / s_.tau);
    const double np = off_p_.norm();
    if (np > 0) off_p_ *= (np - std::min(k * np, s_.max_rate_pos * dt)) / np;
    const double ay = std::abs(off_yaw_);
    if (ay > 0) off_yaw_ *= (ay - std::min(k * ay, s_.max_rate_yaw * dt)) / ay;
  }

  [[nodiscard]] const Eigen::Vector2d& position_offset() const { return off_p_; }
  [[nodiscard]] double yaw_offset() const { return off_yaw_; }

 private:
  OutputSmootherSettings s_;
  Eigen::Vector2d off_p_ = Eigen::Vector2d::Zero();
  double off_yaw_ = 0.0;
};

}  // namespace ars::estimation
