// Goldfarb–Idnani QP solver against independent references: the KKT conditions themselves,
// brute-force enumeration of active sets, closed-form solutions, and dense-vs-banded paths.
//
// Tolerances. The random problems have O(1) data and well-conditioned G (eigenvalues in
// [0.1, ~4]), so a backward-stable method leaves residuals near eps * cond * (number of
// orthogonal updates) ~ 1e-16 * 40 * 200 ~ 1e-12. The 1e-9 bound keeps a 1000x margin for that
// rounding while any algorithmic mistake (a wrong active set, a wrong sign) shows up at 1e-3 or
// worse. The solver's own feasibility_tol (1e-10, a distance) allows inactive constraints to be
// violated by at most 1e-10 * ||row||, ||row|| <= sqrt(60) here, i.e. < 1e-9.
//
// Allocation-freedom of QpSolver::solve() is tested in tests/control/test_qp_alloc.cpp, in the
// program whose Eigen counts its heap allocations (tests/optim/eigen_malloc_guard.hpp).
#include <catch2/catch.hpp>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <vector>

#include "ars/core/scalar.hpp"
#include "ars/optim/banded.hpp"
#include "ars/optim/qp.hpp"

using namespace ars::optim;
using Eigen::MatrixXd;
using Eigen::VectorXd;

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

struct Rng {
  std::mt19937_64 g;
  explicit Rng(std::uint64_t seed) : g(seed) {}
  double uni(double lo = -1.0, double hi = 1.0) { return std::uniform_real_distribution<double>(lo, hi)(g); }
  int integer(int lo, int hi) { return std::uniform_int_distribution<int>(lo, hi)(g); }
  MatrixXd mat(Eigen::Index r, Eigen::Index c) {
    MatrixXd m(r, c);
    for (Eigen::Index j = 0; j < c; ++j)
      for (Eigen::Index i = 0; i < r; ++i) m(i, j) = uni();
    return m;
  }
  VectorXd vec(Eigen::Index n, double lo = -1.0, double hi = 1.0) {
    VectorXd v(n);
    for (Eigen::Index i = 0; i < n; ++i) v(i) = uni(lo, hi);
    return v;
  }
};

// Symmetric positive definite with eigenvalues in [0.1, 0.1 + ~4].
MatrixXd random_spd(Rng& rng, Eigen::Index n) {
  const MatrixXd m = rng.mat(n, n);
  MatrixXd g = m.transpose() * m / static_cast<double>(n) * 3.0 + 0.1 * MatrixXd::Identity(n, n);
  return 0.5 * (g + g.transpose());
}

// A random problem with a known feasible point x_f: inequalities hold at x_f with random slack
// (exactly 0 for about a third of them: weakly active rows make degenerate cases likely), the
// equalities pass through x_f, and the bounds bracket it (some infinite). The linear term pulls
// the unconstrained minimum well outside, so many constraints end up active.
QpProblem random_feasible(Rng& rng, Eigen::Index n, Eigen::Index meq, Eigen::Index min, bool bounds) {
  QpProblem p;
  p.G = random_spd(rng, n);
  const VectorXd xf = rng.vec(n);
  p.a = 4.0 * rng.vec(n);
  p.Aeq = rng.mat(meq, n);
  p.beq = p.Aeq * xf;
  p.Ain = rng.mat(min, n);
  p.bin = p.Ain * xf;
  for (Eigen::Index i = 0; i < min; ++i)
    if (rng.uni(0, 1) > 0.33) p.bin(i) -= rng.uni(0.0, 0.5);
  if (bounds) {
    p.lo.resize(n);
    p.hi.resize(n);
    for (Eigen::Index i = 0; i < n; ++i) {
      p.lo(i) = rng.uni(0, 1) < 0.15 ? -kInf : xf(i) - rng.uni(0.0, 0.7);
      p.hi(i) = rng.uni(0, 1) < 0.15 ? kInf : xf(i) + rng.uni(0.0, 0.7);
    }
  }
  return p;
}

struct Kkt {
  double stationarity = 0, primal = 0, dual = 0, complementarity = 0;
};

// The KKT conditions computed from the problem data and the returned (x, y) only.
Kkt kkt_residuals(const QpProblem& p, const QpResult& r) {
  Kkt k;
  const Eigen::Index n = p.a.size();
  VectorXd g = p.G * r.x + p.a - r.y_bounds;
  if (p.Aeq.rows() > 0) g -= p.Aeq.transpose() * r.y_eq;
  if (p.Ain.rows() > 0) g -= p.Ain.transpose() * r.y_in;
  k.stationarity = g.lpNorm<Eigen::Infinity>();
  if (p.Aeq.rows() > 0) k.primal = (p.Aeq * r.x - p.beq).lpNorm<Eigen::Infinity>();
  if (p.Ain.rows() > 0) {
    const VectorXd s = p.Ain * r.x - p.bin;
    for (Eigen::Index i = 0; i < s.size(); ++i) {
      k.primal = std::max(k.primal, -s(i));
      k.dual = std::max(k.dual, -r.y_in(i));
      k.complementarity = std::max(k.complementarity, std::abs(r.y_in(i) * s(i)));
    }
  }
  for (Eigen::Index i = 0; i < n && p.lo.size() == n; ++i) {
    const double lo = p.lo(i), hi = p.hi(i), x = r.x(i), y = r.y_bounds(i);
    if (lo > -kInf) k.primal = std::max(k.primal, lo - x);
    if (hi < kInf) k.primal = std::max(k.primal, x - hi);
    // y > 0 pushes up from lo, y < 0 down from hi: each needs that bound and must sit on it.
    if (y > 0) k.dual = std::max(k.dual, lo > -kInf ? 0.0 : y);
    if (y < 0) k.dual = std::max(k.dual, hi < kInf ? 0.0 : -y);
    if (y > 0 && lo > -kInf) k.complementarity = std::max(k.complementarity, y * (x - lo));
    if (y < 0 && hi < kInf) k.complementarity = std::max(k.complementarity, -y * (hi - x));
  }
  return k;
}

// All four KKT residuals of r below 1e-9 (the bound for well-posed problems).
void check_kkt(const QpProblem& p, const QpResult& r) {
  const Kkt k = kkt_residuals(p, r);
  CHECK(k.stationarity < 1e-9);
  CHECK(k.primal < 1e-9);
  CHECK(k.dual < 1e-9);
  CHECK(k.complementarity < 1e-9);
}

double objective(const QpProblem& p, const VectorXd& x) { return 0.5 * x.dot(p.G * x) + p.a.dot(x); }

// Brute force: every subset S of the inequality rows (bounds included as rows) with the
// equalities always in, solve the equality-constrained KKT system
//     [G  -C^T] [x]   [-a]
//     [C   0  ] [l] = [ d]
// keep the subsets whose x is feasible and whose inequality multipliers are >= 0, and take the
// smallest objective. For a strictly convex feasible QP this finds the unique minimiser (some
// independent subset carries valid multipliers); no subset qualifies iff the QP is infeasible.
struct Brute {
  bool feasible = false;
  double f = kInf;
  VectorXd x;
};
Brute brute_force(const QpProblem& p) {
  const Eigen::Index n = p.a.size(), meq = p.Aeq.rows();
  std::vector<VectorXd> rows;
  std::vector<double> rhs;
  for (Eigen::Index i = 0; i < p.Ain.rows(); ++i) {
    rows.emplace_back(p.Ain.row(i).transpose());
    rhs.push_back(p.bin(i));
  }
  for (Eigen::Index i = 0; i < p.lo.size(); ++i) {
    if (p.lo(i) > -kInf) {
      rows.emplace_back(VectorXd::Unit(n, i));
      rhs.push_back(p.lo(i));
    }
    if (p.hi(i) < kInf) {
      rows.emplace_back(-VectorXd::Unit(n, i));
      rhs.push_back(-p.hi(i));
    }
  }
  const auto m = static_cast<int>(rows.size());
  Brute best;
  for (std::uint32_t mask = 0; mask < (1u << m); ++mask) {
    std::vector<int> sel;
    for (int j = 0; j < m; ++j)
      if (mask & (1u << j)) sel.push_back(j);
    const Eigen::Index k = meq + static_cast<Eigen::Index>(sel.size());
    if (k > n) continue;
    MatrixXd C(k, n);
    VectorXd d(k);
    if (meq > 0) {
      C.topRows(meq) = p.Aeq;
      d.head(meq) = p.beq;
    }
    for (std::size_t j = 0; j < sel.size(); ++j) {
      C.row(meq + static_cast<Eigen::Index>(j)) = rows[sel[j]].transpose();
      d(meq + static_cast<Eigen::Index>(j)) = rhs[sel[j]];
    }
    if (k > 0 && Eigen::FullPivLU<MatrixXd>(C).rank() < k) continue;
    MatrixXd K = MatrixXd::Zero(n + k, n + k);
    K.topLeftCorner(n, n) = p.G;
    K.topRightCorner(n, k) = -C.transpose();
    K.bottomLeftCorner(k, n) = C;
    VectorXd b(n + k);
    b.head(n) = -p.a;
    b.tail(k) = d;
    const VectorXd sol = K.fullPivLu().solve(b);
    const VectorXd x = sol.head(n);
    bool ok = (sol.tail(k).tail(k - meq).array() >= -1e-10).all();
    for (int j = 0; j < m && ok; ++j) ok = rows[j].dot(x) - rhs[j] >= -1e-10;
    if (!ok) continue;
    const double f = objective(p, x);
    if (f < best.f) {
      best.feasible = true;
      best.f = f;
      best.x = x;
    }
  }
  return best;
}

// MPC-like: tracking a lateral reference that leaves the corridor, smoothness in the Hessian
// (tridiagonal), box bounds, and 2n "rate" rows |x_{i+1} - x_i| <= delta (x_{-1} = x0).
struct MpcLike {
  SymmetricBandedMatrix Gb;
  MatrixXd G;
  VectorXd a, lo, hi, bin;
  SparseRowMatrix Ain;
  MatrixXd Ain_dense;
};
MpcLike mpc_like(Eigen::Index n, double phase) {
  MpcLike m;
  const int ni = static_cast<int>(n);
  m.Gb = SymmetricBandedMatrix(ni, 1, false);
  for (int i = 0; i < ni; ++i) {
    m.Gb.set(i, i, 1.0 + 2.0 * 4.0);
    if (i + 1 < ni) m.Gb.set(i, i + 1, -4.0);
  }
  m.G = m.Gb.to_dense();
  m.a.resize(n);
  m.lo = VectorXd::Constant(n, -1.5);
  m.hi = VectorXd::Constant(n, 1.5);
  for (Eigen::Index i = 0; i < n; ++i) m.a(i) = -2.5 * std::sin(0.25 * static_cast<double>(i) + phase);
  const double delta = 0.12;
  std::vector<Eigen::Triplet<double>> t;
  m.bin.resize(2 * n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const int r = static_cast<int>(i), c = static_cast<int>(i);
    t.emplace_back(2 * r, c, -1.0);  // -(x_i - x_{i-1}) >= -delta
    t.emplace_back(2 * r + 1, c, 1.0);  // (x_i - x_{i-1}) >= -delta
    if (i > 0) {
      t.emplace_back(2 * r, c - 1, 1.0);
      t.emplace_back(2 * r + 1, c - 1, -1.0);
    }
    m.bin(2 * i) = -delta;
    m.bin(2 * i + 1) = -delta;
  }
  m.Ain.resize(2 * n, n);
  m.Ain.setFromTriplets(t.begin(), t.end());
  m.Ain_dense = MatrixXd(m.Ain);
  return m;
}

}  // namespace

TEST_CASE("random well-posed QPs satisfy the KKT conditions to 1e-9", "[optim][qp]") {
  Rng rng(20240611);
  int solved = 0, with_drops = 0;
  for (Eigen::Index n : {1, 2, 5, 10, 20, 40, 60}) {
    for (double mfac : {0.0, 0.5, 1.0, 2.0}) {
      for (int variant = 0; variant < 3; ++variant) {
        const auto min = static_cast<Eigen::Index>(mfac * static_cast<double>(n));
        const Eigen::Index meq = variant == 1 ? n / 4 : 0;
        const bool bounds = variant != 0;
        const QpProblem p = random_feasible(rng, n, meq, min, bounds);
        const QpResult r = solve_qp(p);
        INFO("n=" << n << " m_eq=" << meq << " m_in=" << min << " bounds=" << bounds << " status=" << to_string(r.status));
        REQUIRE(r.status == QpStatus::Optimal);
        check_kkt(p, r);
        CHECK(r.objective == Approx(objective(p, r.x)).epsilon(1e-12).margin(1e-12));
        // Every reported active constraint is active.
        for (const ActiveConstraint& ac : r.active_set) {
          double s = 0;
          if (ac.kind == ActiveConstraint::Kind::Inequality) s = p.Ain.row(ac.index).dot(r.x) - p.bin(ac.index);
          if (ac.kind == ActiveConstraint::Kind::LowerBound) s = r.x(ac.index) - p.lo(ac.index);
          if (ac.kind == ActiveConstraint::Kind::UpperBound) s = p.hi(ac.index) - r.x(ac.index);
          CHECK(std::abs(s) < 1e-9);
        }
        ++solved;
        if (r.iterations > static_cast<int>(r.active_set.size() + static_cast<std::size_t>(meq))) ++with_drops;
      }
    }
  }
  CHECK(solved == 84);
  CHECK(with_drops > 10);  // the suite exercises GI's drop steps, not only additions
}

TEST_CASE("agreement with brute-force active-set enumeration on small problems", "[optim][qp]") {
  Rng rng(7);
  int feasible = 0, infeasible = 0;
  for (int trial = 0; trial < 400; ++trial) {
    const Eigen::Index n = rng.integer(1, 5);
    const Eigen::Index meq = rng.integer(0, static_cast<int>(std::min<Eigen::Index>(2, n - 1)));
    const Eigen::Index min = rng.integer(0, 5);
    QpProblem p = random_feasible(rng, n, meq, min, trial % 2 == 0);
    // Thin the bounds so that at most 8 inequality rows are enumerated (2^8 subsets).
    Eigen::Index rows = min;
    for (Eigen::Index i = 0; i < p.lo.size(); ++i) {
      if (rows >= 8) p.lo(i) = -kInf;
      if (p.lo(i) > -kInf) ++rows;
      if (rows >= 8) p.hi(i) = kInf;
      if (p.hi(i) < kInf) ++rows;
    }
    // Every third problem gets random right-hand sides: feasible or not, by chance.
    if (trial % 3 == 2 && min > 0) p.bin = rng.vec(min, -1.0, 1.5);
    const Brute b = brute_force(p);
    const QpResult r = solve_qp(p);
    INFO("trial " << trial << " n=" << n << " m_eq=" << meq << " m_in=" << min << " status=" << to_string(r.status));
    if (b.feasible) {
      ++feasible;
      REQUIRE(r.status == QpStatus::Optimal);
      CHECK(r.objective == Approx(b.f).epsilon(1e-9).margin(1e-9));
      // Unique minimiser (G > 0). Relative to |x|: random right-hand sides can leave a sliver of
      // a feasible set, with |x| ~ 1e2 and multipliers ~ 1e5, where both methods' rounding is
      // ~1e-10 |x| (seen: 4e-8 at |x| = 245, with the solver's KKT residuals at rounding level).
      CHECK((r.x - b.x).lpNorm<Eigen::Infinity>() < 1e-8 * (1.0 + b.x.lpNorm<Eigen::Infinity>()));
    } else {
      ++infeasible;
      CHECK(r.status == QpStatus::Infeasible);
      CHECK(r.x.allFinite());
    }
  }
  CHECK(feasible > 250);
  CHECK(infeasible > 15);
}

TEST_CASE("infeasible problems are detected", "[optim][qp]") {
  SECTION("x >= 1 and x <= 0 as inequality rows") {
    QpProblem p;
    p.G = MatrixXd::Identity(1, 1);
    p.a = VectorXd::Zero(1);
    p.Ain = (MatrixXd(2, 1) << 1.0, -1.0).finished();
    p.bin = (VectorXd(2) << 1.0, 0.0).finished();
    const QpResult r = solve_qp(p);
    CHECK(r.status == QpStatus::Infeasible);
    CHECK(r.x.allFinite());
  }
  SECTION("a bound against an inequality") {
    QpProblem p;
    p.G = MatrixXd::Identity(2, 2);
    p.a = VectorXd::Zero(2);
    p.Ain = (MatrixXd(1, 2) << 1.0, 1.0).finished();
    p.bin = (VectorXd(1) << 3.0).finished();
    p.lo = VectorXd::Zero(2);
    p.hi = VectorXd::Ones(2);
    CHECK(solve_qp(p).status == QpStatus::Infeasible);
    p.bin(0) = 2.0;  // now exactly the corner (1, 1)
    const QpResult r = solve_qp(p);
    REQUIRE(r.status == QpStatus::Optimal);
    CHECK((r.x - VectorXd::Ones(2)).norm() < 1e-12);
  }
  SECTION("inconsistent equalities, and consistent redundant ones") {
    QpProblem p;
    p.G = MatrixXd::Identity(3, 3);
    p.a = VectorXd::Zero(3);
    p.Aeq = (MatrixXd(2, 3) << 1, 1, 0, 1, 1, 0).finished();
    p.beq = (VectorXd(2) << 1.0, 2.0).finished();
    CHECK(solve_qp(p).status == QpStatus::Infeasible);
    p.beq(1) = 1.0;
    const QpResult r = solve_qp(p);
    REQUIRE(r.status == QpStatus::Optimal);
    CHECK((r.x - Eigen::Vector3d(0.5, 0.5, 0.0)).norm() < 1e-12);  // min |x|^2 on x1 + x2 = 1
  }
  SECTION("a zero row that cannot hold") {
    QpProblem p;
    p.G = MatrixXd::Identity(2, 2);
    p.a = VectorXd::Zero(2);
    p.Ain = MatrixXd::Zero(1, 2);
    p.bin = (VectorXd(1) << 1.0).finished();
    CHECK(solve_qp(p).status == QpStatus::Infeasible);
    p.bin(0) = -1.0;  // 0 >= -1: vacuous
    CHECK(solve_qp(p).status == QpStatus::Optimal);
  }
}

TEST_CASE("non-convex and invalid input are reported, never a wrong optimum", "[optim][qp]") {
  QpProblem p;
  p.G = MatrixXd::Identity(2, 2);
  p.a = VectorXd::Ones(2);
  p.Ain = MatrixXd(0, 2);
  p.bin = VectorXd(0);
  REQUIRE(solve_qp(p).status == QpStatus::Optimal);

  SECTION("indefinite and singular G") {
    QpProblem q = p;
    q.G(1, 1) = -1.0;
    QpResult r = solve_qp(q);
    CHECK(r.status == QpStatus::NotConvex);
    CHECK(r.x.isZero());
    q.G(1, 1) = 0.0;
    CHECK(solve_qp(q).status == QpStatus::NotConvex);
    q.G(1, 1) = 1e-18;  // positive but at rounding level of the diagonal
    CHECK(solve_qp(q).status == QpStatus::NotConvex);
    SymmetricBandedMatrix gb(3, 1, true);
    gb.set(0, 0, 1.0);
    gb.set(1, 1, 1.0);
    gb.set(2, 2, 1.0);
    gb.set(0, 2, 1.0);  // the periodic corner makes the [0 2] minor singular
    QpSolver s(3, 0, 0);
    CHECK_FALSE(s.set_hessian(gb));
    CHECK(s.hessian_status() == QpStatus::NotConvex);
    const QpResult& rs = s.solve(VectorXd::Zero(3), MatrixXd(0, 3), VectorXd(0), MatrixXd(0, 3), VectorXd(0),
                                 VectorXd(), VectorXd());
    CHECK(rs.status == QpStatus::NotConvex);
  }
  SECTION("NaN and inf in the data") {
    QpProblem q = p;
    q.a(0) = std::nan("");
    CHECK(solve_qp(q).status == QpStatus::InvalidInput);
    q = p;
    q.G(0, 1) = q.G(1, 0) = kInf;
    CHECK(solve_qp(q).status == QpStatus::InvalidInput);
    q = p;
    q.Ain = (MatrixXd(1, 2) << 1.0, std::nan("")).finished();
    q.bin = VectorXd::Zero(1);
    const QpResult r = solve_qp(q);
    CHECK(r.status == QpStatus::InvalidInput);
    CHECK(r.x.allFinite());
    q.Ain(0, 1) = 1.0;
    q.bin(0) = kInf;
    CHECK(solve_qp(q).status == QpStatus::InvalidInput);
    q = p;
    q.lo = VectorXd::Constant(2, -kInf);
    q.hi = VectorXd::Constant(2, kInf);
    CHECK(solve_qp(q).status == QpStatus::Optimal);  // infinite bounds in the right direction are fine
    q.lo(0) = kInf;
    CHECK(solve_qp(q).status == QpStatus::InvalidInput);
    q.lo(0) = std::nan("");
    CHECK(solve_qp(q).status == QpStatus::InvalidInput);
  }
  SECTION("mismatched sizes, lo > hi, asymmetric G, no Hessian") {
    QpProblem q = p;
    q.a = VectorXd::Ones(3);
    CHECK(solve_qp(q).status == QpStatus::InvalidInput);
    q = p;
    q.Ain = MatrixXd::Ones(1, 3);
    q.bin = VectorXd::Zero(1);
    CHECK(solve_qp(q).status == QpStatus::InvalidInput);
    q = p;
    q.Ain = MatrixXd::Ones(2, 2);
    q.bin = VectorXd::Zero(1);
    CHECK(solve_qp(q).status == QpStatus::InvalidInput);
    q = p;
    q.lo = VectorXd::Ones(2);
    q.hi = VectorXd::Zero(2);
    CHECK(solve_qp(q).status == QpStatus::InvalidInput);
    q.hi = VectorXd::Ones(3);
    CHECK(solve_qp(q).status == QpStatus::InvalidInput);
    q = p;
    q.G(0, 1) = 0.5;  // G(1, 0) stays 0
    CHECK(solve_qp(q).status == QpStatus::InvalidInput);
    QpSolver s(2, 0, 0);
    const QpResult& r = s.solve(p.a, MatrixXd(0, 2), VectorXd(0), MatrixXd(0, 2), VectorXd(0), VectorXd(), VectorXd());
    CHECK(r.status == QpStatus::InvalidInput);  // no set_hessian yet
    CHECK_THROWS_AS(QpSolver(0, 0, 0), ars::InputError);
    CHECK_THROWS_AS(SymmetricBandedMatrix(4, 2, true), ars::InputError);  // corners overlap the band
  }
}

TEST_CASE("box bounds with diagonal G: the clamp of the unconstrained optimum", "[optim][qp]") {
  Rng rng(3);
  const Eigen::Index n = 30;
  QpProblem p;
  const VectorXd g = rng.vec(n, 0.5, 3.0);
  p.G = g.asDiagonal();
  p.a = 3.0 * rng.vec(n);
  p.lo = rng.vec(n, -1.0, 0.0);
  p.hi = rng.vec(n, 0.0, 1.0);
  p.lo(3) = -kInf;
  p.hi(7) = kInf;
  p.lo(11) = p.hi(11) = 0.25;  // fixed variable: an equality
  const QpResult r = solve_qp(p);
  REQUIRE(r.status == QpStatus::Optimal);
  for (Eigen::Index i = 0; i < n; ++i) {
    // Separable: x_i = clamp(-a_i / g_i, lo_i, hi_i), and the bound multiplier is the gradient.
    const double expected = std::clamp(-p.a(i) / g(i), p.lo(i), p.hi(i));
    CHECK(r.x(i) == Approx(expected).margin(1e-14));
    CHECK(r.y_bounds(i) == Approx(g(i) * expected + p.a(i)).margin(1e-13));
  }
  // The banded (b = 0) path gives the same.
  SymmetricBandedMatrix gb(static_cast<int>(n), 0, false);
  for (int i = 0; i < static_cast<int>(n); ++i) gb.set(i, i, g(i));
  QpSolver s(n, 0, 0);
  REQUIRE(s.set_hessian(gb));
  const QpResult& rb = s.solve(p.a, MatrixXd(0, n), VectorXd(0), MatrixXd(0, n), VectorXd(0), p.lo, p.hi);
  REQUIRE(rb.status == QpStatus::Optimal);
  CHECK((rb.x - r.x).lpNorm<Eigen::Infinity>() < 1e-14);
}

TEST_CASE("equality-constrained QP equals the direct KKT solve", "[optim][qp]") {
  Rng rng(11);
  const Eigen::Index n = 12, m = 5;
  QpProblem p;
  p.G = random_spd(rng, n);
  p.a = rng.vec(n);
  p.Aeq = rng.mat(m, n);
  p.beq = rng.vec(m);
  MatrixXd K = MatrixXd::Zero(n + m, n + m);
  K.topLeftCorner(n, n) = p.G;
  K.topRightCorner(n, m) = -p.Aeq.transpose();
  K.bottomLeftCorner(m, n) = p.Aeq;
  VectorXd b(n + m);
  b << -p.a, p.beq;
  const VectorXd sol = K.partialPivLu().solve(b);
  const QpResult r = solve_qp(p);
  REQUIRE(r.status == QpStatus::Optimal);
  CHECK((r.x - sol.head(n)).lpNorm<Eigen::Infinity>() < 1e-12);
  CHECK((r.y_eq - sol.tail(m)).lpNorm<Eigen::Infinity>() < 1e-11);
  CHECK(r.iterations == m);
}

TEST_CASE("banded Cholesky with periodic corners matches the dense one", "[optim][banded]") {
  for (const bool periodic : {false, true}) {
    for (const int b : {0, 1, 2, 3}) {
      const int n = 23;
      SymmetricBandedMatrix g(n, b, periodic);
      Rng rng(static_cast<std::uint64_t>(b) + (periodic ? 100u : 0u));
      for (int i = 0; i < n; ++i) {
        g.set(i, i, 2.0 * b + 1.5 + rng.uni(0, 1));  // diagonally dominant: SPD
        for (int k = 1; k <= b; ++k)
          if (periodic || i + k < n) g.set(i, (i + k) % n, rng.uni());
      }
      const MatrixXd dense = g.to_dense();
      INFO("b=" << b << " periodic=" << periodic);
      CHECK((dense - dense.transpose()).norm() == 0.0);
      BandedCholesky ch;
      REQUIRE(ch.compute(g));
      const MatrixXd L_dense = dense.llt().matrixL();
      CHECK((ch.matrix_l() - L_dense).lpNorm<Eigen::Infinity>() < 1e-13);
      VectorXd x = VectorXd::LinSpaced(n, -1.0, 2.0);
      const VectorXd expected = dense.llt().solve(x);
      ch.solve_in_place(x);
      CHECK((x - expected).lpNorm<Eigen::Infinity>() < 1e-13);
      MatrixXd J;
      ch.inverse_transpose_factor(J);
      CHECK((J.transpose() * dense * J - MatrixXd::Identity(n, n)).lpNorm<Eigen::Infinity>() < 1e-13);
      VectorXd y(n), v = VectorXd::LinSpaced(n, 0.5, -3.0);
      g.multiply(v, y);
      CHECK((y - dense * v).lpNorm<Eigen::Infinity>() < 1e-13);
    }
  }
}

TEST_CASE("banded path (tridiagonal, periodic corners, n = 500) agrees with the dense path", "[optim][qp][banded]") {
  // A closed-loop smoothing problem: sum (x_{i+1} - x_i)^2 + 0.05 sum x_i^2 + a^T x, where the
  // linear term wants a wavy line well outside a corridor of varying width: many bounds active
  // on both sides, and the corner entries G(0, n-1) couple the ends.
  const int n = 500;
  SymmetricBandedMatrix gb(n, 1, true);
  VectorXd a(n), lo(n), hi(n);
  for (int i = 0; i < n; ++i) {
    gb.set(i, i, 2.0 + 0.05);
    gb.set(i, (i + 1) % n, -1.0);
    const double th = 2.0 * ars::kPi * i / n;
    a(i) = -0.3 * std::sin(5.0 * th) - 0.1 * std::cos(17.0 * th);
    lo(i) = -1.0 - 0.3 * std::cos(3.0 * th);
    hi(i) = 1.0 + 0.2 * std::sin(2.0 * th);
  }
  const MatrixXd G = gb.to_dense();
  CHECK(G(0, n - 1) == -1.0);
  QpSolver banded(n, 0, 0), dense(n, 0, 0);
  REQUIRE(banded.set_hessian(gb));
  REQUIRE(dense.set_hessian(G));
  const MatrixXd none(0, n);
  const VectorXd nv(0);
  const QpResult& rb = banded.solve(a, none, nv, none, nv, lo, hi);
  const QpResult& rd = dense.solve(a, none, nv, none, nv, lo, hi);
  REQUIRE(rb.status == QpStatus::Optimal);
  REQUIRE(rd.status == QpStatus::Optimal);
  INFO("active bounds: " << rb.active_set.size());
  CHECK(rb.active_set.size() > 50);
  CHECK((rb.x - rd.x).lpNorm<Eigen::Infinity>() < 1e-9);
  CHECK((rb.y_bounds - rd.y_bounds).lpNorm<Eigen::Infinity>() < 1e-9);
  QpProblem p;
  p.G = G;
  p.a = a;
  p.lo = lo;
  p.hi = hi;
  check_kkt(p, rb);
}

TEST_CASE("warm start on a perturbed problem takes fewer iterations, same answer", "[optim][qp]") {
  const Eigen::Index n = 40;
  const MpcLike m0 = mpc_like(n, 0.0);
  QpSolver s(n, 0, 2 * n);
  REQUIRE(s.set_hessian(m0.Gb));
  const MatrixXd none(0, n);
  const VectorXd nv(0);
  const QpResult first = s.solve(m0.a, none, nv, m0.Ain, m0.bin, m0.lo, m0.hi);
  REQUIRE(first.status == QpStatus::Optimal);
  // The next control step: the reference has moved a little.
  const MpcLike m1 = mpc_like(n, 0.02);
  const QpResult cold = s.solve(m1.a, none, nv, m1.Ain, m1.bin, m1.lo, m1.hi);
  const QpResult warm = s.solve(m1.a, none, nv, m1.Ain, m1.bin, m1.lo, m1.hi, first.active_set);
  REQUIRE(cold.status == QpStatus::Optimal);
  REQUIRE(warm.status == QpStatus::Optimal);
  INFO("cold " << cold.iterations << " iterations, warm " << warm.iterations << ", active " << cold.active_set.size());
  CHECK(warm.iterations < cold.iterations);
  CHECK((warm.x - cold.x).lpNorm<Eigen::Infinity>() < 1e-10);
  // Warm-starting from its own solution: exactly |A| additions, no drop, no further step.
  const QpResult again = s.solve(m1.a, none, nv, m1.Ain, m1.bin, m1.lo, m1.hi, s.result().active_set);
  CHECK(again.iterations == static_cast<int>(cold.active_set.size()));
  CHECK((again.x - cold.x).lpNorm<Eigen::Infinity>() < 1e-10);
}

TEST_CASE("a wrong or malformed warm start still gives the optimum", "[optim][qp]") {
  Rng rng(5);
  const QpProblem p = random_feasible(rng, 15, 2, 25, true);
  const QpResult cold = solve_qp(p);
  REQUIRE(cold.status == QpStatus::Optimal);
  std::vector<ActiveConstraint> junk;
  for (int i = 0; i < 15; ++i) junk.push_back({ActiveConstraint::Kind::UpperBound, i});  // mostly wrong
  junk.push_back({ActiveConstraint::Kind::Inequality, 999});                             // out of range
  junk.push_back({ActiveConstraint::Kind::LowerBound, -1});
  junk.push_back({ActiveConstraint::Kind::Inequality, 3});
  junk.push_back({ActiveConstraint::Kind::Inequality, 3});  // duplicate
  const QpResult warm = solve_qp(p, {}, junk);
  REQUIRE(warm.status == QpStatus::Optimal);
  CHECK((warm.x - cold.x).lpNorm<Eigen::Infinity>() < 1e-10);
  const Kkt k = kkt_residuals(p, warm);
  CHECK(k.stationarity < 1e-9);
  CHECK(k.dual < 1e-9);
}

TEST_CASE("sparse and dense constraint rows give the same solution", "[optim][qp]") {
  const Eigen::Index n = 60;
  const MpcLike m = mpc_like(n, 0.4);
  QpSolver s(n, 1, 2 * n);
  REQUIRE(s.set_hessian(m.G));
  MatrixXd Aeq = MatrixXd::Zero(1, n);
  Aeq(0, 0) = 1.0;  // pin the first stage
  const VectorXd beq = VectorXd::Constant(1, 0.05);
  const SparseRowMatrix Aeq_s = Aeq.sparseView();
  const QpResult d = s.solve(m.a, Aeq, beq, m.Ain_dense, m.bin, m.lo, m.hi);
  const QpResult sp = s.solve(m.a, Aeq_s, beq, m.Ain, m.bin, m.lo, m.hi);
  REQUIRE(d.status == QpStatus::Optimal);
  REQUIRE(sp.status == QpStatus::Optimal);
  CHECK(d.x(0) == Approx(0.05).margin(1e-14));
  CHECK((d.x - sp.x).lpNorm<Eigen::Infinity>() < 1e-12);
  CHECK((d.y_in - sp.y_in).lpNorm<Eigen::Infinity>() < 1e-10);
  CHECK(d.iterations == sp.iterations);
  QpProblem p;
  p.G = m.G;
  p.a = m.a;
  p.Aeq = Aeq;
  p.beq = beq;
  p.Ain = m.Ain_dense;
  p.bin = m.bin;
  p.lo = m.lo;
  p.hi = m.hi;
  check_kkt(p, sp);
}

TEST_CASE("max iterations stops with a finite iterate", "[optim][qp]") {
  Rng rng(9);
  const QpProblem p = random_feasible(rng, 20, 0, 40, true);
  QpSettings st;
  st.max_iterations = 3;
  const QpResult r = solve_qp(p, st);
  CHECK(r.status == QpStatus::MaxIterations);
  CHECK(r.iterations == 3);
  CHECK(r.x.allFinite());
  CHECK(solve_qp(p).status == QpStatus::Optimal);
}

TEST_CASE("raceline-shaped QP: periodic curvature rows, banded and dense agree", "[optim][qp][banded]") {
  // The benchmark's raceline on a 720 m loop at ds = 3 m: G = D1^T D1 / ds^2 + 1e-4 I (periodic,
  // condition ~4e3), three-point curvature rows with 1/ds^2 coefficients wrapping around the
  // seam, box |alpha| <= 2.5 m. Residuals are absolute on data of order 0.1-1; the conditioning
  // costs about 3 digits over the random tests, still far inside 1e-9.
  const int n = 240;
  const double ds = 3.0, ids2 = 1.0 / (ds * ds), kmax = 0.028;
  SymmetricBandedMatrix gb(n, 1, true);
  VectorXd kref(n);
  for (int i = 0; i < n; ++i) {
    gb.set(i, i, 2.0 * ids2 + 1e-4);
    gb.set(i, (i + 1) % n, -ids2);
    const double th = 2.0 * ars::kPi * i / n;
    kref(i) = 0.03 * std::pow(std::sin(3.0 * th), 7) + 0.01 * std::cos(th);  // corners, both ways
  }
  std::vector<Eigen::Triplet<double>> t;
  VectorXd bin(2 * n);
  for (int i = 0; i < n; ++i) {
    const int im = (i + n - 1) % n, ip = (i + 1) % n;
    for (const int sgn : {-1, 1}) {
      const int row = 2 * i + (sgn > 0 ? 1 : 0);
      t.emplace_back(row, im, sgn * ids2);
      t.emplace_back(row, i, -2.0 * sgn * ids2);
      t.emplace_back(row, ip, sgn * ids2);
      bin(row) = sgn < 0 ? kref(i) - kmax : -kmax - kref(i);
    }
  }
  SparseRowMatrix Ain(2 * n, n);
  Ain.setFromTriplets(t.begin(), t.end());
  const VectorXd a = -1.0 * kref, lo = VectorXd::Constant(n, -2.5), hi = VectorXd::Constant(n, 2.5);
  const MatrixXd none(0, n);
  const VectorXd nv(0);
  QpSolver banded(n, 0, 2 * n), dense(n, 0, 2 * n);
  REQUIRE(banded.set_hessian(gb));
  REQUIRE(dense.set_hessian(gb.to_dense()));
  const QpResult& rb = banded.solve(a, none, nv, Ain, bin, lo, hi);
  const QpResult& rd = dense.solve(a, none, nv, MatrixXd(Ain), bin, lo, hi);
  REQUIRE(rb.status == QpStatus::Optimal);
  REQUIRE(rd.status == QpStatus::Optimal);
  const auto rows = std::count_if(rb.active_set.begin(), rb.active_set.end(), [](const ActiveConstraint& c) {
    return c.kind == ActiveConstraint::Kind::Inequality;
  });
  INFO("active: " << rb.active_set.size() << ", of which curvature rows " << rows);
  CHECK(rows > 0);
  CHECK(rb.active_set.size() > static_cast<std::size_t>(rows));
  CHECK((rb.x - rd.x).lpNorm<Eigen::Infinity>() < 1e-9);
  QpProblem p;
  p.G = gb.to_dense();
  p.a = a;
  p.Ain = MatrixXd(Ain);
  p.bin = bin;
  p.lo = lo;
  p.hi = hi;
  check_kkt(p, rb);
}
