#pragma once
/// @file reference_line.hpp
/// Reference-line preparation for the raceline optimisation: the centreline resampled at a fine
/// step and smoothed, with the track widths carried over so that the edges stay where they are.
///
/// Surveyed centrelines (the racetrack database's are 5 m GPS/satellite traces) carry a few
/// centimetres of noise, which a curvature objective amplifies twice over (kappa ~ p''). TUM's
/// pipeline (Heilmeier et al. 2020, sec. 4.1; global_racetrajectory_optimization's
/// prep_track) resamples at 1 m and fits a smoothing spline before optimising. Here the smoother
/// is the discrete Whittaker-Henderson one on the closed polyline r_i (E. T. Whittaker, "On a
/// new method of graduation", Proc. Edinburgh Math. Soc. 41 (1923)):
///
///     min_p  sum_i |p_i - r_i|^2 + lambda sum_i |p_{i+1} - 2 p_i + p_{i-1}|^2,
///     (I + lambda D2^T D2) p = r,   lambda = (smoothing_length / step_prep)^4,
///
/// a periodic pentadiagonal SPD system (banded Cholesky, O(n)). Its transfer function is
/// 1 / (1 + lambda (2 - 2 cos(omega h))^2) ~ 1 / (1 + (omega * smoothing_length)^4): wavelengths
/// well above 2 pi smoothing_length pass untouched (a 100 m radius shrinks by (l/R)^4, 6 mm for
/// l = 5 m), survey noise at a few metres is removed.
///
/// The shift of each point along the new normal is taken off the left width and added to the
/// right one, so the track edges (centreline +- widths) do not move to first order.
#include <cmath>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "ars/core/error.hpp"
#include "ars/core/range_check.hpp"
#include "ars/core/size_limit.hpp"
#include "ars/optim/banded.hpp"
#include "ars/track/track.hpp"

namespace ars::planning {

struct ReferenceSettings {
  double step_prep = 1.0;         ///< [m] resampling step of the centreline before smoothing
  double smoothing_length = 0.0;  ///< [m] Whittaker smoothing length; 0 keeps the centreline as is

  /// The range table, into rc (names prefixed by `prefix` where a larger struct holds this one).
  /// Only the signs were checked (the sample count, checked where the track's length is known,
  /// is the real bound on step_prep); the bounds are assumed: a step of 1 um .. 100 m (the tests
  /// probe the sample limit with 1e-5 m) and a smoothing length up to 1 km (ars-raceline's
  /// --smooth range).
  void check(RangeCheck& rc, const std::string& prefix = {}) const {
    const auto n = [&](const char* f) { return prefix + f; };
    rc(n("step_prep").c_str(), step_prep, 1e-6, 100.0, "m")(n("smoothing_length").c_str(), smoothing_length, 0.0, 1000.0, "m");
  }
  /// Throws InputError naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    if (!rc.ok()) throw InputError("ReferenceSettings: " + rc.errors());
  }
};

/// The prepared reference as a new track (same bank profile, widths corrected for the shift).
/// Throws InputError for bad settings, or when smoothing moves the line off the track (a width
/// <= 0), naming the station.
[[nodiscard]] inline track::Track prepare_reference(const track::Track& trk, const ReferenceSettings& rs) {
  rs.validate();
  const double L = trk.length();
  const int n = std::max(16, static_cast<int>(checked_count(L, rs.step_prep, 1e6, "reference line (step_prep)")));
  const double h = L / n;
  Eigen::VectorXd rx(n), ry(n);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector2d p = trk.position(h * i);
    rx(i) = p.x();
    ry(i) = p.y();
  }
  Eigen::VectorXd px = rx, py = ry;
  if (rs.smoothing_length > 0) {
    const double lambda = std::pow(rs.smoothing_length / h, 4);
    // D2^T D2 of the cyclic second difference: the stencil (1, -4, 6, -4, 1).
    optim::SymmetricBandedMatrix A(n, 2, true);
    for (int i = 0; i < n; ++i) {
      A.set(i, i, 1.0 + 6.0 * lambda);
      A.set(i, (i + 1) % n, -4.0 * lambda);
      A.set(i, (i + 2) % n, lambda);
    }
    optim::BandedCholesky chol;
    if (!chol.compute(A)) throw InputError("reference line: the smoothing system is not positive definite");
    chol.solve_in_place(px);
    chol.solve_in_place(py);
  }
  std::vector<track::Station> st(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) {
    const int ip = (i + 1) % n, im = (i + n - 1) % n;
    const Eigen::Vector2d t = Eigen::Vector2d(px(ip) - px(im), py(ip) - py(im)).normalized();
    const Eigen::Vector2d nrm(-t.y(), t.x());
    const double shift = Eigen::Vector2d(px(i) - rx(i), py(i) - ry(i)).dot(nrm);
    const double s = h * i;
    auto& q = st[static_cast<std::size_t>(i)];
    q.x = px(i);
    q.y = py(i);
    q.w_left = trk.width_left(s) - shift;
    q.w_right = trk.width_right(s) + shift;
    q.bank = trk.bank(s);
    if (!(q.w_left > 0 && q.w_right > 0))
      throw InputError("reference line: smoothing (" + std::to_string(rs.smoothing_length) +
                       " m) moves the centreline off the track at s = " + std::to_string(s) + " m");
  }
  return track::Track(std::move(st), trk.name());
}

}  // namespace ars::planning
