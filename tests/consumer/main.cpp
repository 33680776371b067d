// Uses the installed headers: the AV-24 model on the embedded LVMS oval. Exits non-zero on any
// physically wrong result, so the install check is a real test.
#include <ars/model/dynamic_single_track.hpp>
#include <ars/model/integrators.hpp>
#include <ars/track/embedded.hpp>

#include <cmath>
#include <cstdio>

int main() {
  const ars::track::Track track = ars::track::embedded("lvms");
  const ars::model::DynamicSingleTrack model(ars::model::av24());
  using S = ars::model::DynState;
  const auto p0 = track.position(0.0);
  auto x = model.rolling_state(p0.x(), p0.y(), track.heading(0.0), 50.0);
  // Coast straight for one second in neutral: the car must slow down (drag) and stay near s = 50 m.
  for (int k = 0; k < 1000; ++k) {
    const ars::model::Road road{track.bank(0.0), 0.0, 1.0, track.heading(0.0)};
    x = ars::model::Rk4::step(model, x, ars::model::DynamicSingleTrack::Input<double>(0.0, 0.0, 0.0), 1e-3, 0, road);
  }
  const auto f = track.project({x[S::X], x[S::Y]}, x[S::psi]);
  std::printf("lvms length %.1f m, after 1 s: s = %.2f m, v = %.2f m/s\n", track.length(), f.s, x[S::vx]);
  const bool ok = std::abs(track.length() - 2414.0) < 0.005 * 2414.0 && x[S::vx] < 49.5 && x[S::vx] > 47.0 &&
                  f.s > 45.0 && f.s < 52.0;
  std::puts(ok ? "consumer: OK" : "consumer: FAILED");
  return ok ? 0 : 1;
}
