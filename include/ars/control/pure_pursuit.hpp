#pragma once
/// @file pure_pursuit.hpp
/// Pure Pursuit steering with a speed-adaptive look-ahead (paper, ARS1: delta = atan(2 L sin(alpha)
/// / L_fw)); the look-ahead grows with speed as in Coulter 1992's tuning guidance.
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <optional>

#include "ars/core/range_check.hpp"
#include "ars/core/scalar.hpp"

namespace ars::control {

/// A path the controllers can follow: Frenet projection with a warm-start hint and a position at
/// arc length s. ars::track::Track models it; so can any user raceline type.
template <typename P>
concept FollowablePath = requires(const P& p, const Eigen::Vector2d& q, double s) {
  { p.length() } -> std::convertible_to<double>;
  { p.position(s) } -> std::convertible_to<Eigen::Vector2d>;
  { p.project(q, s, std::optional<double>{s}).s } -> std::convertible_to<double>;
  { p.to_cartesian(s, s) } -> std::convertible_to<Eigen::Vector2d>;
};

struct PurePursuitSettings {
  double wheelbase = 2.9718;       ///< L [m]
  double lookahead_min = 8.0;      ///< L_fw at standstill [m]
  double lookahead_gain = 0.55;    ///< dL_fw/dv [s]: L_fw = min + gain v
  double lookahead_max = 80.0;     ///< [m]
  double lateral_offset = 0.0;     ///< follow the path shifted left by this [m]
  double delta_max = 0.279;        ///< road-wheel angle limit [rad]

  /// The range table, into rc (names prefixed by `prefix` where a larger struct holds this one).
  /// Nothing was checked before; the bounds are assumed: a wheelbase within the vehicle
  /// table's (0.1 .. 10 m: two axle distances of 0.05 .. 5 m), look-aheads of 0.1 .. 1000 m
  /// (the scenario knob spans 1 .. 100 m) with the maximum not below the minimum, a gain of
  /// 0 .. 10 s (knob: 0 .. 3 s), an offset within 100 m (the track table's widest side) and a
  /// steering limit of 1e-3 .. 1.5 rad (the tests' 1 rad is "unlimited").
  void check(RangeCheck& rc, const std::string& prefix = {}) const {
    const auto n = [&](const char* f) { return prefix + f; };
    rc(n("wheelbase").c_str(), wheelbase, 0.1, 10.0, "m")(n("lookahead_min").c_str(), lookahead_min, 0.1, 1000.0, "m")(
        n("lookahead_gain").c_str(), lookahead_gain, 0.0, 10.0, "s")(
        n("lookahead_max").c_str(), lookahead_max, 0.1, 1000.0, "m")(
        n("lateral_offset").c_str(), lateral_offset, -100.0, 100.0, "m")(n("delta_max").c_str(), delta_max, 1e-3, 1.5, "rad");
    // std::clamp(x, min, max) needs min <= max.
    if (!(lookahead_min <= lookahead_max))
      rc.fail(n("lookahead_min") + " = " + std::to_string(lookahead_min) + " m is above " + n("lookahead_max") + " = " +
              std::to_string(lookahead_max) + " m");
  }
  /// Throws std::invalid_argument naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    rc.throw_if_any("PurePursuitSettings");
  }
};

struct PurePursuitResult {
  double delta = 0.0;      ///< road-wheel angle command [rad]
  double lookahead = 0.0;  ///< L_fw used [m]
  double alpha = 0.0;      ///< angle from the heading to the target point [rad]
  double s_target = 0.0;   ///< arc length of the target point [m]
};

class PurePursuit {
 public:
  explicit PurePursuit(const PurePursuitSettings& s = {}) : s_(s) { s_.validate(); }
  [[nodiscard]] const PurePursuitSettings& settings() const { return s_; }

  /// p_rear: rear-axle position in the map frame; psi: heading [rad]; v: speed [m/s]; s_rear:
  /// the rear axle's arc length on the path (from the caller's projection, warm-started).
  template <FollowablePath Path>
  [[nodiscard]] PurePursuitResult step(const Path& path, const Eigen::Vector2d& p_rear, double psi,
                                       double v, double s_rear) const {
    PurePursuitResult r;
    r.lookahead = std::clamp(s_.lookahead_min + s_.lookahead_gain * std::max(v, 0.0), s_.lookahead_min,
                             s_.lookahead_max);
    // Walk along the path until the chord from the rear axle reaches L_fw: the geometric
    // definition, robust on curved segments where s + L_fw would overshoot.
    double s_t = s_rear + r.lookahead;
    for (int i = 0; i < 3; ++i) {
      const Eigen::Vector2d q = target(path, s_t);
      const double chord = (q - p_rear).norm();
      if (chord <= 1e-6) break;
      s_t += r.lookahead - chord;
    }
    const Eigen::Vector2d q = target(path, s_t);
    const Eigen::Vector2d d = q - p_rear;
    const double ld = std::max(d.norm(), 1e-3);
    r.alpha = wrap_angle(std::atan2(d.y(), d.x()) - psi);
    r.delta = std::clamp(std::atan(2.0 * s_.wheelbase * std::sin(r.alpha) / ld), -s_.delta_max, s_.delta_max);
    r.s_target = s_t;
    return r;
  }

 private:
  template <typename Path>
  Eigen::Vector2d target(const Path& path, double s) const {
    if (s_.lateral_offset == 0.0) return path.position(s);
    return path.to_cartesian(s, s_.lateral_offset);
  }
  PurePursuitSettings s_;
};

}  // namespace ars::control
