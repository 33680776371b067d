// The banded interior-point method against Goldfarb-Idnani (an exact active-set vertex) and the
// KKT conditions, on random periodic banded problems with active bounds and active rows.
#include <catch2/catch.hpp>

#include <cmath>

#include "ars/core/rng.hpp"
#include "ars/optim/banded_ipm.hpp"
#include "ars/optim/qp.hpp"

using namespace ars::optim;
using Eigen::MatrixXd;
using Eigen::VectorXd;

namespace {

struct Problem {
  SymmetricBandedMatrix G;
  VectorXd a, lo, hi, cl, cu;
  BandedRows C;
};

// G = R^T R + 0.1 I with R's rows random on the stencil (so G has half-bandwidth 2b), rows C
// random on the same stencil, the box and the row limits tight enough that both bind.
Problem random_problem(int n, int b, bool rows, std::uint64_t seed) {
  ars::Rng rng(seed);
  Problem p;
  const int w = 2 * b + 1;
  p.C.b = b;
  p.C.periodic = true;
  BandedRows R;
  R.b = b;
  R.w.resize(n, w);
  for (int i = 0; i < n; ++i)
    for (int k = 0; k < w; ++k) R.w(i, k) = rng.normal();
  p.G = SymmetricBandedMatrix(n, 2 * b, true);
  for (int i = 0; i < n; ++i) {
    p.G.add(i, i, 0.1);
    for (int k = 0; k < w; ++k)
      for (int q = k; q < w; ++q) p.G.add(R.col(i, k, n), R.col(i, q, n), R.w(i, k) * R.w(i, q));
  }
  p.a.resize(n);
  p.lo.resize(n);
  p.hi.resize(n);
  for (int i = 0; i < n; ++i) {
    p.a(i) = 5.0 * rng.normal();
    p.lo(i) = -0.5 - rng.uniform();
    p.hi(i) = 0.5 + rng.uniform();
  }
  const int m = rows ? n : 0;
  p.C.w.resize(m, w);
  p.cl.resize(m);
  p.cu.resize(m);
  for (int i = 0; i < m; ++i) {
    for (int k = 0; k < w; ++k) p.C.w(i, k) = rng.normal();
    p.cl(i) = -1.0 - rng.uniform();
    p.cu(i) = (i % 3 == 0) ? std::numeric_limits<double>::infinity() : 1.0 + rng.uniform();
  }
  return p;
}

MatrixXd dense_rows(const Problem& p, int n) {
  MatrixXd C = MatrixXd::Zero(p.C.rows(), n);
  for (int i = 0; i < p.C.rows(); ++i)
    for (int k = 0; k < 2 * p.C.b + 1; ++k) C(i, p.C.col(i, k, n)) += p.C.w(i, k);
  return C;
}

}  // namespace

TEST_CASE("banded IPM matches Goldfarb-Idnani and satisfies KKT", "[optim][ipm]") {
  const int n = 120, b = 3;
  for (const bool rows : {false, true}) {
    for (std::uint64_t seed = 1; seed <= 8; ++seed) {
      const Problem p = random_problem(n, b, rows, seed);
      BandedIpm ipm;
      const BandedIpmResult& r = ipm.solve(p.G, p.a, p.lo, p.hi, p.C, p.cl, p.cu);
      REQUIRE(r.status == QpStatus::Optimal);

      // Reference: the same QP through Goldfarb-Idnani with dense rows C x >= cl, -C x >= -cu.
      const MatrixXd C = dense_rows(p, n);
      std::vector<int> up;
      for (int i = 0; i < C.rows(); ++i)
        if (std::isfinite(p.cu(i))) up.push_back(i);
      MatrixXd Ain(C.rows() + static_cast<Eigen::Index>(up.size()), n);
      VectorXd bin(Ain.rows());
      Ain.topRows(C.rows()) = C;
      bin.head(C.rows()) = p.cl;
      for (std::size_t k = 0; k < up.size(); ++k) {
        Ain.row(C.rows() + static_cast<Eigen::Index>(k)) = -C.row(up[k]);
        bin(C.rows() + static_cast<Eigen::Index>(k)) = -p.cu(up[k]);
      }
      QpSolver gi(n, 0, Ain.rows());
      REQUIRE(gi.set_hessian(p.G.to_dense()));
      const QpResult& g = gi.solve(p.a, MatrixXd(0, n), VectorXd(0), Ain, bin, p.lo, p.hi);
      REQUIRE(g.status == QpStatus::Optimal);
      INFO("rows " << rows << " seed " << seed << " active " << g.active_set.size());
      CHECK(g.active_set.size() > 5);  // the test is only worth something with binding constraints
      // The IPM stops at mean complementarity 1e-10: a weakly active constraint (multiplier
      // ~1e-5) may keep a slack ~1e-5, so x is within ~1e-5 of the exact vertex while the
      // objective, flat to first order there, agrees to 1e-8.
      CHECK((r.x - g.x).lpNorm<Eigen::Infinity>() < 2e-5);
      CHECK(r.objective == Approx(g.objective).epsilon(1e-8));
      // KKT on the IPM's own answer: stationarity with its multipliers, feasibility, signs.
      VectorXd grad(n);
      p.G.multiply(r.x, grad);
      grad += p.a - r.y_bounds - C.transpose() * r.y_rows;
      CHECK(grad.lpNorm<Eigen::Infinity>() < 1e-7);
      CHECK((r.x - p.lo).minCoeff() > -1e-8);
      CHECK((p.hi - r.x).minCoeff() > -1e-8);
      if (rows) {
        const VectorXd cx = C * r.x;
        for (int i = 0; i < n; ++i) {
          CHECK(cx(i) >= p.cl(i) - 1e-8);
          if (std::isfinite(p.cu(i))) CHECK(cx(i) <= p.cu(i) + 1e-8);
        }
      }
    }
  }
}

TEST_CASE("banded IPM reports bad input and an inconsistent row", "[optim][ipm]") {
  Problem p = random_problem(40, 2, true, 3);
  BandedIpm ipm;
  SECTION("lo >= hi") {
    p.lo(3) = p.hi(3);
    CHECK(ipm.solve(p.G, p.a, p.lo, p.hi, p.C, p.cl, p.cu).status == QpStatus::InvalidInput);
  }
  SECTION("NaN in the linear term") {
    p.a(0) = std::nan("");
    CHECK(ipm.solve(p.G, p.a, p.lo, p.hi, p.C, p.cl, p.cu).status == QpStatus::InvalidInput);
  }
  SECTION("a row that the box cannot meet is never Optimal") {
    // |C_0 x| <= sum |C_0k| max(|lo|, |hi|) < 1e3: asking for C_0 x >= 1e3 is infeasible.
    p.cl(0) = 1e3;
    p.cu(0) = 2e3;
    const auto st = ipm.solve(p.G, p.a, p.lo, p.hi, p.C, p.cl, p.cu).status;
    CHECK(st != QpStatus::Optimal);
  }
}
