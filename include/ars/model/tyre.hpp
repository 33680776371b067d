#pragma once
/// @file tyre.hpp
/// Magic Formula tyre forces with combined slip.
#include <cmath>

#include "ars/core/scalar.hpp"
#include "ars/model/params.hpp"

namespace ars::model {

/// Pure-slip Magic Formula y = D sin(C atan(B x - E (B x - atan(B x)))) (Pacejka 2012, eq. 4.49),
/// with D = D0 Fz / Fz0 (linear load sensitivity).
template <typename T>
[[nodiscard]] T magic_formula(const MagicFormula& mf, const T& x, const T& Fz) {
  using std::atan;
  using std::sin;
  const T bx = T(mf.B) * x;
  const T D = T(mf.D0 / mf.Fz0) * Fz;
  return D * sin(T(mf.C) * atan(bx - T(mf.E) * (bx - atan(bx))));
}

/// Slip at which the pure-slip Magic Formula peaks: for E = 0 it is tan(pi / (2 C)) / B; for other
/// E the peak of the shape function is found by bisection on its derivative.
[[nodiscard]] inline double magic_formula_peak_slip(const MagicFormula& mf) {
  const double target = kPi / (2.0 * mf.C);  // the argument of sin reaches pi/2 at the peak
  auto inner = [&](double x) {
    const double bx = mf.B * x;
    return std::atan(bx - mf.E * (bx - std::atan(bx)));
  };
  double lo = 0.0, hi = 10.0 / mf.B;
  if (inner(hi) < target) return hi;  // C <= 1: monotone, no interior peak
  for (int i = 0; i < 200; ++i) {
    const double mid = 0.5 * (lo + hi);
    if (inner(mid) < target) lo = mid; else hi = mid;
  }
  return 0.5 * (lo + hi);
}

/// Tyre forces of one axle in its own frame (x along the wheel heading, y to its left).
template <typename T>
struct AxleForces {
  T Fx;  ///< [N]
  T Fy;  ///< [N]
};

/// One axle's tyre: the two pure-slip curves and their peak slips, computed once at setup so the
/// per-step force evaluation does no root finding.
struct AxleTyre {
  MagicFormula lon;
  MagicFormula lat;
  double kappa_peak = 0.1;  ///< [-]
  double alpha_peak = 0.1;  ///< [rad]

  AxleTyre() = default;
  AxleTyre(const MagicFormula& lon_mf, const MagicFormula& lat_mf)
      : lon(lon_mf), lat(lat_mf),
        kappa_peak(magic_formula_peak_slip(lon_mf)), alpha_peak(magic_formula_peak_slip(lat_mf)) {}

  /// Combined slip by normalised-slip similarity: with kn = kappa/kappa_peak,
  /// an = alpha/alpha_peak and rho = |(kn, an)|, each force is its pure-slip curve evaluated at
  /// the combined slip rho, weighted by its direction cosine (Pacejka 2012, sec. 4.3.2, the
  /// "similarity method"). It reduces exactly to pure slip when either slip is zero and keeps the
  /// force inside the friction envelope. eps regularises the direction at zero slip and moves the
  /// forces by O(eps^2) only.
  template <typename T>
  [[nodiscard]] AxleForces<T> forces(const T& kappa, const T& alpha, const T& Fz) const {
    using std::sqrt;
    constexpr double eps = 1e-9;
    const T kn = kappa / T(kappa_peak);
    const T an = alpha / T(alpha_peak);
    const T rho = sqrt(kn * kn + an * an + T(eps * eps));
    return {kn / rho * magic_formula(lon, T(rho * T(kappa_peak)), Fz),
            an / rho * magic_formula(lat, T(rho * T(alpha_peak)), Fz)};
  }
};

/// An axle's tyre held with whatever the scalar type needs set up once (see
/// DynamicSingleTrack::Constants). Generic: AxleTyre::forces on a copy of the tyre, so every
/// scalar computes what forces() computes. The MPPI's float packs specialise it
/// (ars/control/mppi_kernels.hpp): the same equations with their constants converted once.
template <typename T>
struct PreparedAxleTyre {
  AxleTyre tyre;
  explicit PreparedAxleTyre(const AxleTyre& t) : tyre(t) {}
  [[nodiscard]] AxleForces<T> operator()(const T& kappa, const T& alpha, const T& Fz) const {
    return tyre.forces(kappa, alpha, Fz);
  }
};

}  // namespace ars::model
