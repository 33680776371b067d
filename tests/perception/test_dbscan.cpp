// DBSCAN against an O(n^2) reference written straight from Ester et al. 1996's definitions.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>
#include <set>
#include <vector>

#include "ars/core/error.hpp"
#include "ars/core/rng.hpp"
#include "ars/perception/dbscan.hpp"
#include "ars/perception/pipeline.hpp"
#include "ars/sim/race_driver.hpp"
#include "ars/sim/radar.hpp"
#include "ars/track/embedded.hpp"
#include "radar_model_frames.hpp"

using ars::perception::Dbscan;
using ars::perception::DbscanResult;
using ars::perception::DbscanSettings;
using ars::perception::RadarPoint;
using Cloud = std::vector<Eigen::Vector4d>;

namespace {

// Brute force: neighbourhoods by definition, clusters as connected components of the core
// graph (BFS), border points as non-cores with a core within eps.
struct Reference {
  std::vector<bool> valid, core;
  std::vector<int> component;  // core points: component id; others -1
  std::vector<std::vector<int>> core_neighbours;  // per point: core points within eps
  int components = 0;
};

Reference brute_force(const Cloud& pts, const DbscanSettings& s) {
  const auto n = pts.size();
  Reference r;
  r.valid.assign(n, true);
  r.core.assign(n, false);
  r.component.assign(n, -1);
  r.core_neighbours.resize(n);
  // Scaled coordinates, flat, read through raw pointers: the pair loop is this program's -O0
  // code, where every std::array and std::vector subscript was a call (85 % of the time).
  std::vector<double> q(4 * n);
  std::vector<char> ok(n, 1);
  for (std::size_t i = 0; i < n; ++i) {
    for (int d = 0; d < 4; ++d) {
      q[4 * i + static_cast<std::size_t>(d)] = pts[i][d] * (1.0 / s.scale[d]);
      if (!std::isfinite(q[4 * i + static_cast<std::size_t>(d)])) ok[i] = 0;
    }
    r.valid[i] = ok[i] != 0;
  }
  const double e2 = s.eps * s.eps;
  const double* qp = q.data();
  const char* okp = ok.data();
  std::vector<std::vector<int>> nb(n);
  for (std::size_t i = 0; i < n; ++i) {
    if (!okp[i]) continue;
    const double* a = qp + 4 * i;
    for (std::size_t j = 0; j < n; ++j) {
      if (!okp[j]) continue;
      const double* b = qp + 4 * j;
      const double dx = a[0] - b[0], dy = a[1] - b[1], dz = a[2] - b[2], dv = a[3] - b[3];
      if (dx * dx + dy * dy + dz * dz + dv * dv <= e2) nb[i].push_back(static_cast<int>(j));
    }
    r.core[i] = static_cast<int>(nb[i].size()) >= s.min_points;
  }
  for (std::size_t i = 0; i < n; ++i)
    for (int j : nb[i])
      if (r.core[j]) r.core_neighbours[i].push_back(j);
  for (std::size_t i = 0; i < n; ++i) {
    if (!r.core[i] || r.component[i] >= 0) continue;
    std::vector<int> stack{static_cast<int>(i)};
    r.component[i] = r.components;
    while (!stack.empty()) {
      const int p = stack.back();
      stack.pop_back();
      for (int j : r.core_neighbours[p])
        if (r.component[j] < 0) {
          r.component[j] = r.components;
          stack.push_back(j);
        }
    }
    ++r.components;
  }
  return r;
}

double scaled_d2(const Eigen::Vector4d& a, const Eigen::Vector4d& b, const DbscanSettings& s) {
  double d2 = 0.0;
  for (int d = 0; d < 4; ++d) {
    const double x = a[d] * (1.0 / s.scale[d]) - b[d] * (1.0 / s.scale[d]);
    d2 += x * x;
  }
  return d2;
}

// Checks one result against the reference; returns nothing, fails through CHECK/REQUIRE.
void check_against_reference(const Cloud& pts, const DbscanSettings& s, const DbscanResult& res) {
  const Reference ref = brute_force(pts, s);
  const auto n = pts.size();
  REQUIRE(res.labels.size() == n);
  REQUIRE(res.core.size() == n);
  REQUIRE(res.num_clusters() == ref.components);
  std::map<int, int> comp_to_label, label_to_comp;
  int noise = 0, invalid = 0, mismatches = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const int l = res.labels[i];
    if (!ref.valid[i]) {
      ++invalid;
      if (l != -1 || res.core[i] != 0) ++mismatches;
      continue;
    }
    if ((res.core[i] != 0) != ref.core[i]) ++mismatches;
    if (ref.core[i]) {
      // Same partition of the core points: the component <-> label map is a bijection.
      const int c = ref.component[i];
      if (l < 0) ++mismatches;
      auto [it1, new1] = comp_to_label.emplace(c, l);
      auto [it2, new2] = label_to_comp.emplace(l, c);
      if (it1->second != l || it2->second != c) ++mismatches;
    } else if (!ref.core_neighbours[i].empty()) {
      // Border: in the cluster of a core within eps, namely the nearest (ties: lower index).
      bool joined = false;
      int nearest = -1;
      double best = std::numeric_limits<double>::infinity();
      for (int j : ref.core_neighbours[i]) {
        if (res.labels[j] == l) joined = true;
        const double d2 = scaled_d2(pts[i], pts[j], s);
        if (d2 < best) {
          best = d2;
          nearest = j;
        }
      }
      if (l < 0 || !joined || res.labels[nearest] != l) ++mismatches;
    } else {
      ++noise;
      if (l != -1) ++mismatches;
    }
  }
  CHECK(mismatches == 0);
  CHECK(res.num_noise == noise);
  CHECK(res.num_invalid == invalid);
  CHECK(res.num_dropped == 0);
  // Per-cluster summaries recomputed from the labels.
  int total = 0;
  for (int k = 0; k < res.num_clusters(); ++k) {
    const auto& cl = res.clusters[k];
    const auto mem = res.cluster_members(k);
    REQUIRE(static_cast<int>(mem.size()) == cl.size);
    CHECK(std::is_sorted(mem.begin(), mem.end()));
    Eigen::Vector4d sum = Eigen::Vector4d::Zero();
    Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e300), hi = -lo;
    int cores = 0;
    for (int i : mem) {
      CHECK(res.labels[i] == k);
      sum += pts[i];
      lo = lo.cwiseMin(pts[i].head<3>());
      hi = hi.cwiseMax(pts[i].head<3>());
      cores += res.core[i];
    }
    CHECK(cores == cl.core_points);
    CHECK(cores >= 1);
    CHECK((cl.centroid - sum.head<3>() / cl.size).norm() < 1e-9 * (1.0 + sum.norm()));
    CHECK(std::abs(cl.mean_radial_velocity - sum[3] / cl.size) < 1e-9 * (1.0 + std::abs(sum[3])));
    CHECK(cl.min == lo);
    CHECK(cl.max == hi);
    total += cl.size;
  }
  CHECK(total + res.num_noise + res.num_invalid + res.num_dropped == static_cast<int>(n));
  // Cluster ids follow the lowest member index.
  for (int k = 1; k < res.num_clusters(); ++k)
    CHECK(res.cluster_members(k - 1)[0] < res.cluster_members(k)[0]);
}

// Gaussian blobs plus uniform clutter in a box.
Cloud clustered_cloud(ars::Rng& rng, int n, int blobs, const Eigen::Vector4d& box, double spread) {
  Cloud pts;
  std::vector<Eigen::Vector4d> centres;
  for (int b = 0; b < blobs; ++b)
    centres.emplace_back(rng.uniform(0, box[0]), rng.uniform(0, box[1]), rng.uniform(0, box[2]),
                         rng.uniform(0, box[3]));
  for (int i = 0; i < n; ++i) {
    if (blobs > 0 && rng.uniform() < 0.6) {
      const auto& c = centres[static_cast<std::size_t>(i % blobs)];
      pts.emplace_back(c[0] + spread * rng.normal(), c[1] + spread * rng.normal(),
                       c[2] + 0.3 * spread * rng.normal(), c[3] + 0.5 * spread * rng.normal());
    } else {
      pts.emplace_back(rng.uniform(0, box[0]), rng.uniform(0, box[1]), rng.uniform(0, box[2]),
                       rng.uniform(0, box[3]));
    }
  }
  return pts;
}

}  // namespace

TEST_CASE("dbscan equals the brute-force reference on random clouds", "[perception][dbscan]") {
  Dbscan db;
  std::set<int> grids_seen;
  int cases = 0;
  for (std::uint64_t seed = 1; seed <= 4; ++seed) {
    ars::Rng rng(seed);
    for (int n : {1, 2, 3, 7, 31, 150, 600, 2000}) {
      if (n == 2000 && seed > 2) continue;  // keeps the O(n^2) reference within a second under ASan
      for (int shape = 0; shape < 5; ++shape) {
        DbscanSettings s;
        Cloud pts;
        switch (shape) {
          case 0:  // radar-like: wide in x, narrow in z, velocity spread
            s.eps = 1.0;
            s.scale = Eigen::Vector4d(2.0, 2.0, 2.0, 1.0);
            s.min_points = 3;
            pts = clustered_cloud(rng, n, 4, Eigen::Vector4d(200.0, 30.0, 2.0, 40.0), 1.0);
            break;
          case 1:  // uniform in a 4D cube, dense enough for chains
            s.eps = 0.9;
            s.min_points = 4;
            pts = clustered_cloud(rng, n, 0, Eigen::Vector4d::Constant(std::cbrt(n) * 1.5), 0.0);
            break;
          case 2:  // tight blobs, big eps relative to the box: few cells, many pairs
            s.eps = 2.5;
            s.scale = Eigen::Vector4d(1.0, 1.0, 0.5, 3.0);
            s.min_points = 6;
            pts = clustered_cloud(rng, n, 3, Eigen::Vector4d(10.0, 10.0, 2.0, 5.0), 0.7);
            break;
          case 3:  // dense 4D cube about 6 eps wide: at n = 2000 the full 4D grid pays off
            s.eps = 1.0;
            s.min_points = 12;
            pts = clustered_cloud(rng, n, 0, Eigen::Vector4d::Constant(5.5), 0.0);
            break;
          default:  // long thin line: strong 1D structure
            s.eps = 0.4;
            s.min_points = 2 + static_cast<int>(seed % 3);
            for (int i = 0; i < n; ++i)
              pts.emplace_back(rng.uniform(0, 0.5 * n), 0.1 * rng.normal(), 0.0, rng.uniform(-1, 1));
            break;
        }
        db.set_settings(s);
        const DbscanResult& res = db.run(pts);
        grids_seen.insert(db.grid_dimensions());
        INFO("seed " << seed << " n " << n << " shape " << shape << " grid " << db.grid_dimensions());
        check_against_reference(pts, s, res);
        ++cases;
      }
    }
  }
  CHECK(cases > 100);
  // Every grid layout (0 to 4 gridded dimensions) was compared with the reference. Should a
  // change of the cost model break this, adjust the shapes so that each layout stays covered.
  CHECK(grids_seen == std::set<int>{0, 1, 2, 3, 4});
}

TEST_CASE("dbscan partition does not depend on the input order", "[perception][dbscan]") {
  ars::Rng rng(77);
  DbscanSettings s;
  s.eps = 1.2;
  s.scale = Eigen::Vector4d(2.0, 2.0, 2.0, 1.0);
  s.min_points = 4;
  const Cloud pts = clustered_cloud(rng, 900, 6, Eigen::Vector4d(80.0, 20.0, 2.0, 10.0), 1.2);
  Dbscan db(s);
  const DbscanResult a = db.run(pts);
  REQUIRE(a.num_clusters() > 2);
  for (int trial = 0; trial < 5; ++trial) {
    std::vector<int> perm(pts.size());
    std::iota(perm.begin(), perm.end(), 0);
    for (std::size_t i = perm.size() - 1; i > 0; --i)
      std::swap(perm[i], perm[static_cast<std::size_t>(rng.uniform() * static_cast<double>(i + 1))]);
    Cloud shuffled;
    for (int p : perm) shuffled.push_back(pts[static_cast<std::size_t>(p)]);
    const DbscanResult& b = db.run(shuffled);
    REQUIRE(b.num_clusters() == a.num_clusters());
    // Same partition of all points (borders included: nearest-core is order independent).
    std::map<int, int> ab, ba;
    int bad = 0;
    for (std::size_t k = 0; k < perm.size(); ++k) {
      const int la = a.labels[static_cast<std::size_t>(perm[k])], lb = b.labels[k];
      if ((la < 0) != (lb < 0)) ++bad;
      if (la < 0 || lb < 0) continue;
      if (ab.emplace(la, lb).first->second != lb || ba.emplace(lb, la).first->second != la) ++bad;
      if (a.core[static_cast<std::size_t>(perm[k])] != b.core[k]) ++bad;
    }
    CHECK(bad == 0);
    CHECK(b.num_noise == a.num_noise);
  }
}

TEST_CASE("dbscan edge cases", "[perception][dbscan]") {
  SECTION("empty input") {
    Dbscan db;
    const auto& r = db.run(Cloud{});
    CHECK(r.labels.empty());
    CHECK(r.num_clusters() == 0);
    CHECK(r.num_noise == 0);
    CHECK(r.member_offsets.size() == 1);
  }
  SECTION("one point") {
    const Cloud one{Eigen::Vector4d(1, 2, 3, 4)};
    DbscanSettings s;
    s.min_points = 2;
    CHECK(Dbscan(s).run(one).labels == std::vector<int>{-1});
    s.min_points = 1;
    Dbscan db(s);
    const auto& r = db.run(one);
    REQUIRE(r.num_clusters() == 1);
    CHECK(r.labels[0] == 0);
    CHECK(r.core[0] == 1);
    CHECK(r.clusters[0].centroid == Eigen::Vector3d(1, 2, 3));
    CHECK(r.clusters[0].mean_radial_velocity == 4.0);
  }
  SECTION("all points identical") {
    const Cloud same(300, Eigen::Vector4d(5.0, -3.0, 0.5, 12.0));
    DbscanSettings s;
    s.min_points = 300;  // exactly n: every point counts all n, itself included
    Dbscan db(s);
    const auto& r = db.run(same);
    REQUIRE(r.num_clusters() == 1);
    CHECK(r.clusters[0].size == 300);
    CHECK(r.clusters[0].core_points == 300);
    CHECK(r.clusters[0].min == r.clusters[0].max);
    s.min_points = 301;
    db.set_settings(s);
    CHECK(db.run(same).num_noise == 300);
  }
  SECTION("min_points = 1: every point is a core point, clusters are eps-components") {
    ars::Rng rng(3);
    DbscanSettings s;
    s.min_points = 1;
    s.eps = 0.7;
    const Cloud pts = clustered_cloud(rng, 400, 3, Eigen::Vector4d(30, 30, 3, 3), 0.5);
    const DbscanResult r = Dbscan(s).run(pts);
    CHECK(r.num_noise == 0);
    CHECK(std::all_of(r.core.begin(), r.core.end(), [](std::uint8_t c) { return c == 1; }));
    check_against_reference(pts, s, r);
  }
  SECTION("eps boundary is inclusive") {
    const Cloud pts{Eigen::Vector4d(0, 0, 0, 0), Eigen::Vector4d(1, 0, 0, 0)};
    DbscanSettings s;
    s.eps = 1.0;
    s.min_points = 2;
    CHECK(Dbscan(s).run(pts).num_clusters() == 1);
  }
  SECTION("scale divides: 3 m apart is 1 scaled unit with scale 3") {
    const Cloud pts{Eigen::Vector4d(0, 0, 0, 0), Eigen::Vector4d(0, 3, 0, 0)};
    DbscanSettings s;
    s.min_points = 2;
    s.scale = Eigen::Vector4d(1, 3, 1, 1);
    CHECK(Dbscan(s).run(pts).num_clusters() == 1);
    s.scale = Eigen::Vector4d(3, 1, 1, 3);
    CHECK(Dbscan(s).run(pts).num_clusters() == 0);
  }
  SECTION("a far outlier does not break the grid") {
    ars::Rng rng(9);
    DbscanSettings s;
    Cloud pts = clustered_cloud(rng, 500, 5, Eigen::Vector4d(50, 50, 2, 5), 0.8);
    pts.emplace_back(1e12, -1e12, 0.0, 1e9);
    pts.emplace_back(-1e-300, 1e300, 0.0, 0.0);
    check_against_reference(pts, s, Dbscan(s).run(pts));
    // Finite points whose extent overflows a double: that dimension is simply not gridded.
    pts.emplace_back(0.0, -1.7e308, 1.7e308, 0.0);
    pts.emplace_back(0.0, 1.7e308, -1.7e308, 0.0);
    check_against_reference(pts, s, Dbscan(s).run(pts));
  }
}

TEST_CASE("dbscan labels non-finite points noise and counts them", "[perception][dbscan]") {
  ars::Rng rng(5);
  DbscanSettings s;
  s.eps = 1.0;
  s.min_points = 3;
  Cloud pts = clustered_cloud(rng, 300, 3, Eigen::Vector4d(20, 20, 2, 4), 0.6);
  const Cloud clean = pts;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  // Bad points spliced in at known positions; one sits right on a cluster except for v_r.
  pts.insert(pts.begin() + 10, Eigen::Vector4d(nan, 0, 0, 0));
  pts.insert(pts.begin() + 50, Eigen::Vector4d(pts[60][0], pts[60][1], pts[60][2], inf));
  pts.push_back(Eigen::Vector4d(0, 0, -inf, 0));
  Dbscan db(s);
  const DbscanResult r = db.run(pts);
  CHECK(r.num_invalid == 3);
  CHECK(r.labels[10] == -1);
  CHECK(r.labels[50] == -1);
  CHECK(r.labels.back() == -1);
  check_against_reference(pts, s, r);
  // The finite points cluster exactly as if the bad ones were absent.
  const DbscanResult& c = db.run(clean);
  std::vector<int> kept;
  for (std::size_t i = 0; i < pts.size(); ++i)
    if (i != 10 && i != 50 && i + 1 != pts.size()) kept.push_back(r.labels[i]);
  CHECK(kept == c.labels);
  // A scaled value that overflows is just as invalid.
  DbscanSettings tiny = s;
  tiny.scale = Eigen::Vector4d(1e-300, 1, 1, 1);
  const Cloud big{Eigen::Vector4d(1e10, 0, 0, 0), Eigen::Vector4d(0, 0, 0, 0)};
  CHECK(Dbscan(tiny).run(big).num_invalid == 1);
}

TEST_CASE("dbscan rejects bad settings, naming the field", "[perception][dbscan]") {
  const auto bad = [](auto mutate) {
    DbscanSettings s;
    mutate(s);
    return s;
  };
  using Catch::Matchers::Contains;
  CHECK_THROWS_WITH(Dbscan(bad([](DbscanSettings& s) { s.eps = 0.0; })), Contains("eps"));
  CHECK_THROWS_WITH(Dbscan(bad([](DbscanSettings& s) { s.eps = -1.0; })), Contains("eps"));
  CHECK_THROWS_WITH(Dbscan(bad([](DbscanSettings& s) { s.eps = std::nan(""); })), Contains("eps"));
  CHECK_THROWS_WITH(Dbscan(bad([](DbscanSettings& s) { s.min_points = 0; })), Contains("min_points"));
  CHECK_THROWS_WITH(Dbscan(bad([](DbscanSettings& s) { s.scale[3] = 0.0; })), Contains("scale.3 = 0.000000"));
  CHECK_THROWS_WITH(Dbscan(bad([](DbscanSettings& s) { s.scale[1] = -2.0; })), Contains("scale.1 = -2.000000"));
  CHECK_THROWS_WITH(Dbscan(bad([](DbscanSettings& s) { s.scale[0] = std::nan(""); })), Contains("scale.0 = nan"));
  CHECK_THROWS_WITH(Dbscan(bad([](DbscanSettings& s) { s.scale[2] = 1e-310; })), Contains("scale.2 = 1e-310"));
  CHECK_THROWS_WITH(Dbscan(bad([](DbscanSettings& s) { s.min_cluster_size = 0; })),
                    Contains("min_cluster_size"));
  CHECK_THROWS_AS(Dbscan(bad([](DbscanSettings& s) { s.eps = 0.0; })), ars::InputError);
  CHECK_THROWS_WITH(Dbscan(bad([](DbscanSettings& s) { s.eps = std::numeric_limits<double>::infinity(); })),
                    Contains("eps"));
  Dbscan db;
  CHECK_THROWS_AS(db.set_settings(bad([](DbscanSettings& s) { s.min_points = -3; })), ars::InputError);
  CHECK(db.settings().min_points == DbscanSettings{}.min_points);  // unchanged after the throw
}

TEST_CASE("dbscan rejects an eps whose square underflows or overflows", "[perception][dbscan]") {
  // eps^2 must be a normal double: 2^-511 <= eps < 2^512. Beyond, eps^2 is 0, a subnormal
  // short of precision or inf, and the answer would depend on the grid the cost model picks.
  using Catch::Matchers::Contains;
  const auto with_eps = [](double eps) {
    DbscanSettings s;
    s.eps = eps;
    return s;
  };
  const double lo = 0x1p-511, hi = 0x1.fffffffffffffp+511;
  CHECK(lo * lo == std::numeric_limits<double>::min());
  CHECK(std::isfinite(hi * hi));
  CHECK(std::nextafter(lo, 0.0) * std::nextafter(lo, 0.0) < std::numeric_limits<double>::min());
  CHECK_FALSE(std::isfinite(std::nextafter(hi, 1e300) * std::nextafter(hi, 1e300)));
  CHECK(ars::perception::kDbscanMinEps == lo);
  CHECK(ars::perception::kDbscanMaxEps == hi);
  CHECK_NOTHROW(Dbscan(with_eps(lo)));
  CHECK_NOTHROW(Dbscan(with_eps(hi)));
  for (double eps : {std::nextafter(lo, 0.0), 1e-160, 1e-300, std::nextafter(hi, 1e300), 1e155, 1e300}) {
    INFO("eps " << eps);
    CHECK_THROWS_AS(Dbscan(with_eps(eps)), ars::InputError);
  }
  // The message names the value (1e-160 must not print as 0.000000) and the range.
  CHECK_THROWS_WITH(Dbscan(with_eps(1e-160)),
                    Catch::StartsWith("DbscanSettings: ") && Contains("eps = 1e-160 is outside [1.49167e-154, 1.34078e+154]"));
  CHECK_THROWS_WITH(Dbscan(with_eps(3e154)), Contains("eps = 3e+154"));
  // At the ends of the range the answers are still exact: two points eps apart are neighbours.
  for (double eps : {lo, hi}) {
    const Cloud pts{Eigen::Vector4d(0, 0, 0, 0), Eigen::Vector4d(eps, 0, 0, 0),
                    Eigen::Vector4d(0, 0, 0, 3.0 * eps)};
    DbscanSettings s = with_eps(eps);
    s.min_points = 2;
    const auto r = ars::perception::dbscan(pts, s);
    INFO("eps " << eps);
    CHECK(r.num_clusters() == 1);
    CHECK(r.labels == std::vector<int>{0, 0, -1});
  }
}

TEST_CASE("min_cluster_size drops clusters whose borders were claimed elsewhere", "[perception][dbscan]") {
  // Core a at the origin has exactly 4 points within eps = 1 (itself and b, c, d at 0.9), but
  // each of b, c, d is nearer (0.8) to a core of its own outer cluster, which claims it. a's
  // cluster ends up with one member although a is a core point with min_points = 4 neighbours.
  std::vector<RadarPoint> pts{{0, 0, 0, 0}};
  const Eigen::Vector2d dirs[3] = {{1, 0}, {-1, 0}, {0, 1}};
  for (const auto& u : dirs) {
    const Eigen::Vector2d w(-u.y(), u.x());
    const Eigen::Vector2d b = 0.9 * u, e = 1.7 * u, p1 = 2.3 * u + 0.3 * w, p2 = 2.3 * u - 0.3 * w;
    for (const auto& p : {b, e, p1, p2}) pts.push_back({p.x(), p.y(), 0.0, 0.0});
  }
  DbscanSettings s;
  s.eps = 1.0;
  s.min_points = 4;
  Dbscan db(s);
  const DbscanResult all = db.run(pts);
  REQUIRE(all.num_clusters() == 4);
  CHECK(all.labels[0] == 0);
  CHECK(all.clusters[0].size == 1);
  CHECK(all.clusters[0].core_points == 1);
  for (int k = 1; k < 4; ++k) CHECK(all.clusters[k].size == 4);
  s.min_cluster_size = s.min_points;
  db.set_settings(s);
  const DbscanResult& kept = db.run(pts);
  REQUIRE(kept.num_clusters() == 3);
  CHECK(kept.labels[0] == -1);
  CHECK(kept.core[0] == 1);
  CHECK(kept.num_dropped == 1);
  CHECK(kept.num_noise == 0);
  for (int k = 0; k < 3; ++k) CHECK(kept.clusters[k].size == 4);
  CHECK(kept.member_offsets.back() == 12);
}

TEST_CASE("dbscan adapts any container through PointTraits", "[perception][dbscan]") {
  ars::Rng rng(11);
  const Cloud pts = clustered_cloud(rng, 200, 3, Eigen::Vector4d(20, 20, 2, 4), 0.6);
  std::vector<RadarPoint> radar;
  std::vector<std::array<double, 4>> arrays;
  for (const auto& p : pts) {
    radar.push_back({p[0], p[1], p[2], p[3]});
    arrays.push_back({p[0], p[1], p[2], p[3]});
  }
  DbscanSettings s;
  Dbscan db(s);
  const std::vector<int> ref = db.run(pts).labels;
  CHECK(db.run(radar).labels == ref);
  CHECK(db.run(arrays).labels == ref);
  CHECK(db.run(std::span<const RadarPoint>(radar)).labels == ref);
  CHECK(ars::perception::dbscan(radar, s).labels == ref);
}

// A user type with its own traits: structure-of-arrays storage.
namespace {
struct SoaCloud {
  std::vector<double> x, y, z, v;
};
}  // namespace
template <>
struct ars::perception::PointTraits<SoaCloud> {
  static std::size_t size(const SoaCloud& c) { return c.x.size(); }
  static Eigen::Vector4d point(const SoaCloud& c, std::size_t i) { return {c.x[i], c.y[i], c.z[i], c.v[i]}; }
};

TEST_CASE("dbscan accepts a user-specialised PointTraits", "[perception][dbscan]") {
  ars::Rng rng(12);
  const Cloud pts = clustered_cloud(rng, 150, 2, Eigen::Vector4d(15, 15, 2, 4), 0.6);
  SoaCloud soa;
  for (const auto& p : pts) {
    soa.x.push_back(p[0]);
    soa.y.push_back(p[1]);
    soa.z.push_back(p[2]);
    soa.v.push_back(p[3]);
  }
  static_assert(ars::perception::PointCloud<SoaCloud>);
  static_assert(!ars::perception::PointCloud<std::vector<double>>);
  Dbscan db;
  const std::vector<int> ref = db.run(pts).labels;
  CHECK(db.run(soa).labels == ref);
}

// Realistic radar frames with walls: see radar_model_frames.hpp.

TEST_CASE("dbscan equals the brute force on radar-model frames with walls", "[perception][dbscan]") {
  const DbscanSettings s = ars::perception::PipelineSettings{}.dbscan;
  Dbscan db(s);
  for (const char* name : {"lvms", "road"}) {
    for (const Cloud& frame : ars::test::radar_model_frames<Eigen::Vector4d>(name, 2)) {
      REQUIRE(frame.size() == 800);
      const DbscanResult& r = db.run(frame);
      INFO(name << ": " << r.num_clusters() << " clusters, grid " << db.grid_dimensions());
      CHECK(r.num_clusters() > 20);  // the walls break into many chains
      check_against_reference(frame, s, r);
    }
  }
}

TEST_CASE("dbscan equals the brute force when the pairs outgrow the pair store", "[perception][dbscan]") {
  // Pairs per point, roughly: spread 0.25 ~280 (more than the 32 the store may grow to: the
  // grid is searched twice), 1.2 ~11 (more than the 8 reserved: the store grows once), 4.0
  // ~0.1; then the dense ball again with the grown store.
  ars::Rng rng(31);
  DbscanSettings s;
  s.eps = 1.0;
  s.min_points = 5;
  Dbscan db(s);
  db.reserve(600);
  for (double spread : {0.25, 1.2, 4.0, 0.25}) {
    Cloud pts;
    for (int i = 0; i < 600; ++i)
      pts.emplace_back(spread * rng.normal(), spread * rng.normal(), 0.3 * spread * rng.normal(), spread * rng.normal());
    INFO("spread " << spread);
    check_against_reference(pts, s, db.run(pts));
  }
}
