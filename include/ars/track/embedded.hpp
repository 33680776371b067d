#pragma once
/// @file embedded.hpp
/// Tracks generated in code from public dimensions, so that tests, examples and the simulator
/// run without data files, and the builder they use: a closed loop of straights, circular arcs
/// and spirals (clothoids: curvature linear in s), closed exactly by solving for free straights.
#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <cstddef>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "ars/core/error.hpp"
#include "ars/core/scalar.hpp"
#include "ars/track/csv.hpp"
#include "ars/track/spline.hpp"
#include "ars/track/track.hpp"

namespace ars::track {

/// Cross-section of the road on a straight or an arc; a spiral blends its neighbours' smoothly.
struct RoadSection {
  double half_width;  ///< [m] centreline to each edge
  double bank = 0.0;  ///< [rad] ISO 8855: negative = right edge higher
};

/// One piece of a loop built from curvature.
struct Piece {
  enum class Kind { kStraight, kArc, kSpiral };
  Kind kind = Kind::kStraight;
  double length = 0.0;  ///< [m] straights and spirals
  double radius = 0.0;  ///< [m] arcs; positive turns left
  /// [rad] arcs: heading change of the corner, counting half of each adjacent spiral's turn
  /// (the arc itself is shortened by that much), so a loop's corner angles sum to 2 pi
  /// whatever the spiral lengths. Magnitude only; the direction comes from radius.
  double angle = 0.0;
  RoadSection section{0.0};  ///< straights and arcs
  bool free = false;         ///< straight whose length is solved for to close the loop
};

[[nodiscard]] inline Piece straight(double length, RoadSection section, bool free = false) {
  return {Piece::Kind::kStraight, length, 0.0, 0.0, section, free};
}
[[nodiscard]] inline Piece arc(double radius, double angle, RoadSection section) {
  return {Piece::Kind::kArc, 0.0, radius, std::abs(angle), section, false};
}
/// Curvature linear from the previous piece's to the next one's (neither may be a spiral).
[[nodiscard]] inline Piece spiral(double length) {
  return {Piece::Kind::kSpiral, length, 0.0, 0.0, RoadSection{0.0}, false};
}

struct LoopOptions {
  double target_length = 0.0;  ///< [m] when > 0 the closed geometry is scaled to this length
  double station_step = 2.0;   ///< [m] longest spacing of the generated stations
  double start_heading = 0.0;  ///< [rad] map-frame heading at s = 0 (the origin)
};

namespace detail {

/// A resolved piece: curvature k0 -> k1 linearly over length, sections blended a -> b.
struct LoopSegment {
  double length, k0, k1;
  RoadSection a, b;
  bool free;
};

inline double heading_change(const LoopSegment& seg) {
  return 0.5 * (seg.k0 + seg.k1) * seg.length;
}

inline std::vector<LoopSegment> resolve(const std::vector<Piece>& pieces) {
  const std::size_t n = pieces.size();
  if (n < 2) throw InputError("track layout: needs at least two pieces");
  const auto curv = [&](std::size_t i) {
    return pieces[i].kind == Piece::Kind::kArc ? 1.0 / pieces[i].radius : 0.0;
  };
  const auto spiral_len = [&](std::size_t i) {
    return pieces[i].kind == Piece::Kind::kSpiral ? pieces[i].length : 0.0;
  };
  std::vector<LoopSegment> segs;
  for (std::size_t i = 0; i < n; ++i) {
    const Piece& p = pieces[i];
    const std::size_t prev = (i + n - 1) % n;
    const std::size_t next = (i + 1) % n;
    const std::string at = "track layout: piece " + std::to_string(i) + ": ";
    switch (p.kind) {
      case Piece::Kind::kStraight:
        if (!(p.length >= 0.0) && !p.free) throw InputError(at + "negative straight length");
        segs.push_back({p.length, 0.0, 0.0, p.section, p.section, p.free});
        break;
      case Piece::Kind::kArc: {
        if (!(std::abs(p.radius) > 0.0) || !std::isfinite(p.radius))
          throw InputError(at + "arc radius must be finite and non-zero");
        const double k = 1.0 / p.radius;
        const double own = p.angle - std::abs(k) * 0.5 * (spiral_len(prev) + spiral_len(next));
        if (!(own > 0.0)) throw InputError(at + "adjacent spirals turn more than the corner");
        segs.push_back({own / std::abs(k), k, k, p.section, p.section, false});
        break;
      }
      case Piece::Kind::kSpiral:
        if (pieces[prev].kind == Piece::Kind::kSpiral || pieces[next].kind == Piece::Kind::kSpiral)
          throw InputError(at + "two spirals in a row");
        if (!(p.length > 0.0)) throw InputError(at + "spiral length must be positive");
        segs.push_back(
            {p.length, curv(prev), curv(next), pieces[prev].section, pieces[next].section, false});
        break;
    }
  }
  return segs;
}

/// Walks the segments from the origin. Emits a point every <= step (segment ends included) when
/// `out` is given; returns the end point. Positions come from a 5-point Gauss-Legendre rule on
/// each sub-step, exact to rounding for the quadratic heading of a spiral over a few metres.
inline Eigen::Vector2d walk(const std::vector<LoopSegment>& segs, double heading, double step,
                            std::vector<Station>* out) {
  Eigen::Vector2d p = Eigen::Vector2d::Zero();
  for (const LoopSegment& seg : segs) {
    if (seg.length <= 0.0) continue;
    const auto parts = static_cast<std::size_t>(std::ceil(seg.length / step));
    const double h = seg.length / static_cast<double>(parts);
    const double dk = (seg.k1 - seg.k0) / seg.length;
    const auto psi = [&](double u) { return heading + u * (seg.k0 + 0.5 * dk * u); };
    for (std::size_t j = 0; j < parts; ++j) {
      const double u0 = h * static_cast<double>(j);
      if (out) {
        // smoothstep: C1 ramps of width and bank across a spiral
        const double w = u0 / seg.length;
        const double blend = w * w * (3.0 - 2.0 * w);
        const double half = seg.a.half_width + blend * (seg.b.half_width - seg.a.half_width);
        out->push_back({p.x(), p.y(), half, half, seg.a.bank + blend * (seg.b.bank - seg.a.bank)});
      }
      Eigen::Vector2d dp = Eigen::Vector2d::Zero();
      for (std::size_t k = 0; k < kGaussX.size(); ++k) {
        const double a = psi(u0 + 0.5 * h * (1.0 + kGaussX[k]));
        dp += kGaussW[k] * Eigen::Vector2d(std::cos(a), std::sin(a));
      }
      p += 0.5 * h * dp;
    }
    heading = psi(seg.length);
  }
  return p;
}

/// Sets the free straights so that the loop ends where it starts. Their headings do not depend
/// on their lengths, so the end point is linear in them: one free straight takes the gap's
/// component along it (the layout must close across it by symmetry), two solve a 2x2 system.
inline void close_loop(std::vector<LoopSegment>& segs, double heading0, double step) {
  std::vector<std::size_t> free;
  std::vector<Eigen::Vector2d> dirs;
  double heading = heading0;
  for (std::size_t i = 0; i < segs.size(); ++i) {
    if (segs[i].free) {
      free.push_back(i);
      dirs.emplace_back(std::cos(heading), std::sin(heading));
    }
    heading += heading_change(segs[i]);
  }
  if (free.size() > 2) throw InputError("track layout: at most two free straights");
  const Eigen::Vector2d gap = walk(segs, heading0, step, nullptr);
  if (free.size() == 1) {
    segs[free[0]].length -= gap.dot(dirs[0]);
  } else if (free.size() == 2) {
    // Cramer's rule for a dirs[0] + b dirs[1] = -gap
    const auto cross = [](const Eigen::Vector2d& u, const Eigen::Vector2d& v) {
      return u.x() * v.y() - u.y() * v.x();
    };
    const double det = cross(dirs[0], dirs[1]);
    if (std::abs(det) < 1e-6) throw InputError("track layout: the two free straights are parallel");
    segs[free[0]].length += cross(-gap, dirs[1]) / det;
    segs[free[1]].length += cross(dirs[0], -gap) / det;
  }
  for (std::size_t i : free)
    if (!(segs[i].length >= 0.0))
      throw InputError("track layout: closing needs a negative straight (piece " +
                       std::to_string(i) + ": " + std::to_string(segs[i].length) + " m)");
}

}  // namespace detail

/// Stations of a closed loop of pieces, starting at the origin. Throws ars::InputError when the
/// corners do not add up to one full turn or the loop cannot be closed.
[[nodiscard]] inline std::vector<Station> build_loop(const std::vector<Piece>& pieces,
                                                     const LoopOptions& options = {}) {
  if (!(options.station_step > 0.0)) throw InputError("track layout: station_step must be > 0");
  std::vector<detail::LoopSegment> segs = detail::resolve(pieces);
  double turn = 0.0;
  for (const auto& seg : segs) turn += detail::heading_change(seg);
  if (std::abs(std::abs(turn) - 2.0 * kPi) > 1e-9)
    throw InputError("track layout: corners turn " + std::to_string(turn) +
                     " rad in all, not one full turn (2 pi)");
  detail::close_loop(segs, options.start_heading, options.station_step);
  std::vector<Station> stations;
  const Eigen::Vector2d gap =
      detail::walk(segs, options.start_heading, options.station_step, &stations);
  double length = 0.0;
  for (const auto& seg : segs) length += seg.length;
  if (gap.norm() > 1e-6 * length)
    throw InputError("track layout: loop does not close (gap " + std::to_string(gap.norm()) +
                     " m); give free straights");
  if (options.target_length > 0.0) {
    const double scale = options.target_length / length;
    for (Station& st : stations) {
      st.x *= scale;
      st.y *= scale;
    }
  }
  return stations;
}

namespace detail {
inline constexpr double kMile = 1609.344;  ///< [m] international mile
inline constexpr double kFoot = 0.3048;    ///< [m]
inline constexpr double kDeg = kPi / 180.0;
}  // namespace detail

/// Indianapolis Motor Speedway oval, counter-clockwise, s = 0 mid front straight heading east.
/// Public figures (Wikipedia "Indianapolis Motor Speedway", track layout): 2.5 mi; front and back
/// straights 5/8 mi; short chutes 1/8 mi; four 90 degree turns of 1/4 mi, banked 9 deg 12 min; 50
/// ft wide on the straights, 60 ft in the turns. The quarter-mile turns are read as circular arcs
/// (radius 256.1 m); 60 m entry and exit spirals are taken out of the straights so that the total
/// stays 2.5 mi and the mid-turn radius stays the public one. Width and banking ramp across the
/// spirals.
[[nodiscard]] inline Track ims() {
  using detail::kMile;
  constexpr double kSpiral = 60.0;  // [m] ~1 s at racing speed, keeps d(kappa)/ds modest
  const double radius = 0.25 * kMile / (0.5 * kPi);
  const RoadSection straight_section{0.5 * 50.0 * detail::kFoot, 0.0};
  const RoadSection turn_section{0.5 * 60.0 * detail::kFoot, -(9.0 + 12.0 / 60.0) * detail::kDeg};
  const double front = 0.625 * kMile - kSpiral;
  const double chute = 0.125 * kMile - kSpiral;
  std::vector<Piece> pieces{straight(0.5 * front, straight_section)};
  for (int corner = 0; corner < 4; ++corner) {
    pieces.push_back(spiral(kSpiral));
    pieces.push_back(arc(radius, 0.5 * kPi, turn_section));
    pieces.push_back(spiral(kSpiral));
    pieces.push_back(
        straight(corner == 3 ? 0.5 * front : (corner % 2 == 0 ? chute : front), straight_section));
  }
  return Track(build_loop(pieces), "ims");
}

/// Las Vegas Motor Speedway oval: a 1.5 mi D, counter-clockwise, s = 0 mid front stretch.
/// Public figures (Wikipedia "Las Vegas Motor Speedway"): 1.5 mi; turns banked 20 degrees,
/// straights 9 degrees (TUM's ltpl file has 9 on the front stretch but 6 on the back; the
/// published figure is kept). Layout proportions (curved front stretch of ~640 m radius turning
/// ~67 degrees, ~232 m turn radius, spirals of 150 m into and 200 m out of the turns) follow
/// TUM's ltpl LVMS reference line (sim_vehicle_dynamics, LGPL-3.0); the back straight closes the
/// loop, then the whole is scaled to 1.5 mi (by 1.036). Width 55 ft (16.8 m); the ltpl file's
/// track limits are 14-15 m apart.
[[nodiscard]] inline Track lvms() {
  const double half = 0.5 * 55.0 * detail::kFoot;
  const RoadSection straights{half, -9.0 * detail::kDeg};
  const RoadSection turns{half, -20.0 * detail::kDeg};
  const double front_angle = 67.0 * detail::kDeg;
  const double turn_angle = 0.5 * (2.0 * kPi - front_angle);
  // clang-format off: from the start/finish line round to it
  const std::vector<Piece> pieces{
      arc(640.0, 0.5 * front_angle, straights),  // front stretch, second half
      spiral(150.0),
      arc(232.0, turn_angle, turns),
      spiral(200.0),                     // turns 1-2
      straight(300.0, straights, true),  // back straight, solved
      spiral(200.0),
      arc(232.0, turn_angle, turns),
      spiral(150.0),                              // turns 3-4
      arc(640.0, 0.5 * front_angle, straights)};  // front stretch, first half
  // clang-format on
  return Track(build_loop(pieces, {.target_length = 1.5 * detail::kMile}), "lvms");
}

/// A ~4 km road course in the spirit of the Las Vegas road course (not a survey of it): a long
/// main straight, a fast esse of sweepers, a chicane, a 15 m hairpin doubling back beside the
/// approach, a sequence of 90 degree corners; 13 m wide, flat, counter-clockwise. The main
/// straight and the straight after the hairpin are solved to close the loop.
[[nodiscard]] inline Track road() {
  const RoadSection flat{6.5, 0.0};
  const auto deg = [](double a) { return a * detail::kDeg; };
  // clang-format off: one corner (spiral, arc, spiral) and the straight after it per line
  const std::vector<Piece> pieces{
      straight(900.0, flat, true),  // main straight, solved
      spiral(40.0), arc(70.0, deg(90), flat), spiral(40.0), straight(120.0, flat),
      // fast sweepers: right, long left, right
      spiral(30.0), arc(-250.0, deg(40), flat), spiral(40.0), arc(220.0, deg(70), flat),
      spiral(30.0), arc(-350.0, deg(30), flat), spiral(30.0), straight(50.0, flat), spiral(30.0),
      arc(80.0, deg(90), flat), spiral(30.0), straight(250.0, flat),
      // chicane: left-right
      spiral(12.0), arc(40.0, deg(35), flat), spiral(16.0), arc(-40.0, deg(35), flat), spiral(12.0),
      straight(150.0, flat),
      // hairpin, then back beside the approach 30 m away
      spiral(15.0), arc(15.0, deg(180), flat), spiral(15.0), straight(200.0, flat), spiral(25.0),
      arc(-50.0, deg(90), flat), spiral(25.0), straight(150.0, flat, true),  // solved
      spiral(25.0), arc(-60.0, deg(90), flat), spiral(25.0), straight(300.0, flat), spiral(40.0),
      arc(160.0, deg(90), flat), spiral(40.0), straight(100.0, flat), spiral(30.0),
      arc(70.0, deg(90), flat), spiral(30.0)};
  // clang-format on
  return Track(build_loop(pieces), "road");
}

/// Names accepted by embedded().
[[nodiscard]] inline std::vector<std::string> embedded_names() { return {"ims", "lvms", "road"}; }

namespace detail {
inline std::string lower(std::string_view s) {
  std::string out(s);
  std::transform(out.begin(), out.end(), out.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return out;
}
inline std::string embedded_list() {
  std::string out;
  for (const std::string& n : embedded_names()) out += (out.empty() ? "" : ", ") + n;
  return out;
}
}  // namespace detail

/// A generated track by name (case-insensitive). Throws ars::InputError listing the valid names.
[[nodiscard]] inline Track embedded(std::string_view name) {
  const std::string key = detail::lower(name);
  if (key == "ims") return ims();
  if (key == "lvms") return lvms();
  if (key == "road") return road();
  throw InputError("unknown embedded track '" + std::string(name) +
                   "' (valid: " + detail::embedded_list() + ")");
}

/// An embedded track by name, else a track file (either CSV format) at that path.
[[nodiscard]] inline Track load(const std::string& name_or_path) {
  const auto names = embedded_names();
  if (std::find(names.begin(), names.end(), detail::lower(name_or_path)) != names.end())
    return embedded(name_or_path);
  if (!std::filesystem::exists(name_or_path))
    throw InputError("'" + name_or_path + "' is neither an embedded track (" +
                     detail::embedded_list() + ") nor an existing file");
  return load_track_csv(name_or_path);
}

}  // namespace ars::track
