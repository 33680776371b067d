#pragma once
/// @file size_limit.hpp
/// Sizes derived from inputs (samples from a length and a step, steps from a duration and a
/// time step, buffers from a latency) are checked against a limit before anything is allocated
/// or looped over, so that a bad value is refused at once with both numbers instead of ending
/// in std::bad_alloc, the OOM killer or a run that never ends.
#include <cmath>
#include <cstddef>
#include <cstdio>
#include <string>

#include "ars/core/error.hpp"

namespace ars {

namespace detail {
inline std::string fmt_g(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3g", v);
  return buf;
}
}  // namespace detail

/// round(span / step): the count of steps of `step` in `span`, refused above `limit` (and for a
/// non-finite quotient). `what` names the quantity and `unit` the unit of span and step, as in
/// "min curvature: 6.3e+10 m at 1 m needs 6.3e+10 stations; the limit is 1e+05".
[[nodiscard]] inline std::size_t checked_count(double span, double step, double limit, const std::string& what,
                                               const char* noun = "samples", const char* unit = "m") {
  const double n = span / step;
  if (!(n <= limit))
    throw InputError(what + ": " + detail::fmt_g(span) + " " + unit + " at " + detail::fmt_g(step) + " " + unit +
                     " needs " + detail::fmt_g(n) + " " + noun + "; the limit is " + detail::fmt_g(limit));
  return static_cast<std::size_t>(std::llround(n));
}

}  // namespace ars
