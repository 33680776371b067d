// libFuzzer target: the track CSV reader and the Track it builds (issue 18). Any input may be
// refused with ars::InputError (ParseError included); nothing may crash, hang, read out of bounds
// or allocate without bound, and a track that is accepted must answer its queries with finite
// values.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <sstream>
#include <string>

#include "ars/core/error.hpp"
#include "ars/track/csv.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  std::istringstream in(std::string(reinterpret_cast<const char*>(data), size));
  try {
    const ars::track::Track t = ars::track::read_track_csv(in, "fuzz.csv", "fuzz");
    for (int i = 0; i < 8; ++i) {
      const double s = t.length() * i / 8.0;
      const Eigen::Vector2d p = t.position(s);
      const auto f = t.project(p, t.heading(s));
      if (!std::isfinite(f.s) || !std::isfinite(t.curvature(s)) || !std::isfinite(t.width_left(s))) std::abort();
    }
  } catch (const ars::InputError&) {
  }
  return 0;
}
