#pragma once
/// @file qp.hpp
/// Strictly convex quadratic programs by the Goldfarb–Idnani dual active-set method
/// (D. Goldfarb, A. Idnani, "A numerically stable dual method for solving strictly convex
/// quadratic programs", Math. Programming 27 (1983) 1-33; "GI" below, the method of quadprog).
///
///     minimise    1/2 x^T G x + a^T x          G symmetric positive definite (n x n)
///     subject to  Aeq x  = beq                 m_eq rows
///                 Ain x >= bin                 m_in rows   (sign convention: ">=", as in GI)
///                 lo <= x <= hi                box; -inf / +inf entries mean "no bound"
///
/// Why the dual method: it starts at the unconstrained minimum -G^{-1} a, which is dual feasible,
/// and adds violated constraints one at a time while keeping the multipliers >= 0; no feasible
/// starting point (phase 1) is needed, every iterate is the optimum of a sub-problem, and
/// infeasibility shows up as "no dual step direction" (GI step 2(c)).
///
/// Multiplier convention (the result's y_*): at the solution
///     G x + a = Aeq^T y_eq + Ain^T y_in + y_bounds,
/// y_eq free, y_in >= 0, y_bounds(i) >= 0 when x_i sits on lo_i, <= 0 on hi_i, 0 when inside
/// (a fixed variable lo_i == hi_i is an equality: y_bounds(i) of either sign).
///
/// Factorisation: GI keep J = L^{-T} Q with G = L L^T, and the QR factor R of the active normals
/// in the G^{-1} metric: J^T N_A = [R; 0]. J1 = J(:, 0:q) and J2 = J(:, q:n) then give the
/// reduced inverse Hessian H = J2 J2^T and N* = R^{-1} J1^T (GI's implementation section). Adding a
/// constraint applies one Householder reflection to J2 (GI use Givens rotations; any orthogonal
/// transform that zeroes J2^T n below its first entry does, and the reflector reuses z = J2 J2^T n
/// so it costs one rank-1 update); dropping one restores R with Givens rotations, as GI do.
///
/// Step labels in the comments follow GI's algorithm: step 0 (unconstrained minimum), step 1
/// (pick a violated constraint), step 2(a) (step directions z, r), 2(b) (step lengths t1, t2),
/// 2(c) (i) infeasible, (ii) dual-only step, (iii) primal and dual step, full or partial.
///
/// Cost: set_hessian: dense O(n^3); banded O(n b^2) for L plus O(n^2 b) for J0 = L^{-T}.
/// solve: O(n^2) to restore J = J0, then per active-set change (q active, k the dropped position)
///   d = J^T n+        O(n) for a bound, O(n nnz(row)) for a sparse row, O(n^2) for a dense one
///   z, r, add         O(n (n - q) + q^2)      (gemv J2 d2, triangular solve, rank-1 J2 update)
///   drop              O(n (q - k) + q^2)      (Givens on J's columns and R's rows)
///   violation scan    O(nnz(Ain) + n)         (O(m_in n) for a dense Ain)
/// The J updates stay dense whatever the structure of G; a solve with Q changes is O(Q n^2).
///
/// Real-time use: QpSolver::resize() allocates the work space; solve() then never allocates, and
/// neither does a repeated set_hessian(SymmetricBandedMatrix) of the same size (the first one
/// sizes its factor). The dense set_hessian may (Eigen's blocked LLT and triangular solve take
/// work space). tests/control/test_qp_alloc.cpp counts both operator new and Eigen's mallocs.
/// Vectors passed as Eigen expressions that are not plain contiguous vectors make Eigen::Ref
/// create a temporary: pass Eigen::VectorXd (or a contiguous segment).
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/Jacobi>
#include <Eigen/SparseCore>

#include "ars/core/error.hpp"
#include "ars/core/range_check.hpp"
#include "ars/optim/banded.hpp"

namespace ars::optim {

enum class QpStatus : std::uint8_t {
  Optimal,        ///< x satisfies the KKT conditions within the tolerances (checked a posteriori)
  Infeasible,     ///< no x satisfies the constraints (inconsistent equalities, or GI step 2(c) found
                  ///< no primal and no dual step for a violated constraint)
  MaxIterations,  ///< settings.max_iterations active-set changes without reaching optimality
  NotConvex,      ///< G is not (numerically) positive definite: the Cholesky factorisation failed
  InvalidInput,   ///< wrong sizes, NaN/inf in the data, lo > hi, no Hessian set, G not symmetric
  NumericalError, ///< a non-finite iterate, or the final KKT sanity check failed (ill-conditioning)
};

[[nodiscard]] constexpr const char* to_string(QpStatus s) noexcept {
  switch (s) {
    case QpStatus::Optimal: return "Optimal";
    case QpStatus::Infeasible: return "Infeasible";
    case QpStatus::MaxIterations: return "MaxIterations";
    case QpStatus::NotConvex: return "NotConvex";
    case QpStatus::InvalidInput: return "InvalidInput";
    case QpStatus::NumericalError: return "NumericalError";
  }
  return "?";
}

/// One active inequality or bound. Equalities are always active and are not listed.
struct ActiveConstraint {
  enum class Kind : std::uint8_t { Inequality, LowerBound, UpperBound };
  Kind kind = Kind::Inequality;
  int index = 0;  ///< row of Ain, or variable index for a bound
  friend bool operator==(const ActiveConstraint&, const ActiveConstraint&) = default;
};

struct QpSettings {
  /// Cap on active-set changes: every constraint added or dropped counts one, including the
  /// equality and warm-start additions. 0 = automatic: 10 (n + m_eq + m_in + finite bounds) + 10.
  /// The method terminates finitely in exact arithmetic (the dual objective rises with every full
  /// step, GI); this only stops cycling on rounding.
  int max_iterations = 0;
  /// Primal tolerance [units of x]. A constraint counts as violated when its slack divided by the
  /// Euclidean norm of its row, i.e. the distance from x to its hyperplane, is below -this; an
  /// equality that is linearly dependent on earlier ones is accepted as redundant when its
  /// residual distance is within this, else the problem is Infeasible. Meant for x of order 1.
  double feasibility_tol = 1e-10;
  /// Linear-dependence tolerance [-, relative]. A constraint row n is dependent on the active ones
  /// when ||J2^T n|| <= dependency_tol * ||J^T n||: the part of n outside their span (measured in
  /// the G^{-1} metric, where GI work) is rounding-level. Then no primal step exists (GI's z = 0).
  double dependency_tol = 1e-12;
  /// A posteriori check before reporting Optimal [-, relative]: the stationarity residual
  /// ||G x + a - N^T y||_inf must be below this times (1 + ||a||_inf + ||G x||_inf), and the
  /// active constraints' residual distances below this times (1 + ||x||_inf). A sanity net against
  /// ill-conditioning, not the accuracy achieved (which is near rounding, see the tests).
  double kkt_check_tol = 1e-6;

  /// The range table, into rc (names prefixed by `prefix` where a larger struct holds this one).
  /// Nothing was checked before; the bounds are assumed, numerical: an iteration cap up to 1e7
  /// (0: automatic), tolerances from near rounding (1e-16) to 1e-2 (1 for the a-posteriori
  /// check, a relative residual), for x of order 1.
  void check(RangeCheck& rc, const std::string& prefix = {}) const {
    const auto n = [&](const char* f) { return prefix + f; };
    rc(n("max_iterations").c_str(), max_iterations, 0, 1e7)(n("feasibility_tol").c_str(), feasibility_tol, 1e-16, 1e-2)(
        n("dependency_tol").c_str(), dependency_tol, 1e-16, 1e-2)(n("kkt_check_tol").c_str(), kkt_check_tol, 1e-16, 1.0);
  }
  /// Throws InputError naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    if (!rc.ok()) throw InputError("QpSettings: " + rc.errors());
  }
};

struct QpResult {
  QpStatus status = QpStatus::InvalidInput;
  int iterations = 0;       ///< active-set changes made (see QpSettings::max_iterations)
  double objective = 0.0;   ///< 1/2 x^T G x + a^T x at the returned x
  /// Optimal: the minimiser. Infeasible / MaxIterations / NumericalError: the last iterate (finite,
  /// in general violating constraints; zeros if it was not finite). NotConvex / InvalidInput: 0.
  Eigen::VectorXd x;
  Eigen::VectorXd y_eq;      ///< multipliers of Aeq x = beq (free sign), see the file comment
  Eigen::VectorXd y_in;      ///< multipliers of Ain x >= bin (>= 0)
  Eigen::VectorXd y_bounds;  ///< signed bound multipliers: > 0 on lo, < 0 on hi
  /// Active inequalities and bounds, in the order they entered; pass it as the next warm start.
  std::vector<ActiveConstraint> active_set;
};

using SparseRowMatrix = Eigen::SparseMatrix<double, Eigen::RowMajor, int>;

/// Read-only view of a constraint matrix, dense (column-major) or sparse (row-major). Converts
/// implicitly from Eigen::MatrixXd and SparseRowMatrix and holds pointers only: a parameter type,
/// it must not outlive the matrix. Sparse rows make the violation scan O(nnz) instead of O(m n),
/// which is what the raceline's 3-nonzero curvature rows need.
class ConstraintRows {
 public:
  ConstraintRows() = default;
  ConstraintRows(const Eigen::MatrixXd& m) noexcept  // NOLINT(google-explicit-constructor): by design
      : rows_(m.rows()), cols_(m.cols()), dense_(m.data()), ld_(m.rows()) {}
  ConstraintRows(const SparseRowMatrix& m) noexcept  // NOLINT(google-explicit-constructor)
      : rows_(m.rows()), cols_(m.cols()), sparse_(true), outer_(m.outerIndexPtr()),
        inner_(m.innerIndexPtr()), val_(m.valuePtr()), nnz_(m.innerNonZeroPtr()) {}
  /// Dense column-major block: element (r, c) at data[r + c * outer_stride].
  ConstraintRows(const double* data, Eigen::Index rows, Eigen::Index cols, Eigen::Index outer_stride) noexcept
      : rows_(rows), cols_(cols), dense_(data), ld_(outer_stride) {}

  [[nodiscard]] Eigen::Index rows() const noexcept { return rows_; }
  [[nodiscard]] Eigen::Index cols() const noexcept { return cols_; }
  [[nodiscard]] bool sparse() const noexcept { return sparse_; }

 private:
  friend class QpSolver;
  using DenseMap = Eigen::Map<const Eigen::MatrixXd, 0, Eigen::OuterStride<>>;
  [[nodiscard]] DenseMap map() const noexcept { return {dense_, rows_, cols_, Eigen::OuterStride<>(ld_)}; }
  [[nodiscard]] Eigen::Index row_begin(Eigen::Index r) const noexcept { return outer_[r]; }
  [[nodiscard]] Eigen::Index row_end(Eigen::Index r) const noexcept {
    return nnz_ ? outer_[r] + nnz_[r] : outer_[r + 1];
  }
  [[nodiscard]] bool all_finite() const noexcept {
    if (!sparse_) return rows_ == 0 || map().allFinite();
    for (Eigen::Index r = 0; r < rows_; ++r)
      for (Eigen::Index k = row_begin(r); k < row_end(r); ++k)
        if (!std::isfinite(val_[k])) return false;
    return true;
  }
  [[nodiscard]] double dot(Eigen::Index r, const Eigen::VectorXd& x) const noexcept {
    double s = 0.0;
    if (!sparse_) {
      for (Eigen::Index c = 0; c < cols_; ++c) s += dense_[r + c * ld_] * x(c);
    } else {
      for (Eigen::Index k = row_begin(r); k < row_end(r); ++k) s += val_[k] * x(inner_[k]);
    }
    return s;
  }
  [[nodiscard]] double norm(Eigen::Index r) const noexcept {
    double s = 0.0;
    if (!sparse_) {
      for (Eigen::Index c = 0; c < cols_; ++c) s += dense_[r + c * ld_] * dense_[r + c * ld_];
    } else {
      for (Eigen::Index k = row_begin(r); k < row_end(r); ++k) s += val_[k] * val_[k];
    }
    return std::sqrt(s);
  }
  // d = J^T n_r. Dense: gather the (strided) row, then one transposed gemv. Sparse: each entry of d
  // is a gather from one contiguous column of J, O(n nnz_r).
  void jt_row(Eigen::Index r, const Eigen::MatrixXd& J, Eigen::VectorXd& d, Eigen::VectorXd& buf) const noexcept {
    if (!sparse_) {
      for (Eigen::Index c = 0; c < cols_; ++c) buf(c) = dense_[r + c * ld_];
      d.noalias() = J.transpose() * buf;
      return;
    }
    const Eigen::Index n = J.rows(), b = row_begin(r), e = row_end(r);
    for (Eigen::Index j = 0; j < n; ++j) {
      const double* col = J.data() + j * n;
      double s = 0.0;
      for (Eigen::Index k = b; k < e; ++k) s += col[inner_[k]] * val_[k];
      d(j) = s;
    }
  }
  // out += A^T y (for the KKT check).
  void add_transpose_times(const Eigen::VectorXd& y, Eigen::VectorXd& out) const noexcept {
    if (rows_ == 0) return;
    if (!sparse_) {
      out.noalias() += map().transpose() * y;
      return;
    }
    for (Eigen::Index r = 0; r < rows_; ++r)
      for (Eigen::Index k = row_begin(r); k < row_end(r); ++k) out(inner_[k]) += val_[k] * y(r);
  }

  Eigen::Index rows_ = 0, cols_ = 0;
  bool sparse_ = false;
  const double* dense_ = nullptr;
  Eigen::Index ld_ = 0;
  const int* outer_ = nullptr;
  const int* inner_ = nullptr;
  const double* val_ = nullptr;
  const int* nnz_ = nullptr;
};

/// Reusable Goldfarb–Idnani solver for a fixed size (n variables, m_eq equalities, m_in
/// inequalities; bounds on every variable are always available). Typical real-time use:
///
///     QpSolver qp(n, m_eq, m_in);            // allocates
///     if (!qp.set_hessian(G)) ...;           // factorise once (dense or SymmetricBandedMatrix)
///     for (;;) {                             // each control step: new a, b, bounds
///       const QpResult& r = qp.solve(a, Aeq, beq, Ain, bin, lo, hi, qp.result().active_set);
///     }
///
/// solve() returns a reference to the solver's own result (overwritten by the next solve), which
/// is what keeps it allocation-free. Not thread-safe; one solver per thread.
class QpSolver {
 public:
  QpSolver() = default;
  QpSolver(Eigen::Index n, Eigen::Index m_eq, Eigen::Index m_in, const QpSettings& settings = {})
      : settings_(settings) {
    settings_.validate();
    resize(n, m_eq, m_in);
  }

  /// Allocates all work space for (n, m_eq, m_in); forgets the Hessian. Throws InputError for
  /// n < 1 or negative counts (setup-time input).
  void resize(Eigen::Index n, Eigen::Index m_eq, Eigen::Index m_in) {
    if (n < 1 || m_eq < 0 || m_in < 0)
      throw InputError("QpSolver::resize: need n >= 1, m_eq >= 0, m_in >= 0 (n=" + std::to_string(n) +
                       ", m_eq=" + std::to_string(m_eq) + ", m_in=" + std::to_string(m_in) + ")");
    n_ = n;
    meq_ = m_eq;
    min_ = m_in;
    lo0_ = meq_ + min_;
    hi0_ = lo0_ + n_;
    mtot_ = hi0_ + n_;
    hess_ = HessKind::None;
    hess_status_ = QpStatus::InvalidInput;
    J0_.setZero(n, n);
    J_.setZero(n, n);
    R_.setZero(n, n);
    G_.resize(0, 0);
    for (Eigen::VectorXd* v : {&x_, &d_, &z_, &r_, &u_, &v_, &w_, &tmp_, &cvec_, &gx_, &rowbuf_}) v->setZero(n);
    sbuf_.setZero(std::max(meq_, min_));
    rownorm_.setZero(meq_ + min_);
    inv_rownorm_.setZero(meq_ + min_);
    state_.assign(mtot_, kOff);
    active_.assign(n, 0);
    warm_.assign(n, ActiveConstraint{});
    res_ = QpResult{};
    res_.x.setZero(n);
    res_.y_eq.setZero(meq_);
    res_.y_in.setZero(min_);
    res_.y_bounds.setZero(n);
    res_.active_set.reserve(n);
  }

  [[nodiscard]] Eigen::Index n() const noexcept { return n_; }
  [[nodiscard]] Eigen::Index m_eq() const noexcept { return meq_; }
  [[nodiscard]] Eigen::Index m_in() const noexcept { return min_; }
  [[nodiscard]] QpSettings& settings() noexcept { return settings_; }
  [[nodiscard]] const QpSettings& settings() const noexcept { return settings_; }

  /// Dense G: Cholesky (LLT) and J0 = L^{-T}, O(n^3). Only the lower triangle feeds the factor,
  /// but G must be symmetric to 1e-10 relative. Returns false (and hessian_status() says why:
  /// InvalidInput or NotConvex) when G is unusable; solve() then returns that status.
  [[nodiscard]] bool set_hessian(const Eigen::MatrixXd& G) {
    hess_ = HessKind::None;
    hess_status_ = QpStatus::InvalidInput;
    if (G.rows() != n_ || G.cols() != n_ || !G.allFinite()) return false;
    const double gmax = G.cwiseAbs().maxCoeff();
    for (Eigen::Index j = 0; j < n_; ++j)
      for (Eigen::Index i = j + 1; i < n_; ++i)
        if (std::abs(G(i, j) - G(j, i)) > 1e-10 * std::max(1.0, gmax)) return false;
    hess_status_ = QpStatus::NotConvex;
    llt_.compute(G);
    if (llt_.info() != Eigen::Success) return false;
    // Eigen's LLT only fails on a pivot <= 0; also refuse pivots at rounding level of the diagonal
    // (numerically singular G), the same floor as BandedCholesky.
    const double floor = static_cast<double>(n_) * std::numeric_limits<double>::epsilon() *
                         G.diagonal().cwiseAbs().maxCoeff();
    const auto& lm = llt_.matrixLLT();
    for (Eigen::Index i = 0; i < n_; ++i)
      if (!(lm(i, i) * lm(i, i) > floor)) return false;
    // GI step 0: J = L^{-T} (so that J^T G J = I and H = G^{-1} = J J^T). U = L^T: U J0 = I.
    J0_.setIdentity();
    llt_.matrixU().solveInPlace(J0_);
    G_ = G;
    hess_ = HessKind::Dense;
    hess_status_ = QpStatus::Optimal;
    return true;
  }

  /// Banded (optionally periodic) G: O(n b^2) Cholesky, O(n^2 b) for J0 = L^{-T}.
  [[nodiscard]] bool set_hessian(const SymmetricBandedMatrix& G) {
    hess_ = HessKind::None;
    hess_status_ = QpStatus::InvalidInput;
    if (G.size() != n_ || !G.band().allFinite()) return false;
    hess_status_ = QpStatus::NotConvex;
    if (!chol_b_.compute(G)) return false;
    chol_b_.inverse_transpose_factor(J0_);
    Gb_ = G;
    hess_ = HessKind::Banded;
    hess_status_ = QpStatus::Optimal;
    return true;
  }

  /// Optimal when the last set_hessian succeeded, else why it failed (InvalidInput when unset).
  [[nodiscard]] QpStatus hessian_status() const noexcept { return hess_status_; }

  /// Solves with the factorised G. Sizes: a n; Aeq m_eq x n (or 0 rows when m_eq = 0); beq m_eq;
  /// Ain m_in x n; bin m_in; lo, hi n, or empty for "no bounds". beq, bin, a and the matrices must
  /// be finite; lo may hold -inf, hi +inf. `warm`: the active set of an earlier solution (e.g.
  /// result().active_set itself): those constraints are made active first; entries that are out
  /// of range, duplicated, on an infinite bound, or linearly dependent on earlier ones are
  /// skipped, and ones whose multiplier turns out negative are dropped again (see warm_start()).
  [[nodiscard]] const QpResult& solve(const Eigen::Ref<const Eigen::VectorXd>& a, ConstraintRows Aeq,
                                      const Eigen::Ref<const Eigen::VectorXd>& beq, ConstraintRows Ain,
                                      const Eigen::Ref<const Eigen::VectorXd>& bin,
                                      const Eigen::Ref<const Eigen::VectorXd>& lo,
                                      const Eigen::Ref<const Eigen::VectorXd>& hi,
                                      std::span<const ActiveConstraint> warm = {}) {
    // Copy the warm set first: it may be res_.active_set, which is about to be overwritten.
    nwarm_ = std::min<std::size_t>(warm.size(), warm_.size());
    std::copy_n(warm.begin(), nwarm_, warm_.begin());
    res_.iterations = 0;
    res_.active_set.clear();
    iterations_ = 0;
    QpStatus st = bind(a, Aeq, beq, Ain, bin, lo, hi);
    if (st != QpStatus::Optimal) return finish_without_iterate(st);
    st = run();
    return finish(st);
  }

  [[nodiscard]] const QpResult& result() const noexcept { return res_; }

 private:
  enum class HessKind : std::uint8_t { None, Dense, Banded };
  static constexpr signed char kInactive = 0, kActive = 1, kOff = 2;
  static constexpr double kInf = std::numeric_limits<double>::infinity();

  // ---- problem binding and validation --------------------------------------------------------
  QpStatus bind(const Eigen::Ref<const Eigen::VectorXd>& a, const ConstraintRows& Aeq,
                const Eigen::Ref<const Eigen::VectorXd>& beq, const ConstraintRows& Ain,
                const Eigen::Ref<const Eigen::VectorXd>& bin, const Eigen::Ref<const Eigen::VectorXd>& lo,
                const Eigen::Ref<const Eigen::VectorXd>& hi) {
    if (n_ == 0) return QpStatus::InvalidInput;
    if (hess_ == HessKind::None) return hess_status_;
    auto rows_ok = [&](const ConstraintRows& A, Eigen::Index m) {
      return A.rows() == m && (m == 0 || A.cols() == n_);
    };
    if (a.size() != n_ || !rows_ok(Aeq, meq_) || beq.size() != meq_ || !rows_ok(Ain, min_) ||
        bin.size() != min_ || (lo.size() != 0 && lo.size() != n_) || (hi.size() != 0 && hi.size() != n_))
      return QpStatus::InvalidInput;
    if (!a.allFinite() || !beq.allFinite() || !bin.allFinite() || !Aeq.all_finite() || !Ain.all_finite())
      return QpStatus::InvalidInput;
    a_ = a.data();
    beq_ = beq.data();
    bin_ = bin.data();
    lo_ = lo.size() ? lo.data() : nullptr;
    hi_ = hi.size() ? hi.data() : nullptr;
    eq_ = Aeq;
    in_ = Ain;
    for (Eigen::Index i = 0; i < n_; ++i) {
      const double l = lo_ ? lo_[i] : -kInf, h = hi_ ? hi_[i] : kInf;
      if (std::isnan(l) || std::isnan(h) || l == kInf || h == -kInf || l > h) return QpStatus::InvalidInput;
    }
    return QpStatus::Optimal;
  }

  // ---- constraint access: ids [0,meq) equalities, [meq,lo0) Ain rows, [lo0,hi0) x_i >= lo_i,
  //      [hi0,mtot) -x_i >= -hi_i. Every constraint is n_c^T x >= b_c (or = b_c). ---------------
  [[nodiscard]] double rhs(Eigen::Index c) const noexcept {
    if (c < meq_) return beq_[c];
    if (c < lo0_) return bin_[c - meq_];
    if (c < hi0_) return lo_[c - lo0_];
    return -hi_[c - hi0_];
  }
  [[nodiscard]] double slack(Eigen::Index c) const noexcept {
    if (c < meq_) return eq_.dot(c, x_) - beq_[c];
    if (c < lo0_) return in_.dot(c - meq_, x_) - bin_[c - meq_];
    if (c < hi0_) return x_(c - lo0_) - lo_[c - lo0_];
    return hi_[c - hi0_] - x_(c - hi0_);
  }
  [[nodiscard]] double row_norm(Eigen::Index c) const noexcept { return c < lo0_ ? rownorm_(c) : 1.0; }
  // d = J^T n_c (GI's d = [d1; d2]); a bound's row of J costs O(n).
  void load_d(Eigen::Index c) noexcept {
    if (c < meq_) {
      eq_.jt_row(c, J_, d_, rowbuf_);
    } else if (c < lo0_) {
      in_.jt_row(c - meq_, J_, d_, rowbuf_);
    } else if (c < hi0_) {
      d_ = J_.row(c - lo0_).transpose();
    } else {
      d_ = -J_.row(c - hi0_).transpose();
    }
  }

  // ---- GI building blocks ---------------------------------------------------------------------
  // GI step 2(a): primal direction z = H n+ = J2 d2 and dual direction r = N* n+ = R^{-1} d1.
  void directions() noexcept {
    const Eigen::Index k = n_ - q_;
    if (k > 0) {
      z_.noalias() = J_.rightCols(k) * d_.tail(k);
    } else {
      z_.setZero();
    }
    if (q_ > 0) {
      r_.head(q_) = d_.head(q_);
      R_.topLeftCorner(q_, q_).triangularView<Eigen::Upper>().solveInPlace(r_.head(q_));
    }
  }
  // Dependence test of GI step 2(b): is n+ (numerically) in the span of the active normals?
  [[nodiscard]] bool dependent(double& d2_sq) const noexcept {
    if (q_ >= n_) {
      d2_sq = 0.0;
      return true;
    }
    d2_sq = d_.tail(n_ - q_).squaredNorm();
    const double d_sq = d2_sq + d_.head(q_).squaredNorm();
    const double tol = settings_.dependency_tol;
    return d2_sq <= tol * tol * d_sq;
  }
  // Adds constraint c (directions() done for it, not dependent) with multiplier u_new: the
  // J/R update for adding a constraint (GI's implementation). A reflector Q2 = I - beta v v^T with
  // Q2 d2 = gamma e1 makes J2^T n+ = gamma e1, so R gains the column [d1; gamma]. J2 v is
  // z + sigma ||d2|| J2 e1, so the update is one rank-1 pass over J2: O(n (n - q)).
  void add_constraint(Eigen::Index c, double u_new) noexcept {
    const Eigen::Index k = n_ - q_;
    const double d20 = d_(q_);
    const double nrm = d_.tail(k).norm();
    const double sgn = d20 >= 0.0 ? 1.0 : -1.0;
    v_.head(k) = d_.tail(k);
    v_(0) += sgn * nrm;
    const double beta = 1.0 / (nrm * (nrm + std::abs(d20)));
    w_ = z_ + (sgn * nrm) * J_.col(q_);
    w_ *= beta;
    for (Eigen::Index j = 0; j < k; ++j) {
      const double vj = v_(j);
      if (vj != 0.0) J_.col(q_ + j).noalias() -= vj * w_;  // bounds give sparse d2 early on
    }
    R_.col(q_).head(q_) = d_.head(q_);
    R_(q_, q_) = -sgn * nrm;
    active_[q_] = c;
    u_(q_) = u_new;
    state_[c] = kActive;
    ++q_;
  }
  // Drops the constraint at active position pos (GI's deletion update): delete its column
  // of R, then Givens rotations on rows (j, j+1) restore the triangle; the same rotations act on
  // columns j, j+1 of J (J^T N = [R; 0] is kept) and on d = J^T n+ so that step 2(a) can reuse
  // it. O(n (q - pos) + q^2).
  void drop_constraint(Eigen::Index pos) noexcept {
    state_[active_[pos]] = kInactive;
    for (Eigen::Index j = pos; j + 1 < q_; ++j) {
      active_[j] = active_[j + 1];
      u_(j) = u_(j + 1);
      R_.col(j).head(j + 2) = R_.col(j + 1).head(j + 2);
    }
    for (Eigen::Index j = pos; j + 1 < q_; ++j) {
      const double a = R_(j, j), b = R_(j + 1, j);
      if (b == 0.0) continue;
      const double h = std::hypot(a, b), c = a / h, s = b / h;
      R_(j, j) = h;
      R_(j + 1, j) = 0.0;
      for (Eigen::Index l = j + 1; l + 1 < q_; ++l) {
        const double t1 = R_(j, l), t2 = R_(j + 1, l);
        R_(j, l) = c * t1 + s * t2;
        R_(j + 1, l) = -s * t1 + c * t2;
      }
      // applyOnTheRight(p, q, G(c, s)) makes col_p = c col_p - s col_q; we want + s.
      J_.applyOnTheRight(j, j + 1, Eigen::JacobiRotation<double>(c, -s));
      const double t1 = d_(j), t2 = d_(j + 1);
      d_(j) = c * t1 + s * t2;
      d_(j + 1) = -s * t1 + c * t2;
    }
    --q_;
  }
  // x and u on the current active manifold in closed form (only used after a warm-start drop,
  // where GI's incremental update does not apply): x = -H a + N*^T b_A, u = N* (G x + a), i.e.
  // x = -J2 J2^T a + J1 R^{-T} b_A and u = R^{-1} (R^{-T} b_A + J1^T a). O(n^2).
  void recompute_on_manifold() noexcept {
    tmp_.noalias() = J_.transpose() * Eigen::Map<const Eigen::VectorXd>(a_, n_);
    for (Eigen::Index j = 0; j < q_; ++j) cvec_(j) = rhs(active_[j]);
    if (q_ > 0) R_.topLeftCorner(q_, q_).transpose().triangularView<Eigen::Lower>().solveInPlace(cvec_.head(q_));
    u_.head(q_) = cvec_.head(q_) + tmp_.head(q_);
    if (q_ > 0) R_.topLeftCorner(q_, q_).triangularView<Eigen::Upper>().solveInPlace(u_.head(q_));
    cvec_.tail(n_ - q_) = -tmp_.tail(n_ - q_);
    x_.noalias() = J_ * cvec_;
  }
  // Makes c active by a full step whatever the sign of its slack (equalities, warm start): the
  // step x += t2 z moves x along the current manifold onto n_c^T x = b_c (GI step 2(c)(iii) with
  // t = t2, which may be negative here). The multipliers are not updated: the caller recomputes
  // them once in closed form after the whole batch, which saves the O(q^2) r = R^{-1} d1 per
  // addition. Returns false when c is dependent on the active set (not added).
  bool force_add(Eigen::Index c) noexcept {
    const double s = slack(c);
    load_d(c);
    const Eigen::Index k = n_ - q_;
    if (k > 0) z_.noalias() = J_.rightCols(k) * d_.tail(k);
    double d2_sq = 0.0;
    if (dependent(d2_sq)) return false;
    x_.noalias() += (-s / d2_sq) * z_;
    add_constraint(c, 0.0);
    ++iterations_;
    return true;
  }

  // ---- the method ------------------------------------------------------------------------------
  QpStatus run() {
    const QpSettings& st = settings_;
    // GI step 0: the unconstrained minimum x = -G^{-1} a, H = G^{-1} (J = L^{-T}), A = {}.
    J_ = J0_;
    q_ = 0;
    x_ = -Eigen::Map<const Eigen::VectorXd>(a_, n_);
    if (hess_ == HessKind::Dense) {
      llt_.solveInPlace(x_);
    } else {
      chol_b_.solve_in_place(x_);
    }
    // Constraint states; all-zero general rows are decided here (no direction can fix them).
    Eigen::Index nbounds = 0;
    for (Eigen::Index c = 0; c < lo0_; ++c) {
      const double nr = c < meq_ ? eq_.norm(c) : in_.norm(c - meq_);
      rownorm_(c) = nr;
      inv_rownorm_(c) = nr > 0.0 ? 1.0 / nr : 0.0;
      state_[c] = c < meq_ ? kOff : kInactive;
      if (nr == 0.0) {
        const double b = rhs(c);
        if (c < meq_ ? std::abs(b) > st.feasibility_tol : b > st.feasibility_tol) return QpStatus::Infeasible;
        state_[c] = kOff;
      }
    }
    for (Eigen::Index i = 0; i < n_; ++i) {
      const bool has_lo = lo_ && lo_[i] > -kInf, has_hi = hi_ && hi_[i] < kInf;
      state_[lo0_ + i] = has_lo ? kInactive : kOff;
      state_[hi0_ + i] = has_hi ? kInactive : kOff;
      nbounds += (has_lo ? 1 : 0) + (has_hi ? 1 : 0);
      if (has_lo && has_hi && lo_[i] == hi_[i]) state_[hi0_ + i] = kOff;  // fixed: lower as equality
    }
    max_it_ = st.max_iterations > 0 ? st.max_iterations
                                    : static_cast<int>(std::min<Eigen::Index>(
                                          10 * (n_ + meq_ + min_ + nbounds) + 10, std::numeric_limits<int>::max()));

    // Equalities first, as GI handle them: full steps with free-sign multipliers, never dropped.
    // A dependent equality is redundant when consistent, else the problem is infeasible.
    for (Eigen::Index c = 0; c < meq_; ++c) {
      if (rownorm_(c) == 0.0) continue;
      if (force_add(c)) continue;
      if (std::abs(slack(c)) > st.feasibility_tol * rownorm_(c)) return QpStatus::Infeasible;
    }
    for (Eigen::Index i = 0; lo_ && hi_ && i < n_; ++i) {
      const Eigen::Index c = lo0_ + i;
      if (state_[c] != kInactive || lo_[i] != hi_[i]) continue;
      if (force_add(c)) continue;
      if (std::abs(slack(c)) > st.feasibility_tol) return QpStatus::Infeasible;
      state_[c] = kOff;
    }
    q_eq_ = q_;

    const QpStatus ws = warm_start();
    if (ws != QpStatus::Optimal) return ws;
    return main_loop();
  }

  // Warm start: make the given constraints active as if they were equalities (full steps, any
  // sign), giving x = the minimiser on their manifold and its multipliers u. Then, while some
  // inequality multiplier is negative, drop the most negative one and recompute x, u on the
  // smaller manifold. What remains is an "S-pair" in GI's sense (x optimal for the sub-problem
  // of the active constraints, u >= 0, normals independent), the state GI's step 1 requires, so
  // the main loop proceeds from there exactly as from a cold start. When the warm set is the
  // optimal one, the solve ends after its q additions and one violation scan, skipping the
  // add-then-drop detours and the per-addition scans of a cold start.
  QpStatus warm_start() {
    for (std::size_t w = 0; w < nwarm_; ++w) {
      if (iterations_ >= max_it_) return QpStatus::MaxIterations;
      const ActiveConstraint& ac = warm_[w];
      Eigen::Index c = -1;
      if (ac.index < 0) continue;
      switch (ac.kind) {
        case ActiveConstraint::Kind::Inequality: c = ac.index < min_ ? meq_ + ac.index : -1; break;
        case ActiveConstraint::Kind::LowerBound: c = ac.index < n_ ? lo0_ + ac.index : -1; break;
        case ActiveConstraint::Kind::UpperBound: c = ac.index < n_ ? hi0_ + ac.index : -1; break;
      }
      if (c < 0 || state_[c] != kInactive) continue;
      (void)force_add(c);  // a dependent one is skipped
    }
    // x and u exactly on the manifold of everything added so far (equalities included); this also
    // clears the rounding the incremental x updates accumulated.
    if (q_ > 0) recompute_on_manifold();
    for (;;) {
      Eigen::Index worst = -1;
      double umin = 0.0;
      for (Eigen::Index j = q_eq_; j < q_; ++j)
        if (u_(j) < umin) {
          umin = u_(j);
          worst = j;
        }
      if (worst < 0) break;
      if (iterations_ >= max_it_) return QpStatus::MaxIterations;
      drop_constraint(worst);
      ++iterations_;
      recompute_on_manifold();
    }
    return x_.allFinite() ? QpStatus::Optimal : QpStatus::NumericalError;
  }

  // GI step 1: the most violated constraint by distance (slack / row norm), or -1.
  [[nodiscard]] Eigen::Index most_violated() noexcept {
    double best = -settings_.feasibility_tol;
    Eigen::Index p = -1;
    if (min_ > 0) {
      if (!in_.sparse()) {
        sbuf_.head(min_).noalias() = in_.map() * x_;
        for (Eigen::Index i = 0; i < min_; ++i) {
          const Eigen::Index c = meq_ + i;
          if (state_[c] != kInactive) continue;
          const double v = (sbuf_(i) - bin_[i]) * inv_rownorm_(c);
          if (v < best) {
            best = v;
            p = c;
          }
        }
      } else {
        for (Eigen::Index i = 0; i < min_; ++i) {
          const Eigen::Index c = meq_ + i;
          if (state_[c] != kInactive) continue;
          const double v = (in_.dot(i, x_) - bin_[i]) * inv_rownorm_(c);
          if (v < best) {
            best = v;
            p = c;
          }
        }
      }
    }
    for (Eigen::Index i = 0; i < n_; ++i) {
      if (state_[lo0_ + i] == kInactive) {
        const double v = x_(i) - lo_[i];
        if (v < best) {
          best = v;
          p = lo0_ + i;
        }
      }
      if (state_[hi0_ + i] == kInactive) {
        const double v = hi_[i] - x_(i);
        if (v < best) {
          best = v;
          p = hi0_ + i;
        }
      }
    }
    return p;
  }

  QpStatus main_loop() {
    for (;;) {
      // Step 1: choose a violated constraint p; none left means x is optimal.
      const Eigen::Index p = most_violated();
      if (p < 0) return QpStatus::Optimal;
      double u_plus = 0.0;  // the new constraint's multiplier, u+_{q+1} of GI
      double sp = slack(p);
      load_d(p);
      // Step 2: step towards satisfying p, dropping constraints whose multiplier hits zero.
      for (;;) {
        if (iterations_ >= max_it_) return QpStatus::MaxIterations;
        directions();  // (a)
        double d2_sq = 0.0;
        const bool dep = dependent(d2_sq);
        // (b) partial step t1: the largest step keeping the active inequality multipliers >= 0
        // (equalities, positions < q_eq_, are free); k its blocking constraint.
        double t1 = kInf;
        Eigen::Index k = -1;
        for (Eigen::Index j = q_eq_; j < q_; ++j)
          if (r_(j) > 0.0) {
            // u >= 0 holds up to rounding; a -1e-17 must not turn into a backward step.
            const double ratio = std::max(0.0, u_(j)) / r_(j);
            if (ratio < t1) {
              t1 = ratio;
              k = j;
            }
          }
        // Full step t2 = -s_p(x) / (z^T n+), and z^T n+ = d2^T d2 since z = J2 d2.
        const double t2 = dep ? kInf : -sp / d2_sq;
        if (!dep && t2 <= t1) {  // (c)(iii) full step: p becomes active
          if (!std::isfinite(t2)) return QpStatus::NumericalError;
          x_.noalias() += t2 * z_;
          if (q_ > 0) u_.head(q_).noalias() -= t2 * r_.head(q_);
          add_constraint(p, u_plus + t2);
          ++iterations_;
          break;
        }
        if (k < 0) return QpStatus::Infeasible;  // (c)(i): t1 = t2 = inf, no primal or dual step
        // (c)(ii) dual-only step (z = 0) or (c)(iii) partial step: move by t1, drop k, back to (a).
        if (!dep) x_.noalias() += t1 * z_;
        if (q_ > 0) u_.head(q_).noalias() -= t1 * r_.head(q_);
        u_(k) = 0.0;
        u_plus += t1;
        drop_constraint(k);  // also rotates d = J^T n_p
        ++iterations_;
        sp = slack(p);
      }
    }
  }

  // ---- result -----------------------------------------------------------------------------------
  const QpResult& finish_without_iterate(QpStatus st) {
    res_.status = st;
    res_.x.setZero();
    res_.y_eq.setZero();
    res_.y_in.setZero();
    res_.y_bounds.setZero();
    res_.objective = 0.0;
    res_.iterations = 0;
    return res_;
  }

  void hessian_times_x() noexcept {
    if (hess_ == HessKind::Dense) {
      gx_.noalias() = G_ * x_;
    } else {
      Gb_.multiply(x_, gx_);
    }
  }

  const QpResult& finish(QpStatus st) {
    res_.iterations = iterations_;
    if (!x_.allFinite() || !u_.head(q_).allFinite()) {
      st = QpStatus::NumericalError;
      x_.setZero();
      q_ = 0;
    }
    res_.x = x_;
    res_.y_eq.setZero();
    res_.y_in.setZero();
    res_.y_bounds.setZero();
    for (Eigen::Index j = 0; j < q_; ++j) {
      const Eigen::Index c = active_[j];
      const double u = u_(j);
      if (c < meq_) {
        res_.y_eq(c) = u;
      } else if (c < lo0_) {
        res_.y_in(c - meq_) = u;
        res_.active_set.push_back({ActiveConstraint::Kind::Inequality, static_cast<int>(c - meq_)});
      } else if (c < hi0_) {
        res_.y_bounds(c - lo0_) += u;
        if (j >= q_eq_) res_.active_set.push_back({ActiveConstraint::Kind::LowerBound, static_cast<int>(c - lo0_)});
      } else {
        res_.y_bounds(c - hi0_) -= u;
        res_.active_set.push_back({ActiveConstraint::Kind::UpperBound, static_cast<int>(c - hi0_)});
      }
    }
    hessian_times_x();
    const Eigen::Map<const Eigen::VectorXd> a(a_, n_);
    res_.objective = 0.5 * x_.dot(gx_) + a.dot(x_);
    if (st == QpStatus::Optimal && !kkt_sane()) st = QpStatus::NumericalError;
    res_.status = st;
    return res_;
  }

  // A posteriori sanity check of an "Optimal" answer (see QpSettings::kkt_check_tol): the
  // stationarity residual and the residuals of the constraints held active. The inactive ones
  // passed the final violation scan, and u >= 0 holds by GI's ratio test. O(n^2) dense G, else
  // O(n b + nnz(A)).
  [[nodiscard]] bool kkt_sane() noexcept {
    const double tol = settings_.kkt_check_tol;
    const Eigen::Map<const Eigen::VectorXd> a(a_, n_);
    tmp_ = gx_ + a - res_.y_bounds;
    const double scale = 1.0 + a.lpNorm<Eigen::Infinity>() + gx_.lpNorm<Eigen::Infinity>();
    cvec_.setZero();
    if (meq_ > 0) eq_.add_transpose_times(res_.y_eq, cvec_);
    if (min_ > 0) in_.add_transpose_times(res_.y_in, cvec_);
    if (!((tmp_ - cvec_).lpNorm<Eigen::Infinity>() <= tol * scale)) return false;
    const double xscale = 1.0 + x_.lpNorm<Eigen::Infinity>();
    for (Eigen::Index j = 0; j < q_; ++j) {
      const Eigen::Index c = active_[j];
      if (!(std::abs(slack(c)) <= tol * xscale * row_norm(c))) return false;
    }
    return true;
  }

  // sizes
  Eigen::Index n_ = 0, meq_ = 0, min_ = 0, lo0_ = 0, hi0_ = 0, mtot_ = 0;
  QpSettings settings_;
  // Hessian
  HessKind hess_ = HessKind::None;
  QpStatus hess_status_ = QpStatus::InvalidInput;
  Eigen::MatrixXd G_;               ///< dense G (dense path; for the objective and the KKT check)
  SymmetricBandedMatrix Gb_;        ///< banded G (banded path)
  Eigen::LLT<Eigen::MatrixXd> llt_;
  BandedCholesky chol_b_;
  Eigen::MatrixXd J0_;              ///< L^{-T}, restored into J_ at each solve
  // GI state: J = [J1 J2], R (q x q upper, in the top-left corner), active ids, multipliers
  Eigen::MatrixXd J_, R_;
  Eigen::VectorXd x_, d_, z_, r_, u_, v_, w_, tmp_, cvec_, gx_, rowbuf_, sbuf_, rownorm_, inv_rownorm_;
  std::vector<Eigen::Index> active_;
  std::vector<signed char> state_;
  std::vector<ActiveConstraint> warm_;
  std::size_t nwarm_ = 0;
  Eigen::Index q_ = 0, q_eq_ = 0;
  int iterations_ = 0, max_it_ = 0;
  // the bound problem (valid during solve())
  const double *a_ = nullptr, *beq_ = nullptr, *bin_ = nullptr, *lo_ = nullptr, *hi_ = nullptr;
  ConstraintRows eq_, in_;
  QpResult res_;
};

/// A QP held by value, for one-off solves and tests.
struct QpProblem {
  Eigen::MatrixXd G;
  Eigen::VectorXd a;
  Eigen::MatrixXd Aeq;  ///< m_eq x n (0 x n or 0 x 0 when none)
  Eigen::VectorXd beq;
  Eigen::MatrixXd Ain;  ///< m_in x n, rows of Ain x >= bin
  Eigen::VectorXd bin;
  Eigen::VectorXd lo, hi;  ///< size n, or empty for no bounds
};

/// One-off dense solve (allocates a solver). Wrong sizes give InvalidInput, not an exception.
[[nodiscard]] inline QpResult solve_qp(const QpProblem& p, const QpSettings& settings = {},
                                       std::span<const ActiveConstraint> warm = {}) {
  const Eigen::Index n = p.a.size();
  if (n < 1) return QpResult{};
  QpSolver s(n, p.Aeq.rows(), p.Ain.rows(), settings);
  if (!s.set_hessian(p.G)) {
    QpResult r;
    r.status = s.hessian_status();
    r.x.setZero(n);
    r.y_eq.setZero(p.Aeq.rows());
    r.y_in.setZero(p.Ain.rows());
    r.y_bounds.setZero(n);
    return r;
  }
  return s.solve(p.a, p.Aeq, p.beq, p.Ain, p.bin, p.lo, p.hi, warm);
}

}  // namespace ars::optim
