#pragma once
/// @file banded_ipm.hpp
/// Primal-dual interior-point method for strictly convex QPs whose Hessian and constraint rows
/// are banded (optionally cyclic, as on a closed raceline):
///
///     min 1/2 x^T G x + a^T x   s.t.  lo <= x <= hi,   cl <= C x <= cu,
///
/// with C's row i nonzero only in columns i - b .. i + b (mod n when periodic).
///
/// Why a second solver next to Goldfarb-Idnani (qp.hpp): a raceline at 3 m on a 6 km circuit has
/// n ~ 2000 and a few hundred active bounds, and every active-set change of a dual active-set
/// method costs O(n^2) on its dense n x n factors. An interior-point method instead solves, per
/// iteration, the reduced Newton system
///
///     (G + D_x + C^T D_c C) dx = rhs,     D = S^{-1} Z  (diagonal),
///
/// which keeps G's band (C^T D C has half-bandwidth 2b): O(n b^2) per iteration, and the
/// iteration count (15-30) hardly depends on how many constraints end up active. The iteration is
/// Mehrotra's predictor-corrector (S. Mehrotra, "On the implementation of a primal-dual interior
/// point method", SIAM J. Optim. 2(4) (1992) 575-601; the QP form as in J. Nocedal, S. Wright,
/// "Numerical Optimization", 2nd ed., Springer 2006, Algorithm 16.4), one step length for primal
/// and dual variables.
///
/// The answer is accurate to the tolerance (relative residuals and complementarity), not exact as
/// an active-set vertex: 1e-10 by default, i.e. far below a micrometre on a raceline. Anything
/// but Optimal (MaxIterations, NumericalError, NotConvex, InvalidInput) is for the caller to
/// handle; the raceline falls back to Goldfarb-Idnani.
#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Core>

#include "ars/core/range_check.hpp"
#include "ars/optim/banded.hpp"
#include "ars/optim/qp.hpp"

namespace ars::optim {

/// m x n rows with a fixed stencil width: row i has entries w(i, k), k = 0..2b, in column
/// i + k - b (mod n when periodic; dropped outside 0..n-1 otherwise).
struct BandedRows {
  int b = 0;
  bool periodic = true;
  /// rows x (2b + 1), row-major: the assembly walks one row's stencil at a time.
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> w;

  [[nodiscard]] int rows() const noexcept { return static_cast<int>(w.rows()); }
  [[nodiscard]] int col(int i, int k, int n) const noexcept {
    const int j = i + k - b;  // in (-n, 2n) for b < n
    if (periodic) return j < 0 ? j + n : (j >= n ? j - n : j);
    return (j >= 0 && j < n) ? j : -1;
  }
};

struct BandedIpmSettings {
  int max_iterations = 60;
  double tol = 1e-10;     ///< on the relative dual and primal residuals and on the mean complementarity
  double step_frac = 0.995;  ///< fraction of the step to the boundary

  /// The range table, into rc. Nothing was checked before; the bounds are assumed, numerical:
  /// 1 .. 1000 iterations (an interior-point method converges in tens), a tolerance from near
  /// rounding to 1e-2, and a step fraction in [0.5, 0.9999] (1 would land on the boundary,
  /// where the barrier is infinite).
  void check(RangeCheck& rc) const {
    rc("max_iterations", max_iterations, 1, 1000)("tol", tol, 1e-16, 1e-2)("step_frac", step_frac, 0.5, 0.9999);
  }
  /// Throws std::invalid_argument naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    rc.throw_if_any("BandedIpmSettings");
  }
};

struct BandedIpmResult {
  QpStatus status = QpStatus::InvalidInput;
  int iterations = 0;
  double objective = 0.0;
  Eigen::VectorXd x;
  Eigen::VectorXd y_bounds;  ///< signed bound multipliers: > 0 on lo, < 0 on hi (as QpResult)
  Eigen::VectorXd y_rows;    ///< signed row multipliers: > 0 on cl, < 0 on cu
};

class BandedIpm {
 public:
  explicit BandedIpm(BandedIpmSettings s = {}) : s_(s) { s_.validate(); }
  [[nodiscard]] BandedIpmSettings& settings() noexcept { return s_; }

  /// G: the Hessian, its bandwidth at least 2 * C.b (C.rows() may be 0). Bounds must be finite
  /// (a raceline's are) with lo < hi; row limits may be +-inf (that side is then dropped).
  [[nodiscard]] const BandedIpmResult& solve(const SymmetricBandedMatrix& G, const Eigen::VectorXd& a,
                                             const Eigen::VectorXd& lo, const Eigen::VectorXd& hi,
                                             const BandedRows& C, const Eigen::VectorXd& cl,
                                             const Eigen::VectorXd& cu) {
    const int n = G.size(), m = C.rows();
    BandedIpmResult& r = res_;
    r.iterations = 0;
    r.status = QpStatus::InvalidInput;
    if (a.size() != n || lo.size() != n || hi.size() != n || cl.size() != m || cu.size() != m ||
        (m > 0 && (C.w.cols() != 2 * C.b + 1 || 2 * C.b > G.bandwidth() || C.periodic != G.periodic())) ||
        !a.allFinite() || !G.band().allFinite() || !C.w.allFinite() || !lo.allFinite() || !hi.allFinite() ||
        (lo.array() >= hi.array()).any() || cl.hasNaN() || cu.hasNaN() || (m > 0 && (cl.array() > cu.array()).any()))
      return r;
    resize(n, m);
    // Row sides in use: +inf / -inf limits are dropped.
    for (int i = 0; i < m; ++i) {
      has_cl_[i] = std::isfinite(cl(i));
      has_cu_[i] = std::isfinite(cu(i));
    }
    // Start: the box centre, slacks pushed to at least 1 away from 0 (Mehrotra's heuristic
    // shape), multipliers 1.
    x_ = 0.5 * (lo + hi);
    rows_times(C, x_, cx_);
    sl_ = (x_ - lo).cwiseMax(1e-2);
    su_ = (hi - x_).cwiseMax(1e-2);
    for (int i = 0; i < m; ++i) {
      tl_(i) = has_cl_[i] ? std::max(cx_(i) - cl(i), 1.0) : 1.0;
      tu_(i) = has_cu_[i] ? std::max(cu(i) - cx_(i), 1.0) : 1.0;
    }
    zl_.setOnes();
    zu_.setOnes();
    yl_.setOnes();
    yu_.setOnes();
    const double scale_d = 1.0 + a.lpNorm<Eigen::Infinity>();
    const double scale_p = 1.0 + std::max(lo.lpNorm<Eigen::Infinity>(), hi.lpNorm<Eigen::Infinity>());
    int npairs = 2 * n;
    for (int i = 0; i < m; ++i) npairs += (has_cl_[i] ? 1 : 0) + (has_cu_[i] ? 1 : 0);

    r.status = QpStatus::MaxIterations;
    for (int it = 0; it < s_.max_iterations; ++it) {
      // Residuals: rd = G x + a - (zl - zu) - C^T (yl - yu); primal ones per side.
      G.multiply(x_, rd_);
      rd_ += a - zl_ + zu_;
      for (int i = 0; i < m; ++i) ymix_(i) = (has_cl_[i] ? yl_(i) : 0.0) - (has_cu_[i] ? yu_(i) : 0.0);
      rows_transpose_add(C, ymix_, -1.0, rd_);
      rows_times(C, x_, cx_);
      rpl_ = x_ - lo - sl_;
      rpu_ = hi - x_ - su_;
      double mu = sl_.dot(zl_) + su_.dot(zu_), rp = std::max(rpl_.lpNorm<Eigen::Infinity>(), rpu_.lpNorm<Eigen::Infinity>());
      for (int i = 0; i < m; ++i) {
        rcl_(i) = has_cl_[i] ? cx_(i) - cl(i) - tl_(i) : 0.0;
        rcu_(i) = has_cu_[i] ? cu(i) - cx_(i) - tu_(i) : 0.0;
        if (has_cl_[i]) mu += tl_(i) * yl_(i);
        if (has_cu_[i]) mu += tu_(i) * yu_(i);
        rp = std::max({rp, std::abs(rcl_(i)), std::abs(rcu_(i))});
      }
      mu /= npairs;
      if (!std::isfinite(mu) || !rd_.allFinite()) {
        r.status = QpStatus::NumericalError;
        break;
      }
      if (rd_.lpNorm<Eigen::Infinity>() <= s_.tol * scale_d && rp <= s_.tol * scale_p && mu <= s_.tol) {
        r.status = QpStatus::Optimal;
        break;
      }
      ++r.iterations;
      // Reduced matrix M = G + D_x + C^T D_c C.
      M_ = G;
      for (int i = 0; i < n; ++i) M_.add_band(i, 0, zl_(i) / sl_(i) + zu_(i) / su_(i));
      for (int i = 0; i < m; ++i) {
        const double d = (has_cl_[i] ? yl_(i) / tl_(i) : 0.0) + (has_cu_[i] ? yu_(i) / tu_(i) : 0.0);
        if (d == 0.0) continue;
        const int w = 2 * C.b + 1;
        const double* ci = C.w.data() + static_cast<Eigen::Index>(i) * w;
        for (int p = 0; p < w; ++p) {
          const int jp = C.col(i, p, n);
          if (jp < 0) continue;
          const double cp = d * ci[p];
          for (int q = p; q < w; ++q) {
            if (!C.periodic && C.col(i, q, n) < 0) continue;
            M_.add_band(jp, q - p, cp * ci[q]);  // column jp + (q - p), mod n
          }
        }
      }
      if (!chol_.compute(M_)) {
        r.status = QpStatus::NotConvex;
        break;
      }
      // Predictor (sigma = 0), then the corrector with Mehrotra's centring.
      direction(C, 0.0, false);
      const double a_aff = max_step(1.0);
      double mu_aff = (sl_ + a_aff * dsl_).dot(zl_ + a_aff * dzl_) + (su_ + a_aff * dsu_).dot(zu_ + a_aff * dzu_);
      for (int i = 0; i < m; ++i) {
        if (has_cl_[i]) mu_aff += (tl_(i) + a_aff * dtl_(i)) * (yl_(i) + a_aff * dyl_(i));
        if (has_cu_[i]) mu_aff += (tu_(i) + a_aff * dtu_(i)) * (yu_(i) + a_aff * dyu_(i));
      }
      mu_aff /= npairs;
      const double sigma = std::pow(mu_aff / mu, 3);
      direction(C, sigma * mu, true);
      const double step = max_step(s_.step_frac);
      x_ += step * dx_;
      sl_ += step * dsl_;
      su_ += step * dsu_;
      zl_ += step * dzl_;
      zu_ += step * dzu_;
      tl_ += step * dtl_;
      tu_ += step * dtu_;
      yl_ += step * dyl_;
      yu_ += step * dyu_;
    }
    r.x = x_;
    r.y_bounds = zl_ - zu_;
    r.y_rows.resize(m);
    for (int i = 0; i < m; ++i) r.y_rows(i) = (has_cl_[i] ? yl_(i) : 0.0) - (has_cu_[i] ? yu_(i) : 0.0);
    G.multiply(x_, rd_);
    r.objective = 0.5 * x_.dot(rd_) + a.dot(x_);
    if (!r.x.allFinite()) r.status = QpStatus::NumericalError;
    return r;
  }

 private:
  void resize(int n, int m) {
    for (Eigen::VectorXd* v : {&x_, &sl_, &su_, &zl_, &zu_, &rd_, &rpl_, &rpu_, &dx_, &dsl_, &dsu_, &dzl_, &dzu_,
                               &rhs_, &dsl_aff_, &dsu_aff_, &dzl_aff_, &dzu_aff_})
      v->resize(n);
    for (Eigen::VectorXd* v : {&cx_, &tl_, &tu_, &yl_, &yu_, &ymix_, &rcl_, &rcu_, &dtl_, &dtu_, &dyl_, &dyu_, &cdx_,
                               &dtl_aff_, &dtu_aff_, &dyl_aff_, &dyu_aff_, &tmp_m_})
      v->resize(m);
    has_cl_.resize(static_cast<std::size_t>(m));
    has_cu_.resize(static_cast<std::size_t>(m));
  }

  static void rows_times(const BandedRows& C, const Eigen::VectorXd& x, Eigen::VectorXd& out) {
    const int n = static_cast<int>(x.size()), w = 2 * C.b + 1;
    for (int i = 0; i < C.rows(); ++i) {
      double s = 0.0;
      for (int k = 0; k < w; ++k) {
        const int j = C.col(i, k, n);
        if (j >= 0) s += C.w(i, k) * x(j);
      }
      out(i) = s;
    }
  }
  static void rows_transpose_add(const BandedRows& C, const Eigen::VectorXd& y, double alpha, Eigen::VectorXd& out) {
    const int n = static_cast<int>(out.size()), w = 2 * C.b + 1;
    for (int i = 0; i < C.rows(); ++i) {
      const double yi = alpha * y(i);
      if (yi == 0.0) continue;
      for (int k = 0; k < w; ++k) {
        const int j = C.col(i, k, n);
        if (j >= 0) out(j) += C.w(i, k) * yi;
      }
    }
  }

  // Newton direction for the complementarity target s z = target (target = sigma mu); with
  // `second_order` the predictor's ds_aff dz_aff is subtracted as well (Mehrotra's corrector).
  // Per pair (slack s, multiplier z, primal residual rp = (x-side) - s):
  //   ds = (x-side change) + rp,   dz = (target - s z - corr - z ds) / s.
  void direction(const BandedRows& C, double target, bool second_order) {
    const int n = static_cast<int>(x_.size()), m = C.rows();
    if (second_order) {  // the predictor's direction, for the corrector's second-order term
      dsl_aff_ = dsl_;
      dsu_aff_ = dsu_;
      dzl_aff_ = dzl_;
      dzu_aff_ = dzu_;
      dtl_aff_ = dtl_;
      dtu_aff_ = dtu_;
      dyl_aff_ = dyl_;
      dyu_aff_ = dyu_;
    }
    const auto cc = [&](double s, double z, double ds_a, double dz_a) {  // s z - target + corr
      return s * z - target + (second_order ? ds_a * dz_a : 0.0);
    };
    // rhs = -rd + sum over pairs of (+-row) * (z rp - rc) / s, with rc = s z - target + corr:
    // lower box pair (row +e_i): dzl = -(rcl + zl dsl)/sl, dsl = dx + rpl.
    rhs_ = -rd_;
    for (int i = 0; i < n; ++i) {
      const double rcl = cc(sl_(i), zl_(i), second_order ? dsl_aff_(i) : 0.0, second_order ? dzl_aff_(i) : 0.0);
      const double rcu = cc(su_(i), zu_(i), second_order ? dsu_aff_(i) : 0.0, second_order ? dzu_aff_(i) : 0.0);
      rhs_(i) += -(rcl + zl_(i) * rpl_(i)) / sl_(i) + (rcu + zu_(i) * rpu_(i)) / su_(i);
    }
    for (int i = 0; i < m; ++i) {
      double v = 0.0;
      if (has_cl_[i]) {
        const double rc = cc(tl_(i), yl_(i), second_order ? dtl_aff_(i) : 0.0, second_order ? dyl_aff_(i) : 0.0);
        v += -(rc + yl_(i) * rcl_(i)) / tl_(i);
      }
      if (has_cu_[i]) {
        const double rc = cc(tu_(i), yu_(i), second_order ? dtu_aff_(i) : 0.0, second_order ? dyu_aff_(i) : 0.0);
        v += (rc + yu_(i) * rcu_(i)) / tu_(i);
      }
      tmp_m_(i) = v;
    }
    rows_transpose_add(C, tmp_m_, 1.0, rhs_);
    dx_ = rhs_;
    chol_.solve_in_place(dx_);
    // Back-substitution for slacks and multipliers.
    for (int i = 0; i < n; ++i) {
      const double rcl = cc(sl_(i), zl_(i), second_order ? dsl_aff_(i) : 0.0, second_order ? dzl_aff_(i) : 0.0);
      const double rcu = cc(su_(i), zu_(i), second_order ? dsu_aff_(i) : 0.0, second_order ? dzu_aff_(i) : 0.0);
      dsl_(i) = dx_(i) + rpl_(i);
      dsu_(i) = -dx_(i) + rpu_(i);
      dzl_(i) = -(rcl + zl_(i) * dsl_(i)) / sl_(i);
      dzu_(i) = -(rcu + zu_(i) * dsu_(i)) / su_(i);
    }
    rows_times(C, dx_, cdx_);
    for (int i = 0; i < m; ++i) {
      if (has_cl_[i]) {
        const double rc = cc(tl_(i), yl_(i), second_order ? dtl_aff_(i) : 0.0, second_order ? dyl_aff_(i) : 0.0);
        dtl_(i) = cdx_(i) + rcl_(i);
        dyl_(i) = -(rc + yl_(i) * dtl_(i)) / tl_(i);
      } else {
        dtl_(i) = dyl_(i) = 0.0;
      }
      if (has_cu_[i]) {
        const double rc = cc(tu_(i), yu_(i), second_order ? dtu_aff_(i) : 0.0, second_order ? dyu_aff_(i) : 0.0);
        dtu_(i) = -cdx_(i) + rcu_(i);
        dyu_(i) = -(rc + yu_(i) * dtu_(i)) / tu_(i);
      } else {
        dtu_(i) = dyu_(i) = 0.0;
      }
    }
  }

  // Largest step in (0, 1] keeping every slack and multiplier positive, times frac.
  [[nodiscard]] double max_step(double frac) const {
    double t = 1.0 / frac;
    const auto limit = [&](const Eigen::VectorXd& v, const Eigen::VectorXd& dv) {
      for (Eigen::Index i = 0; i < v.size(); ++i)
        if (dv(i) < 0.0) t = std::min(t, -v(i) / dv(i));
    };
    limit(sl_, dsl_);
    limit(su_, dsu_);
    limit(zl_, dzl_);
    limit(zu_, dzu_);
    for (Eigen::Index i = 0; i < tl_.size(); ++i) {
      const auto ii = static_cast<std::size_t>(i);
      if (has_cl_[ii]) {
        if (dtl_(i) < 0.0) t = std::min(t, -tl_(i) / dtl_(i));
        if (dyl_(i) < 0.0) t = std::min(t, -yl_(i) / dyl_(i));
      }
      if (has_cu_[ii]) {
        if (dtu_(i) < 0.0) t = std::min(t, -tu_(i) / dtu_(i));
        if (dyu_(i) < 0.0) t = std::min(t, -yu_(i) / dyu_(i));
      }
    }
    return std::min(1.0, frac * t);
  }

  BandedIpmSettings s_;
  BandedIpmResult res_;
  SymmetricBandedMatrix M_;
  BandedCholesky chol_;
  Eigen::VectorXd x_, sl_, su_, zl_, zu_, rd_, rpl_, rpu_, dx_, dsl_, dsu_, dzl_, dzu_, rhs_;
  Eigen::VectorXd dsl_aff_, dsu_aff_, dzl_aff_, dzu_aff_;
  Eigen::VectorXd cx_, tl_, tu_, yl_, yu_, ymix_, rcl_, rcu_, dtl_, dtu_, dyl_, dyu_, cdx_;
  Eigen::VectorXd dtl_aff_, dtu_aff_, dyl_aff_, dyu_aff_, tmp_m_;
  std::vector<char> has_cl_, has_cu_;
};

}  // namespace ars::optim
