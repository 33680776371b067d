#pragma once
/// @file speed_profile.hpp
/// A closed-circuit speed profile by the classic forward-backward pass: a lateral limit from
/// curvature (with banking and downforce), then acceleration and braking limits inside a friction
/// ellipse. It is the demo driver's speed target; the raceline issue adds the full g-g-v version.
#include <algorithm>
#include <cmath>
#include <vector>

#include "ars/core/error.hpp"
#include "ars/core/scalar.hpp"

namespace ars::planning {

struct SpeedProfileSettings {
  double mu = 0.85;            ///< usable friction ratio lateral/normal [-]
  double ax_max = 6.0;         ///< traction-limited acceleration [m/s^2]
  double ax_min = -11.0;       ///< braking deceleration limit [m/s^2] (negative)
  double v_max = 70.0;         ///< top-speed cap [m/s]
  double downforce_per_mass = 0.0;  ///< rho ClA / (2 m) [1/m]: normal acceleration per v^2
  double drag_per_mass = 0.0;  ///< rho CdA / (2 m) [1/m]: drag deceleration per v^2
};

struct SpeedProfile {
  std::vector<double> s;   ///< [m] station arc lengths (closed: s.back() + ds wraps to 0)
  std::vector<double> v;   ///< [m/s]
  std::vector<double> ax;  ///< [m/s^2]
  double lap_time = 0.0;   ///< [s]

  /// Linear interpolation on the closed loop. length is the loop's arc length [m].
  [[nodiscard]] double speed_at(double si, double length) const { return interp(v, si, length); }
  [[nodiscard]] double accel_at(double si, double length) const { return interp(ax, si, length); }

 private:
  [[nodiscard]] double interp(const std::vector<double>& y, double si, double length) const {
    const double ds = length / static_cast<double>(s.size());
    double q = std::fmod(si, length);
    if (q < 0) q += length;
    const double f = q / ds;
    const auto i = static_cast<std::size_t>(f) % s.size();
    const std::size_t j = (i + 1) % s.size();
    const double w = f - std::floor(f);
    return (1.0 - w) * y[i] + w * y[j];
  }
};

/// kappa and bank sampled at n equally spaced stations of a closed loop of the given length.
/// Bank uses the ISO roll sign: a turn toward the low side (kappa * bank < 0) gains grip.
[[nodiscard]] inline SpeedProfile compute_speed_profile(const std::vector<double>& kappa,
                                                        const std::vector<double>& bank, double length,
                                                        const SpeedProfileSettings& st) {
  const std::size_t n = kappa.size();
  if (n < 3 || bank.size() != n) throw InputError("speed profile: need >= 3 stations and one bank per station");
  if (!(length > 0) || !(st.mu > 0) || !(st.ax_max > 0) || !(st.ax_min < 0) || !(st.v_max > 0))
    throw InputError("speed profile: length, mu, ax_max, v_max must be > 0 and ax_min < 0");
  const double ds = length / static_cast<double>(n);
  SpeedProfile p;
  p.s.resize(n);
  p.v.resize(n);
  p.ax.assign(n, 0.0);
  std::vector<double> ay_cap(n);
  for (std::size_t i = 0; i < n; ++i) {
    p.s[i] = ds * static_cast<double>(i);
    // Steady turn on a bank phi: v^2 |k| = mu (g cos phi + c_l v^2) + g sin(phi_in), where phi_in
    // is the bank toward the turn's centre. Solved for v; a non-positive denominator means the
    // downforce outgrows the curvature, so only the top speed limits.
    const double k = std::abs(kappa[i]);
    const double phi_in = kappa[i] * bank[i] < 0 ? std::abs(bank[i]) : -std::abs(bank[i]);
    const double num = st.mu * kGravity * std::cos(phi_in) + kGravity * std::sin(phi_in);
    const double den = k - st.mu * st.downforce_per_mass;
    p.v[i] = (den > 1e-9 && num > 0) ? std::min(st.v_max, std::sqrt(num / den)) : st.v_max;
    ay_cap[i] = st.mu * (kGravity + st.downforce_per_mass * p.v[i] * p.v[i]) + kGravity * std::sin(phi_in);
  }
  // Share of the friction ellipse left for a_x at speed v on station i.
  auto ax_share = [&](std::size_t i, double v) {
    const double ay = v * v * std::abs(kappa[i]);
    const double r = std::clamp(ay / std::max(ay_cap[i], 1e-6), 0.0, 1.0);
    return std::sqrt(1.0 - r * r);
  };
  // Two laps of each pass so the start/finish seam carries the limits across (closed circuit).
  for (int lap = 0; lap < 2; ++lap) {
    for (std::size_t k = 0; k < n; ++k) {
      const std::size_t i = k, j = (k + 1) % n;
      const double a = st.ax_max * ax_share(i, p.v[i]) - st.drag_per_mass * p.v[i] * p.v[i];
      p.v[j] = std::min(p.v[j], std::sqrt(std::max(0.0, p.v[i] * p.v[i] + 2.0 * a * ds)));
    }
  }
  for (int lap = 0; lap < 2; ++lap) {
    for (std::size_t k = n; k-- > 0;) {
      const std::size_t i = k, j = (k + 1) % n;
      // Braking is also bounded by the tyres: mu times the normal acceleration with downforce.
      const double vj2 = p.v[j] * p.v[j];
      const double brake_cap = std::min(-st.ax_min, st.mu * (kGravity + st.downforce_per_mass * vj2));
      const double a = brake_cap * ax_share(j, p.v[j]) + st.drag_per_mass * vj2;
      p.v[i] = std::min(p.v[i], std::sqrt(p.v[j] * p.v[j] + 2.0 * a * ds));
    }
  }
  p.lap_time = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t j = (i + 1) % n;
    p.ax[i] = (p.v[j] * p.v[j] - p.v[i] * p.v[i]) / (2.0 * ds);
    p.lap_time += 2.0 * ds / std::max(p.v[i] + p.v[j], 1e-6);
  }
  return p;
}

}  // namespace ars::planning
