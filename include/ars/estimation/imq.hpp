#pragma once
/// @file imq.hpp
/// The inverse multi-quadratic (IMQ) observation weight of the paper's ARS2 estimator, from
/// Duran-Martin et al. 2024 ("Outlier-robust Kalman filtering through generalised Bayes"):
/// w = (1 + |z - h(x)|^2 / c^2)^(-1/2), applied to the gain as K = w^2 Sigma H^T R^-1, i.e. the
/// update runs with R / w^2. Plus the paper's speed-based soft thresholds c.
#include <algorithm>
#include <cmath>

#include "ars/core/scalar.hpp"

namespace ars::estimation {

/// The residual norm IMQ weighs.
enum class ImqNorm {
  Off,          ///< w == 1: a plain Kalman update
  Euclidean,    ///< |r|_2 in measurement units, c in the same units (the paper's form)
  Mahalanobis,  ///< sqrt(r^T S^-1 r) with S the innovation covariance, c in standard deviations
};

[[nodiscard]] inline const char* to_string(ImqNorm n) {
  switch (n) {
    case ImqNorm::Off: return "off";
    case ImqNorm::Euclidean: return "euclidean";
    case ImqNorm::Mahalanobis: return "mahalanobis";
  }
  return "unknown";
}

/// IMQ weight from a squared residual norm and the soft threshold c > 0; in (0, 1], 1 at r = 0,
/// strictly decreasing in |r|, w ~ c/|r| for |r| >> c (so w^2 |r|^2 stays bounded by c^2).
template <typename T>
[[nodiscard]] T imq_weight(T r_squared, T c) {
  using std::sqrt;
  return T(1) / sqrt(T(1) + r_squared / (c * c));
}

/// Position soft threshold of the paper (sec. "State Estimation"): max(0.75, min(3, v dt)) [m],
/// v the speed [m/s] and dt the time since the previous fix of that type [s].
template <typename T>
[[nodiscard]] T imq_threshold_position(T speed, T dt) {
  return std::max(T(0.75), std::min(T(3.0), speed * dt));
}

/// Orientation soft threshold of the paper: max(pi/36, min(pi/18, omega dt)) [rad].
template <typename T>
[[nodiscard]] T imq_threshold_orientation(T omega, T dt) {
  return std::max(T(kPi / 36.0), std::min(T(kPi / 18.0), omega * dt));
}

}  // namespace ars::estimation
