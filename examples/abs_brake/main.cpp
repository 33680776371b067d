// Example: the ABS slip controller (ars/control/abs.hpp) in a straight-line stop of the dynamic
// single-track model (ars/model/), from 250 to 50 km/h on a flat, dry road.
//
//   example_abs_brake [FROM_KPH] [TO_KPH]      defaults: 250 50
//
// Full brake pressure is requested from the start; every 10 ms the ABS turns the request, the
// wheel speeds and the measured deceleration into the line pressure, and the model is
// integrated with RK4 at 1 ms in 6th gear, throttle closed. Prints the stopping distance against
// the friction bound: both axles at the tyres' peak mu on their full load, downforce included,
// plus drag and rolling resistance, integrated over speed (no car stops shorter). Exits 1 on a
// physically wrong result: shorter than that bound, more than 1.5 times it (the ABS gives away
// grip), or the slip running away past 0.3.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <string>

#include "ars/control/abs.hpp"
#include "ars/core/error.hpp"
#include "ars/model/dynamic_single_track.hpp"
#include "ars/model/integrators.hpp"

namespace {
// Command-line argument i as a number, `fallback` when it is not given.
double number_arg(int argc, char** argv, int i, double fallback) {
  if (i >= argc) return fallback;
  char* end = nullptr;
  const double v = std::strtod(argv[i], &end);
  if (end == argv[i] || *end != '\0' || !std::isfinite(v))
    throw ars::InputError(std::string("argument ") + std::to_string(i) + ": not a number: '" + argv[i] + "'");
  return v;
}
}  // namespace

int main(int argc, char** argv) try {
  using namespace ars;
  using model::DynState;
  const double v0 = number_arg(argc, argv, 1, 250.0) / 3.6;      // [m/s]
  const double v_stop = number_arg(argc, argv, 2, 50.0) / 3.6;  // [m/s]
  if (!(v_stop > 3.0 && v0 > v_stop && v0 < 100.0)) throw InputError("need 11 < TO_KPH < FROM_KPH < 360");
  const model::DynamicSingleTrack car(model::av24());
  const model::VehicleParams& p = car.params();

  // Settings: the defaults; the tracked slip is the front tyre's Magic Formula peak, with the
  // load feed-forward and the safe release above 25 % slip.
  control::AbsController abs(p, control::AbsSettings{});

  const double h = 1e-3, dt = 0.01;  // physics and control steps [s]
  const model::Road road{};          // flat, mu 1
  model::DynamicSingleTrack::State<double> x = car.rolling_state(0.0, 0.0, 0.0, v0);
  model::DynamicSingleTrack::Input<double> u = model::DynamicSingleTrack::Input<double>::Zero();
  model::DynOutputs<double> out{};
  double max_slip = 0.0, t = 0.0;
  for (int tick = 0; x[DynState::vx] > v_stop; ++tick) {
    if (tick % 10 == 0) {
      (void)car.derivative(x, u, 6, road, nullptr, nullptr, &out);  // the measured deceleration
      const control::AbsInput in{x[DynState::vx], x[DynState::omega_f], x[DynState::omega_r], p.brakes.pressure_max,
                                 out.ax};
      const control::AbsOutput a = abs.step(in, dt);
      u[model::DynInput::brake] = a.brake;
      max_slip = std::max({max_slip, a.lambda_f, a.lambda_r});
    }
    x = model::Rk4::step(car, x, u, h, 6, road);
    t = (tick + 1) * h;
    if (!x.allFinite() || t > 60.0) throw InputError("the stop did not end (non-finite state or over 60 s)");
  }
  const double distance = x[DynState::X];

  // The friction bound: d = integral of v / a_max(v) dv, a_max the deceleration with both axles
  // at the larger tyre peak mu on the whole normal load (weight plus downforce), drag and rolling.
  const double mu = std::max(p.tyre_lon_front.D0 / p.tyre_lon_front.Fz0, p.tyre_lon_rear.D0 / p.tyre_lon_rear.Fz0);
  double bound = 0.0;
  const double dv = 0.01;
  for (double v = v_stop + 0.5 * dv; v < v0; v += dv) {
    const double q = 0.5 * p.rho_air * v * v;
    const double Fz = p.mass * kGravity + q * (p.cl_a_front + p.cl_a_rear);
    bound += v * dv * p.mass / (mu * Fz + q * p.cd_a + p.c_rr * Fz);
  }

  std::printf("ABS stop %.0f -> %.0f km/h in %.2f s: %.1f m (friction bound %.1f m, ratio %.3f), max slip %.3f "
              "(target %.3f), %ld releases\n",
              v0 * 3.6, v_stop * 3.6, t, distance, bound, distance / bound, max_slip, abs.settings().lambda_target,
              abs.releases());
  const bool ok = distance >= bound && distance <= 1.5 * bound && max_slip < 0.3;
  if (!ok) std::printf("FAIL: physically wrong stop\n");
  return ok ? 0 : 1;
} catch (const std::exception& e) {
  std::cerr << "example_abs_brake: " << e.what() << "\n";
  return 2;
}
