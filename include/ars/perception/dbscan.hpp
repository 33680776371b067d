#pragma once
/// @file dbscan.hpp
/// DBSCAN (Ester, Kriegel, Sander, Xu 1996, "A density-based algorithm for discovering clusters in
/// large spatial databases with noise", KDD) over 4D radar detections (x, y, z, v_r), as ARS2
/// clusters moving radar returns over 3D position and radial velocity.
///
/// Definitions used here (Ester et al., Def. 1-6), on scaled coordinates q_d = p_d * (1 / scale_d)
/// (the reciprocal is formed once: four divisions per point cost ~1 us of a 20 us frame):
///  - N_eps(p) = { q : |p - q| <= eps }, Euclidean, inclusive, p itself included, decided as
///    ((dx*dx + dy*dy) + dz*dz) + dv*dv <= eps*eps on the scaled coordinates in IEEE double
///    without fused multiply-add (each square and each partial sum rounded): the answer of
///    scikit-learn's DBSCAN and of the unfused arithmetic, under any -ffp-contract or -march the
///    header is compiled with (see dist2 / dist2_ieee).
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
/// it visible. Bad settings (eps outside [2^-511, 2^512), where eps^2 would underflow or overflow;
/// min_points < 1; scale <= 0, subnormal or non-finite) throw ars::InputError, naming the field.
///
/// Neighbour search: a dense uniform grid in scaled space over a subset of the 4 dimensions,
/// chosen per call from the data's extent by a small cost model (cells of side >= eps, so the
/// neighbours of a point lie in the 3^k surrounding cells; a side is doubled when the table
/// would exceed max(256, 16 n) cells). Points are binned by a counting sort; every pair of
/// neighbouring cells is visited once (half stencil), each stencil row as one contiguous range
/// whose candidates are stored without a branch, so the expected cost is O(n) for data of
/// bounded density. The pairs found while counting neighbours are kept (8 per point, growing
/// once to 32) so that linking clusters does not search the grid again.
/// Why not a hash of the 4D cell: 3^4 = 81 probes per occupied cell at a few ns each would
/// already exceed the 30 us budget of an 800-point frame; a radar frame's extent is bounded,
/// so a dense table of O(n) cells fits and needs no probing. Outliers only coarsen the grid
/// (and clamping to the table keeps the search exact), never break it.
///
/// Memory: a Dbscan object keeps every buffer between calls. A call allocates only when it sees
/// more points than any earlier call or reserve(), or, once in the object's life per reserved
/// size, when its pairs within eps exceed 8 per reserved point: the pair store then grows to 32
/// per point and keeps that size (denser calls search the grid twice instead of growing more).
/// So after a warm-up on representative frames, calls on the same or fewer points do not
/// allocate (reserve() sizes everything else for the worst case of n points up front).
#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <concepts>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <limits>
#include <span>
#include <string>
#include <type_traits>
#include <vector>

#include "ars/core/error.hpp"
#include "ars/core/range_check.hpp"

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

  /// The range table, into rc (names prefixed by `prefix` where a larger struct holds this one);
  /// defined below, after the eps range.
  void check(RangeCheck& rc, const std::string& prefix = {}) const;
  /// Throws ars::InputError naming every field outside its range.
  void validate() const;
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

/// The eps range: eps * eps must be a normal double (2^-1022 <= eps^2 <= DBL_MAX), i.e.
/// 2^-511 <= eps < 2^512 (about 1.49e-154 to 1.34e154). Outside it eps^2 underflows (to zero or
/// a subnormal that has lost its precision) or overflows to inf, and the neighbour test would
/// then answer for whichever grid the cost model picks rather than for eps.
inline constexpr double kDbscanMinEps = 0x1p-511;
inline constexpr double kDbscanMaxEps = 0x1.fffffffffffffp+511;

/// eps as above; each scale a normal, finite double (1 / scale is then finite too, and a
/// subnormal divisor is refused); min_points and min_cluster_size from 1 up to reserve()'s
/// point capacity, 2^28 (a larger count could never be met). These are numerical ranges, not
/// physical ones: the scaled space is dimensionless and the tests probe its ends.
inline void DbscanSettings::check(RangeCheck& rc, const std::string& prefix) const {
  const auto n = [&](const char* f) { return prefix + f; };
  constexpr double kMaxCount = std::numeric_limits<int>::max() / 8;
  rc(n("eps").c_str(), eps, kDbscanMinEps, kDbscanMaxEps);
  for (int d = 0; d < 4; ++d)
    rc((n("scale.") + std::to_string(d)).c_str(), scale[d], std::numeric_limits<double>::min(),
       std::numeric_limits<double>::max(), d < 3 ? "m" : "m/s");
  rc(n("min_points").c_str(), min_points, 1, kMaxCount)(n("min_cluster_size").c_str(), min_cluster_size, 1, kMaxCount);
}

inline void DbscanSettings::validate() const {
  RangeCheck rc;
  check(rc);
  if (!rc.ok()) throw InputError("DbscanSettings: " + rc.errors());
}

/// The free form of DbscanSettings::validate().
inline void validate(const DbscanSettings& s) { s.validate(); }

class Dbscan {
 public:
  explicit Dbscan(const DbscanSettings& s = {}) { set_settings(s); }

  void set_settings(const DbscanSettings& s) {
    s.validate();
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
    // n_edges_ counts the used part; a store grown by a dense call (grow_edges) is kept.
    edges_.resize(std::max(edges_.size(), kEdgesPerPoint * n + 64));
    reserved_ = n;
  }

  /// Clusters one cloud. The reference stays valid until the next call on this object.
  template <PointCloud C>
  const DbscanResult& run(const C& cloud) {
    using Traits = PointTraits<C>;
    const std::size_t n = static_cast<std::size_t>(Traits::size(cloud));
    begin(n);
    // The bounding box in locals: as members, every update would be a store and reload (they
    // may alias the point buffers), a chain of store-forwarding latencies through the loop.
    P4 lo, hi;
    lo.fill(std::numeric_limits<double>::infinity());
    hi.fill(-std::numeric_limits<double>::infinity());
    for (std::size_t i = 0; i < n; ++i) add(i, Traits::point(cloud, i), lo, hi);
    lo_ = lo;
    hi_ = hi;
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

  struct Edge {  // a pair within eps, sorted indices
    int i, j;
  };

  static std::int64_t cell_budget(std::size_t m) {
    return std::clamp<std::int64_t>(16 * static_cast<std::int64_t>(m), 256, std::int64_t{1} << 28);
  }

  void begin(std::size_t n) {
    reserve(n);
    n_ = static_cast<int>(n);
    m_ = 0;
    raw_.resize(n);
    vq_.resize(n);
    vorig_.resize(n);
    res_.num_invalid = 0;
  }

  void add(std::size_t i, const Eigen::Vector4d& p, P4& lo, P4& hi) {
    P4& r = raw_[i];
    P4 q;
    // q * 0 is (+-)0 for finite q, NaN for NaN/inf: one test for all four. (Not q - q: under
    // -ffp-contract=fast that may become fma(p, 1/scale, -q), the product's rounding error.)
    double probe = 0.0;
    for (int d = 0; d < 4; ++d) {
      r[d] = p[d];
      q[d] = p[d] * inv_scale_[d];
      probe += q[d] * 0.0;
    }
    if (probe != 0.0) {
      ++res_.num_invalid;
      return;
    }
    for (int d = 0; d < 4; ++d) {
      lo[d] = std::min(lo[d], q[d]);
      hi[d] = std::max(hi[d], q[d]);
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
    eps2_ = s_.eps * s_.eps;  // a normal double (validate): no underflow, no overflow
    eps2_lo_ = eps2_ * (1.0 - kRel);
    eps2_hi_ = eps2_ * (1.0 + kRel);

    // Phase 1: |N_eps| for every point (each neighbouring pair visited once). The pairs found
    // are kept so that phase 2 need not search the grid again.
    std::fill(count_.begin(), count_.end(), 1);
    const bool edges_complete = collect_pairs();
    for (std::size_t s = 0; s < m; ++s) core_s_[s] = count_[s] >= s_.min_points ? 1 : 0;

    // Phase 2: clusters are connected components of the core graph (Ester et al., Lemma 1-2:
    // a cluster is the set density-reachable from any of its cores); union-find instead of the
    // paper's region-growing queue gives the same components without a seed list.
    for (std::size_t s = 0; s < m; ++s) {
      parent_[s] = static_cast<int>(s);
      best_d2_[s] = std::numeric_limits<double>::infinity();
      best_core_[s] = -1;
    }
    const auto link = [this](int i, int j) {
      const bool ci = core_s_[i] != 0, cj = core_s_[j] != 0;
      if (ci && cj) {
        unite(i, j);
      } else if (ci) {
        offer_border(j, i);
      } else if (cj) {
        offer_border(i, j);
      }
    };
    if (edges_complete) {
      // Last pair first: the roots are the largest indices, so a pair (i, j), i < j, taken
      // after those of larger i mostly finds j already below its final root, and unite stops
      // after a step or two (on the radar frames ~4% fewer instructions per call than in order).
      for (std::size_t e = n_edges_; e-- > 0;) link(edges_[e].i, edges_[e].j);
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

  // Calls block(a, b, j0, j1, own) for every occupied cell [a, b) (sorted indices) and each
  // row [j0, j1) of its forward half stencil, so that the candidate pairs (i, j), i in [a, b),
  // j in [j0, j1) cover every unordered pair of points in neighbouring cells exactly once. The
  // cell's own row (own = true, j0 = a: the rest of this cell and all of cell x+1, or
  // everything when k == 0) contributes only the pairs with j > i.
  template <class Block>
  void for_each_block(Block&& block) const {
    for (int a = 0; a < m_;) {
      const int c = scell_[a];
      const int b = cell_start_[c + 1];
      block(a, b, a, plan_.k == 0 ? m_ : cell_start_[c + 2], true);
      for (int o = 0; o < n_off_; ++o) {
        const auto cn = static_cast<std::size_t>(c + off_[o]);
        const int b0 = cell_start_[cn - 1], b1 = cell_start_[cn + 2];
        if (b0 != b1) block(a, b, b0, b1, false);
      }
      a = b;
    }
  }

  // The squared distance as the compiler sees fit: under -ffp-contract=fast (GCC's default
  // outside ISO mode, with -march=native or -mfma) it becomes fused multiply-adds, under
  // -ffp-contract=off four rounded squares summed in order. Both are within gamma_4 * S of the
  // exact sum S of the four squares (Higham, "Accuracy and Stability of Numerical Algorithms",
  // 2nd ed., Sec. 3.1: a sum of n non-negative terms, in any order, with or without fusing),
  // gamma_4 = 4u / (1 - 4u) ~ 4.4e-16. So when this value is not within a relative kRel of a
  // threshold, the reference value dist2_ieee() is on the same side of it; only within that
  // band is the reference computed (within_eps, offer_border). kRel = 2^-46 ~ 1.4e-14 covers
  // twice gamma_4 with a wide margin, and also the absolute error of squares that underflow
  // into subnormals (<= 2^-1075 each, <= 2^-52 of eps^2 since eps^2 >= 2^-1022).
  [[nodiscard]] static double dist2(const P4& a, const P4& b) {
    const double dx = a[0] - b[0];
    const double dy = a[1] - b[1];
    const double dz = a[2] - b[2];
    const double dv = a[3] - b[3];
    return dx * dx + dy * dy + dz * dz + dv * dv;
  }

  // The reference squared distance, whatever the compiler flags: each of the four squares and
  // each partial sum rounded to double, summed in the order x, y, z, v_r, i.e. what
  // ((dx*dx + dy*dy) + dz*dz) + dv*dv gives in IEEE double without fused multiply-add. This is
  // what scikit-learn compares (its trees sum (x1_j - x2_j)^2 in a loop and test the sum
  // <= r * r; its brute force tests squared distances <= radius^2), and what the O(n^2)
  // reference in the tests computes. Every intermediate passes through a volatile, so no
  // product can be fused into the following addition (a volatile read is an opaque value,
  // not a product), not even under -ffp-contract=fast. Slow (a store and a load per step):
  // only for values in the kRel band of a decision.
  [[nodiscard]] static double dist2_ieee(const P4& a, const P4& b) {
    volatile double t = 0.0;
    double sum = 0.0;
    for (int d = 0; d < 4; ++d) {
      const double x = a[d] - b[d];
      t = x * x;
      const double sq = t;
      t = sum + sq;
      sum = t;
    }
    return sum;
  }

  // The neighbour test: dist2_ieee(a, b) <= fl(eps * eps), decided from the fast value
  // wherever that is provably the same answer.
  [[nodiscard]] bool within_eps(const P4& a, const P4& b) const {
    const double d2 = dist2(a, b);
    if (d2 <= eps2_lo_) return true;
    if (d2 > eps2_hi_) return false;
    return dist2_ieee(a, b) <= eps2_;
  }

  // Calls fn(i, j) once for every unordered pair of sorted indices within eps for which
  // pre(i, j) holds (pre runs before the distance, to skip pairs that cannot matter).
  template <class Pre, class Fn>
  void for_each_pair(Pre&& pre, Fn&& fn) {
    const P4* q = sq_.data();
    for_each_block([&](int a, int b, int j0, int j1, bool own) {
      for (int i = a; i < b; ++i)
        for (int j = own ? i + 1 : j0; j < j1; ++j)
          if (pre(i, j) && within_eps(q[i], q[j])) fn(i, j);
    });
  }

  // Phase 1: stores every pair within eps in edges_ while the store has room, and counts both
  // ends in count_; returns whether every pair was stored. In each (cell, stencil row) block
  // every candidate is written to the next slot and the slot pointer advances only when it is
  // within eps, so the candidate loop has no data-dependent branch (a radar frame's
  // candidates pass about two times in three).
  bool collect_pairs() {
    const P4* q = sq_.data();
    int* cnt = count_.data();
    std::size_t ne = 0;
    bool stored = true;
    for_each_block([&](int a, int b, int j0, int j1, bool own) {
      const std::int64_t rows = b - a, cols = j1 - j0;
      const std::int64_t total = own ? rows * cols - rows * (rows + 1) / 2 : rows * cols;
      if (total <= 0) return;
      const auto need = static_cast<std::size_t>(total);
      if (stored && edges_.size() - ne < need) stored = grow_edges(ne + need);
      if (!stored) {  // the store is full: count only, phase 2 searches the grid again
        for (int i = a; i < b; ++i)
          for (int j = own ? i + 1 : j0; j < j1; ++j)
            if (within_eps(q[i], q[j])) {
              ++cnt[i];
              ++cnt[j];
            }
        return;
      }
      Edge* const e0 = edges_.data() + ne;
      Edge* const e = own ? scan_block<true>(e0, a, b, j0, j1) : scan_block<false>(e0, a, b, j0, j1);
      ne = static_cast<std::size_t>(e - edges_.data());
    });
    for (std::size_t k = 0; k < ne; ++k) {
      ++cnt[edges_[k].i];
      ++cnt[edges_[k].j];
    }
    n_edges_ = ne;
    return stored;
  }

  // Two doubles as one value (GCC/Clang vector extension: an SSE2 register on x86-64, NEON on
  // AArch64, a pair of scalars elsewhere): a point's four coordinates are two of them.
  using V2 = double __attribute__((vector_size(16)));
  static V2 load2(const double* p) {
    V2 v;
    std::memcpy(&v, p, sizeof v);
    return v;
  }

  // One block's candidates: i in [a, b), j from (Own ? i + 1 : j0) up to j1, as a loop per
  // row with q[i] held in two registers. Returns the end of the pairs written from `out`. (A
  // single loop over the block's candidates, wrapping i and j by hand, was measured slower:
  // it re-derived i, j and q[i] at every step, and the rows' varying lengths cost less than
  // that.) The squared distance is summed as (dx^2 + dz^2) + (dy^2 + dv^2), a different
  // order from dist2 but within the same bound (see there), so the band test holds for it.
  template <bool Own>
  Edge* scan_block(Edge* const out, int a, int b, int j0, int j1) const {
    const P4* q = sq_.data();
    const double lo = eps2_lo_, hi = eps2_hi_;
    Edge* e = out;
    std::ptrdiff_t sure = 0;  // candidates within eps2_lo_; fewer than stored: some in the band
    for (int i = a; i < b; ++i) {
      const V2 qi01 = load2(q[i].data()), qi23 = load2(q[i].data() + 2);
      for (int j = Own ? i + 1 : j0; j < j1; ++j) {
        const V2 d01 = load2(q[j].data()) - qi01, d23 = load2(q[j].data() + 2) - qi23;
        const V2 s2 = d01 * d01 + d23 * d23;  // (dx^2 + dz^2) + (dy^2 + dv^2): see dist2
        const double d2 = s2[0] + s2[1];
        *e = Edge{i, j};
        e += d2 <= hi ? 1 : 0;
        sure += d2 <= lo ? 1 : 0;
      }
    }
    if (e - out != sure) {  // rare: recheck this block's pairs against the reference and compact
      Edge* w = out;
      for (Edge* r = out; r != e; ++r)
        if (dist2_ieee(q[r->i], q[r->j]) <= eps2_) *w++ = *r;
      e = w;
    }
    return e;
  }

  // The pair store holds kEdgesPerPoint slots per reserved point; the first call that needs
  // more grows it once to kMaxEdgesPerPoint per reserved point, so later calls on as many
  // points allocate nothing. Denser calls search the grid a second time instead.
  bool grow_edges(std::size_t need) {
    const std::size_t limit = kMaxEdgesPerPoint * reserved_ + 64;
    if (need > limit) return false;
    if (edges_.size() < limit) edges_.resize(limit);
    return true;
  }

  // Union-find in Rem's form with splicing (Patwary, Blair, Manne, "Experiments on
  // union-find algorithms for the disjoint-set data structure", SEA 2010, found it the fastest
  // of the variants they compared): parent_[x] >= x, a root is the largest index of its set.
  // unite walks both paths at once and stops as soon as they meet, so an edge inside an
  // already joined set costs two loads.
  int find(int x) {
    int* p = parent_.data();
    while (p[x] != x) {
      p[x] = p[p[x]];  // path halving keeps parent_[x] >= x
      x = p[x];
    }
    return x;
  }
  void unite(int x, int y) {
    int* p = parent_.data();
    while (p[x] != p[y]) {
      if (p[x] < p[y]) {
        if (p[x] == x) {
          p[x] = p[y];
          return;
        }
        const int z = p[x];
        p[x] = p[y];
        x = z;
      } else {
        if (p[y] == y) {
          p[y] = p[x];
          return;
        }
        const int z = p[y];
        p[y] = p[x];
        y = z;
      }
    }
  }
  // A border point joins its nearest core: the least dist2_ieee, ties to the lower input
  // index. The fast value decides wherever the two distances are provably apart (see dist2);
  // otherwise both reference values are computed, so that the choice is the same under any
  // contraction setting. kTiny covers squares of differences below ~1e-154, whose error is
  // absolute (subnormal), not relative.
  void offer_border(int border, int core) {
    const P4* q = sq_.data();
    const double d2 = dist2(q[border], q[core]);
    const int cur = best_core_[border];
    bool take = cur < 0;
    if (!take) {
      const double best = best_d2_[border];
      if (d2 < best * (1.0 - kRel) - kTiny) {
        take = true;
      } else if (d2 <= best * (1.0 + kRel) + kTiny) {
        const double a = dist2_ieee(q[border], q[core]), b = dist2_ieee(q[border], q[cur]);
        take = a < b || (a == b && sorig_[core] < sorig_[cur]);
      }
    }
    if (take) {
      best_d2_[border] = d2;
      best_core_[border] = core;
    }
  }

  void label() {
    const auto m = static_cast<std::size_t>(m_);
    const auto n = static_cast<std::size_t>(n_);
    // Every point straight below its root first: parent_[x] >= x, so a descending pass finds
    // each parent already pointing at its root (one load a point, no find loops below).
    int* par = parent_.data();
    for (std::size_t s = m; s-- > 0;) par[s] = par[par[s]];
    int noise = 0;
    for (std::size_t s = 0; s < m; ++s) {
      const int i = sorig_[s];
      const std::uint8_t c = core_s_[s];
      res_.core[i] = c;
      const int bc = best_core_[s];
      const int r = c != 0 ? par[s] : par[std::max(bc, 0)];
      root_orig_[i] = (c != 0 || bc >= 0) ? r : -1;
      noise += (c == 0 && bc < 0) ? 1 : 0;
    }
    res_.num_noise = noise;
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
  // Pairs within eps kept from phase 1, per point: reserved, and the most the store grows to
  // (grow_edges); denser data searches the grid twice instead. 8 covers the radar model's
  // frames with walls (3-4 pairs per point) with room; 8 bytes a slot, so 64 bytes a point.
  static constexpr std::size_t kEdgesPerPoint = 8;
  static constexpr std::size_t kMaxEdgesPerPoint = 32;
  // The band around a decision within which the reference distance is computed (see dist2).
  static constexpr double kRel = 0x1p-46;
  static constexpr double kTiny = 0x1p-1000;

  DbscanSettings s_;
  std::array<double, 4> inv_scale_{};
  std::size_t reserved_ = 0;
  int n_ = 0;  // input points
  int m_ = 0;  // finite points
  double eps2_ = 1.0;                  // fl(eps * eps)
  double eps2_lo_ = 1.0, eps2_hi_ = 1.0;  // eps2_ * (1 -+ kRel)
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
  std::vector<double> best_d2_;        // border: dist2 to the nearest core so far
  std::vector<int> best_core_;         // border: that core (sorted index)
  std::vector<int> root_orig_;         // per input index: union-find root, -1 if none
  std::vector<int> cid_of_root_;       // root -> cluster id (then scratch)
  std::vector<Edge> edges_;            // phase-1 pairs within eps (see grow_edges)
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
