#pragma once
/// @file crossings.hpp
/// Where closed polylines cross themselves or each other: the check Track runs on its
/// centreline and boundaries when it is built. A uniform grid keeps it near-linear in the number
/// of segments (a 100 km track is 3e5 of them); the brute-force O(n^2) pair loop is its test.
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <utility>
#include <vector>

namespace ars::track {

/// One proper crossing of segment `seg_a` of polyline `poly_a` with segment `seg_b` of polyline
/// `poly_b` (segment i joins point i to point i + 1, the last one back to point 0).
struct PolylineCrossing {
  std::size_t poly_a, seg_a, poly_b, seg_b;
  Eigen::Vector2d p;  ///< the crossing point [m]
};

namespace detail {

inline double orient2(const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& c) {
  return (b.x() - a.x()) * (c.y() - a.y()) - (b.y() - a.y()) * (c.x() - a.x());
}

/// Proper crossing of segments ab and cd: each one's ends strictly on opposite sides of the
/// other. Touching and collinear overlap do not count; on survey data in doubles they do not
/// happen, and a real crossing always has a proper crossing beside it.
inline bool segments_properly_cross(const Eigen::Vector2d& a, const Eigen::Vector2d& b,
                                    const Eigen::Vector2d& c, const Eigen::Vector2d& d,
                                    Eigen::Vector2d* p = nullptr) {
  const double o1 = orient2(a, b, c), o2 = orient2(a, b, d);
  const double o3 = orient2(c, d, a), o4 = orient2(c, d, b);
  if (!((o1 > 0.0 && o2 < 0.0) || (o1 < 0.0 && o2 > 0.0))) return false;
  if (!((o3 > 0.0 && o4 < 0.0) || (o3 < 0.0 && o4 > 0.0))) return false;
  if (p != nullptr) *p = a + (o3 / (o3 - o4)) * (b - a);
  return true;
}

/// A uniform grid over segments: each cell lists every segment whose bounding box overlaps it (a
/// superset of those that touch it; the tests on top are exact), stored compressed:
/// start[c] .. start[c + 1] index ids. Track's point-in-track test and the crossing search
/// below both stand on it.
struct SegmentGrid {
  Eigen::Vector2d lo = Eigen::Vector2d::Zero();    ///< [m] the grid's corner
  Eigen::Vector2d cell = Eigen::Vector2d::Ones();  ///< [m] a cell's size
  std::size_t nx = 0, ny = 0;
  std::vector<std::uint32_t> start, ids;

  /// The cell index of coordinate v along one axis, clamped into the grid.
  [[nodiscard]] static std::size_t clamp_ix(double v, double l, double size, std::size_t n) {
    const double f = std::floor((v - l) / size);
    if (f <= 0.0) return 0;
    return std::min(n - 1, static_cast<std::size_t>(f));
  }
  [[nodiscard]] std::size_t cell_index(const Eigen::Vector2d& p) const {
    return clamp_ix(p.y(), lo.y(), cell.y(), ny) * nx + clamp_ix(p.x(), lo.x(), cell.x(), nx);
  }
  /// f(c) for each cell c the bounding box of segment ab overlaps.
  template <class F>
  void for_cells(const Eigen::Vector2d& a, const Eigen::Vector2d& b, F&& f) const {
    const Eigen::Vector2d mn = a.cwiseMin(b), mx = a.cwiseMax(b);
    const std::size_t x0 = clamp_ix(mn.x(), lo.x(), cell.x(), nx), x1 = clamp_ix(mx.x(), lo.x(), cell.x(), nx);
    const std::size_t y0 = clamp_ix(mn.y(), lo.y(), cell.y(), ny), y1 = clamp_ix(mx.y(), lo.y(), cell.y(), ny);
    for (std::size_t iy = y0; iy <= y1; ++iy)
      for (std::size_t ix = x0; ix <= x1; ++ix) f(iy * nx + ix);
  }
  /// Bins segments 0 .. n-1 (lo, cell, nx and ny set first); ends(i) returns segment i's two
  /// end points as a std::pair.
  template <class Ends>
  void bin(std::size_t n, Ends&& ends) {
    start.assign(nx * ny + 1, 0);
    for (std::size_t i = 0; i < n; ++i) {
      const auto [a, b] = ends(i);
      for_cells(a, b, [&](std::size_t c) { ++start[c + 1]; });
    }
    for (std::size_t c = 0; c < nx * ny; ++c) start[c + 1] += start[c];
    ids.resize(start.back());
    std::vector<std::uint32_t> fill(start.begin(), start.end() - 1);
    for (std::size_t i = 0; i < n; ++i) {
      const auto [a, b] = ends(i);
      for_cells(a, b, [&](std::size_t c) { ids[fill[c]++] = static_cast<std::uint32_t>(i); });
    }
  }
};

/// Segments of the same polyline that share a point are neighbours, never a crossing.
inline bool adjacent(std::size_t i, std::size_t j, std::size_t n) {
  const std::size_t d = i > j ? i - j : j - i;
  return d <= 1 || d == n - 1;
}

}  // namespace detail

/// Every proper crossing among the closed polylines, up to `max_hits` of them (the search stops
/// there, so a badly broken input costs no more than a clean one). A polyline needs at least 3
/// points to have segments; shorter ones are skipped. Each crossing is reported once.
[[nodiscard]] inline std::vector<PolylineCrossing> polyline_crossings(
    const std::vector<const std::vector<Eigen::Vector2d>*>& polylines, std::size_t max_hits = 64) {
  struct Seg {
    Eigen::Vector2d a, b;
    std::uint32_t poly, index;
  };
  std::vector<Seg> segs;
  std::size_t total = 0;
  for (const auto* pl : polylines) total += pl->size() >= 3 ? pl->size() : 0;
  segs.reserve(total);
  Eigen::Vector2d lo = Eigen::Vector2d::Constant(std::numeric_limits<double>::infinity()), hi = -lo;
  for (std::size_t k = 0; k < polylines.size(); ++k) {
    const auto& pl = *polylines[k];
    if (pl.size() < 3) continue;
    for (std::size_t i = 0; i < pl.size(); ++i) {
      segs.push_back({pl[i], pl[(i + 1) % pl.size()], static_cast<std::uint32_t>(k), static_cast<std::uint32_t>(i)});
      lo = lo.cwiseMin(pl[i]);
      hi = hi.cwiseMax(pl[i]);
    }
  }
  std::vector<PolylineCrossing> hits;
  if (segs.empty()) return hits;
  // About one segment per cell on average; at most 1024 x 1024 cells (a 4 MiB index).
  const Eigen::Vector2d extent = (hi - lo).cwiseMax(1e-6);
  const double cell = std::max(std::sqrt(extent.x() * extent.y() / static_cast<double>(segs.size())),
                               std::max(extent.x(), extent.y()) / 1024.0);
  detail::SegmentGrid g;
  g.lo = lo;
  g.cell = Eigen::Vector2d::Constant(cell);
  g.nx = std::min<std::size_t>(static_cast<std::size_t>(extent.x() / cell) + 1, 1024);
  g.ny = std::min<std::size_t>(static_cast<std::size_t>(extent.y() / cell) + 1, 1024);
  g.bin(segs.size(), [&](std::size_t i) { return std::pair{segs[i].a, segs[i].b}; });

  for (std::size_t c = 0; c < g.nx * g.ny && hits.size() < max_hits; ++c) {
    for (std::uint32_t u = g.start[c]; u < g.start[c + 1] && hits.size() < max_hits; ++u) {
      for (std::uint32_t v = u + 1; v < g.start[c + 1] && hits.size() < max_hits; ++v) {
        const Seg& s = segs[g.ids[u]];
        const Seg& t = segs[g.ids[v]];
        if (s.poly == t.poly && detail::adjacent(s.index, t.index, polylines[s.poly]->size())) continue;
        Eigen::Vector2d p;
        if (!detail::segments_properly_cross(s.a, s.b, t.a, t.b, &p)) continue;
        // Both segments are listed in every cell the crossing's neighbourhood overlaps: the
        // crossing counts in the cell that holds its point.
        if (g.cell_index(p) != c) continue;
        const bool s_first = s.poly < t.poly || (s.poly == t.poly && s.index < t.index);
        const Seg& f = s_first ? s : t;
        const Seg& h = s_first ? t : s;
        hits.push_back({f.poly, f.index, h.poly, h.index, p});
      }
    }
  }
  return hits;
}

}  // namespace ars::track
