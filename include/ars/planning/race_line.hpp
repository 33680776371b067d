#pragma once
/// @file race_line.hpp
/// The line a car races on, as a path the controllers follow: the minimum-curvature raceline
/// (min_curvature.hpp), a trajectory file written by ars-raceline, or one of the oval's parallel
/// racelines. Each is returned as a track::Track whose centreline is the line and whose widths are
/// the distances from the line to the real track's edges, so it has the projection, curvature and
/// bank that PurePursuit, the LMPC and the path segmenter (control/path_segment.hpp) need, and a
/// cross-track error measured on it is the error against the line, not the centreline.
///
/// Parallel racelines (paper, ARS2: the IAC ovals are raced on fixed lines, an inside and an
/// outside one, between which the behaviour planner switches): lines at a set lateral offset from
/// the centreline, each with a speed profile of its own.
#include <charconv>
#include <cmath>
#include <fstream>
#include <optional>
#include <string>
#include <string_view>
#include <system_error>
#include <vector>

#include <Eigen/Core>

#include "ars/core/bounded_io.hpp"
#include "ars/core/error.hpp"
#include "ars/core/range_check.hpp"
#include "ars/planning/min_curvature.hpp"
#include "ars/planning/speed_profile.hpp"
#include "ars/track/track.hpp"

namespace ars::planning {

/// A closed line through `points` (at most a few metres apart, no duplicated closing point) as a
/// Track on `trk`: widths from each point to trk's edges, banks from `bank` (one per point).
/// Throws InputError when a point lies off the track or the sizes disagree.
[[nodiscard]] inline track::Track line_on_track(const track::Track& trk, const std::vector<Eigen::Vector2d>& points,
                                                const std::vector<double>& bank, const std::string& name) {
  if (points.size() < 4 || bank.size() != points.size())
    throw InputError("line '" + name + "': needs >= 4 points and one bank per point, got " +
                     std::to_string(points.size()) + " and " + std::to_string(bank.size()));
  std::vector<track::Station> st(points.size());
  std::optional<double> hint;
  for (std::size_t i = 0; i < points.size(); ++i) {
    const Eigen::Vector2d& q = points[i];
    if (!q.allFinite() || !std::isfinite(bank[i]))
      throw InputError("line '" + name + "': non-finite point or bank at sample " + std::to_string(i));
    const track::FrenetPose f = trk.project(q, 0.0, hint);
    hint = f.s;
    const double wl = trk.width_left(f.s) - f.d, wr = trk.width_right(f.s) + f.d;
    if (!(wl > 0 && wr > 0))
      throw InputError("line '" + name + "': sample " + std::to_string(i) + " lies " + std::to_string(f.d) +
                       " m off the centreline at s = " + std::to_string(f.s) + " m, outside the track");
    st[i] = {q.x(), q.y(), wr, wl, bank[i]};
  }
  return track::Track(std::move(st), name);
}

/// The minimum-curvature raceline's output samples as a line on trk.
[[nodiscard]] inline track::Track raceline_track(const track::Track& trk, const Raceline& rl) {
  if (rl.status == MinCurvatureStatus::QpFailed)
    throw InputError("raceline on '" + trk.name() + "': the optimisation failed; no line to follow");
  std::vector<Eigen::Vector2d> pts(rl.x.size());
  for (std::size_t i = 0; i < pts.size(); ++i) pts[i] = {rl.x[i], rl.y[i]};
  return line_on_track(trk, pts, rl.bank, trk.name() + " raceline");
}

/// Lateral offsets of the parallel racelines from the centreline [m], each toward its own side.
struct ParallelLineSettings {
  double inside_offset = 3.0;   ///< toward the inside of the turns [m], >= 0
  double outside_offset = 3.0;  ///< toward the outside [m], >= 0
  double step = 2.0;            ///< [m] sample spacing along the centreline (0.5 .. 10)
  double edge_margin = 1.5;     ///< [m] the line's clearance to either edge, at least (>= 0)

  /// The range table, into rc: step as above; the offsets and the margin had to be >= 0 and
  /// finite, and up to 100 m is assumed (the track table's widest side).
  void check(RangeCheck& rc) const {
    rc("inside_offset", inside_offset, 0.0, 100.0, "m")("outside_offset", outside_offset, 0.0, 100.0, "m")(
        "step", step, 0.5, 10.0, "m")("edge_margin", edge_margin, 0.0, 100.0, "m");
  }
  /// Throws InputError naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    if (!rc.ok()) throw InputError("ParallelLineSettings: " + rc.errors());
  }
};

/// +1 when the track turns left on the whole (counter-clockwise), -1 otherwise: the inside is to
/// the left of a counter-clockwise loop.
[[nodiscard]] inline double turning_sign(const track::Track& trk) {
  double sum = 0.0;
  const int n = std::max(16, static_cast<int>(trk.length() / 5.0));
  for (int i = 0; i < n; ++i) sum += trk.curvature(trk.length() * i / n);
  return sum >= 0 ? 1.0 : -1.0;
}

/// The centreline shifted by `offset` [m] (positive to the left), as a line on trk. Throws
/// InputError where the line would pass closer than s.edge_margin to an edge.
[[nodiscard]] inline track::Track offset_line(const track::Track& trk, double offset, const ParallelLineSettings& s,
                                              const std::string& name) {
  if (!std::isfinite(offset)) throw InputError("line '" + name + "': offset must be finite");
  s.validate();
  const auto n = static_cast<std::size_t>(std::max(16.0, std::round(trk.length() / s.step)));
  std::vector<Eigen::Vector2d> pts(n);
  std::vector<double> bank(n);
  for (std::size_t i = 0; i < n; ++i) {
    const double si = trk.length() * static_cast<double>(i) / static_cast<double>(n);
    if (offset + s.edge_margin > trk.width_left(si) || -offset + s.edge_margin > trk.width_right(si))
      throw InputError("line '" + name + "': an offset of " + std::to_string(offset) + " m leaves less than " +
                       std::to_string(s.edge_margin) + " m to the edge at s = " + std::to_string(si) + " m");
    pts[i] = trk.to_cartesian(si, offset);
    bank[i] = trk.bank(si);
  }
  return line_on_track(trk, pts, bank, name);
}

/// The inside (inside = true) or outside parallel raceline of trk.
[[nodiscard]] inline track::Track parallel_line(const track::Track& trk, bool inside, const ParallelLineSettings& s = {}) {
  s.validate();
  const double side = turning_sign(trk) * (inside ? 1.0 : -1.0);
  return offset_line(trk, side * (inside ? s.inside_offset : s.outside_offset), s,
                     trk.name() + (inside ? " inside line" : " outside line"));
}

/// A trajectory file as ars-raceline writes it: '#' comment lines, then per line
/// "s_m; x_m; y_m; psi_rad; kappa_radpm; vx_mps; ax_mps2" at equal arc-length steps.
struct Trajectory {
  std::vector<double> s, x, y, psi, kappa, vx, ax;
};

/// A trajectory file: a regular file of at most 256 MiB (max_rows lines of seven numbers), lines
/// of at most 4096 characters.
inline constexpr FileLimits kTrajectoryFileLimits{256ull << 20, 4096};

struct TrajectoryReadSettings {
  std::size_t max_rows = 1'000'000;  ///< samples at most (a 1000 km loop at 1 m)
  double spacing_tolerance = 0.05;   ///< [-] allowed relative deviation of a step from the mean

  /// The range table, into rc. Nothing was checked before; assumed: 4 .. 1e7 rows (a file
  /// needs 4 samples; 1e7 is a 10000 km loop at 1 m, past what a 256 MiB file holds) and a
  /// tolerance of 0 .. 1 (a step may then differ from the mean by all of it).
  void check(RangeCheck& rc) const {
    rc("max_rows", static_cast<double>(max_rows), 4.0, 1e7)("spacing_tolerance", spacing_tolerance, 0.0, 1.0);
  }
  /// Throws InputError naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    if (!rc.ok()) throw InputError("TrajectoryReadSettings: " + rc.errors());
  }
};

/// Reads a trajectory file; throws ParseError naming the file and the line for anything that is
/// not seven finite numbers, a speed < 0, a non-increasing or unevenly spaced s, or too many rows.
[[nodiscard]] inline Trajectory read_trajectory(const std::string& path, const TrajectoryReadSettings& rs = {}) {
  rs.validate();
  std::ifstream in = open_bounded(path, "trajectory file", kTrajectoryFileLimits);
  BoundedLines lines(in, kTrajectoryFileLimits.max_line_length);
  Trajectory t;
  std::string line;
  std::size_t lineno = 0;
  const auto fail = [&](const std::string& what) {
    throw ParseError(path, static_cast<int>(lineno), what);
  };
  while (lines.next(line)) {
    ++lineno;
    if (lines.too_long()) fail("line longer than 4096 characters");
    const auto first = line.find_first_not_of(" \t");
    if (first == std::string::npos || line[first] == '#') continue;
    if (t.s.size() >= rs.max_rows) fail("more than " + std::to_string(rs.max_rows) + " samples");
    double v[7];
    std::string_view rest(line);
    for (int k = 0; k < 7; ++k) {
      const auto sep = rest.find(';');
      if ((sep == std::string_view::npos) != (k == 6))
        fail(k == 6 ? "more than 7 fields" : "expected 7 fields separated by ';', got " + std::to_string(k + 1));
      std::string_view f = rest.substr(0, sep);
      while (!f.empty() && (f.front() == ' ' || f.front() == '\t')) f.remove_prefix(1);
      while (!f.empty() && (f.back() == ' ' || f.back() == '\t')) f.remove_suffix(1);
      const auto r = std::from_chars(f.data(), f.data() + f.size(), v[k]);
      if (r.ec != std::errc() || r.ptr != f.data() + f.size() || !std::isfinite(v[k]))
        fail("field " + std::to_string(k + 1) + " ('" + std::string(f) + "') is not a finite number");
      if (sep != std::string_view::npos) rest.remove_prefix(sep + 1);
    }
    if (v[5] < 0) fail("negative speed " + std::to_string(v[5]) + " m/s");
    if (!t.s.empty() && !(v[0] > t.s.back())) fail("s must increase");
    for (auto [vec, x] : {std::pair{&t.s, v[0]}, {&t.x, v[1]}, {&t.y, v[2]}, {&t.psi, v[3]}, {&t.kappa, v[4]},
                          {&t.vx, v[5]}, {&t.ax, v[6]}})
      vec->push_back(x);
  }
  if (t.s.size() < 4) throw ParseError(path, static_cast<int>(lineno), "needs at least 4 samples, got " + std::to_string(t.s.size()));
  const double mean = (t.s.back() - t.s.front()) / static_cast<double>(t.s.size() - 1);
  for (std::size_t i = 1; i < t.s.size(); ++i)
    if (std::abs(t.s[i] - t.s[i - 1] - mean) > rs.spacing_tolerance * mean)
      throw ParseError(path, static_cast<int>(lineno), "samples " + std::to_string(i - 1) + " and " + std::to_string(i) +
                       " are not at the file's equal arc-length step (" + std::to_string(mean) + " m)");
  return t;
}

/// A trajectory's line on trk (banks from trk), and its speed profile as the file gives it.
struct RaceLine {
  track::Track path;
  SpeedProfile profile;
};

[[nodiscard]] inline RaceLine trajectory_line(const track::Track& trk, const Trajectory& t, const std::string& name) {
  std::vector<Eigen::Vector2d> pts(t.x.size());
  std::vector<double> bank(t.x.size());
  for (std::size_t i = 0; i < pts.size(); ++i) {
    pts[i] = {t.x[i], t.y[i]};
    bank[i] = trk.bank(trk.project(pts[i]).s);
  }
  track::Track path = line_on_track(trk, pts, bank, name);
  SpeedProfile p;
  const std::size_t n = t.s.size();
  const double ds = path.length() / static_cast<double>(n);
  p.s.resize(n);
  p.kappa = t.kappa;
  p.v = t.vx;
  p.ax = t.ax;
  for (std::size_t i = 0; i < n; ++i) {
    p.s[i] = ds * static_cast<double>(i);
    p.lap_time += 2.0 * ds / std::max(p.v[i] + p.v[(i + 1) % n], 1e-6);
  }
  return {std::move(path), std::move(p)};
}

}  // namespace ars::planning
