#pragma once
/// @file dual.hpp
/// A small forward-mode dual number, so that every templated model yields exact Jacobians
/// without depending on Ceres. The value type T may itself be an AD type (ceres::Jet), which
/// is how Jacobians are produced when the model is evaluated on Jets.
#include <Eigen/Core>
#include <cmath>

#include "ars/core/scalar.hpp"

namespace ars {

template <typename T, int N>
struct Dual {
  using Vec = Eigen::Matrix<T, N, 1>;
  T a{};                 ///< value
  Vec v{Vec::Zero()};    ///< derivative with respect to the N seeded inputs

  Dual() = default;
  // Implicit from constants so that model code can write `T(1.0)` and `x * 2.0`.
  Dual(const T& value) : a(value) {}  // NOLINT(google-explicit-constructor)
  template <typename U>
    requires(std::is_arithmetic_v<U> && !std::is_same_v<U, T>)
  Dual(U value) : a(T(value)) {}  // NOLINT(google-explicit-constructor)
  Dual(const T& value, const Vec& deriv) : a(value), v(deriv) {}

  /// The dual variable x_i = value + e_i.
  static Dual variable(const T& value, int i) {
    Dual d(value);
    d.v[i] = T(1);
    return d;
  }

  Dual& operator+=(const Dual& o) { a += o.a; v += o.v; return *this; }
  Dual& operator-=(const Dual& o) { a -= o.a; v -= o.v; return *this; }
  Dual& operator*=(const Dual& o) { *this = *this * o; return *this; }
  Dual& operator/=(const Dual& o) { *this = *this / o; return *this; }
};

template <typename T, int N> Dual<T, N> operator+(const Dual<T, N>& x) { return x; }
template <typename T, int N> Dual<T, N> operator-(const Dual<T, N>& x) { return {-x.a, -x.v}; }
template <typename T, int N> Dual<T, N> operator+(const Dual<T, N>& x, const Dual<T, N>& y) { return {x.a + y.a, x.v + y.v}; }
template <typename T, int N> Dual<T, N> operator-(const Dual<T, N>& x, const Dual<T, N>& y) { return {x.a - y.a, x.v - y.v}; }
template <typename T, int N> Dual<T, N> operator*(const Dual<T, N>& x, const Dual<T, N>& y) {
  return {x.a * y.a, (x.v * y.a + y.v * x.a).eval()};
}
template <typename T, int N> Dual<T, N> operator/(const Dual<T, N>& x, const Dual<T, N>& y) {
  const T inv = T(1) / y.a;
  return {x.a * inv, ((x.v - y.v * (x.a * inv)) * inv).eval()};
}
// Mixed operations with plain arithmetic constants.
#define ARS_DUAL_MIXED(op)                                                                   \
  template <typename T, int N, typename U>                                                   \
    requires std::is_arithmetic_v<U>                                                         \
  Dual<T, N> operator op(const Dual<T, N>& x, U c) { return x op Dual<T, N>(T(c)); }         \
  template <typename T, int N, typename U>                                                   \
    requires std::is_arithmetic_v<U>                                                         \
  Dual<T, N> operator op(U c, const Dual<T, N>& x) { return Dual<T, N>(T(c)) op x; }
ARS_DUAL_MIXED(+)
ARS_DUAL_MIXED(-)
ARS_DUAL_MIXED(*)
ARS_DUAL_MIXED(/)
#undef ARS_DUAL_MIXED

#define ARS_DUAL_CMP(op)                                                                     \
  template <typename T, int N>                                                               \
  bool operator op(const Dual<T, N>& x, const Dual<T, N>& y) { return x.a op y.a; }          \
  template <typename T, int N, typename U>                                                   \
    requires std::is_arithmetic_v<U>                                                         \
  bool operator op(const Dual<T, N>& x, U c) { return x.a op T(c); }                         \
  template <typename T, int N, typename U>                                                   \
    requires std::is_arithmetic_v<U>                                                         \
  bool operator op(U c, const Dual<T, N>& x) { return T(c) op x.a; }
ARS_DUAL_CMP(<)
ARS_DUAL_CMP(>)
ARS_DUAL_CMP(<=)
ARS_DUAL_CMP(>=)
ARS_DUAL_CMP(==)
ARS_DUAL_CMP(!=)
#undef ARS_DUAL_CMP

// Elementary functions: chain rule on the value type, found through ADL for nested AD types.
template <typename T, int N> Dual<T, N> sin(const Dual<T, N>& x) { using std::sin; using std::cos; return {sin(x.a), (x.v * cos(x.a)).eval()}; }
template <typename T, int N> Dual<T, N> cos(const Dual<T, N>& x) { using std::sin; using std::cos; return {cos(x.a), (x.v * T(-sin(x.a))).eval()}; }
template <typename T, int N> Dual<T, N> tan(const Dual<T, N>& x) {
  using std::tan; const T t = tan(x.a); return {t, (x.v * T(T(1) + t * t)).eval()};
}
template <typename T, int N> Dual<T, N> exp(const Dual<T, N>& x) { using std::exp; const T e = exp(x.a); return {e, (x.v * e).eval()}; }
template <typename T, int N> Dual<T, N> log(const Dual<T, N>& x) { using std::log; return {log(x.a), (x.v / x.a).eval()}; }
template <typename T, int N> Dual<T, N> sqrt(const Dual<T, N>& x) {
  using std::sqrt; const T s = sqrt(x.a); return {s, (x.v / T(T(2) * s)).eval()};
}
template <typename T, int N> Dual<T, N> atan(const Dual<T, N>& x) { using std::atan; return {atan(x.a), (x.v / T(T(1) + x.a * x.a)).eval()}; }
template <typename T, int N> Dual<T, N> tanh(const Dual<T, N>& x) {
  using std::tanh; const T t = tanh(x.a); return {t, (x.v * T(T(1) - t * t)).eval()};
}
template <typename T, int N> Dual<T, N> atan2(const Dual<T, N>& y, const Dual<T, N>& x) {
  using std::atan2;
  const T r2 = x.a * x.a + y.a * y.a;
  return {atan2(y.a, x.a), ((y.v * x.a - x.v * y.a) / r2).eval()};
}
template <typename T, int N> Dual<T, N> abs(const Dual<T, N>& x) { return x.a < T(0) ? -x : x; }
template <typename T, int N> Dual<T, N> pow(const Dual<T, N>& x, double p) {
  using std::pow; const T y = pow(x.a, p); return {y, (x.v * T(T(p) * pow(x.a, p - 1.0))).eval()};
}
template <typename T, int N> bool isfinite(const Dual<T, N>& x) {
  using std::isfinite;
  if (!isfinite(x.a)) return false;
  for (int i = 0; i < N; ++i) if (!isfinite(x.v[i])) return false;
  return true;
}

}  // namespace ars

namespace Eigen {
/// Lets ars::Dual live in fixed-size Eigen matrices (state vectors of the AD evaluation).
template <typename T, int N>
struct NumTraits<ars::Dual<T, N>> : NumTraits<T> {
  using Real = ars::Dual<T, N>;
  using NonInteger = Real;
  using Nested = Real;
  using Literal = Real;
  enum {
    IsComplex = 0,
    IsInteger = 0,
    IsSigned = 1,
    RequireInitialization = 1,
    ReadCost = 1,
    AddCost = 1 + N,
    MulCost = 1 + 2 * N
  };
  static Real epsilon() { return Real(NumTraits<T>::epsilon()); }
  static Real dummy_precision() { return Real(NumTraits<T>::dummy_precision()); }
  static Real highest() { return Real(NumTraits<T>::highest()); }
  static Real lowest() { return Real(NumTraits<T>::lowest()); }
};
}  // namespace Eigen
