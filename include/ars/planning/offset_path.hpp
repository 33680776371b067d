#pragma once
/// @file offset_path.hpp
/// The local plan as a path the controllers follow: a base line (the track's centreline or a
/// raceline, as track::Track) shifted sideways by an offset d(s) along its normal. The Frenet
/// planner (frenet.hpp) writes d(s) from its chosen trajectory every cycle; pure pursuit, the
/// LMPC and the path segmenter read positions, curvature and the projection from it as from any
/// other line (control::FollowablePath), parameterised by the base's arc length, so the base's
/// speed profile still indexes it.
///
/// Between knots d(s) is the cubic Hermite spline through the knots' offsets and slopes
/// dd/ds = d_dot / s_dot, so the path is C1 and its curvature bounded (the planner's quintics
/// are C2; the knots are its 0.1 s samples). Before the first knot and after the last the
/// offset is held. Fixed capacity, no allocation.
#include <algorithm>
#include <array>
#include <cmath>
#include <optional>

#include <Eigen/Core>

#include "ars/core/error.hpp"
#include "ars/core/scalar.hpp"
#include "ars/planning/frenet.hpp"
#include "ars/track/track.hpp"

namespace ars::planning {

template <class Base>
class OffsetPath {
 public:
  static constexpr int kMaxKnots = FrenetSettings::kMaxSteps;

  explicit OffsetPath(const Base& base, double d = 0.0) : base_(base) { set_constant(d); }

  /// A constant offset d [m] all the way round.
  void set_constant(double d) {
    if (!std::isfinite(d)) throw InputError("OffsetPath: non-finite offset");
    n_ = 1;
    s_[0] = 0.0;
    d_[0] = d;
    m_[0] = 0.0;
  }
  /// The offsets of a planned trajectory: its (s, d, dd/ds) where s increases; a standing car's
  /// samples (s_dot ~ 0) add nothing new and are skipped.
  void set(const FrenetTrajectory& tr) {
    if (tr.n < 1) throw InputError("OffsetPath::set: an empty trajectory");
    int n = 0;
    for (int i = 0; i < tr.n && n < kMaxKnots; ++i) {
      const FrenetPoint& p = tr.points[std::size_t(i)];
      if (!std::isfinite(p.s) || !std::isfinite(p.d)) throw InputError("OffsetPath::set: non-finite sample");
      if (n > 0 && p.s <= s_[std::size_t(n - 1)] + 1e-3) continue;
      s_[std::size_t(n)] = p.s;
      d_[std::size_t(n)] = p.d;
      m_[std::size_t(n)] = p.s_dot > 0.1 ? p.d_dot / p.s_dot : 0.0;
      ++n;
    }
    n_ = std::max(n, 1);
  }

  /// d(s) [m] at the base's arc length s (any lap: taken next to the first knot).
  [[nodiscard]] double offset(double s) const {
    if (n_ == 1) return d_[0];
    const double L = base_.length();
    double ds = std::fmod(s - s_[0], L);
    if (ds > 0.5 * L) ds -= L;
    if (ds < -0.5 * L) ds += L;
    const double u = s_[0] + ds;
    if (u <= s_[0]) return d_[0];
    if (u >= s_[std::size_t(n_ - 1)]) return d_[std::size_t(n_ - 1)];
    const auto it = std::upper_bound(s_.begin(), s_.begin() + n_, u);
    const auto i = std::size_t(it - s_.begin()) - 1;
    const double h = s_[i + 1] - s_[i], t = (u - s_[i]) / h, t2 = t * t, t3 = t2 * t;
    return (2 * t3 - 3 * t2 + 1) * d_[i] + (t3 - 2 * t2 + t) * h * m_[i] + (-2 * t3 + 3 * t2) * d_[i + 1] +
           (t3 - t2) * h * m_[i + 1];
  }

  [[nodiscard]] const Base& base() const { return base_; }
  [[nodiscard]] double length() const { return base_.length(); }
  [[nodiscard]] Eigen::Vector2d position(double s) const { return base_.to_cartesian(s, offset(s)); }
  /// d is taken along the base's normal: the same as the path's to first order in its slope.
  [[nodiscard]] Eigen::Vector2d to_cartesian(double s, double d) const { return base_.to_cartesian(s, offset(s) + d); }
  [[nodiscard]] double heading(double s) const {
    const Eigen::Vector2d t = position(s + kH) - position(s - kH);
    return std::atan2(t.y(), t.x());
  }
  /// [1/m] of the shifted curve, by central differences over kH (a 2 m stencil smooths the
  /// Hermite spline's curvature steps at the knots).
  [[nodiscard]] double curvature(double s) const {
    const Eigen::Vector2d a = position(s - kH), b = position(s), c = position(s + kH);
    const Eigen::Vector2d d1 = (c - a) / (2 * kH), d2 = (c - 2 * b + a) / (kH * kH);
    const double n = d1.norm();
    return (d1.x() * d2.y() - d1.y() * d2.x()) / std::max(n * n * n, 1e-9);
  }
  [[nodiscard]] double bank(double s) const { return base_.bank(s); }
  [[nodiscard]] double width_left(double s) const { return base_.width_left(s) - offset(s); }
  [[nodiscard]] double width_right(double s) const { return base_.width_right(s) + offset(s); }
  /// The foot point on the base, its offset from this path and the heading error to it.
  [[nodiscard]] track::FrenetPose project(const Eigen::Vector2d& q, double psi = 0.0,
                                          std::optional<double> s_hint = std::nullopt) const {
    const track::FrenetPose f = base_.project(q, psi, s_hint);
    return {f.s, f.d - offset(f.s), wrap_angle(psi - heading(f.s))};
  }

 private:
  static constexpr double kH = 2.0;  ///< [m]
  const Base& base_;
  std::array<double, kMaxKnots> s_{}, d_{}, m_{};
  int n_ = 1;
};

}  // namespace ars::planning
