#pragma once
/// @file min_curvature.hpp
/// Minimum-curvature raceline as a quadratic program, after A. Heilmeier, A. Wischnewski,
/// L. Hermansdorfer, J. Betz, M. Lienkamp, B. Lohmann, "Minimum curvature trajectory planning and
/// control for an autonomous race car", Vehicle System Dynamics 58(10) (2020) 1497-1527
/// ("Heilmeier" below; section 3 is the optimisation problem).
///
/// Formulation (Heilmeier sec. 3.1-3.3):
///   * reference r_i: the track centreline sampled at n equal arc-length steps h ~ step_opt, with
///     left unit normals n_i; the raceline nodes are p_i = r_i + alpha_i n_i, alpha bounded by the
///     track edges less half the vehicle width (Heilmeier sec. 3.1).
///   * a closed C2 cubic spline through the p_i with uniform parameter step h: its second
///     derivatives at the nodes solve the cyclic tridiagonal system
///         M_{i-1} + 4 M_i + M_{i+1} = 6/h^2 (p_{i+1} - 2 p_i + p_{i-1}),
///     i.e. p'' = P p with P = 6/h^2 A^{-1} D (A = cyc. tridiag(1,4,1), D the cyclic 2nd difference).
///   * curvature kappa = (x' y'' - y' x'') / |p'|^3 with x', y' frozen at the linearisation point:
///     kappa = kappa0 + K alpha, both linear in the node coordinates (Heilmeier's linearisation of
///     the curvature, sec. 3.2), and the objective sum_i kappa_i^2 = 1/2 a^T H a + f^T a,
///     H = 2 K^T K, f = 2 K^T kappa0; |kappa0 + K alpha| <= kappa_max as 2n linear rows.
///
/// H = 2 K^T K is only positive semi-definite to rounding (a straight can slide sideways at
/// almost no curvature cost), and Goldfarb-Idnani need G positive definite: a Tikhonov term
/// eps I with eps = regularisation * trace(H) / n (1e-9 by default) is added. It moves the optimum
/// by ~eps/lambda_min of the curved part, far below a millimetre for any real track.
///
/// Structure (Settings::structure):
///   Banded: A^{-1}'s entries are g(k) = (lambda^k + lambda^(n-k)) / ((1 - lambda^n) 2 sqrt 3),
///     lambda = sqrt 3 - 2 ~ -0.268, at cyclic distance k. P is truncated where |P_k| / |P_0|
///     drops below band_tol, and its rows are re-summed to exactly zero so that P still ignores
///     translations; what is dropped is bounded by ||P - P_b||_inf <= band_tol |P_0| (the tail of
///     a geometric series with ratio |lambda|), i.e. a curvature error of at most
///     band_tol |P_0| * 2 * (coordinate spread over the band) -- about 1e-10 1/m for 1e-12 at 3 m.
///     K is then banded (half-bandwidth b) and H banded-periodic (2b), so the QP gets the banded
///     Hessian (O(n b^2)) and sparse constraint rows.
///   Dense: P from a dense LU solve of A; dense H and rows. O(n^3): for tests and small tracks.
///   Tracks with n <= 4 b stations use Dense whatever is asked (the banded periodic factor needs
///   n > 2 * bandwidth).
///
/// Iterative variant (Heilmeier sec. 3.4): alpha stays relative to the original reference, but
/// x', y' (and so K, kappa0) are re-frozen at the previous iteration's raceline, and the QP is
/// warm-started from the previous active set, until the linearisation error
/// max_i |kappa_spline(p(alpha)) - (kappa0 + K alpha)_i| is below iter_tol.
///
/// A property of the frozen-derivative linearisation worth knowing: on a circle it makes
/// kappa_lin grow with the radius (|p''| grows, |p'| is frozen), so the optimum is the INNER arc,
/// which is also the faster one at a constant a_y limit. The tests check exactly that.
#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/LU>
#include <Eigen/SparseCore>

#include "ars/core/error.hpp"
#include "ars/core/range_check.hpp"
#include "ars/core/size_limit.hpp"
#include "ars/optim/banded.hpp"
#include "ars/optim/banded_ipm.hpp"
#include "ars/optim/qp.hpp"
#include "ars/planning/reference_line.hpp"
#include "ars/planning/speed_profile.hpp"
#include "ars/track/spline.hpp"
#include "ars/track/track.hpp"

namespace ars::planning {

struct MinCurvatureSettings {
  enum class Structure : std::uint8_t { Banded, Dense };
  /// Reference-line preparation (resampling and smoothing, reference_line.hpp) before the
  /// optimisation; with smoothing_length = 0 the track's own centreline is the reference.
  ReferenceSettings reference{};
  double step_opt = 3.0;     ///< [m] target spacing of the optimisation stations (exact: L / n)
  double step_out = 2.0;     ///< [m] target spacing of the output samples along the raceline
  double width_opt = 3.4;    ///< [m] vehicle width including safety margins
  double kappa_max = 0.12;   ///< [1/m] curvature limit; +inf drops the 2n curvature rows
  bool iterative = false;    ///< re-linearise until the linearisation error is below iter_tol
  int max_iterations = 10;   ///< QP solves at most (iterative only)
  double iter_tol = 0.01;    ///< [1/m] on max |kappa_true - kappa_lin| (iterative only)
  Structure structure = Structure::Banded;
  double band_tol = 1e-12;        ///< [-] relative size of the dropped spline-inverse entries
  double regularisation = 1e-9;   ///< [-] Tikhonov term relative to trace(H) / n
  optim::QpSettings qp{};

  /// The range table, into rc, the parts' under "reference." and "qp.". The signs and band_tol
  /// in (0, 1) were checked before; the station and sample counts, checked where the track's
  /// length is known, are the real bounds on the steps. Assumed: steps of 1 um .. 1 km (the
  /// tests probe the count limits with 1e-4 and 1e-6 m), a width up to 100 m, a curvature
  /// limit from 1e-6 1/m to +inf (no rows), 1 .. 1000 QP solves, a linearisation tolerance of
  /// 1e-12 .. 1 1/m, band_tol 1e-16 .. 0.5 and a regularisation of 1e-16 .. 1.
  void check(RangeCheck& rc) const {
    reference.check(rc, "reference.");
    rc("step_opt", step_opt, 1e-6, 1000.0, "m")("step_out", step_out, 1e-6, 1000.0, "m")(
        "width_opt", width_opt, 0.0, 100.0, "m")("kappa_max", kappa_max, 1e-6, INFINITY, "1/m")(
        "max_iterations", max_iterations, 1, 1000)("iter_tol", iter_tol, 1e-12, 1.0, "1/m")(
        "band_tol", band_tol, 1e-16, 0.5)("regularisation", regularisation, 1e-16, 1.0);
    qp.check(rc, "qp.");
  }
  /// Throws InputError naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    if (!rc.ok()) throw InputError("MinCurvatureSettings: " + rc.errors());
  }
};

enum class MinCurvatureStatus : std::uint8_t {
  Ok,             ///< the QP solved (iterative: and the linearisation error reached iter_tol)
  QpFailed,       ///< a QP did not solve; qp_status says why; the raceline is the last good one
  NotConverged,   ///< iterative: max_iterations reached above iter_tol; the last raceline
};

[[nodiscard]] constexpr const char* to_string(MinCurvatureStatus s) noexcept {
  switch (s) {
    case MinCurvatureStatus::Ok: return "Ok";
    case MinCurvatureStatus::QpFailed: return "QpFailed";
    case MinCurvatureStatus::NotConverged: return "NotConverged";
  }
  return "?";
}

struct Raceline {
  MinCurvatureStatus status = MinCurvatureStatus::QpFailed;
  optim::QpStatus qp_status = optim::QpStatus::InvalidInput;  ///< of the last QP solved
  int iterations = 0;                ///< QPs solved
  int qp_iterations = 0;             ///< active-set changes or interior-point iterations, all QPs
  /// QPs solved by the banded interior-point method (optim/banded_ipm.hpp); the others (dense
  /// structure, or an interior-point failure) by Goldfarb-Idnani.
  int ipm_solves = 0;
  double linearisation_error = 0.0;  ///< [1/m] max |kappa_true - kappa_lin| at the last solution
  bool banded = false;               ///< which structure was used

  // Per optimisation station i (n of them, s_ref = i * step).
  double step = 0.0;                ///< [m] optimisation step actually used (track length / n)
  std::vector<double> s_ref;        ///< [m] station arc length on the centreline
  std::vector<double> alpha;        ///< [m] lateral offset, positive to the left
  std::vector<double> alpha_min;    ///< [m] its bounds
  std::vector<double> alpha_max;
  std::vector<double> kappa_nodes;  ///< [1/m] spline curvature at the nodes

  // Output samples at equal arc length along the raceline (closed: the last joins the first).
  double length = 0.0;       ///< [m] raceline length
  std::vector<double> s, x, y, psi, kappa, bank;
  double kappa_sq_integral = 0.0;  ///< [1/m] sum kappa^2 ds over the output samples
  double max_abs_kappa = 0.0;      ///< [1/m] over the output samples
};

namespace detail {

// Second-derivative operator p'' = P p of the uniform closed cubic spline, as a symmetric
// Toeplitz-cyclic stencil P_k, k = 0..b (P_{-k} = P_k), with rows summing to zero.
inline std::vector<double> spline_second_derivative_stencil(int n, double h, double band_tol) {
  const double lambda = std::sqrt(3.0) - 2.0;
  const double lam_n = std::pow(lambda, static_cast<double>(n));
  const auto g = [&](int k) {  // cyclic A^{-1} entry at distance k, 0 <= k <= n
    k = std::abs(k) % n;
    return (std::pow(lambda, static_cast<double>(k)) + std::pow(lambda, static_cast<double>(n - k))) /
           ((1.0 - lam_n) * 2.0 * std::sqrt(3.0));
  };
  // Dropped tail relative to |P_0|: sum_{k>b} 2 |P_k| / |P_0| ~ 1.73 |lambda|^b.
  int b = 1;
  while (1.73 * std::pow(-lambda, static_cast<double>(b)) > band_tol && b < n) ++b;
  const double scale = 6.0 / (h * h);
  std::vector<double> P(static_cast<std::size_t>(b) + 1);
  for (int k = 0; k <= b; ++k) P[static_cast<std::size_t>(k)] = scale * (g(k - 1) - 2.0 * g(k) + g(k + 1));
  double off = 0.0;
  for (int k = 1; k <= b; ++k) off += 2.0 * P[static_cast<std::size_t>(k)];
  P[0] = -off;
  return P;
}

inline Eigen::MatrixXd spline_second_derivative_dense(int n, double h) {
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(n, n), D = Eigen::MatrixXd::Zero(n, n);
  for (int i = 0; i < n; ++i) {
    const int ip = (i + 1) % n, im = (i + n - 1) % n;
    A(i, i) = 4.0;
    A(i, ip) += 1.0;
    A(i, im) += 1.0;
    D(i, i) = -2.0;
    D(i, ip) += 1.0;
    D(i, im) += 1.0;
  }
  return Eigen::PartialPivLU<Eigen::MatrixXd>(A).solve(D) * (6.0 / (h * h));
}

inline track::PeriodicSpline2d uniform_spline(const std::vector<Eigen::Vector2d>& pts, double h) {
  std::vector<double> knots(pts.size());
  for (std::size_t i = 0; i < pts.size(); ++i) knots[i] = h * static_cast<double>(i);
  return track::PeriodicSpline2d(pts, std::move(knots), h * static_cast<double>(pts.size()));
}

inline double cross(const Eigen::Vector2d& a, const Eigen::Vector2d& b) { return a.x() * b.y() - a.y() * b.x(); }

}  // namespace detail

/// Work space kept between optimisations (replanning, benchmarks): the QP solver's three n x n
/// matrices are ~90 MB at n = 2000, and first-touching them costs a good part of a solve.
struct MinCurvatureWorkspace {
  optim::QpSolver qp;
  optim::BandedIpm ipm;
  Eigen::Index n = 0, m_in = -1;
};

/// Minimum-curvature raceline on a closed track. Throws InputError for bad settings or a track
/// too narrow for width_opt (naming the station); QP trouble is reported in the status.
[[nodiscard]] inline Raceline optimise_min_curvature(const track::Track& trk, const MinCurvatureSettings& st,
                                                     MinCurvatureWorkspace& ws) {
  using Vec = Eigen::VectorXd;
  st.validate();
  // The QP is n x n (banded: n x band), the output m samples: both are refused before the
  // reference is prepared. 1e5 stations is a 300 km loop at the default 3 m step.
  const double kMaxStations = st.structure == MinCurvatureSettings::Structure::Dense ? 5e3 : 1e5;
  const std::size_t n_opt = checked_count(trk.length(), st.step_opt, kMaxStations, "min curvature (step_opt)", "stations");
  (void)checked_count(trk.length(), st.step_out, 1e6, "min curvature (step_out)", "output samples");
  if (st.reference.smoothing_length != 0.0) {
    MinCurvatureSettings inner = st;
    inner.reference.smoothing_length = 0.0;
    return optimise_min_curvature(prepare_reference(trk, st.reference), inner, ws);
  }

  const double L = trk.length();
  const int n = std::max(8, static_cast<int>(n_opt));
  const double h = L / n;
  const auto nz = static_cast<std::size_t>(n);

  Raceline out;
  out.step = h;
  out.s_ref.resize(nz);
  out.alpha_min.resize(nz);
  out.alpha_max.resize(nz);
  // Coordinates relative to the centroid keep P's truncation error proportional to the track's
  // size rather than to where its map origin is.
  std::vector<Eigen::Vector2d> r(nz), nrm(nz);
  std::vector<double> bank_ref(nz);
  Eigen::Vector2d centre = Eigen::Vector2d::Zero();
  for (std::size_t i = 0; i < nz; ++i) {
    const double s = h * static_cast<double>(i);
    out.s_ref[i] = s;
    r[i] = trk.position(s);
    centre += r[i];
    nrm[i] = trk.normal(s);
    bank_ref[i] = trk.bank(s);
    const double wl = trk.width_left(s), wr = trk.width_right(s);
    if (!(wl + wr > st.width_opt))
      throw InputError("min curvature: track narrower (" + std::to_string(wl + wr) + " m) than width_opt (" +
                       std::to_string(st.width_opt) + " m) at station " + std::to_string(i) + ", s = " +
                       std::to_string(s) + " m");
    out.alpha_min[i] = -(wr - 0.5 * st.width_opt);
    out.alpha_max[i] = wl - 0.5 * st.width_opt;
  }
  centre /= static_cast<double>(n);
  for (auto& p : r) p -= centre;

  const std::vector<double> stencil = detail::spline_second_derivative_stencil(n, h, st.band_tol);
  const int b = static_cast<int>(stencil.size()) - 1;
  const bool banded = st.structure == MinCurvatureSettings::Structure::Banded && n > 4 * b;
  out.banded = banded;
  Eigen::MatrixXd Pd;
  if (!banded) Pd = detail::spline_second_derivative_dense(n, h);

  // Second derivatives of the reference coordinates: constant over the iterations.
  Vec rxx(n), ryy(n);
  {
    Vec rx(n), ry(n);
    for (int i = 0; i < n; ++i) {
      rx(i) = r[static_cast<std::size_t>(i)].x();
      ry(i) = r[static_cast<std::size_t>(i)].y();
    }
    if (banded) {
      for (int i = 0; i < n; ++i) {
        double sx = 0.0, sy = 0.0;
        for (int k = -b; k <= b; ++k) {
          const int j = (i + k + n) % n;
          sx += stencil[static_cast<std::size_t>(std::abs(k))] * rx(j);
          sy += stencil[static_cast<std::size_t>(std::abs(k))] * ry(j);
        }
        rxx(i) = sx;
        ryy(i) = sy;
      }
    } else {
      rxx = Pd * rx;
      ryy = Pd * ry;
    }
  }

  const bool limit = std::isfinite(st.kappa_max);
  const Eigen::Index m_in = limit ? 2 * n : 0;
  // Goldfarb-Idnani's work space (three dense n x n matrices) only when it is used: the dense
  // structure, or a banded problem the interior-point method did not solve.
  const auto ensure_gi = [&] {
    if (ws.n != n || ws.m_in != m_in) {
      ws.qp.resize(n, 0, m_in);
      ws.n = n;
      ws.m_in = m_in;
    }
  };
  if (!banded) ensure_gi();
  optim::QpSolver& qp = ws.qp;
  qp.settings() = st.qp;
  const Eigen::MatrixXd Aeq(0, n);
  const Vec beq(0);
  Vec lo(n), hi(n), f(n), kappa0(n), bin(m_in);
  for (int i = 0; i < n; ++i) {
    lo(i) = out.alpha_min[static_cast<std::size_t>(i)];
    hi(i) = out.alpha_max[static_cast<std::size_t>(i)];
  }
  const int w = 2 * b + 1;  // nonzeros per banded K row
  Eigen::MatrixXd Kw(banded ? n : 0, banded ? w : 0);  // K(i, i + k) at Kw(i, k + b)
  Eigen::MatrixXd Kd;
  optim::SparseRowMatrix Ain_s;
  Eigen::MatrixXd Ain_d;
  std::vector<Eigen::Triplet<double>> trip;

  Vec alpha = Vec::Zero(n);
  std::vector<Eigen::Vector2d> pts(nz);
  const auto nodes = [&](const Vec& a) {
    for (std::size_t i = 0; i < nz; ++i) pts[i] = r[i] + a(static_cast<Eigen::Index>(i)) * nrm[i];
    return detail::uniform_spline(pts, h);
  };
  const auto true_kappa = [&](const track::PeriodicSpline2d& sp, Vec& kap) {
    for (int i = 0; i < n; ++i) {
      const auto e = sp.eval_local(static_cast<std::size_t>(i), 0.0);
      kap(i) = detail::cross(e.dp, e.ddp) / std::pow(e.dp.norm(), 3);
    }
  };
  Vec kap_true(n), kap_lin(n);
  std::vector<optim::ActiveConstraint> warm;
  optim::SymmetricBandedMatrix Hb;
  optim::BandedRows rows;
  Vec row_lo, row_hi;
  bool have_solution = false;
  out.status = MinCurvatureStatus::NotConverged;

  for (int it = 0; it < st.max_iterations; ++it) {
    // Freeze x', y' at the current raceline (the reference itself on the first pass).
    const track::PeriodicSpline2d sp = nodes(alpha);
    Vec dx(n), dy(n), c(n);
    for (int i = 0; i < n; ++i) {
      const auto e = sp.eval_local(static_cast<std::size_t>(i), 0.0);
      dx(i) = e.dp.x();
      dy(i) = e.dp.y();
      c(i) = 1.0 / std::pow(e.dp.norm(), 3);
      kappa0(i) = c(i) * (dx(i) * ryy(i) - dy(i) * rxx(i));
    }
    f.setZero();
    bool hess_ok = false;
    if (banded) {
      if (Hb.size() != n || Hb.bandwidth() != 2 * b) Hb = optim::SymmetricBandedMatrix(n, 2 * b, true);
      optim::SymmetricBandedMatrix& H = Hb;
      H.set_zero();
      for (int i = 0; i < n; ++i)
        for (int k = -b; k <= b; ++k) {
          const auto j = static_cast<std::size_t>((i + k + n) % n);
          Kw(i, k + b) = c(i) * stencil[static_cast<std::size_t>(std::abs(k))] * (dx(i) * nrm[j].y() - dy(i) * nrm[j].x());
        }
      double trace = 0.0;
      for (int i = 0; i < n; ++i)
        for (int a = 0; a < w; ++a) {
          const double ka = Kw(i, a);
          const int ja = (i + a - b + n) % n;
          f(ja) += 2.0 * ka * kappa0(i);
          trace += 2.0 * ka * ka;
          for (int q = a; q < w; ++q) H.add_band(ja, q - a, 2.0 * ka * Kw(i, q));  // column ja + (q - a)
        }
      const double eps = st.regularisation * trace / n;
      for (int i = 0; i < n; ++i) H.add_band(i, 0, eps);
      hess_ok = true;  // factorised by whichever solver runs
      if (limit) {
        trip.clear();
        trip.reserve(static_cast<std::size_t>(2 * n * w));
        for (int i = 0; i < n; ++i)
          for (int a = 0; a < w; ++a) {
            const int j = (i + a - b + n) % n;
            trip.emplace_back(i, j, Kw(i, a));
            trip.emplace_back(n + i, j, -Kw(i, a));
          }
        Ain_s.resize(2 * n, n);
        Ain_s.setFromTriplets(trip.begin(), trip.end());
        Ain_s.makeCompressed();
      }
    } else {
      Kd.resize(n, n);
      for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) {
          const auto jj = static_cast<std::size_t>(j);
          Kd(i, j) = c(i) * Pd(i, j) * (dx(i) * nrm[jj].y() - dy(i) * nrm[jj].x());
        }
      Eigen::MatrixXd H = 2.0 * Kd.transpose() * Kd;
      f = 2.0 * Kd.transpose() * kappa0;
      H.diagonal().array() += st.regularisation * H.trace() / n;
      hess_ok = qp.set_hessian(H);
      if (limit) {
        Ain_d.resize(2 * n, n);
        Ain_d.topRows(n) = Kd;
        Ain_d.bottomRows(n) = -Kd;
      }
    }
    if (limit) {
      bin.head(n) = Vec::Constant(n, -st.kappa_max) - kappa0;
      bin.tail(n) = Vec::Constant(n, -st.kappa_max) + kappa0;
    }
    if (!hess_ok) {
      out.qp_status = qp.hessian_status();
      out.status = MinCurvatureStatus::QpFailed;
      break;
    }
    // Banded: the interior-point method first (O(n b^2) per iteration whatever the number of
    // active bounds); Goldfarb-Idnani (O(n^2) per active-set change) only if it fails.
    bool solved = false;
    if (banded) {
      rows.b = b;
      rows.periodic = true;
      if (limit) {
        rows.w = Kw;
        row_lo = Vec::Constant(n, -st.kappa_max) - kappa0;
        row_hi = Vec::Constant(n, st.kappa_max) - kappa0;
      } else {
        rows.w.resize(0, w);
        row_lo.resize(0);
        row_hi.resize(0);
      }
      const optim::BandedIpmResult& ir = ws.ipm.solve(Hb, f, lo, hi, rows, row_lo, row_hi);
      out.qp_iterations += ir.iterations;
      if (ir.status == optim::QpStatus::Optimal) {
        out.qp_status = ir.status;
        alpha = ir.x.cwiseMax(lo).cwiseMin(hi);  // interior to tolerance: onto the bounds exactly
        ++out.ipm_solves;
        solved = true;
      } else if (ensure_gi(), !qp.set_hessian(Hb)) {
        out.qp_status = qp.hessian_status();
        out.status = MinCurvatureStatus::QpFailed;
        break;
      }
    }
    if (!solved) {
      const optim::QpResult& res = banded ? qp.solve(f, Aeq, beq, Ain_s, bin, lo, hi, warm)
                                          : qp.solve(f, Aeq, beq, Ain_d, bin, lo, hi, warm);
      out.qp_status = res.status;
      out.qp_iterations += res.iterations;
      if (res.status != optim::QpStatus::Optimal) {
        out.status = MinCurvatureStatus::QpFailed;
        break;
      }
      alpha = res.x;
      warm = res.active_set;
    }
    ++out.iterations;
    have_solution = true;
    // Linearisation error of this pass at its own solution.
    if (banded) {
      for (int i = 0; i < n; ++i) {
        double s = kappa0(i);
        for (int a = 0; a < w; ++a) s += Kw(i, a) * alpha((i + a - b + n) % n);
        kap_lin(i) = s;
      }
    } else {
      kap_lin = kappa0 + Kd * alpha;
    }
    true_kappa(nodes(alpha), kap_true);
    out.linearisation_error = (kap_true - kap_lin).lpNorm<Eigen::Infinity>();
    if (!st.iterative || out.linearisation_error < st.iter_tol) {
      out.status = MinCurvatureStatus::Ok;
      break;
    }
  }
  if (!have_solution) alpha.setZero();  // a failed first QP: report the centreline

  // Output: the raceline spline resampled at equal arc length (Newton on s(u) per segment).
  const track::PeriodicSpline2d sp = nodes(alpha);
  true_kappa(sp, kap_true);
  out.alpha.assign(alpha.data(), alpha.data() + n);
  out.kappa_nodes.assign(kap_true.data(), kap_true.data() + n);
  std::vector<double> cum(nz + 1, 0.0);
  for (std::size_t i = 0; i < nz; ++i) cum[i + 1] = cum[i] + sp.segment_arc_length(i);
  out.length = cum[nz];
  const auto m = std::max<std::size_t>(3, checked_count(out.length, st.step_out, 1e6, "min curvature (step_out)", "output samples"));
  const double ds = out.length / static_cast<double>(m);
  for (auto* v : {&out.s, &out.x, &out.y, &out.psi, &out.kappa, &out.bank}) v->resize(m);
  std::size_t seg = 0;
  for (std::size_t j = 0; j < m; ++j) {
    const double s = ds * static_cast<double>(j);
    while (seg + 1 < nz && cum[seg + 1] <= s) ++seg;
    double u = h * (s - cum[seg]) / (cum[seg + 1] - cum[seg]);
    for (int k = 0; k < 8; ++k) {
      const double err = cum[seg] + sp.arc_length_local(seg, u) - s;
      u = std::clamp(u - err / sp.speed_local(seg, u), 0.0, h);
      if (std::abs(err) < 1e-12 * out.length) break;
    }
    const auto e = sp.eval_local(seg, u);
    out.s[j] = s;
    out.x[j] = e.p.x() + centre.x();
    out.y[j] = e.p.y() + centre.y();
    out.psi[j] = std::atan2(e.dp.y(), e.dp.x());
    out.kappa[j] = detail::cross(e.dp, e.ddp) / std::pow(e.dp.norm(), 3);
    const double t = u / h;
    out.bank[j] = (1.0 - t) * bank_ref[seg] + t * bank_ref[(seg + 1) % nz];
    out.kappa_sq_integral += out.kappa[j] * out.kappa[j] * ds;
    out.max_abs_kappa = std::max(out.max_abs_kappa, std::abs(out.kappa[j]));
  }
  return out;
}

[[nodiscard]] inline Raceline optimise_min_curvature(const track::Track& trk, const MinCurvatureSettings& st = {}) {
  MinCurvatureWorkspace ws;
  return optimise_min_curvature(trk, st, ws);
}

/// Speed profile along the raceline's output samples (equal spacing, closed loop).
[[nodiscard]] inline SpeedProfile raceline_speed_profile(const Raceline& rl, const VelocityProfileSettings& vs) {
  return compute_speed_profile(rl.kappa, rl.bank, rl.length, vs);
}

}  // namespace ars::planning
