#pragma once
/// @file interp.hpp
/// Fixed-size piecewise-linear lookup tables (engine maps, g-g-v limits), generic in the scalar so
/// the derivative with respect to the query flows through AD types.
#include <array>
#include <cstddef>

#include "ars/core/scalar.hpp"

namespace ars {

/// y(x) on strictly increasing breakpoints; held constant outside the table.
template <std::size_t N>
struct LinearTable {
  static_assert(N >= 2, "a table needs at least two breakpoints");
  std::array<double, N> x{};
  std::array<double, N> y{};

  template <typename T>
  [[nodiscard]] T operator()(const T& q, T* dy_dq = nullptr) const {
    const double qv = static_cast<double>(value_of(q));
    if (qv <= x.front()) {
      if (dy_dq) *dy_dq = T(0.0);
      return T(y.front());
    }
    if (qv >= x.back()) {
      if (dy_dq) *dy_dq = T(0.0);
      return T(y.back());
    }
    std::size_t i = 1;
    while (x[i] < qv) ++i;
    const double slope = (y[i] - y[i - 1]) / (x[i] - x[i - 1]);
    if (dy_dq) *dy_dq = T(slope);
    return T(y[i - 1]) + (q - T(x[i - 1])) * T(slope);
  }

  [[nodiscard]] bool is_increasing() const {
    for (std::size_t i = 1; i < N; ++i)
      if (!(x[i] > x[i - 1])) return false;
    return true;
  }
};

}  // namespace ars
