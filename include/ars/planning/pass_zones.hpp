#pragma once
/// @file pass_zones.hpp
/// Where two cars do not fit side by side, for the behaviour planner's attack rule: a pass
/// begun before a corner the passing line cannot take at the racing line's pace ends alongside
/// in it, and there one of the two cars runs out of grip or of road. The paper's ARS2 plans its
/// overtakes "with respect to the racing rules" and names no such rule; this is ars's, from the
/// head-to-head sweep's failures (docs/planning.md): on the road course every car that left the
/// track while passing was on the passing line, or changing onto it, in a corner where that line
/// is the inside one.
///
/// A station is in a zone where the passing line's own speed profile (its curvature, the same
/// g-g-v diagram) is below `slow_share` of the racing line's there, or where the passing line
/// turns tighter than the steering reaches (`kappa_max`). room_ahead(s) is the distance from s to
/// the next zone's first station (0 inside a zone, +inf where the lap has none).
///
/// Apart from those, lane_change_ok(s) is false where the racing line's profile already asks the
/// tyres for more than `lane_change_use` of their side grip (its v^2 kappa less the bank's share,
/// against the diagram's lateral limit under the profile's braking there): a lane change adds
/// its own lateral acceleration and a yaw transient the point-mass diagram does not see, and in
/// the sweep every lane change begun in a road-course corner at the limit spun the car.
#include <cmath>
#include <cstddef>
#include <limits>
#include <string>
#include <vector>

#include "ars/core/error.hpp"
#include "ars/core/range_check.hpp"
#include "ars/planning/speed_profile.hpp"

namespace ars::planning {

struct PassZoneSettings {
  /// A station is a zone where the passing line's speed is below this share of the racing
  /// line's, 0.5..1. The road course's first left-hander (63 m radius) is 3.6 % slower on the
  /// inside lane 4.5 m in; LVMS's banked turns 1-2 %.
  double slow_share = 0.97;
  /// ... or where the passing line's |curvature| exceeds this [1/m], 0.001..10 (the steering's
  /// reach; +inf: no such limit).
  double kappa_max = std::numeric_limits<double>::infinity();
  /// No lane change where the racing line uses more than this share of the side grip, 0.1..1
  /// (1: anywhere). LVMS's banked turns at the head-to-head runs' 240 km/h cap use about 0.6.
  double lane_change_use = 0.8;

  void validate() const {
    RangeCheck rc;
    rc("slow_share", slow_share, 0.5, 1.0);
    rc("lane_change_use", lane_change_use, 0.1, 1.0);
    if (!(kappa_max == std::numeric_limits<double>::infinity())) rc("kappa_max", kappa_max, 0.001, 10.0, "[1/m]");
    rc.throw_if_any("PassZoneSettings");
  }
};

class PassZones {
 public:
  PassZones() = default;
  /// racing, passing: the two lines' profiles on the same stations of the loop `line` (anything
  /// with length() and bank(s)), from line_speed_profile with the same step on lines that share
  /// their arc length, as an OffsetPath shares its base's; `limits`: the racing profile's.
  template <typename Line>
  PassZones(const Line& line, const SpeedProfile& racing, const SpeedProfile& passing, const VelocityProfileSettings& limits,
            const PassZoneSettings& s = {}) {
    s.validate();
    const double length = line.length();
    const std::size_t n = racing.s.size();
    if (n < 3 || passing.s.size() != n || racing.v.size() != n || passing.v.size() != n || passing.kappa.size() != n ||
        racing.kappa.size() != n || racing.ax.size() != n)
      throw InputError("PassZones: the two profiles need the same >= 3 stations (racing " + std::to_string(n) +
                       ", passing " + std::to_string(passing.s.size()) + ")");
    if (!(length > 0.0) || !std::isfinite(length)) throw InputError("PassZones: the loop's length must be finite and > 0");
    length_ = length;
    ds_ = length / static_cast<double>(n);
    zone_.assign(n, 0);
    busy_.assign(n, 0);
    for (std::size_t i = 0; i < n; ++i) {
      if (!std::isfinite(racing.v[i]) || !std::isfinite(passing.v[i]) || !std::isfinite(passing.kappa[i]) ||
          !std::isfinite(racing.kappa[i]) || !std::isfinite(racing.ax[i]))
        throw InputError("PassZones: non-finite profile at station " + std::to_string(i));
      zone_[i] = passing.v[i] < s.slow_share * racing.v[i] || std::abs(passing.kappa[i]) > s.kappa_max;
      const RoadPoint q(racing.kappa[i], line.bank(ds_ * static_cast<double>(i)));
      const double v = racing.v[i];
      busy_[i] = q.ay_tyre(v) > s.lane_change_use * q.ay_lim(limits, v, std::max(0.0, -racing.ax[i]));
    }
    // Distance to the next zone station, backwards twice round the loop so it carries across
    // the start line.
    room_.assign(n, std::numeric_limits<double>::infinity());
    double next = std::numeric_limits<double>::infinity();
    for (int lap = 0; lap < 2; ++lap)
      for (std::size_t k = n; k-- > 0;) {
        next = zone_[k] ? 0.0 : next + ds_;
        room_[k] = next;
      }
    for (std::size_t i = 0; i < n; ++i) zones_ += zone_[i] && !zone_[(i + n - 1) % n];
    if (zones_ == 0 && zone_[0]) zones_ = 1;  // the whole loop
  }

  /// [m] from s to the next zone (0 inside one, +inf if the loop has none).
  [[nodiscard]] double room_ahead(double s) const {
    if (room_.empty()) return std::numeric_limits<double>::infinity();
    double q = std::fmod(s, length_);
    if (q < 0.0) q += length_;
    const auto i = static_cast<std::size_t>(q / ds_) % room_.size();
    if (zone_[i]) return 0.0;
    // room_[i] is from station i; s lies (q - s_i) past it, short of station i + 1.
    return std::max(0.0, room_[i] - (q - ds_ * static_cast<double>(i)));
  }
  [[nodiscard]] bool in_zone(double s) const { return !room_.empty() && room_ahead(s) == 0.0; }
  /// Whether a lane change may begin at s: the racing line there leaves enough side grip.
  [[nodiscard]] bool lane_change_ok(double s) const {
    if (busy_.empty()) return true;
    double q = std::fmod(s, length_);
    if (q < 0.0) q += length_;
    return !busy_[static_cast<std::size_t>(q / ds_) % busy_.size()];
  }
  /// [m] the stretches without lane changes, in total.
  [[nodiscard]] double busy_length() const {
    double l = 0.0;
    for (const char b : busy_) l += b ? ds_ : 0.0;
    return l;
  }
  /// How many separate zones the loop has.
  [[nodiscard]] int zones() const { return zones_; }
  /// [m] the zones' total length.
  [[nodiscard]] double zone_length() const {
    double l = 0.0;
    for (const char z : zone_) l += z ? ds_ : 0.0;
    return l;
  }

 private:
  std::vector<char> zone_, busy_;
  std::vector<double> room_;
  double length_ = 1.0, ds_ = 1.0;
  int zones_ = 0;
};

}  // namespace ars::planning
