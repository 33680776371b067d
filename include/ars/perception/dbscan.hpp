#pragma once
/// @file dbscan.hpp
/// DBSCAN (Ester, Kriegel, Sander, Xu 1996, "A density-based algorithm for discovering clusters in
/// large spatial databases with noise", KDD) over 4D radar detections (x, y, z, v_r), as ARS2
/// clusters moving radar returns over 3D position and radial velocity.
///
/// Definitions used here (Ester et al., Def. 1-6), on scaled coordinates q_d = p_d * (1 / scale_d)
/// (the reciprocal is formed once: four divisions per point cost ~1 us of a 20 us frame):
///  - N_eps(p) = { q : |p - q| <= eps }, Euclidean, inclusive, p itself included; the squared
///    distance is evaluated as dx*dx + dy*dy + dz*dz + dv*dv in double on the scaled coordinates.
///  - p is a core point iff |N_eps(p)| >= min_points (MinPts, counting p itself).
///  - Clusters are the connected components of core points under "within eps" (density
///    reachability restricted to cores); every non-core point with a core point within eps is a
///    border point and joins exactly one cluster: the one of its nearest core point (ties: the
///    core with the lower input index). The paper lets the first expansion that reaches a border
///    point claim it, which depends on the input order; nearest-core makes the whole partition
///    independent of the input order (up to exact distance ties).
///  - Everything else is noise (label -1).
///
/// Non-finite input: a detection with a NaN/inf coordinate (or one whose scaled value overflows)
/// is labelled noise, counted in DbscanResult::num_invalid, and takes no part in any
/// neighbourhood. A radar frame with one bad return must not abort the pipeline; the count keeps
/// it visible. Bad settings (eps <= 0, min_points < 1, scale <= 0, subnormal or non-finite) throw
/// ars::InputError, naming the field.
///
/// Neighbour search: a dense uniform grid in scaled space over a subset of the 4 dimensions,
/// chosen per call from the data's extent by a small cost model (cells of side >= eps, so the
/// neighbours of a point lie in the 3^k surrounding cells; a side is doubled when the table
/// would exceed max(256, 4 n) cells). Points are binned by a counting sort; every pair of
/// neighbouring cells is visited once (half stencil), each stencil row as one contiguous range,
/// so the expected cost is O(n) for data of bounded density. The pairs found while counting
/// neighbours are kept (up to 4 n) so that linking clusters does not search the grid again.
/// Why not a hash of the 4D cell: 3^4 = 81 probes per occupied cell at a few ns each would
/// already exceed the 30 us budget of an 800-point frame; a radar frame's extent is bounded,
/// so a dense table of O(n) cells fits and needs no probing. Outliers only coarsen the grid
/// (and clamping to the table keeps the search exact), never break it.
///
/// Memory: a Dbscan object keeps every buffer between calls. A call allocates only when it sees
/// more points than any earlier call or reserve(); calls on the same or fewer points do not
/// allocate at all (the buffers are sized for the worst case of n points up front).
#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <concepts>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <span>
#include <string>
#include <type_traits>
#include <vector>

#include "ars/core/error.hpp"

namespace ars::perception {

/// A plain radar detection; any struct works through PointTraits, this one is provided.
struct RadarPoint {
  double x = 0.0;    ///< [m]
  double y = 0.0;    ///< [m]
  double z = 0.0;    ///< [m]
  double v_r = 0.0;  ///< radial velocity [m/s]
};

/// How one element converts to (x, y, z, v_r). Specialise for your element type to get the
/// std::vector / std::span adaptors below for free.
template <class T>
struct PointElement;

template <>
struct PointElement<Eigen::Vector4d> {
  static Eigen::Vector4d get(const Eigen::Vector4d& p) { return p; }
};
template <>
struct PointElement<RadarPoint> {
  static Eigen::Vector4d get(const RadarPoint& p) { return {p.x, p.y, p.z, p.v_r}; }
};
template <>
struct PointElement<std::array<double, 4>> {
  static Eigen::Vector4d get(const std::array<double, 4>& p) { return {p[0], p[1], p[2], p[3]}; }
};

namespace detail {
template <class T>
concept HasPointElement = requires(const T& t) {
  { PointElement<T>::get(t) } -> std::convertible_to<Eigen::Vector4d>;
};
}  // namespace detail

/// The container adaptor (in the manner of nanoflann's dataset adaptor): `size(c)` and
/// `point(c, i) -> Eigen::Vector4d` (x, y, z, v_r). Specialise it for any container; the
/// clustering core only ever sees Eigen::Vector4d.
template <class Container>
struct PointTraits;

template <class T, class A>
  requires detail::HasPointElement<T>
struct PointTraits<std::vector<T, A>> {
  static std::size_t size(const std::vector<T, A>& c) { return c.size(); }
  static Eigen::Vector4d point(const std::vector<T, A>& c, std::size_t i) { return PointElement<T>::get(c[i]); }
};

template <class T, std::size_t E>
  requires detail::HasPointElement<std::remove_cv_t<T>>
struct PointTraits<std::span<T, E>> {
  static std::size_t size(const std::span<T, E>& c) { return c.size(); }
  static Eigen::Vector4d point(const std::span<T, E>& c, std::size_t i) {
    return PointElement<std::remove_cv_t<T>>::get(c[i]);
  }
};

template <class C>
concept PointCloud = requires(const C& c, std::size_t i) {
  { PointTraits<C>::size(c) } -> std::convertible_to<std::size_t>;
  { PointTraits<C>::point(c, i) } -> std::convertible_to<Eigen::Vector4d>;
};

struct DbscanSettings {
  /// Neighbourhood radius on the scaled distance (dimensionless once scaled).
  double eps = 1.0;
  /// Divisors per dimension (x [m], y [m], z [m], v_r [m/s]): q_d = p_d * (1 / scale_d). With scale
  /// (2, 2, 2, 1) and eps = 1, two detections 2 m apart at equal v_r are neighbours, and so are
  /// two at the same place 1 m/s apart.
  Eigen::Vector4d scale = Eigen::Vector4d::Ones();
  /// MinPts: a core point has at least this many points within eps, itself included. 1 makes
  /// every point a core point (single-linkage components at eps).
  int min_points = 3;
  /// ARS2's "a cluster is valid only with >= N_min points" rule: clusters with fewer members are
  /// dissolved, their points labelled -1 and counted in num_dropped. Since every cluster holds a
  /// core point with >= min_points neighbours, setting this to min_points only ever bites when
  /// those neighbours were border points claimed by a nearer core of another cluster (a border
  /// point joins one cluster only); 1 keeps every cluster.
  int min_cluster_size = 1;
};

struct DbscanCluster {
  int size = 0;                         ///< member count (core + border)
  int core_points = 0;                  ///< of which core points
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();  ///< mean (x, y, z) [m], unscaled
  double mean_radial_velocity = 0.0;    ///< mean v_r [m/s]
  Eigen::Vector3d min = Eigen::Vector3d::Zero();  ///< axis-aligned box, lower corner [m]
  Eigen::Vector3d max = Eigen::Vector3d::Zero();  ///< axis-aligned box, upper corner [m]
};

/// One call's output. Cluster ids run 0..k-1 in the order of each cluster's lowest input index.
/// For n input points: sum of cluster sizes + num_noise + num_invalid + num_dropped == n.
struct DbscanResult {
  static constexpr int kNoise = -1;
  std::vector<int> labels;           ///< per input point: cluster id, or -1 (noise/invalid/dropped)
  std::vector<std::uint8_t> core;    ///< per input point: 1 if a core point
  std::vector<DbscanCluster> clusters;
  std::vector<int> member_offsets;   ///< cluster k's members are members[offsets[k], offsets[k+1])
  std::vector<int> members;          ///< input indices grouped by cluster, ascending in each
  int num_noise = 0;                 ///< finite points that are neither core nor border
  int num_invalid = 0;               ///< points with a non-finite coordinate (labelled -1)
  int num_dropped = 0;               ///< points of clusters removed by min_cluster_size

  [[nodiscard]] int num_clusters() const { return static_cast<int>(clusters.size()); }
  [[nodiscard]] std::span<const int> cluster_members(int k) const {
    const auto b = static_cast<std::size_t>(member_offsets[k]);
    const auto e = static_cast<std::size_t>(member_offsets[k + 1]);
    return std::span<const int>(members).subspan(b, e - b);
  }
};

/// Throws ars::InputError naming the first bad field.
inline void validate(const DbscanSettings& s) {
  if (!(std::isfinite(s.eps) && s.eps > 0.0))
    throw InputError("DbscanSettings.eps must be finite and > 0, got " + std::to_string(s.eps));
  if (s.min_points < 1)
    throw InputError("DbscanSettings.min_points must be >= 1, got " + std::to_string(s.min_points));
  if (s.min_cluster_size < 1)
    throw InputError("DbscanSettings.min_cluster_size must be >= 1, got " +
                     std::to_string(s.min_cluster_size));
  for (int d = 0; d < 4; ++d) {
    if (!(std::isfinite(s.scale[d]) && s.scale[d] > 0.0 && std::isfinite(1.0 / s.scale[d])))
      throw InputError("DbscanSettings.scale[" + std::to_string(d) +
                       "] must be finite, > 0 and not subnormal, got " + std::to_string(s.scale[d]));
  }
}

class Dbscan {
 public:
  explicit Dbscan(const DbscanSettings& s = {}) { set_settings(s); }

  void set_settings(const DbscanSettings& s) {
    validate(s);
    s_ = s;
    for (int d = 0; d < 4; ++d) inv_scale_[d] = 1.0 / s.scale[d];
  }
  [[nodiscard]] const DbscanSettings& settings() const { return s_; }

  /// Sizes every buffer for clouds of up to max_points, so that no later call of that size
  /// allocates. run() does this itself for the largest size it has seen. Throws InputError
  /// beyond 2^28 points (int indices with room for the grid).
  void reserve(std::size_t max_points) {
    if (max_points > static_cast<std::size_t>(std::numeric_limits<int>::max() / 8))
      throw InputError("Dbscan: too many points (" + std::to_string(max_points) + ")");
    if (max_points <= reserved_ && reserved_ > 0) return;
    const std::size_t n = max_points;
    for (auto* v : {&vorig_, &vcell_, &sorig_, &scell_, &count_, &parent_, &best_core_, &root_orig_,
                    &cid_of_root_, &res_.labels, &res_.members})
      v->reserve(n);
    raw_.reserve(n);
    vq_.reserve(n);
    sq_.reserve(n);
    best_d2_.reserve(n);
    core_s_.reserve(n);
    res_.core.reserve(n);
    res_.clusters.reserve(n);
    res_.member_offsets.reserve(n + 1);
    cell_start_.reserve(static_cast<std::size_t>(cell_budget(n)) + 1);
    edges_.resize(kEdgesPerPoint * n + 64);  // fixed size; n_edges_ counts the used part
    reserved_ = n;
  }

  /// Clusters one cloud. The reference stays valid until the next call on this object.
  template <PointCloud C>
  const DbscanResult& run(const C& cloud) {
    using Traits = PointTraits<C>;
    const std::size_t n = static_cast<std::size_t>(Traits::size(cloud));
    begin(n);
    for (std::size_t i = 0; i < n; ++i) add(i, Traits::point(cloud, i));
    finish();
    return res_;
  }

  [[nodiscard]] const DbscanResult& result() const { return res_; }

  /// Diagnostic: how many of the 4 dimensions the last call's grid used (0 = one cell, i.e.
  /// all pairs; chosen by the cost model, it never changes the result).
  [[nodiscard]] int grid_dimensions() const { return plan_.k; }

 private:
  using P4 = std::array<double, 4>;

  // The grid chosen for one call: k dimensions dim[0..k), their cell side, unpadded cell
  // counts, strides in the padded table (one empty cell on each side spares bounds checks).
  struct Plan {
    int k = 0;
    std::array<int, 4> dim{};
    std::array<double, 4> inv_side{};
    std::array<std::int64_t, 4> ncell{};
    std::array<std::int64_t, 4> stride{};
    std::int64_t cells = 1;
  };

  static std::int64_t cell_budget(std::size_t m) {
    return std::clamp<std::int64_t>(4 * static_cast<std::int64_t>(m), 256, std::int64_t{1} << 28);
  }

  void begin(std::size_t n) {
    reserve(n);
    n_ = static_cast<int>(n);
    m_ = 0;
    raw_.resize(n);
    vq_.resize(n);
    vorig_.resize(n);
    res_.num_invalid = 0;
    lo_.fill(std::numeric_limits<double>::infinity());
    hi_.fill(-std::numeric_limits<double>::infinity());
  }

  void add(std::size_t i, const Eigen::Vector4d& p) {
    P4& r = raw_[i];
    P4 q;
    double probe = 0.0;  // q - q is 0 for finite q, NaN for NaN/inf: one test for all four
    for (int d = 0; d < 4; ++d) {
      r[d] = p[d];
      q[d] = p[d] * inv_scale_[d];
      probe += q[d] - q[d];
    }
    if (probe != 0.0) {
      ++res_.num_invalid;
      return;
    }
    for (int d = 0; d < 4; ++d) {
      lo_[d] = std::min(lo_[d], q[d]);
      hi_[d] = std::max(hi_[d], q[d]);
    }
    vq_[m_] = q;
    vorig_[m_] = static_cast<int>(i);
    ++m_;
  }

  void finish() {
    const auto m = static_cast<std::size_t>(m_);
    const auto n = static_cast<std::size_t>(n_);
    sq_.resize(m);
    sorig_.resize(m);
    scell_.resize(m);
    vcell_.resize(m);
    count_.resize(m);
    core_s_.resize(m);
    parent_.resize(m);
    best_d2_.resize(m);
    best_core_.resize(m);
    cid_of_root_.resize(m);
    root_orig_.assign(n, -1);
    res_.labels.assign(n, DbscanResult::kNoise);
    res_.core.assign(n, 0);
    res_.clusters.clear();
    res_.members.clear();
    res_.member_offsets.assign(1, 0);
    res_.num_noise = 0;
    res_.num_dropped = 0;
    plan_ = Plan{};
    if (m == 0) return;

    plan_grid();
    bin();
    eps2_ = s_.eps * s_.eps;

    // Phase 1: |N_eps| for every point (each neighbouring pair visited once). The pairs found
    // are kept, up to a fixed capacity, so that phase 2 need not search the grid again.
    std::fill(count_.begin(), count_.end(), 1);
    n_edges_ = 0;
    bool edges_complete = false;
    if (s_.min_points > 1) {
      edges_complete = true;
      const std::size_t cap = edges_.size();
      for_each_pair([](int, int) { return true; }, [&](int i, int j, double d2) {
        ++count_[i];
        ++count_[j];
        if (n_edges_ < cap) edges_[n_edges_++] = Edge{i, j, d2};
        else edges_complete = false;
      });
    }
    for (std::size_t s = 0; s < m; ++s) core_s_[s] = count_[s] >= s_.min_points ? 1 : 0;

    // Phase 2: clusters are connected components of the core graph (Ester et al., Lemma 1-2:
    // a cluster is the set density-reachable from any of its cores); union-find instead of the
    // paper's region-growing queue gives the same components without a seed list.
    for (std::size_t s = 0; s < m; ++s) {
      parent_[s] = static_cast<int>(s);
      best_d2_[s] = std::numeric_limits<double>::infinity();
      best_core_[s] = -1;
    }
    const auto link = [this](int i, int j, double d2) {
      const bool ci = core_s_[i] != 0, cj = core_s_[j] != 0;
      if (ci && cj) {
        unite(i, j);
      } else if (ci) {
        offer_border(j, i, d2);
      } else if (cj) {
        offer_border(i, j, d2);
      }
    };
    if (edges_complete) {
      for (std::size_t e = 0; e < n_edges_; ++e) link(edges_[e].i, edges_[e].j, edges_[e].d2);
    } else {
      for_each_pair(
          [this](int i, int j) {
            const bool ci = core_s_[i] != 0, cj = core_s_[j] != 0;
            if (ci && cj) return find(i) != find(j);
            return ci || cj;
          },
          link);
    }
    label();
  }

  // Picks which dimensions to grid and the cell sides: the cheapest of the 16 subsets under
  // a uniform-density cost model (range scans + distance tests + table clearing).
  void plan_grid() {
    const auto m = static_cast<std::size_t>(m_);
    // The side exceeds eps by a relative 1e-6 so that rounding in (q - lo) * (1 / side) can
    // never put two points within eps more than one cell apart: the error is below 4 ulp of
    // the cell coordinate, which the budget keeps under 2^28 (4 ulp * 2^28 ~ 2.4e-7 cells).
    const double side0 = s_.eps * (1.0 + 1e-6);
    const std::int64_t budget = cell_budget(m);
    P4 ext;
    for (int d = 0; d < 4; ++d) ext[d] = hi_[d] - lo_[d];
    const auto ncells = [&](int d, double side) {
      const double c = std::floor(ext[d] / side) + 1.0;
      return c < 1e15 ? static_cast<std::int64_t>(c) : std::int64_t{1'000'000'000'000'000};
    };
    const double md = static_cast<double>(m);
    double best_cost = std::numeric_limits<double>::infinity();
    // A dimension whose extent overflows (finite points 1e308 apart) cannot be gridded.
    int usable = 0;
    for (int d = 0; d < 4; ++d)
      if (ext[d] <= std::numeric_limits<double>::max()) usable |= 1 << d;
    for (int mask = 0; mask < 16; ++mask) {
      if ((mask & ~usable) != 0) continue;
      Plan p;
      std::array<double, 4> side{};
      for (int d = 0; d < 4; ++d) {
        if ((mask >> d & 1) == 0) continue;
        const int t = p.k++;
        p.dim[t] = d;
        side[t] = side0;
        p.ncell[t] = ncells(d, side0);
        if (p.ncell[t] > budget - 2) {
          side[t] = std::max(side0, ext[d] / static_cast<double>(budget - 3));
          p.ncell[t] = ncells(d, side[t]);
          while (p.ncell[t] > budget - 2) {
            side[t] *= 1.01;
            p.ncell[t] = ncells(d, side[t]);
          }
        }
      }
      const auto padded = [&p] {  // in double: four counts near the budget overflow int64
        double c = 1.0;
        for (int t = 0; t < p.k; ++t) c *= static_cast<double>(p.ncell[t] + 2);
        return c;
      };
      while (padded() > static_cast<double>(budget)) {
        int t_max = 0;
        for (int t = 1; t < p.k; ++t)
          if (p.ncell[t] > p.ncell[t_max]) t_max = t;
        side[t_max] *= 2.0;
        p.ncell[t_max] = ncells(p.dim[t_max], side[t_max]);
      }
      p.cells = static_cast<std::int64_t>(padded());
      double inner = 1.0, frac = 1.0, rows = 1.0;
      for (int t = 0; t < p.k; ++t) {
        const auto c = static_cast<double>(p.ncell[t]);
        inner *= c;
        frac *= std::min(1.0, 3.0 / c);
        if (t > 0) rows *= 3.0;
        p.inv_side[t] = 1.0 / side[t];
      }
      // Ranges scanned per occupied cell: its own row plus the forward half of the other rows.
      const double ranges = p.k == 0 ? 1.0 : 1.0 + 0.5 * (rows - 1.0);
      const double occupied = inner * (1.0 - std::exp(-md / inner));
      const double cost = occupied * ranges * kRangeCost + 0.5 * md * md * frac +
                          kCellClearCost * static_cast<double>(p.cells);
      if (cost < best_cost) {
        best_cost = cost;
        plan_ = p;
      }
    }
    std::int64_t stride = 1;
    for (int t = 0; t < plan_.k; ++t) {
      plan_.stride[t] = stride;
      stride *= plan_.ncell[t] + 2;
    }
    // Forward half of the 3^k stencil, visiting each pair of neighbouring cells once. The three
    // cells x-1, x, x+1 along the first gridded dimension are adjacent in the table and so in
    // sorted order: a stencil row is one contiguous range. Kept: the rows whose offset in the
    // other dimensions is lexicographically positive (all three cells ahead); the own row
    // contributes only cell x+1, handled in for_each_range.
    n_off_ = 0;
    int total = 1;
    for (int t = 1; t < plan_.k; ++t) total *= 3;
    for (int code = 0; plan_.k > 1 && code < total; ++code) {
      std::int64_t lin = 0;
      int c = code;
      for (int t = 1; t < plan_.k; ++t) {
        lin += static_cast<std::int64_t>(c % 3 - 1) * plan_.stride[t];
        c /= 3;
      }
      if (lin > 0) off_[n_off_++] = lin;
    }
  }

  template <int K>
  [[nodiscard]] std::int64_t cell_of(const P4& q) const {
    std::int64_t idx = 0;
    for (int t = 0; t < K; ++t) {
      const int d = plan_.dim[t];
      auto c = static_cast<std::int64_t>((q[d] - lo_[d]) * plan_.inv_side[t]);
      // Clamping is 1-Lipschitz on integers, so neighbours stay within one cell of each other.
      c = std::clamp<std::int64_t>(c, 0, plan_.ncell[t] - 1);
      idx += (c + 1) * plan_.stride[t];
    }
    return idx;
  }

  // Counting sort of the valid points by cell; within a cell the input order is kept.
  void bin() {
    switch (plan_.k) {  // the dimension count as a constant lets the compiler unroll cell_of
      case 0: return bin_k<0>();
      case 1: return bin_k<1>();
      case 2: return bin_k<2>();
      case 3: return bin_k<3>();
      default: return bin_k<4>();
    }
  }
  template <int K>
  void bin_k() {
    const auto m = static_cast<std::size_t>(m_);
    const auto cells = static_cast<std::size_t>(plan_.cells);
    cell_start_.assign(cells + 1, 0);
    for (std::size_t v = 0; v < m; ++v) {
      const auto c = static_cast<int>(cell_of<K>(vq_[v]));
      vcell_[v] = c;
      ++cell_start_[c];
    }
    // Inclusive prefix sums give each cell's end; filling backwards from the ends leaves each
    // entry at its cell's begin and keeps the input order inside a cell.
    for (std::size_t c = 1; c < cells; ++c) cell_start_[c] += cell_start_[c - 1];
    cell_start_[cells] = m_;
    for (std::size_t v = m; v-- > 0;) {
      const int c = vcell_[v];
      const int s = --cell_start_[c];
      sq_[s] = vq_[v];
      sorig_[s] = vorig_[v];
      scell_[s] = c;
    }
  }

  // Calls visit(i, j_begin, j_end) so that the candidate pairs (i, j), j in [j_begin, j_end),
  // cover every unordered pair of sorted indices in neighbouring cells exactly once.
  template <class Visit>
  void for_each_range(Visit&& visit) const {
    for (int a = 0; a < m_;) {
      const int c = scell_[a];
      const int b = cell_start_[c + 1];
      // Own row: the rest of this cell and all of cell x+1 (one table cell when k == 0).
      const int own_end = plan_.k == 0 ? m_ : cell_start_[c + 2];
      for (int i = a; i < b; ++i) visit(i, i + 1, own_end);
      for (int o = 0; o < n_off_; ++o) {
        const auto cn = static_cast<std::size_t>(c + off_[o]);
        const int b0 = cell_start_[cn - 1], b1 = cell_start_[cn + 2];
        if (b0 == b1) continue;
        for (int i = a; i < b; ++i) visit(i, b0, b1);
      }
      a = b;
    }
  }

  [[nodiscard]] static double dist2(const P4& a, const P4& b) {
    const double dx = a[0] - b[0];
    const double dy = a[1] - b[1];
    const double dz = a[2] - b[2];
    const double dv = a[3] - b[3];
    return dx * dx + dy * dy + dz * dz + dv * dv;
  }

  // Calls fn(i, j, d2) once for every unordered pair of sorted indices within eps for which
  // pre(i, j) holds (pre runs before the distance, to skip pairs that cannot matter).
  template <class Pre, class Fn>
  void for_each_pair(Pre&& pre, Fn&& fn) {
    const P4* q = sq_.data();
    const double e2 = eps2_;
    for_each_range([&](int i, int j0, int j1) {
      for (int j = j0; j < j1; ++j) {
        if (!pre(i, j)) continue;
        const double d2 = dist2(q[i], q[j]);
        if (d2 <= e2) fn(i, j, d2);
      }
    });
  }

  int find(int x) {
    while (parent_[x] != x) {
      parent_[x] = parent_[parent_[x]];
      x = parent_[x];
    }
    return x;
  }
  void unite(int a, int b) {
    a = find(a);
    b = find(b);
    if (a == b) return;
    if (a < b) parent_[b] = a;
    else parent_[a] = b;
  }
  void offer_border(int border, int core, double d2) {
    const int cur = best_core_[border];
    if (d2 < best_d2_[border] || (d2 == best_d2_[border] && sorig_[core] < sorig_[cur])) {
      best_d2_[border] = d2;
      best_core_[border] = core;
    }
  }

  void label() {
    const auto m = static_cast<std::size_t>(m_);
    const auto n = static_cast<std::size_t>(n_);
    for (std::size_t s = 0; s < m; ++s) {
      const int i = sorig_[s];
      const bool c = core_s_[s] != 0;
      res_.core[i] = c ? 1 : 0;
      const int s_int = static_cast<int>(s);
      root_orig_[i] = c ? find(s_int) : (best_core_[s] >= 0 ? find(best_core_[s]) : -1);
      if (root_orig_[i] < 0) ++res_.num_noise;
    }
    std::fill(cid_of_root_.begin(), cid_of_root_.end(), -1);
    // Ids in order of first appearance; summaries accumulated in the same pass (clusters has
    // capacity for n, so push_back never allocates).
    int k = 0;
    for (std::size_t i = 0; i < n; ++i) {
      const int r = root_orig_[i];
      if (r < 0) continue;
      if (cid_of_root_[r] < 0) {
        cid_of_root_[r] = k++;
        DbscanCluster& fresh = res_.clusters.emplace_back();
        fresh.min.setConstant(std::numeric_limits<double>::infinity());
        fresh.max.setConstant(-std::numeric_limits<double>::infinity());
      }
      const int l = cid_of_root_[r];
      res_.labels[i] = l;
      DbscanCluster& cl = res_.clusters[static_cast<std::size_t>(l)];
      const P4& p = raw_[i];
      ++cl.size;
      cl.core_points += res_.core[i];
      for (int d = 0; d < 3; ++d) {
        cl.centroid[d] += p[d];
        cl.min[d] = std::min(cl.min[d], p[d]);
        cl.max[d] = std::max(cl.max[d], p[d]);
      }
      cl.mean_radial_velocity += p[3];
    }
    if (s_.min_cluster_size > 1) {
      // Reuse cid_of_root_ as old-id -> new-id map (k <= m).
      int kept = 0;
      for (int c = 0; c < k; ++c) {
        const auto cu = static_cast<std::size_t>(c);
        if (res_.clusters[cu].size >= s_.min_cluster_size) {
          res_.clusters[static_cast<std::size_t>(kept)] = res_.clusters[cu];
          cid_of_root_[cu] = kept++;
        } else {
          res_.num_dropped += res_.clusters[cu].size;
          cid_of_root_[cu] = -1;
        }
      }
      for (std::size_t i = 0; i < n; ++i) {
        const int l = res_.labels[i];
        if (l >= 0) res_.labels[i] = cid_of_root_[static_cast<std::size_t>(l)];
      }
      k = kept;
      res_.clusters.resize(static_cast<std::size_t>(k));
    }
    for (auto& cl : res_.clusters) {
      const double inv = 1.0 / static_cast<double>(cl.size);
      cl.centroid *= inv;
      cl.mean_radial_velocity *= inv;
    }
    // Members grouped by cluster through a counting sort over the labels.
    res_.member_offsets.assign(static_cast<std::size_t>(k) + 1, 0);
    for (std::size_t c = 0; c < static_cast<std::size_t>(k); ++c)
      res_.member_offsets[c + 1] = res_.member_offsets[c] + res_.clusters[c].size;
    res_.members.resize(static_cast<std::size_t>(res_.member_offsets.back()));
    // cid_of_root_ is free again: use it as the write cursor per cluster.
    int* cursor = cid_of_root_.data();
    for (int c = 0; c < k; ++c) cursor[c] = res_.member_offsets[static_cast<std::size_t>(c)];
    for (std::size_t i = 0; i < n; ++i) {
      const int l = res_.labels[i];
      if (l >= 0) res_.members[static_cast<std::size_t>(cursor[l]++)] = static_cast<int>(i);
    }
  }

  // Relative costs of scanning one stencil range and of clearing one table entry, in units
  // of one distance test (tuned on the 800-point radar benchmark).
  static constexpr double kRangeCost = 2.0;
  static constexpr double kCellClearCost = 0.05;
  // Pairs within eps kept from phase 1, per point; denser data searches the grid twice instead.
  static constexpr std::size_t kEdgesPerPoint = 4;

  DbscanSettings s_;
  std::array<double, 4> inv_scale_{};
  std::size_t reserved_ = 0;
  int n_ = 0;  // input points
  int m_ = 0;  // finite points
  double eps2_ = 1.0;
  P4 lo_{}, hi_{};  // bounding box of the scaled finite points
  Plan plan_;
  std::array<std::int64_t, 13> off_{};  // row offsets: (3^3 - 1) / 2 at most
  int n_off_ = 0;

  std::vector<P4> raw_;                // per input index, unscaled
  std::vector<P4> vq_;                 // valid points, scaled, input order
  std::vector<int> vorig_, vcell_;     // their input index and cell
  std::vector<P4> sq_;                 // valid points sorted by cell
  std::vector<int> sorig_, scell_;     // sorted -> input index, cell
  std::vector<int> cell_start_;        // padded table: begin of each cell in sorted order
  std::vector<int> count_;             // |N_eps| per sorted point
  std::vector<std::uint8_t> core_s_;   // core flag per sorted point
  std::vector<int> parent_;            // union-find over sorted indices
  std::vector<double> best_d2_;        // border: squared distance to the nearest core so far
  std::vector<int> best_core_;         // border: that core (sorted index)
  std::vector<int> root_orig_;         // per input index: union-find root, -1 if none
  std::vector<int> cid_of_root_;       // root -> cluster id (then scratch)
  struct Edge {
    int i, j;
    double d2;
  };
  std::vector<Edge> edges_;            // phase-1 pairs within eps, kEdgesPerPoint n slots
  std::size_t n_edges_ = 0;            // slots used
  DbscanResult res_;
};

/// One-shot convenience: allocates a fresh Dbscan each call; keep a Dbscan object in loops.
template <PointCloud C>
[[nodiscard]] DbscanResult dbscan(const C& cloud, const DbscanSettings& s) {
  Dbscan d(s);
  return d.run(cloud);
}

}  // namespace ars::perception
