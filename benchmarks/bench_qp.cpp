// Goldfarb–Idnani QP solver on the two problem shapes it exists for:
//  (1) a lateral MPC: N = 40..80 stages, tridiagonal G, box bounds and 2N sparse rate rows,
//      solved at 50-100 Hz on a reference that advances each step, cold and warm-started;
//  (2) a raceline: n = 1950 stations (Monza 5.8 km at 3 m), tridiagonal-periodic G, box bounds
//      on every station and 2n three-point curvature rows, cold start.
// The problems are synthetic but shaped like the real ones (see the builders).
#include <benchmark/benchmark.h>

#include <cmath>
#include <vector>

#include "ars/core/scalar.hpp"
#include "ars/optim/banded_ipm.hpp"
#include "ars/optim/qp.hpp"

namespace {
using ars::optim::ActiveConstraint;
using ars::optim::BandedIpm;
using ars::optim::BandedRows;
using ars::optim::QpSolver;
using ars::optim::QpStatus;
using ars::optim::SparseRowMatrix;
using ars::optim::SymmetricBandedMatrix;
using Eigen::MatrixXd;
using Eigen::VectorXd;

// Lateral MPC over N stages: x_i the lateral offset [m] at stage i. Tracking weight 1, smoothness
// weight 4 on (x_i - x_{i-1}), corridor |x_i| <= 1.5 m, rate |x_i - x_{i-1}| <= 0.12 m per stage
// (x_{-1} = 0: the current offset). The linear term tracks a reference sin(0.25 i + phase) of
// amplitude 2.5 m, which leaves the corridor: bounds and rate rows become active.
struct Mpc {
  int n = 0;
  SymmetricBandedMatrix G;
  SparseRowMatrix Ain;
  MatrixXd Ain_dense;
  VectorXd bin, lo, hi;
  std::vector<VectorXd> a;  // one linear term per control step (the reference moves on)
};

Mpc make_mpc(int n, int steps) {
  Mpc m;
  m.n = n;
  m.G = SymmetricBandedMatrix(n, 1, false);
  for (int i = 0; i < n; ++i) {
    m.G.set(i, i, 1.0 + 2.0 * 4.0);
    if (i + 1 < n) m.G.set(i, i + 1, -4.0);
  }
  std::vector<Eigen::Triplet<double>> t;
  for (int i = 0; i < n; ++i) {
    t.emplace_back(2 * i, i, -1.0);
    t.emplace_back(2 * i + 1, i, 1.0);
    if (i > 0) {
      t.emplace_back(2 * i, i - 1, 1.0);
      t.emplace_back(2 * i + 1, i - 1, -1.0);
    }
  }
  m.Ain.resize(2 * n, n);
  m.Ain.setFromTriplets(t.begin(), t.end());
  m.Ain_dense = MatrixXd(m.Ain);
  m.bin = VectorXd::Constant(2 * n, -0.12);
  m.lo = VectorXd::Constant(n, -1.5);
  m.hi = VectorXd::Constant(n, 1.5);
  for (int k = 0; k < steps; ++k) {
    VectorXd a(n);
    const double phase = 0.02 * k;  // 50 Hz at ~1 stage per 12 steps
    for (int i = 0; i < n; ++i) a(i) = -2.5 * std::sin(0.25 * i + phase);
    m.a.push_back(a);
  }
  return m;
}

void BM_MpcQp(benchmark::State& st) {
  const int n = static_cast<int>(st.range(0));
  const bool warm = st.range(1) != 0;
  const bool dense_rows = st.range(2) != 0;
  const Mpc m = make_mpc(n, 64);
  QpSolver qp(n, 0, 2 * n);
  if (!qp.set_hessian(m.G)) st.SkipWithError("set_hessian failed");
  const MatrixXd none(0, n);
  const VectorXd nv(0);
  std::size_t k = 0;
  double iterations = 0, active = 0, solves = 0;
  for (auto _ : st) {
    const VectorXd& a = m.a[k++ % m.a.size()];
    const std::span<const ActiveConstraint> ws =
        warm ? std::span<const ActiveConstraint>(qp.result().active_set) : std::span<const ActiveConstraint>();
    const auto& r = dense_rows ? qp.solve(a, none, nv, m.Ain_dense, m.bin, m.lo, m.hi, ws)
                               : qp.solve(a, none, nv, m.Ain, m.bin, m.lo, m.hi, ws);
    if (r.status != QpStatus::Optimal) st.SkipWithError("MPC QP not optimal");
    iterations += r.iterations;
    active += static_cast<double>(r.active_set.size());
    solves += 1;
    benchmark::DoNotOptimize(r.x.data());
  }
  st.counters["iterations"] = iterations / solves;
  st.counters["active"] = active / solves;
}
// args: n, warm, dense rows
BENCHMARK(BM_MpcQp)
    ->ArgNames({"n", "warm", "dense_rows"})
    ->Args({40, 0, 0})
    ->Args({40, 1, 0})
    ->Args({80, 0, 0})
    ->Args({80, 1, 0})
    ->Args({80, 0, 1})
    ->Args({80, 1, 1})
    ->Args({120, 0, 0})
    ->Args({120, 1, 0})
    ->Unit(benchmark::kMicrosecond);

// Raceline: n stations ds apart on a closed loop, alpha_i the lateral shift [m]. The reference
// curvature is a Monza-like sequence of corners (two chicanes, Lesmo 1 and 2, Ascari, Parabolica)
// as smooth bumps. Objective: smoothness sum (alpha_{i+1} - alpha_i)^2 / ds^2 + 1e-4 sum alpha^2
// (tridiagonal with the periodic corner) minus w sum kappa_ref,i alpha_i, which pulls the line to
// the inside of every corner. Box: |alpha_i| <= 4.5 m. Curvature rows (3 nonzeros, periodic):
// |kappa_ref,i + (alpha_{i-1} - 2 alpha_i + alpha_{i+1}) / ds^2| <= kappa_max.
struct Raceline {
  int n = 0;
  SymmetricBandedMatrix G;
  SparseRowMatrix Ain;
  VectorXd a, bin, lo, hi;
};

Raceline make_raceline(int n = 1950, double ds = 3.0) {
  Raceline r;
  r.n = n;
  const double L = n * ds;
  struct Corner {
    double s, half_len, kappa;
  };
  // position [m], half length [m], peak curvature [1/m] (left > 0)
  const std::vector<Corner> corners = {
      {700, 25, 1.0 / 30},   {760, 25, -1.0 / 30},  {1600, 120, 1.0 / 200}, {2150, 30, -1.0 / 35},
      {2230, 30, 1.0 / 35},  {2600, 60, 1.0 / 60},  {2950, 50, 1.0 / 50},   {3900, 35, -1.0 / 45},
      {3980, 40, 1.0 / 60},  {4060, 35, 1.0 / 50},  {5100, 140, 1.0 / 90},
  };
  VectorXd kref = VectorXd::Zero(n);
  for (int i = 0; i < n; ++i) {
    const double s = i * ds;
    for (const Corner& c : corners) {
      double d = std::remainder(s - c.s, L);
      if (std::abs(d) < c.half_len) {
        const double w = std::cos(0.5 * ars::kPi * d / c.half_len);
        kref(i) += c.kappa * w * w;
      }
    }
  }
  const double ids2 = 1.0 / (ds * ds);
  r.G = SymmetricBandedMatrix(n, 1, true);
  for (int i = 0; i < n; ++i) {
    r.G.set(i, i, 2.0 * ids2 + 1e-4);
    r.G.set(i, (i + 1) % n, -ids2);
  }
  r.a = -1.0 * kref;
  r.lo = VectorXd::Constant(n, -4.5);
  r.hi = VectorXd::Constant(n, 4.5);
  const double kmax = 0.9 / 30.0;
  std::vector<Eigen::Triplet<double>> t;
  r.bin.resize(2 * n);
  for (int i = 0; i < n; ++i) {
    const int im = (i + n - 1) % n, ip = (i + 1) % n;
    // kappa_i <= kmax:  -(D2 alpha)_i >= kref_i - kmax
    t.emplace_back(2 * i, im, -ids2);
    t.emplace_back(2 * i, i, 2.0 * ids2);
    t.emplace_back(2 * i, ip, -ids2);
    r.bin(2 * i) = kref(i) - kmax;
    // kappa_i >= -kmax:  (D2 alpha)_i >= -kmax - kref_i
    t.emplace_back(2 * i + 1, im, ids2);
    t.emplace_back(2 * i + 1, i, -2.0 * ids2);
    t.emplace_back(2 * i + 1, ip, ids2);
    r.bin(2 * i + 1) = -kmax - kref(i);
  }
  r.Ain.resize(2 * n, n);
  r.Ain.setFromTriplets(t.begin(), t.end());
  return r;
}

void BM_RacelineQpCold(benchmark::State& st) {
  const Raceline r = make_raceline();
  QpSolver qp(r.n, 0, 2 * r.n);
  if (!qp.set_hessian(r.G)) st.SkipWithError("set_hessian failed");
  const MatrixXd none(0, r.n);
  const VectorXd nv(0);
  int iterations = 0;
  std::size_t active = 0;
  for (auto _ : st) {
    const auto& res = qp.solve(r.a, none, nv, r.Ain, r.bin, r.lo, r.hi);
    if (res.status != QpStatus::Optimal) st.SkipWithError("raceline QP not optimal");
    iterations = res.iterations;
    active = res.active_set.size();
    benchmark::DoNotOptimize(res.x.data());
  }
  st.counters["iterations"] = iterations;
  st.counters["active"] = static_cast<double>(active);
}
BENCHMARK(BM_RacelineQpCold)->Unit(benchmark::kMillisecond)->Iterations(1);

// The one-off factorisation the raceline reuses: banded-periodic Cholesky plus J0 = L^{-T}.
void BM_RacelineSetHessian(benchmark::State& st) {
  const Raceline r = make_raceline();
  QpSolver qp(r.n, 0, 2 * r.n);
  for (auto _ : st) benchmark::DoNotOptimize(qp.set_hessian(r.G));
}
BENCHMARK(BM_RacelineSetHessian)->Unit(benchmark::kMillisecond);

// The same raceline QP through the banded interior-point method (what optimise_min_curvature
// uses on banded problems): the rows as a 3-point stencil with both limits.
void BM_RacelineQpIpm(benchmark::State& st) {
  const Raceline r = make_raceline();
  const double ids2 = 1.0 / 9.0, kmax = 0.9 / 30.0;
  BandedRows C;
  C.b = 1;
  C.w.resize(r.n, 3);
  VectorXd cl(r.n), cu(r.n);
  for (int i = 0; i < r.n; ++i) {
    C.w(i, 0) = ids2;  // kappa_i = kref_i + (D2 alpha)_i within +-kmax
    C.w(i, 1) = -2.0 * ids2;
    C.w(i, 2) = ids2;
    const double kref = -r.a(i);
    cl(i) = -kmax - kref;
    cu(i) = kmax - kref;
  }
  // BandedRows need G's bandwidth >= 2b: widen the tridiagonal G to a pentadiagonal pattern.
  SymmetricBandedMatrix G(r.n, 2, true);
  for (int i = 0; i < r.n; ++i) {
    G.set(i, i, r.G(i, i));
    G.set(i, (i + 1) % r.n, r.G(i, (i + 1) % r.n));
  }
  BandedIpm ipm;
  int iterations = 0;
  for (auto _ : st) {
    const auto& res = ipm.solve(G, r.a, r.lo, r.hi, C, cl, cu);
    if (res.status != QpStatus::Optimal) st.SkipWithError("raceline IPM not optimal");
    iterations = res.iterations;
    benchmark::DoNotOptimize(res.x.data());
  }
  st.counters["iterations"] = iterations;
}
BENCHMARK(BM_RacelineQpIpm)->Unit(benchmark::kMillisecond);
}  // namespace
