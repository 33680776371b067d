// Uses the installed headers: the AV-24 model on the embedded LVMS oval. Exits non-zero on any
// physically wrong result, so the install check is a real test.
#include <ars/model/dynamic_single_track.hpp>
#include <ars/model/integrators.hpp>
#include <ars/track/embedded.hpp>

#include <cmath>
#include <cstdio>
#ifdef ARS_CONSUMER_HAS_CAN
#include <ars/can/codec.hpp>
#endif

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
  bool can_ok = true;
#ifdef ARS_CONSUMER_HAS_CAN
  // ars::can links: a Motorola field with its MSB at bit 7 is big endian, 0x1234 -> 12 34.
  ars::can::Signal sig;
  sig.length = 16;
  sig.order = ars::can::ByteOrder::Motorola;
  sig.start_bit = 7;
  std::uint8_t d[8] = {};
  (void)ars::can::SignalCodec(sig).encode(4660.0, d);
  can_ok = d[0] == 0x12 && d[1] == 0x34;
  std::printf("ars::can: Motorola 0x1234 -> %02X %02X\n", d[0], d[1]);
#endif
  std::puts(ok && can_ok ? "consumer: OK" : "consumer: FAILED");
  return ok && can_ok ? 0 : 1;
}
