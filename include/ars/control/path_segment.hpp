#pragma once
/// @file path_segment.hpp
/// The online path segment: the stretch of the raceline just ahead of the car, in the vehicle
/// frame (x forward, y left), resampled at a fixed arc-length step. This is what ARS1's online
/// planner hands its controllers every cycle (paper, ARS1: "the nearest segment of the global
/// raceline, transformed into the vehicle frame"), so the controllers never need the map frame.
///
/// Fixed capacity (template N): no allocation per cycle. The foot point of the car on the path
/// is found with a hinted projection, so a step costs O(N) plus one local search.
#include <array>
#include <cmath>
#include <optional>

#include <Eigen/Core>

#include "ars/control/pure_pursuit.hpp"
#include "ars/core/error.hpp"
#include "ars/core/range_check.hpp"
#include "ars/core/scalar.hpp"

namespace ars::control {

struct PathSegmentSettings {
  double step = 2.0;          ///< [m] arc-length spacing of the samples
  double behind = 0.0;        ///< [m] how far behind the foot point the segment starts

  /// The range table, into rc. Only step > 0 and behind >= 0 (finite) were checked; the upper
  /// bounds are assumed: a 100 m spacing and 1 km behind are beyond any segment a controller
  /// reads, and step at least 1 mm keeps the samples apart at double precision on a 100 km loop.
  void check(RangeCheck& rc) const { rc("step", step, 1e-3, 100.0, "m")("behind", behind, 0.0, 1000.0, "m"); }
  /// Throws InputError naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    if (!rc.ok()) throw InputError("PathSegmentSettings: " + rc.errors());
  }
};

template <int N>
struct PathSegment {
  static_assert(N >= 2, "a segment needs at least two points");
  std::array<double, N> s{};          ///< [m] path arc length of each sample (wrapped into [0, L))
  std::array<Eigen::Vector2d, N> p_vehicle{};  ///< [m] sample positions in the vehicle frame
  std::array<double, N> heading_vehicle{};      ///< [rad] path heading relative to the car's
  double s_foot = 0.0;                ///< [m] arc length of the car's foot point
  double cross_track = 0.0;           ///< [m] car's offset from the path, positive left of it
  double heading_error = 0.0;         ///< [rad] car heading minus path heading at the foot point
};

class PathSegmenter {
 public:
  explicit PathSegmenter(PathSegmentSettings s = {}) : s_(s) { s.validate(); }

  /// The segment for a car at p_map with yaw psi [rad] (map frame, ENU). s_hint: the previous
  /// foot point (kept internally after the first call when not given).
  template <int N, FollowablePath Path>
  void update(const Path& path, const Eigen::Vector2d& p_map, double psi, PathSegment<N>& out,
              std::optional<double> s_hint = std::nullopt) {
    if (!p_map.allFinite() || !std::isfinite(psi)) throw InputError("PathSegmenter: non-finite pose");
    if (!s_hint && have_hint_) s_hint = hint_;
    const auto f = path.project(p_map, psi, s_hint);
    hint_ = f.s;
    have_hint_ = true;
    out.s_foot = f.s;
    out.cross_track = f.d;
    out.heading_error = f.heading_error;
    const double c = std::cos(psi), sn = std::sin(psi), L = path.length();
    for (int i = 0; i < N; ++i) {
      double si = std::fmod(f.s - s_.behind + s_.step * i, L);
      if (si < 0) si += L;
      const Eigen::Vector2d q = path.position(si) - p_map;
      const auto k = static_cast<std::size_t>(i);
      out.s[k] = si;
      // R(psi)^T q: the map-frame offset seen from the car.
      out.p_vehicle[k] = {c * q.x() + sn * q.y(), -sn * q.x() + c * q.y()};
      // Central difference over +-kHalf: the heading error is kappa' kHalf^2 / 6, nothing at 0.25 m.
      const double sp = std::fmod(si + kHalf, L), sm = std::fmod(si - kHalf + L, L);
      const Eigen::Vector2d t = path.position(sp) - path.position(sm);
      out.heading_vehicle[k] = wrap_angle(std::atan2(t.y(), t.x()) - psi);
    }
  }

 private:
  static constexpr double kHalf = 0.25;  ///< [m]
  PathSegmentSettings s_;
  double hint_ = 0.0;
  bool have_hint_ = false;
};

}  // namespace ars::control
