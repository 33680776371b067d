#pragma once
/// @file pure_pursuit.hpp
/// Pure Pursuit steering with a speed-adaptive look-ahead (paper, ARS1: delta = atan(2 L sin(alpha)
/// / L_fw)); the look-ahead grows with speed as in Coulter 1992's tuning guidance.
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <optional>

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
};

struct PurePursuitResult {
  double delta = 0.0;      ///< road-wheel angle command [rad]
  double lookahead = 0.0;  ///< L_fw used [m]
  double alpha = 0.0;      ///< angle from the heading to the target point [rad]
  double s_target = 0.0;   ///< arc length of the target point [m]
};

class PurePursuit {
 public:
  explicit PurePursuit(const PurePursuitSettings& s = {}) : s_(s) {}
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
