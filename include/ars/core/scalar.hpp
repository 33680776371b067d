#pragma once
/// @file scalar.hpp
/// Scalar-generic helpers shared by every module. The models are templated on the scalar type
/// (double, float, ceres::Jet, ars::Dual); these helpers let one body of code serve all of them
/// without including any of the AD headers here.
#include <cmath>
#include <concepts>
#include <numbers>
#include <type_traits>

namespace ars {

inline constexpr double kGravity = 9.80665;  ///< standard gravity [m/s^2] (CGPM 1901)
inline constexpr double kPi = std::numbers::pi;

namespace detail {
template <typename T>
concept HasValueMember = requires(const T& t) { t.a; };
}  // namespace detail

/// The plain floating-point value of a scalar: the scalar itself for float/double, the real part
/// `a` for forward-mode AD types (ceres::Jet and ars::Dual both store it as `a`), recursively.
template <typename T>
[[nodiscard]] constexpr auto value_of(const T& x) {
  if constexpr (std::is_arithmetic_v<T>) {
    return x;
  } else if constexpr (detail::HasValueMember<T>) {
    return value_of(x.a);
  } else {
    static_assert(sizeof(T) == 0, "ars::value_of: unsupported scalar type");
  }
}

/// Wraps an angle to (-pi, pi]. Works on any scalar: the derivative passes through unchanged.
template <typename T>
[[nodiscard]] T wrap_angle(const T& angle) {
  const double v = static_cast<double>(value_of(angle));
  if (v > -kPi && v <= kPi) return angle;
  const double k = std::floor((v + kPi) / (2.0 * kPi));
  T out = angle - T(2.0 * kPi * k);
  if (value_of(out) <= -kPi) out = out + T(2.0 * kPi);
  return out;
}

/// Clamp on any scalar; the derivative is the one of the active branch (zero when saturated).
template <typename T, typename L, typename H>
[[nodiscard]] T clamp_s(const T& x, const L& lo, const H& hi) {
  if (value_of(x) < value_of(lo)) return T(lo);
  if (value_of(x) > value_of(hi)) return T(hi);
  return x;
}

template <typename T>
[[nodiscard]] T max_s(const T& a, const T& b) {
  return value_of(a) >= value_of(b) ? a : b;
}
template <typename T>
[[nodiscard]] T min_s(const T& a, const T& b) {
  return value_of(a) <= value_of(b) ? a : b;
}

/// |x| on any scalar (ceres::Jet and ars::Dual provide abs through ADL).
template <typename T>
[[nodiscard]] T abs_s(const T& x) {
  return value_of(x) < 0 ? T(-x) : x;
}

/// sign(x) as a plain double: the derivative of sign is zero almost everywhere.
template <typename T>
[[nodiscard]] double sign_of(const T& x) {
  const auto v = value_of(x);
  return v > 0 ? 1.0 : (v < 0 ? -1.0 : 0.0);
}

}  // namespace ars
