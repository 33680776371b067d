// DBSCAN built with -ffp-contract=fast -march=native (this file only; see CMakeLists.txt).
// The header is compiled with its user's flags, so its neighbour test and its nearest-core
// choice must give the answers of IEEE double arithmetic without fused multiply-add (what
// scikit-learn and the O(n^2) reference in tests/perception compute) whatever the compiler
// fuses. Each case is built so that a fused evaluation of dx*dx + dy*dy + dz*dz + dv*dv in
// this translation unit decides differently from the unfused one.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <vector>

#include "ars/core/rng.hpp"
#include "ars/perception/dbscan.hpp"

using ars::perception::Dbscan;
using ars::perception::DbscanSettings;
using Cloud = std::vector<Eigen::Vector4d>;

namespace {

// A value the optimiser cannot see, so that nothing below is folded at compile time (constant
// folding would round each operation separately and hide the fusing).
double opaque(double x) {
  volatile double v = x;
  return v;
}

// The squared distance as this translation unit's flags compile it: fused where the CPU has
// FMA. The same expression as the header's fast path.
double fused_d2(const Eigen::Vector4d& a, const Eigen::Vector4d& b) {
  const double dx = a[0] - b[0], dy = a[1] - b[1], dz = a[2] - b[2], dv = a[3] - b[3];
  return dx * dx + dy * dy + dz * dz + dv * dv;
}

// The reference: four rounded squares summed in order, every intermediate through a volatile
// so that no flag can fuse a product into the next addition.
double ieee_d2(const Eigen::Vector4d& a, const Eigen::Vector4d& b) {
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

constexpr bool kFusing =
#if defined(__FMA__) || defined(__ARM_FEATURE_FMA)
    true;
#else
    false;
#endif

// Whether this translation unit really fuses the header's expression for the squared distance:
// an FMA target is not enough, the compiler may also vectorise the sum (no fusing at all). The
// cases that need a fused evaluation to differ are only counted when it does.
bool tu_fuses_d2() {
  return fused_d2({opaque(0.9), opaque(1.8), 0.0, 0.0}, Eigen::Vector4d::Zero()) == 4.05;
}

}  // namespace

TEST_CASE("this translation unit fuses multiply-adds", "[perception][dbscan][fp_contract]") {
  const double a = opaque(0.9), b = opaque(1.8);
  if (!kFusing) {
    WARN("no FMA in this build's target: the cases below run, but nothing is fused");
    return;
  }
  // Unfused: 0.81 + 3.24 rounds to 4.050000000000001; fma(0.9, 0.9, 3.24) and
  // fma(1.8, 1.8, 0.81) both give 4.05.
  CHECK(a * a + b * b == 4.05);
  CHECK(ieee_d2({a, b, 0, 0}, {0, 0, 0, 0}) == 4.050000000000001);
  // The header's four-term form too, or the tests below could not fail (GCC -O2 and clang -O1
  // with -ffp-contract=fast -march=native both fuse it).
  CHECK(tu_fuses_d2());
}

TEST_CASE("dbscan at exactly eps: the issue's pair is two noise points under any contraction",
          "[perception][dbscan][fp_contract]") {
  // |p - q|^2 = 0.81 + 3.24 = 4.050000000000001 unfused, 4.05 fused; eps^2 rounds to 4.05.
  // scikit-learn (every algorithm) and the unfused arithmetic: not neighbours.
  const Cloud pts{{0.0, 0.0, 0.0, 0.0}, {0.9, 1.8, 0.0, 0.0}};
  DbscanSettings s;
  s.eps = opaque(2.0124611797498106);
  s.min_points = 2;
  REQUIRE(s.eps * s.eps == 4.05);
  const auto r = ars::perception::dbscan(pts, s);
  CHECK(r.num_clusters() == 0);
  CHECK(r.labels == std::vector<int>{-1, -1});
  CHECK(r.num_noise == 2);
  // One ulp more eps (eps^2 = 4.050000000000002) and they are neighbours.
  s.eps = std::nextafter(s.eps, 10.0);
  CHECK(ars::perception::dbscan(pts, s).num_clusters() == 1);
}

TEST_CASE("dbscan neighbour test on pairs a few ulps from eps matches unfused arithmetic",
          "[perception][dbscan][fp_contract]") {
  // A hub at the origin and up to 8 points at distance ~eps = 1 from it, near the +-axes (so
  // more than eps from each other): with min_points = 2 a point is in the hub's cluster exactly
  // when it is within eps of the hub. Each point is nudged by ulps until the fused and the
  // unfused sum fall on different sides of eps^2 = 1.
  ars::Rng rng(2024);
  DbscanSettings s;
  s.eps = 1.0;
  s.min_points = 2;
  Dbscan db(s);
  const Eigen::Vector4d hub = Eigen::Vector4d::Zero();
  int flips = 0, checked = 0, mismatches = 0;
  for (int run = 0; run < 40; ++run) {
    Cloud pts{hub};
    std::vector<bool> within;
    for (int k = 0; k < 8; ++k) {
      Eigen::Vector4d best = Eigen::Vector4d::Zero();
      bool found = false;
      for (int tries = 0; tries < 200 && !found; ++tries) {
        Eigen::Vector4d v(0.05 * rng.normal(), 0.05 * rng.normal(), 0.05 * rng.normal(), 0.05 * rng.normal());
        v[k / 2] = (k % 2 == 0 ? 1.0 : -1.0) * (1.0 + 0.1 * std::abs(rng.normal()));
        v /= std::sqrt(ieee_d2(v, hub));
        best = v;
        for (int nudge = -3; nudge <= 3 && !found; ++nudge) {
          Eigen::Vector4d w = v;
          for (int u = 0; u < std::abs(nudge); ++u) w[0] = std::nextafter(w[0], nudge > 0 ? 2.0 : -2.0);
          if ((fused_d2(w, hub) <= 1.0) != (ieee_d2(w, hub) <= 1.0)) {
            best = w;
            found = true;
          }
        }
      }
      flips += found ? 1 : 0;
      pts.push_back(best);
      within.push_back(ieee_d2(best, hub) <= 1.0);
    }
    for (std::size_t i = 1; i < pts.size(); ++i)  // the points reach the hub only, not each other
      for (std::size_t j = 1; j < i; ++j) REQUIRE(ieee_d2(pts[i], pts[j]) > 1.2);  // well past eps^2
    const auto& r = db.run(pts);
    const bool any = std::find(within.begin(), within.end(), true) != within.end();
    for (std::size_t k = 0; k < within.size(); ++k) {
      const bool joined = any && r.labels[k + 1] == r.labels[0] && r.labels[0] >= 0;
      mismatches += joined != within[k] ? 1 : 0;
      ++checked;
    }
  }
  INFO(flips << " of " << checked << " points sit where fusing flips the answer");
  CHECK(mismatches == 0);
  if (tu_fuses_d2()) CHECK(flips > checked / 4);
}

TEST_CASE("dbscan nearest-core choice on a tie is the same under any contraction",
          "[perception][dbscan][fp_contract]") {
  // Border B at the origin, cores C1 = (a, b, 0, 0) and C2 = (0, 0, a, b) or (0, 0, b, a):
  // unfused, both
  // squared distances are fl(fl(a^2) + fl(b^2)), a tie that goes to the core with the lower
  // input index. Fused, they are fl(a^2 + fl(b^2)) and fl(b^2 + fl(a^2)) in some order, which
  // differ for the (a, b) picked here. Each core gets three supporters further out (so it is a
  // core with min_points = 4 and B, with only C1 and C2 in reach, is not).
  ars::Rng rng(99);
  DbscanSettings s;
  s.eps = 1.0;
  s.min_points = 4;
  Dbscan db(s);
  int fused_differs = 0, cases = 0;
  for (int trial = 0; trial < 2000 && cases < 20; ++trial) {
    const double ang = rng.uniform(0.2, 1.3), len = rng.uniform(0.8, 0.95);
    const double a = len * std::cos(ang), b = len * std::sin(ang);
    const Eigen::Vector4d B = Eigen::Vector4d::Zero(), C1(a, b, 0, 0);
    // Whichever order the compiler fuses in, one of these two differs from C1 when fused.
    Eigen::Vector4d C2(0, 0, a, b);
    if (fused_d2(C1, B) == fused_d2(C2, B)) C2 = Eigen::Vector4d(0, 0, b, a);
    REQUIRE(ieee_d2(C1, B) == ieee_d2(C2, B));
    if (tu_fuses_d2() && fused_d2(C1, B) == fused_d2(C2, B)) continue;  // no flip to catch here
    fused_differs += fused_d2(C1, B) != fused_d2(C2, B) ? 1 : 0;
    ++cases;
    for (int order = 0; order < 2; ++order) {
      const Eigen::Vector4d& first = order == 0 ? C1 : C2;
      const Eigen::Vector4d& second = order == 0 ? C2 : C1;
      Cloud pts{B, first, second};
      for (const Eigen::Vector4d& c : {first, second}) {
        const Eigen::Vector4d dir = c / std::sqrt(ieee_d2(c, B));
        for (double t : {0.3, 0.6, 0.9}) pts.push_back(c + t * dir);
      }
      const auto& r = db.run(pts);
      INFO("a " << a << " b " << b << " order " << order);
      REQUIRE(r.num_clusters() == 2);
      CHECK(r.core[0] == 0);
      CHECK(r.labels[0] == r.labels[1]);  // the tie goes to input index 1
    }
  }
  CHECK(cases == 20);
  if (tu_fuses_d2()) CHECK(fused_differs == cases);
}

TEST_CASE("dbscan with fused arithmetic equals the unfused brute force on random clouds",
          "[perception][dbscan][fp_contract]") {
  // Borders, cores and clusters over whole clouds, against an O(n^2) reference on ieee_d2.
  ars::Rng rng(7);
  for (int n : {50, 400}) {
    Cloud pts;
    for (int i = 0; i < n; ++i)
      pts.emplace_back(rng.uniform(0, 12), rng.uniform(0, 12), rng.uniform(0, 1), rng.uniform(-2, 2));
    DbscanSettings s;
    s.eps = 1.1;
    s.min_points = 4;
    s.scale = Eigen::Vector4d(2.0, 2.0, 2.0, 1.0);
    const auto r = ars::perception::dbscan(pts, s);
    Cloud q;
    for (const auto& p : pts) q.push_back(p.cwiseProduct(s.scale.cwiseInverse()));
    const double e2 = s.eps * s.eps;
    std::vector<int> count(static_cast<std::size_t>(n), 0);
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < n; ++j) count[static_cast<std::size_t>(i)] += ieee_d2(q[i], q[j]) <= e2 ? 1 : 0;
    int bad = 0;
    for (int i = 0; i < n; ++i) {
      const bool core = count[static_cast<std::size_t>(i)] >= s.min_points;
      bad += (r.core[static_cast<std::size_t>(i)] != 0) != core ? 1 : 0;
      // A border joins the cluster of its nearest core (ties: lower index); noise has none.
      int nearest = -1;
      double best = 0.0;
      for (int j = 0; j < n && !core; ++j) {
        if (count[static_cast<std::size_t>(j)] < s.min_points) continue;
        const double d2 = ieee_d2(q[i], q[j]);
        if (d2 <= e2 && (nearest < 0 || d2 < best)) {
          nearest = j;
          best = d2;
        }
      }
      if (!core) {
        const int want = nearest < 0 ? -1 : r.labels[static_cast<std::size_t>(nearest)];
        bad += r.labels[static_cast<std::size_t>(i)] != want ? 1 : 0;
      }
    }
    INFO("n " << n);
    CHECK(bad == 0);
  }
}
