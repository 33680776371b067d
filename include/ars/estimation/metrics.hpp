#pragma once
/// @file metrics.hpp
/// Localisation metrics: the paper's heading and position jerk (third time derivatives of the
/// estimate, sec. "State Estimation"), RMSE and maximum error against ground truth, and the
/// normalised estimation error squared (NEES) with its chi-square band.
#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <algorithm>
#include <cmath>

#include "ars/core/scalar.hpp"

namespace ars::estimation {

/// Mean absolute third derivative of a 2D position and of a heading sampled at a fixed period,
/// by the third backward difference (x_k - 3 x_{k-1} + 3 x_{k-2} - x_{k-3}) / dt^3, exact for
/// cubics. The heading is unwrapped first.
class JerkMeter {
 public:
  explicit JerkMeter(double dt) : dt_(dt) {}

  void add(const Eigen::Vector2d& p, double heading) {
    if (n_ > 0) heading = h_[0] + wrap_angle(heading - h_[0]);  // unwrap against the last sample
    for (int i = 3; i > 0; --i) {
      p_[i] = p_[i - 1];
      h_[i] = h_[i - 1];
    }
    p_[0] = p;
    h_[0] = heading;
    ++n_;
    if (n_ < 4) return;
    const double k = 1.0 / (dt_ * dt_ * dt_);
    const Eigen::Vector2d jp = (p_[0] - 3.0 * p_[1] + 3.0 * p_[2] - p_[3]) * k;
    const double jh = (h_[0] - 3.0 * h_[1] + 3.0 * h_[2] - h_[3]) * k;
    sum_p_ += jp.norm();
    sum_h_ += std::abs(jh);
    ++m_;
  }
  void reset() { n_ = m_ = 0; sum_p_ = sum_h_ = 0.0; }

  [[nodiscard]] double position_jerk() const { return m_ ? sum_p_ / static_cast<double>(m_) : 0.0; }  ///< [m/s^3]
  [[nodiscard]] double heading_jerk() const { return m_ ? sum_h_ / static_cast<double>(m_) : 0.0; }   ///< [rad/s^3]
  [[nodiscard]] long long samples() const { return m_; }

 private:
  double dt_;
  Eigen::Vector2d p_[4]{};
  double h_[4]{};
  long long n_ = 0, m_ = 0;
  double sum_p_ = 0.0, sum_h_ = 0.0;
};

/// RMSE and maximum of an error norm.
struct ErrorStats {
  double sum_sq = 0.0, max = 0.0;
  long long n = 0;
  void add(double e) {
    sum_sq += e * e;
    max = std::max(max, std::abs(e));
    ++n;
  }
  [[nodiscard]] double rmse() const { return n ? std::sqrt(sum_sq / static_cast<double>(n)) : 0.0; }
};

/// e^T P^-1 e; +inf when P is not positive definite.
template <int N>
[[nodiscard]] double nees(const Eigen::Matrix<double, N, 1>& e, const Eigen::Matrix<double, N, N>& P) {
  Eigen::LLT<Eigen::Matrix<double, N, N>> llt(P);
  if (llt.info() != Eigen::Success) return INFINITY;
  return e.dot(llt.solve(e));
}

/// Two-sided 95% chi-square band of a single NEES sample with `dof` degrees of freedom
/// (quantiles 0.025 and 0.975; tabulated, e.g. NIST/SEMATECH e-Handbook, table 1.3.6.7.4).
struct ChiSquareBand {
  double lo, hi;
};
[[nodiscard]] constexpr ChiSquareBand chi2_band_95(int dof) {
  switch (dof) {
    case 1: return {0.000982, 5.0239};
    case 2: return {0.0506, 7.3778};
    case 3: return {0.2158, 9.3484};
    case 6: return {1.2373, 14.4494};
    default: return {0.0, INFINITY};
  }
}

/// Fraction of NEES samples inside their band, and the mean NEES.
struct NeesStats {
  ChiSquareBand band{0.0, INFINITY};
  long long n = 0, inside = 0;
  double sum = 0.0;
  void add(double v) {
    ++n;
    sum += v;
    if (v >= band.lo && v <= band.hi) ++inside;
  }
  [[nodiscard]] double fraction_inside() const { return n ? static_cast<double>(inside) / static_cast<double>(n) : 0.0; }
  [[nodiscard]] double mean() const { return n ? sum / static_cast<double>(n) : 0.0; }
};

}  // namespace ars::estimation
