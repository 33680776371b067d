#pragma once
/// @file banded.hpp
/// Symmetric banded matrices, optionally with periodic (cyclic) corners, and their Cholesky factor.
///
/// A closed-track raceline couples the last stations to the first ones, so its Hessian is banded
/// *plus* corner blocks; an MPC horizon is plainly banded. Both are factorised here in O(n b^2)
/// instead of the dense O(n^3). The periodic case is handled exactly (no Woodbury update): the
/// Cholesky factor of a cyclic band of half-bandwidth b is the band plus b dense last rows (an
/// "arrowhead" factor), computed as a 2x2 block factorisation
///
///     G = [A  B^T]   =  [L_A  0  ] [L_A^T  W^T ]     A: leading (n-b)x(n-b) block, purely banded
///         [B  C  ]      [W    L_S] [0      L_S^T]    W = B L_A^{-T},  L_S L_S^T = C - W W^T.
///
/// The factor is the unique Cholesky factor of G (positive diagonal), so a banded and a dense
/// factorisation of the same matrix agree to rounding.
#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include <Eigen/Core>

#include "ars/core/error.hpp"

namespace ars::optim {

/// Symmetric n x n matrix with nonzeros only where the (cyclic, when periodic) distance between
/// row and column is at most the half-bandwidth b. Storage is O(n b): band()(k, i) holds
/// G(i, (i + k) mod n) for k = 0..b. Non-periodic entries with i + k >= n do not exist (stay 0).
class SymmetricBandedMatrix {
 public:
  SymmetricBandedMatrix() = default;

  /// Throws InputError for n < 1, b < 0, b >= n, or periodic with 2b >= n (the two corners would
  /// overlap the band: such a matrix is dense, use the dense path).
  SymmetricBandedMatrix(int n, int bandwidth, bool periodic = false)
      : n_(n), b_(bandwidth), periodic_(periodic) {
    if (n < 1 || bandwidth < 0 || bandwidth >= n || (periodic && 2 * bandwidth >= n))
      throw InputError("SymmetricBandedMatrix: need n >= 1, 0 <= b < n, and n > 2b when periodic (n=" +
                       std::to_string(n) + ", b=" + std::to_string(bandwidth) + ")");
    band_.setZero(b_ + 1, n_);
  }

  [[nodiscard]] int size() const noexcept { return n_; }
  [[nodiscard]] int bandwidth() const noexcept { return b_; }
  [[nodiscard]] bool periodic() const noexcept { return periodic_; }
  [[nodiscard]] const Eigen::MatrixXd& band() const noexcept { return band_; }
  /// Adds v to G(i, i + k) (mod n when periodic), 0 <= k <= b, without the pattern checks of
  /// add(): for assembly loops that already index by band offset.
  void add_band(int i, int k, double v) noexcept { band_(k, i) += v; }
  /// All entries to zero, keeping the pattern and the storage.
  void set_zero() noexcept { band_.setZero(); }

  /// Sets G(i, j) = G(j, i) = v. Throws InputError outside the pattern (setup-time use).
  void set(int i, int j, double v) {
    int k = 0, c = 0;
    if (!locate(i, j, k, c))
      throw InputError("SymmetricBandedMatrix::set: (" + std::to_string(i) + ", " + std::to_string(j) +
                       ") is outside the band");
    band_(k, c) = v;
  }
  /// Adds v to G(i, j) (and so to G(j, i)); throws like set().
  void add(int i, int j, double v) {
    int k = 0, c = 0;
    if (!locate(i, j, k, c))
      throw InputError("SymmetricBandedMatrix::add: (" + std::to_string(i) + ", " + std::to_string(j) +
                       ") is outside the band");
    band_(k, c) += v;
  }
  /// G(i, j); 0 outside the pattern.
  [[nodiscard]] double operator()(int i, int j) const noexcept {
    int k = 0, c = 0;
    return locate(i, j, k, c) ? band_(k, c) : 0.0;
  }

  [[nodiscard]] Eigen::MatrixXd to_dense() const {
    Eigen::MatrixXd d = Eigen::MatrixXd::Zero(n_, n_);
    for (int i = 0; i < n_; ++i)
      for (int k = 0; k <= b_; ++k) {
        const int j = i + k;
        if (j >= n_ && !periodic_) break;
        const int jj = j % n_;
        d(i, jj) = d(jj, i) = band_(k, i);
      }
    return d;
  }

  /// y = G x in O(n b); no allocation. y must not alias x.
  void multiply(const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::Ref<Eigen::VectorXd> y) const noexcept {
    y.setZero();
    for (int i = 0; i < n_; ++i) {
      y(i) += band_(0, i) * x(i);
      for (int k = 1; k <= b_; ++k) {
        int j = i + k;
        if (j >= n_) {
          if (!periodic_) break;
          j -= n_;
        }
        y(i) += band_(k, i) * x(j);
        y(j) += band_(k, i) * x(i);
      }
    }
  }

 private:
  [[nodiscard]] bool locate(int i, int j, int& k, int& c) const noexcept {
    if (i < 0 || j < 0 || i >= n_ || j >= n_) return false;
    if (!periodic_) {
      if (j < i) std::swap(i, j);
      k = j - i;
      c = i;
      return k <= b_;
    }
    const int off = ((j - i) % n_ + n_) % n_;  // cyclic offset from i forward to j
    if (off <= b_) {
      k = off;
      c = i;
      return true;
    }
    if (n_ - off <= b_) {  // j is behind i: store as G(j, j + (n - off))
      k = n_ - off;
      c = j;
      return true;
    }
    return false;
  }

  int n_ = 0;
  int b_ = 0;
  bool periodic_ = false;
  Eigen::MatrixXd band_;
};

/// Cholesky factor G = L L^T of a SymmetricBandedMatrix (block "arrowhead" form, see the file
/// comment). Costs: compute O(n b^2); solve O(n b); inverse_transpose_factor O(n^2 b).
class BandedCholesky {
 public:
  /// Factorises G. Returns false when G is not numerically positive definite: a pivot d_j (the
  /// squared diagonal of L) at or below n * eps * max_i |G_ii|, i.e. a pivot indistinguishable
  /// from rounding of the diagonal's size. Allocates only when the size or bandwidth changes.
  [[nodiscard]] bool compute(const SymmetricBandedMatrix& G) {
    n_ = G.size();
    b_ = G.bandwidth();
    t_ = G.periodic() ? b_ : 0;
    N_ = n_ - t_;
    ok_ = false;
    if (n_ < 1) return false;
    const Eigen::MatrixXd& g = G.band();
    double max_diag = 0.0;
    for (int i = 0; i < n_; ++i) max_diag = std::max(max_diag, std::abs(g(0, i)));
    pivot_floor_ = static_cast<double>(n_) * std::numeric_limits<double>::epsilon() * max_diag;
    if (!(max_diag > 0.0) || !g.allFinite()) return false;

    // 1) A = L_A L_A^T, A = G[0:N, 0:N] is banded without wrap (its entries are at distance < n-b).
    //    Row by row, each entry a dot product of two contiguous stored rows: O(N b^2).
    lr_.setZero(N_, b_ + 1);
    for (int i = 0; i < N_; ++i) {
      const int l0 = std::max(0, i - b_);
      double* ri = lr_.data() + static_cast<Eigen::Index>(i) * (b_ + 1);
      for (int j = l0; j <= i; ++j) {
        const double* rj = lr_.data() + static_cast<Eigen::Index>(j) * (b_ + 1);
        double s = g(i - j, j);  // A(i, j) = G(j, j + (i - j))
        const double* pi = ri + (l0 - i + b_);
        const double* pj = rj + (l0 - j + b_);
        s -= dot(pi, pj, j - l0);
        if (j == i) {
          if (!(s > pivot_floor_)) return false;
          ri[b_] = std::sqrt(s);
        } else {
          ri[j - i + b_] = s / rj[b_];
        }
      }
    }
    // 2) W = B L_A^{-T}: row r of W solves L_A w = B_r^T (forward substitution, O(N b) each).
    //    B_r = G(N + r, 0:N) holds band entries near its end and wrapped corner entries at its start.
    w_.setZero(t_, N_);
    ls_.setZero(t_, t_);
    for (int r = 0; r < t_; ++r) {
      const int gi = N_ + r;
      for (int j = 0; j < N_; ++j) w_(r, j) = G(gi, j);
      forward_a(w_.row(r).transpose());
    }
    // 3) S = C - W W^T, then the small dense L_S.
    for (int r = 0; r < t_; ++r)
      for (int c = 0; c <= r; ++c) ls_(r, c) = G(N_ + r, N_ + c) - w_.row(r).dot(w_.row(c));
    for (int j = 0; j < t_; ++j) {
      double s = ls_(j, j);
      for (int l = 0; l < j; ++l) s -= ls_(j, l) * ls_(j, l);
      if (!(s > pivot_floor_)) return false;
      ls_(j, j) = std::sqrt(s);
      for (int i = j + 1; i < t_; ++i) {
        double v = ls_(i, j);
        for (int l = 0; l < j; ++l) v -= ls_(i, l) * ls_(j, l);
        ls_(i, j) = v / ls_(j, j);
      }
    }
    ok_ = true;
    return true;
  }

  [[nodiscard]] bool ok() const noexcept { return ok_; }
  [[nodiscard]] int size() const noexcept { return n_; }

  /// x <- G^{-1} x in O(n b); no allocation.
  void solve_in_place(Eigen::Ref<Eigen::VectorXd> x) const noexcept {
    auto xa = x.head(N_);
    forward_a(xa);
    for (int r = 0; r < t_; ++r) x(N_ + r) -= w_.row(r).dot(xa);
    for (int i = 0; i < t_; ++i) {  // L_S y = rhs
      double s = x(N_ + i);
      for (int l = 0; l < i; ++l) s -= ls_(i, l) * x(N_ + l);
      x(N_ + i) = s / ls_(i, i);
    }
    for (int i = t_ - 1; i >= 0; --i) {  // L_S^T z = y
      double s = x(N_ + i);
      for (int l = i + 1; l < t_; ++l) s -= ls_(l, i) * x(N_ + l);
      x(N_ + i) = s / ls_(i, i);
    }
    for (int r = 0; r < t_; ++r) xa -= x(N_ + r) * w_.row(r).transpose();
    backward_a(xa, N_ - 1);
  }

  /// J = L^{-T} (upper triangular, dense), column by column by back substitution L^T J e_j = e_j.
  /// A column j < n-b only reaches rows 0..j, so the total is ~n^2 b / 2 multiply-adds rather
  /// than the dense n^3 / 3. Resizes J to n x n.
  void inverse_transpose_factor(Eigen::MatrixXd& J) const {
    J.setZero(n_, n_);
    for (int j = 0; j < N_; ++j) {
      J(j, j) = 1.0;
      backward_a(J.col(j).head(N_), j);
    }
    for (int c = 0; c < t_; ++c) {
      auto col = J.col(N_ + c);
      // y_T = L_S^{-T} e_c, then y_A = L_A^{-T} (-W^T y_T).
      for (int i = t_ - 1; i >= 0; --i) {
        double s = (i == c) ? 1.0 : 0.0;
        for (int l = i + 1; l < t_; ++l) s -= ls_(l, i) * col(N_ + l);
        col(N_ + i) = s / ls_(i, i);
      }
      for (int r = 0; r < t_; ++r) col.head(N_) -= col(N_ + r) * w_.row(r).transpose();
      backward_a(col.head(N_), N_ - 1);
    }
  }

  /// Dense L (for tests and inspection).
  [[nodiscard]] Eigen::MatrixXd matrix_l() const {
    Eigen::MatrixXd L = Eigen::MatrixXd::Zero(n_, n_);
    for (int j = 0; j < N_; ++j)
      for (int k = 0; k <= b_ && j + k < N_; ++k) L(j + k, j) = lr_(j + k, b_ - k);
    L.bottomLeftCorner(t_, N_) = w_;
    L.bottomRightCorner(t_, t_) = ls_.triangularView<Eigen::Lower>();
    return L;
  }

 private:
  // Four partial sums: the compiler may not reorder a floating-point reduction on its own, and
  // a single dependent chain is what bounds the factorisation's speed.
  static double dot(const double* a, const double* b, int len) noexcept {
    double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
    int l = 0;
    for (; l + 4 <= len; l += 4) {
      s0 += a[l] * b[l];
      s1 += a[l + 1] * b[l + 1];
      s2 += a[l + 2] * b[l + 2];
      s3 += a[l + 3] * b[l + 3];
    }
    for (; l < len; ++l) s0 += a[l] * b[l];
    return (s0 + s1) + (s2 + s3);
  }
  // L_A y = v in place, O(N b).
  template <typename V>
  void forward_a(V&& v) const noexcept {
    for (int i = 0; i < N_; ++i) {
      double s = v(i);
      for (int l = std::max(0, i - b_); l < i; ++l) s -= lr_(i, l - i + b_) * v(l);
      v(i) = s / lr_(i, b_);
    }
  }
  // L_A^T y = v in place for rows 0..last, assuming v(i) = 0 = y(i) for i > last (a column of
  // L_A^{-T} stops at its diagonal), O(last b).
  template <typename V>
  void backward_a(V&& v, int last) const noexcept {
    for (int i = last; i >= 0; --i) {
      double s = v(i);
      const int hi = std::min(last, i + b_);
      for (int k = i + 1; k <= hi; ++k) s -= lr_(k, i - k + b_) * v(k);
      v(i) = s / lr_(i, b_);
    }
  }

  int n_ = 0, b_ = 0, t_ = 0, N_ = 0;
  bool ok_ = false;
  double pivot_floor_ = 0.0;
  /// N x (b+1) row-major: lr_(i, t) = L(i, i - b + t) of the leading banded block (t = b: diagonal)
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> lr_;
  /// t x N row-major: the dense tail rows of L left of the corner block (solved row by row)
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> w_;
  Eigen::MatrixXd ls_;  ///< t x t lower: Cholesky of the Schur complement C - W W^T
};

}  // namespace ars::optim
