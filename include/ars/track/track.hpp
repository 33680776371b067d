#pragma once
/// @file track.hpp
/// A closed racetrack: arc-length centreline spline, widths and banking along it, Frenet
/// projection, boundary polygons and a fast on-track test.
#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "ars/core/error.hpp"
#include "ars/core/scalar.hpp"
#include "ars/track/crossings.hpp"
#include "ars/track/spline.hpp"

namespace ars::track {

/// One centreline sample as the track files give it.
struct Station {
  double x;           ///< [m] map frame (ENU) east
  double y;           ///< [m] map frame (ENU) north
  double w_right;     ///< [m] centreline to the right edge, > 0
  double w_left;      ///< [m] centreline to the left edge, > 0
  double bank = 0.0;  ///< [rad] road roll about the driving direction, ISO 8855 (left edge up > 0)
};

/// What a track's geometry may do that the checks would otherwise refuse.
struct TrackOptions {
  /// Grade-separated crossings (bridges, tunnels: Suzuka has one) the centreline may have, in
  /// 0 .. kMaxCrossings. Boundary crossings next to an allowed one are part of it. Track files
  /// declare theirs with a comment line `# crossings: N`.
  std::size_t crossings = 0;
  static constexpr std::size_t kMaxCrossings = 8;
};

/// A map-frame pose in the track's Frenet frame.
struct FrenetPose {
  double s;              ///< [m] arc length of the foot point on the centreline, in [0, length)
  double d;              ///< [m] signed offset from the centreline, positive to the left
  double heading_error;  ///< [rad] wrap_angle(psi - heading(s))
};

namespace detail {

/// Twice the signed area of a closed polygon (positive counter-clockwise).
inline double twice_signed_area(const std::vector<Eigen::Vector2d>& poly) {
  double a = 0.0;
  for (std::size_t i = 0, j = poly.size() - 1; i < poly.size(); j = i++)
    a += poly[j].x() * poly[i].y() - poly[i].x() * poly[j].y();
  return a;
}

/// Crossing-number point-in-polygon for several closed polygons at once, accelerated by a uniform
/// grid. Each cell stores the edges that touch it and, for a reference point inside it, the
/// crossing parity of every polygon. A query flips those parities for each cell edge that the
/// segment from the query to the reference point crosses; only edges in the cell can cross it
/// because the cell is convex. Cost: the few edges of one cell.
class CrossingGrid {
 public:
  static constexpr std::size_t kMaxPolygons = 32;  ///< one parity bit each

  CrossingGrid() = default;

  explicit CrossingGrid(const std::vector<const std::vector<Eigen::Vector2d>*>& polygons) {
    std::size_t n_edges = 0;
    lo_ = Eigen::Vector2d::Constant(std::numeric_limits<double>::infinity());
    hi_ = -lo_;
    if (polygons.size() > kMaxPolygons)
      throw std::invalid_argument("CrossingGrid: too many polygons");
    for (std::size_t k = 0; k < polygons.size(); ++k) {
      const auto& poly = *polygons[k];
      for (std::size_t i = 0, j = poly.size() - 1; i < poly.size(); j = i++) {
        edges_.push_back({poly[j], poly[i], static_cast<std::uint8_t>(k)});
        lo_ = lo_.cwiseMin(poly[i]);
        hi_ = hi_.cwiseMax(poly[i]);
      }
      n_edges += poly.size();
    }
    if (n_edges == 0) return;
    // About two cells per edge keeps a cell's list short on any track shape.
    const Eigen::Vector2d extent = (hi_ - lo_).cwiseMax(1e-6);
    const double cell = std::sqrt(extent.x() * extent.y() / (2.0 * static_cast<double>(n_edges)));
    g_.lo = lo_;
    g_.nx = std::clamp<std::size_t>(static_cast<std::size_t>(extent.x() / cell) + 1, 1, 2048);
    g_.ny = std::clamp<std::size_t>(static_cast<std::size_t>(extent.y() / cell) + 1, 1, 2048);
    g_.cell = extent.cwiseQuotient(Eigen::Vector2d(static_cast<double>(g_.nx), static_cast<double>(g_.ny)));
    g_.bin(edges_.size(), [&](std::size_t i) { return std::pair{edges_[i].a, edges_[i].b}; });
    place_reference_points();
  }

  /// Crossing parity of each polygon at p: bit k set when p is inside polygon k.
  [[nodiscard]] std::uint32_t inside_bits(const Eigen::Vector2d& p) const {
    if (edges_.empty() || p.x() < lo_.x() || p.y() < lo_.y() || p.x() > hi_.x() || p.y() > hi_.y())
      return 0;
    const std::size_t c = g_.cell_index(p);
    std::uint32_t bits = ref_bits_[c];
    const Eigen::Vector2d& r = ref_[c];
    for (std::uint32_t e = g_.start[c]; e < g_.start[c + 1]; ++e) {
      const Edge& edge = edges_[g_.ids[e]];
      if (segments_cross(p, r, edge.a, edge.b)) bits ^= (1u << edge.polygon);
    }
    return bits;
  }

 private:
  struct Edge {
    Eigen::Vector2d a, b;
    std::uint8_t polygon;
  };

  /// Half-open test (a zero orientation counts as negative) so that a shared vertex on pr is
  /// counted for exactly one of its two edges, as in the crossing-number rule.
  static bool segments_cross(const Eigen::Vector2d& p, const Eigen::Vector2d& r,
                             const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
    return ((orient2(a, b, p) > 0.0) != (orient2(a, b, r) > 0.0)) &&
           ((orient2(p, r, a) > 0.0) != (orient2(p, r, b) > 0.0));
  }

  /// One reference point per cell with its crossing parity. The points of a row share one
  /// horizontal line; each edge adds its crossing of the few row lines it spans, so a row's
  /// sorted crossings give every point's parity as the count of crossings to its right, as in
  /// the brute-force rule. A point must not lie (numerically) on a cell edge, or the two parity
  /// computations could disagree there, so a few positions inside the cell are tried in turn.
  void place_reference_points() {
    static constexpr std::array<double, 4> kTries{0.5, 0.31, 0.71, 0.13};
    const auto row_y = [&](std::size_t iy) {
      return lo_.y() + (static_cast<double>(iy) + 0.5) * g_.cell.y();
    };
    std::vector<std::vector<std::pair<double, std::uint32_t>>> rows(g_.ny);
    for (const Edge& e : edges_) {
      // rows whose line may cross the edge, widened by one: the test below decides exactly
      const std::size_t y0 =
          SegmentGrid::clamp_ix(std::min(e.a.y(), e.b.y()) - g_.cell.y(), lo_.y(), g_.cell.y(), g_.ny);
      const std::size_t y1 =
          SegmentGrid::clamp_ix(std::max(e.a.y(), e.b.y()) + g_.cell.y(), lo_.y(), g_.cell.y(), g_.ny);
      for (std::size_t iy = y0; iy <= y1; ++iy) {
        const double y = row_y(iy);
        if ((e.a.y() > y) != (e.b.y() > y))
          rows[iy].emplace_back(crossing_x(e, y), 1u << e.polygon);
      }
    }
    ref_.resize(g_.nx * g_.ny);
    ref_bits_.assign(g_.nx * g_.ny, 0);
    std::vector<std::uint32_t> right_of;  // right_of[k]: parity bits of crossings k.. of the row
    for (std::size_t iy = 0; iy < g_.ny; ++iy) {
      auto& xs = rows[iy];
      std::sort(xs.begin(), xs.end());
      right_of.assign(xs.size() + 1, 0);
      for (std::size_t k = xs.size(); k-- > 0;) right_of[k] = right_of[k + 1] ^ xs[k].second;
      for (std::size_t ix = 0; ix < g_.nx; ++ix) {
        const std::size_t c = iy * g_.nx + ix;
        const auto at = [&](double fx, double fy) {
          return Eigen::Vector2d(lo_.x() + (static_cast<double>(ix) + fx) * g_.cell.x(),
                                 lo_.y() + (static_cast<double>(iy) + fy) * g_.cell.y());
        };
        bool on_row = false;
        for (double fx : kTries) {
          ref_[c] = at(fx, 0.5);
          on_row = clear_of_edges(c, ref_[c]);
          if (on_row) break;
        }
        if (on_row) {
          const auto first_right = std::upper_bound(
              xs.begin(), xs.end(), ref_[c].x(),
              [](double x, const std::pair<double, std::uint32_t>& v) { return x < v.first; });
          ref_bits_[c] = right_of[static_cast<std::size_t>(first_right - xs.begin())];
          continue;
        }
        // An edge runs along the row line inside this cell: leave the line (rare).
        for (double f : kTries) {
          ref_[c] = at(f, 1.0 - 0.9 * f);
          if (clear_of_edges(c, ref_[c])) break;
        }
        ref_bits_[c] = brute_force_bits(ref_[c]);
      }
    }
  }

  static double crossing_x(const Edge& e, double y) {
    return e.a.x() + (y - e.a.y()) * (e.b.x() - e.a.x()) / (e.b.y() - e.a.y());
  }

  [[nodiscard]] bool clear_of_edges(std::size_t c, const Eigen::Vector2d& r) const {
    const double tol = 1e-7 * g_.cell.minCoeff();
    for (std::uint32_t e = g_.start[c]; e < g_.start[c + 1]; ++e) {
      const Edge& edge = edges_[g_.ids[e]];
      const Eigen::Vector2d ab = edge.b - edge.a;
      const double t =
          std::clamp((r - edge.a).dot(ab) / std::max(ab.squaredNorm(), 1e-300), 0.0, 1.0);
      if ((edge.a + t * ab - r).norm() < tol) return false;
    }
    return true;
  }

  /// Crossing number along the ray from p towards +x (setup only: O(edges)).
  [[nodiscard]] std::uint32_t brute_force_bits(const Eigen::Vector2d& p) const {
    std::uint32_t bits = 0;
    for (const Edge& e : edges_)
      if ((e.a.y() > p.y()) != (e.b.y() > p.y()) && p.x() < crossing_x(e, p.y()))
        bits ^= (1u << e.polygon);
    return bits;
  }

  std::vector<Edge> edges_;
  Eigen::Vector2d lo_ = Eigen::Vector2d::Zero(), hi_ = Eigen::Vector2d::Zero();  ///< the edges' bounding box
  SegmentGrid g_;  ///< the edges binned
  std::vector<Eigen::Vector2d> ref_;
  std::vector<std::uint32_t> ref_bits_;
};

}  // namespace detail

/// A closed track. Immutable after construction; every query is const and thread-safe.
class Track {
 public:
  /// [m] longest centreline spline segment. fit_arc_length halves it where |dp/ds| would stray
  /// more than kSpeedTolerance from 1: the generated tracks stay at 1 m (error <= 1.3e-5), the
  /// noisy 5 m surveys of e.g. Spa and Berlin need 0.5 m.
  static constexpr double kSplineStep = 1.0;
  static constexpr double kSpeedTolerance = 1e-4;  ///< on | |dp/ds| - 1 |
  static constexpr double kBoundaryStep = 1.0;     ///< [m] boundary polygon spacing along s
  static constexpr double kCoincident = 1e-6;      ///< [m] points closer than this are the same
  /// Bounds that keep every size derived from a track (spline samples at down to 1/8 m, boundary
  /// polygons at 1 m, the containment grid) small: the Nordschleife is 21 km, real surveys space
  /// their stations 1-10 m apart, and the steepest banking raced on is about 36 degrees.
  static constexpr double kMaxLength = 100e3;         ///< [m] centreline polygon length
  static constexpr std::size_t kMaxStations = 1'000'000;
  static constexpr double kMaxStationSpacing = 1000.0;  ///< [m] between consecutive stations
  static constexpr double kMaxWidth = 100.0;            ///< [m] each side of the centreline
  static constexpr double kMaxBank = 0.8;               ///< [rad] |bank|, 46 degrees
  static constexpr double kMaxTurn = 150.0 * kPi / 180.0;  ///< [rad] heading change at one station
  static constexpr double kMaxBackwards = 10.0;  ///< [m] longest stretch a boundary may run backwards

  /// stations form a closed loop (the last joins the first; a duplicated closing point is
  /// dropped). Throws ars::InputError naming the problem.
  explicit Track(std::vector<Station> stations, std::string name = "", TrackOptions options = {})
      : name_(std::move(name)), stations_(std::move(stations)) {
    if (options.crossings > TrackOptions::kMaxCrossings)
      fail("declares " + std::to_string(options.crossings) + " crossings; the limit is " +
           std::to_string(TrackOptions::kMaxCrossings));
    validate();
    std::vector<Eigen::Vector2d> points;
    points.reserve(stations_.size());
    for (const Station& st : stations_) points.emplace_back(st.x, st.y);
    // The checks above leave folds the spline cannot parametrise by arc length (a run of
    // stations that doubles back); its error becomes the track's, naming the file's track.
    ArcLengthSpline fit;
    try {
      fit = fit_arc_length(points, kSplineStep, kSpeedTolerance);
    } catch (const std::invalid_argument& e) {
      fail(std::string("the centreline cannot be fitted by arc length (stations that double back on "
                       "themselves?): ") + e.what());
    }
    spline_ = std::move(fit.spline);
    station_s_ = std::move(fit.point_s);
    station_s_.push_back(spline_.period());
    build_blocks();
    build_boundaries();
    check_crossings(options.crossings);
  }

  [[nodiscard]] const std::string& name() const { return name_; }
  [[nodiscard]] double length() const { return spline_.period(); }         ///< [m]
  [[nodiscard]] double wrap_s(double s) const { return spline_.wrap(s); }  ///< into [0, length)
  /// [m] a difference of arc lengths into [-length/2, length/2): the short way round.
  [[nodiscard]] double wrap_ds(double ds) const {
    return wrap_s(ds + 0.5 * length()) - 0.5 * length();
  }

  [[nodiscard]] Eigen::Vector2d position(double s) const { return spline_.position(s); }
  [[nodiscard]] Eigen::Vector2d tangent(double s) const {  ///< unit
    return spline_.eval(s).dp.normalized();
  }
  [[nodiscard]] Eigen::Vector2d normal(double s) const { return left_of(tangent(s)); }  ///< unit
  [[nodiscard]] double heading(double s) const {  ///< [rad] in (-pi, pi]
    const Eigen::Vector2d dp = spline_.eval(s).dp;
    return std::atan2(dp.y(), dp.x());
  }
  [[nodiscard]] double curvature(double s) const {  ///< [1/m], positive turning left
    const auto e = spline_.eval(s);
    const double speed = e.dp.norm();
    return (e.dp.x() * e.ddp.y() - e.dp.y() * e.ddp.x()) / (speed * speed * speed);
  }
  [[nodiscard]] double width_left(double s) const { return interpolate(s, &Station::w_left); }
  [[nodiscard]] double width_right(double s) const { return interpolate(s, &Station::w_right); }
  [[nodiscard]] double bank(double s) const { return interpolate(s, &Station::bank); }  ///< [rad]

  [[nodiscard]] Eigen::Vector2d to_cartesian(double s, double d) const {
    const auto e = spline_.eval(s);
    return e.p + d * left_of(e.dp.normalized());
  }

  /// Foot point of p_map on the centreline. With s_hint (e.g. the previous s of the same car)
  /// only a window around it is searched, widened while the nearest sample sits on its edge, so
  /// the local branch wins where the track passes close to itself; cost O(1). Without a hint the
  /// whole centreline is scanned and the nearest refined candidate wins.
  [[nodiscard]] FrenetPose project(const Eigen::Vector2d& p_map, double psi = 0.0,
                                   std::optional<double> s_hint = std::nullopt) const {
    const double s = s_hint ? local_foot(p_map, *s_hint) : global_foot(p_map);
    const auto e = spline_.eval(s);
    const Eigen::Vector2d t = e.dp.normalized();
    return {wrap_s(s), (p_map - e.p).dot(left_of(t)), wrap_angle(psi - std::atan2(t.y(), t.x()))};
  }

  /// Boundary polygons (closed, kBoundaryStep apart along s, not repeating the first point).
  [[nodiscard]] const std::vector<Eigen::Vector2d>& left_boundary() const { return left_; }
  [[nodiscard]] const std::vector<Eigen::Vector2d>& right_boundary() const { return right_; }
  /// Whichever of left/right encloses the other (larger area): right on a counter-clockwise track.
  [[nodiscard]] const std::vector<Eigen::Vector2d>& outer_boundary() const {
    return left_is_outer_ ? left_ : right_;
  }
  [[nodiscard]] const std::vector<Eigen::Vector2d>& inner_boundary() const {
    return left_is_outer_ ? right_ : left_;
  }

  /// p_map inside the outer boundary and not inside the inner one (crossing-number rule on the
  /// boundary polygons), in O(1): one grid cell's edges.
  [[nodiscard]] bool contains(const Eigen::Vector2d& p_map) const {
    return grid_.inside_bits(p_map) == 1u;  // bit 0: outer, bit 1: inner
  }

  /// The stations as given (less a duplicated closing point) and their arc lengths [m].
  [[nodiscard]] const std::vector<Station>& stations() const { return stations_; }
  [[nodiscard]] double station_s(std::size_t i) const { return station_s_[i]; }
  /// The arc-length centreline spline itself.
  [[nodiscard]] const PeriodicSpline2d& centreline() const { return spline_; }

 private:
  /// The unit vector 90 degrees counter-clockwise of unit t: the left normal.
  static Eigen::Vector2d left_of(const Eigen::Vector2d& t) { return {-t.y(), t.x()}; }

  [[noreturn]] void fail(const std::string& what) const {
    throw InputError("track '" + name_ + "': " + what);
  }

  void validate() {
    if (stations_.size() >= 2) {
      const Station& a = stations_.front();
      const Station& b = stations_.back();
      if (std::hypot(a.x - b.x, a.y - b.y) <= kCoincident) stations_.pop_back();
    }
    const std::size_t n = stations_.size();
    if (n < 4) fail("needs at least 4 stations, got " + std::to_string(n));
    if (n > kMaxStations)
      fail("has " + std::to_string(n) + " stations; the limit is " + std::to_string(kMaxStations));
    for (std::size_t i = 0; i < n; ++i) {
      const Station& st = stations_[i];
      if (!std::isfinite(st.x) || !std::isfinite(st.y) || !std::isfinite(st.w_right) ||
          !std::isfinite(st.w_left) || !std::isfinite(st.bank))
        fail("station " + std::to_string(i) + ": non-finite value");
    }
    double polygon_length = 0.0;
    for (std::size_t i = 0; i < n; ++i) {
      const Station& st = stations_[i];
      const std::string at = "station " + std::to_string(i) + " (" + std::to_string(st.x) + ", " + std::to_string(st.y) + "): ";
      if (!(st.w_right > 0.0) || !(st.w_left > 0.0)) fail(at + "width must be positive");
      if (!(st.w_right <= kMaxWidth) || !(st.w_left <= kMaxWidth))
        fail(at + "a width over " + std::to_string(kMaxWidth) + " m");
      if (!(std::abs(st.bank) <= kMaxBank))
        fail(at + "bank " + std::to_string(st.bank) + " rad is outside [-" + std::to_string(kMaxBank) + ", " +
             std::to_string(kMaxBank) + "] rad");
      const Station& next = stations_[(i + 1) % n];
      const double gap = std::hypot(next.x - st.x, next.y - st.y);
      if (gap <= kCoincident) fail(at + "coincides with station " + std::to_string((i + 1) % n));
      if (!(gap <= kMaxStationSpacing))
        fail(at + std::to_string(gap) + " m from station " + std::to_string((i + 1) % n) + "; the limit is " +
             std::to_string(kMaxStationSpacing) + " m");
      polygon_length += gap;
      // A centreline that reverses between two stations is a survey error (or a mutated file),
      // never a corner: real surveys turn a few degrees per station. 150 degrees is refused.
      const Station& prev = stations_[(i + n - 1) % n];
      const double ax = st.x - prev.x, ay = st.y - prev.y, bx = next.x - st.x, by = next.y - st.y;
      const double turn = std::atan2(ax * by - ay * bx, ax * bx + ay * by);
      if (std::abs(turn) > kMaxTurn)
        fail(at + "the centreline turns back by " + std::to_string(std::abs(turn) * 180.0 / kPi) +
             " degrees (the limit is 150)");
    }
    if (!(polygon_length <= kMaxLength))
      fail("the centreline is " + std::to_string(polygon_length) + " m long; the limit is " +
           std::to_string(kMaxLength) + " m");
  }

  /// Rule: the centreline may not cross itself (beyond `allowed` declared bridges), and neither
  /// boundary may cross itself, the other or the centreline, nor run backwards (a boundary
  /// offset by more than the corner radius folds over and reverses). All three curves
  /// are sampled on the boundaries' 1 m grid, so a fold down to a metre is seen.
  void check_crossings(std::size_t allowed) const {
    const std::size_t n = left_.size();
    const double step = length() / static_cast<double>(n);
    std::vector<Eigen::Vector2d> centre(n);
    for (std::size_t i = 0; i < n; ++i) centre[i] = position(step * static_cast<double>(i));
    const auto where = [&](std::size_t seg, const Eigen::Vector2d& p) {
      const double s = step * (static_cast<double>(seg) + 0.5);
      const auto it = std::upper_bound(station_s_.begin(), station_s_.end(), s);
      const auto station = static_cast<std::size_t>(std::max<std::ptrdiff_t>(it - station_s_.begin() - 1, 0));
      char buf[160];
      std::snprintf(buf, sizeof buf, "at (%.2f, %.2f), near station %zu (s = %.1f m)", p.x(), p.y(), station, s);
      return std::string(buf);
    };
    const std::vector<PolylineCrossing> hits = polyline_crossings({&centre, &left_, &right_}, 4 * allowed + 64);
    static constexpr const char* kCurve[] = {"the centreline", "the left boundary", "the right boundary"};
    std::vector<Eigen::Vector2d> bridges;
    for (const PolylineCrossing& h : hits) {
      if (h.poly_a != 0 || h.poly_b != 0) continue;
      if (bridges.size() == allowed)
        fail("the centreline crosses itself " + where(h.seg_a, h.p) + " and again at s = " +
             std::to_string(static_cast<long>(step * static_cast<double>(h.seg_b))) + " m" +
             (allowed == 0 ? std::string("; a track with a bridge declares it (# crossings: 1)")
                           : "; " + std::to_string(allowed) + " crossing(s) declared"));
      bridges.push_back(h.p);
    }
    // Near a bridge the boundaries cross each other as the two roads do: within the reach of
    // both roads' full widths, at any crossing angle down to 20 degrees.
    double w_max = 0.0;
    for (const Station& st : stations_) w_max = std::max(w_max, st.w_left + st.w_right);
    const double reach = 3.0 * w_max;
    for (const PolylineCrossing& h : hits) {
      if (h.poly_a == 0 && h.poly_b == 0) continue;
      const bool at_bridge = std::any_of(bridges.begin(), bridges.end(),
                                         [&](const Eigen::Vector2d& b) { return (b - h.p).norm() <= reach; });
      if (at_bridge) continue;
      fail(std::string(kCurve[h.poly_a]) + " crosses " +
           (h.poly_a == h.poly_b ? std::string("itself") : std::string(kCurve[h.poly_b])) + " " + where(h.seg_a, h.p) +
           " (a width larger than the corner's radius, or stations that fold back?)");
    }
    // A boundary offset by more than the corner's radius runs backwards there (its tangent is
    // t (1 - w kappa)). Where a corner does that, its boundary loops and crosses itself, which
    // the test above sees; but a whole loop can invert without a crossing (a 90 m width on an
    // 80 m circle). Survey noise folds a boundary over for a metre or two at a kerb (Austin,
    // Shanghai, Sochi and Spa do): runs backwards longer than kMaxBackwards are refused.
    for (const auto* side : {&left_, &right_}) {
      std::size_t run = 0, first = 0;
      for (std::size_t k = 0; k < 2 * n && k < n + run + 1; ++k) {
        const std::size_t i = k % n, j = (i + 1) % n;
        if (((*side)[j] - (*side)[i]).dot(centre[j] - centre[i]) > 0.0) {
          run = 0;
          continue;
        }
        if (run++ == 0) first = i;
        if (static_cast<double>(run) * step > kMaxBackwards) {
          const double s = step * (static_cast<double>(first) + 0.5);
          char buf[96];
          std::snprintf(buf, sizeof buf, ": its width %.1f m is over the corner's radius %.1f m",
                        side == &left_ ? width_left(s) : width_right(s), 1.0 / std::max(std::abs(curvature(s)), 1e-12));
          fail(std::string(side == &left_ ? kCurve[1] : kCurve[2]) + " runs backwards for over " +
               std::to_string(static_cast<int>(kMaxBackwards)) + " m " + where(first, (*side)[first]) + buf);
        }
      }
    }
  }

  /// Periodic linear interpolation of one station field at s.
  [[nodiscard]] double interpolate(double s, double Station::*field) const {
    const double sw = wrap_s(s);
    const auto it = std::upper_bound(station_s_.begin(), station_s_.end(), sw);
    const auto i = static_cast<std::size_t>(std::max<std::ptrdiff_t>(
        0, std::min<std::ptrdiff_t>(it - station_s_.begin(),
                                    static_cast<std::ptrdiff_t>(stations_.size())) -
               1));
    const double s0 = station_s_[i];
    const double w = (sw - s0) / (station_s_[i + 1] - s0);
    const double v0 = stations_[i].*field;
    const double v1 = stations_[(i + 1) % stations_.size()].*field;
    return v0 + w * (v1 - v0);
  }

  void build_boundaries() {
    const auto n = static_cast<std::size_t>(std::ceil(length() / kBoundaryStep));
    const double step = length() / static_cast<double>(n);
    left_.resize(n);
    right_.resize(n);
    for (std::size_t i = 0; i < n; ++i) {
      const double s = step * static_cast<double>(i);
      left_[i] = to_cartesian(s, width_left(s));
      right_[i] = to_cartesian(s, -width_right(s));
    }
    left_is_outer_ =
        std::abs(detail::twice_signed_area(left_)) > std::abs(detail::twice_signed_area(right_));
    grid_ = detail::CrossingGrid({&outer_boundary(), &inner_boundary()});
  }

  // ---- projection -------------------------------------------------------------------------
  /// Squared distance from p to chord i of the knot polygon, and the foot's spline parameter.
  [[nodiscard]] std::pair<double, double> chord_foot(const Eigen::Vector2d& p,
                                                     std::size_t i) const {
    const std::size_t j = (i + 1) % spline_.size();
    const Eigen::Vector2d a = spline_.point(i);
    const Eigen::Vector2d ab = spline_.point(j) - a;
    const double t = std::clamp((p - a).dot(ab) / ab.squaredNorm(), 0.0, 1.0);
    const double h = spline_.knot(i + 1) - spline_.knot(i);
    return {(a + t * ab - p).squaredNorm(), spline_.knot(i) + t * h};
  }

  /// Refines the foot point near chord i: it lies on chord i's spline segment or a neighbour's.
  [[nodiscard]] double refine_near(const Eigen::Vector2d& p, std::size_t i, double s0) const {
    const std::size_t n = spline_.size();
    const double lo =
        spline_.knot(i) - (spline_.knot((i + n - 1) % n + 1) - spline_.knot((i + n - 1) % n));
    const double hi =
        spline_.knot(i + 1) + (spline_.knot((i + 1) % n + 1) - spline_.knot((i + 1) % n));
    return refine(p, lo, hi, s0);
  }

  /// Stationary point of |p(s) - q|^2 on [lo, hi]: Newton on g(s) = (p - q).p', kept inside a
  /// sign-change bracket (bisection when a step leaves it). When g does not change sign the
  /// minimum is at an end or the distance is not unimodal there (q beyond the radius of
  /// curvature), and a golden-section search on the distance itself takes over.
  [[nodiscard]] double refine(const Eigen::Vector2d& q, double lo, double hi, double s) const {
    const auto g = [&](double t, double* dg) {
      const auto e = spline_.eval(t);
      const Eigen::Vector2d r = e.p - q;
      if (dg) *dg = e.dp.squaredNorm() + r.dot(e.ddp);
      return r.dot(e.dp);
    };
    const double g_lo = g(lo, nullptr);
    const double g_hi = g(hi, nullptr);
    if (!(g_lo < 0.0 && g_hi > 0.0)) return golden(q, lo, hi);
    for (int it = 0; it < 60; ++it) {
      double dg = 0.0;
      const double gs = g(s, &dg);
      if (gs < 0.0) lo = s; else hi = s;
      double next = s - gs / dg;
      if (!(dg > 0.0) || !(next > lo && next < hi)) next = 0.5 * (lo + hi);
      const double step = std::abs(next - s);
      s = next;
      if (step < 1e-10 || hi - lo < 1e-10) break;
    }
    return s;
  }

  [[nodiscard]] double golden(const Eigen::Vector2d& q, double lo, double hi) const {
    constexpr double kInvPhi = 0.6180339887498949;
    const auto f = [&](double t) { return (spline_.position(t) - q).squaredNorm(); };
    double a = hi - kInvPhi * (hi - lo);
    double b = lo + kInvPhi * (hi - lo);
    double fa = f(a), fb = f(b);
    while (hi - lo > 1e-9) {
      if (fa < fb) {  // minimum in [lo, b]: old a becomes the new b
        hi = b;
        b = a;
        fb = fa;
        a = hi - kInvPhi * (hi - lo);
        fa = f(a);
      } else {
        lo = a;
        a = b;
        fa = fb;
        b = lo + kInvPhi * (hi - lo);
        fb = f(b);
      }
    }
    return 0.5 * (lo + hi);
  }

  /// Bounding circles of runs of kBlock chords, for the global search.
  void build_blocks() {
    const std::size_t n = spline_.size();
    blocks_.clear();
    for (std::size_t first = 0; first < n; first += kBlock) {
      const std::size_t last = std::min(n, first + kBlock);  // knots first..last close the run
      Eigen::Vector2d lo = spline_.point(first), hi = lo;
      for (std::size_t i = first; i <= last; ++i) {
        lo = lo.cwiseMin(spline_.point(i % n));
        hi = hi.cwiseMax(spline_.point(i % n));
      }
      Block b{0.5 * (lo + hi), 0.0, first, last};
      for (std::size_t i = first; i <= last; ++i)
        b.radius = std::max(b.radius, (spline_.point(i % n) - b.centre).norm());
      blocks_.push_back(b);
    }
  }

  /// Nearest foot point over the whole loop. Every local minimum of the chord distance within a
  /// margin of the best is refined on the spline: chords cut corners by at most h^2 kappa / 8
  /// (mm here), so the true nearest branch is among them even where two branches are nearly
  /// equidistant. The blocks' circles skip runs of chords that cannot come within the margin, so
  /// this is the brute-force result at a fraction of its cost.
  [[nodiscard]] double global_foot(const Eigen::Vector2d& p) const {
    constexpr double kMargin = 1.0;  // [m]
    double upper = std::numeric_limits<double>::infinity();
    for (const Block& b : blocks_) upper = std::min(upper, (p - b.centre).norm() + b.radius);
    const auto candidate = [&](const Block& b) {
      return (p - b.centre).norm() - b.radius <= upper + kMargin;
    };
    double best = std::numeric_limits<double>::infinity();
    for (const Block& b : blocks_)
      if (candidate(b))
        for (std::size_t i = b.first; i < b.last; ++i)
          best = std::min(best, chord_foot(p, i).first);
    const double limit = (std::sqrt(best) + kMargin) * (std::sqrt(best) + kMargin);
    const std::size_t n = spline_.size();
    double best_s = 0.0;
    double best_d2 = std::numeric_limits<double>::infinity();
    for (const Block& b : blocks_) {
      if (!candidate(b)) continue;
      for (std::size_t i = b.first; i < b.last; ++i) {
        const auto cur = chord_foot(p, i);
        if (cur.first > limit || cur.first > chord_foot(p, (i + n - 1) % n).first ||
            cur.first > chord_foot(p, (i + 1) % n).first)
          continue;
        const double s = refine_near(p, i, cur.second);
        const double r2 = (spline_.position(s) - p).squaredNorm();
        if (r2 < best_d2) {
          best_d2 = r2;
          best_s = s;
        }
      }
    }
    return best_s;
  }

  [[nodiscard]] double local_foot(const Eigen::Vector2d& p, double s_hint) const {
    const std::size_t n = spline_.size();
    const std::size_t centre = spline_.segment(wrap_s(s_hint));
    // +-3 segments (~3 m at kSplineStep) cover a physics step's travel many times over; the
    // window doubles whenever the nearest chord lies on its edge, so a stale hint costs time only.
    constexpr std::size_t kHalfWindow = 3;
    for (std::size_t half = kHalfWindow; 2 * half + 1 < n; half *= 2) {
      std::size_t best_k = 0;
      std::pair<double, double> best{std::numeric_limits<double>::infinity(), 0.0};
      for (std::size_t k = 0; k <= 2 * half; ++k) {
        const auto foot = chord_foot(p, (centre + n - half + k) % n);
        if (foot.first < best.first) {
          best = foot;
          best_k = k;
        }
      }
      if (best_k != 0 && best_k != 2 * half)
        return refine_near(p, (centre + n - half + best_k) % n, best.second);
    }
    return global_foot(p);  // the hint was far off: the window grew past the whole loop
  }

  struct Block {
    Eigen::Vector2d centre;  ///< [m] circle holding chords first..last-1 (knots first..last)
    double radius;           ///< [m]
    std::size_t first, last;
  };
  static constexpr std::size_t kBlock = 16;  ///< chords per block

  std::string name_;
  std::vector<Station> stations_;
  PeriodicSpline2d spline_;
  std::vector<double> station_s_;  ///< [m] per station, plus length() closing the loop
  std::vector<Eigen::Vector2d> left_, right_;
  bool left_is_outer_ = false;
  std::vector<Block> blocks_;
  detail::CrossingGrid grid_;
};

}  // namespace ars::track
