#pragma once
/// Closed-form test tracks shared by the unit tests.
#include <cmath>
#include <vector>

#include "ars/core/scalar.hpp"
#include "ars/track/track.hpp"

namespace ars::test {

/// Counter-clockwise circle of radius R about the origin, n stations, half_width to each side.
inline track::Track circle_track(double R, double half_width, int n) {
  std::vector<track::Station> st;
  st.reserve(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) {
    const double a = 2 * kPi * i / n;
    st.push_back({R * std::cos(a), R * std::sin(a), half_width, half_width, 0.0});
  }
  return track::Track(st, "circle");
}

}  // namespace ars::test
