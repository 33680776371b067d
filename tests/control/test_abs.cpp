// ABS: the slip definition, the feed-forward pressure against the friction peak it is meant to
// hold, the PID's direction, the safe release, pass-through cases, and a closed-loop stop on
// the dynamic model checked against the friction-limited stopping distance.
#include "optim/eigen_malloc_guard.hpp"  // first in every file of test_control (see test_lmpc.cpp)

#include <catch2/catch.hpp>

#include <cmath>
#include <limits>
#include <vector>

#include "ars/control/abs.hpp"
#include "ars/model/dynamic_single_track.hpp"
#include "ars/model/integrators.hpp"

using namespace ars;

TEST_CASE("ABS slip ratio and feed-forward pressure", "[control][abs]") {
  const model::VehicleParams p = model::av24();
  const control::AbsController abs(p);
  // lambda = (V - omega R) / V (paper, ARS2).
  CHECK(abs.slip(50.0, 50.0 / p.wheel_radius) == Approx(0.0).margin(1e-15));
  CHECK(abs.slip(50.0, 0.9 * 50.0 / p.wheel_radius) == Approx(0.1));
  CHECK(abs.slip(50.0, 0.0) == Approx(1.0));
  CHECK(abs.slip(1.0, 0.0) == 0.0);  // below v_min: undefined, reported 0
  // Target: the longitudinal Magic Formula peak (~0.10 by the AV-24 preset's B, C).
  CHECK(abs.settings().lambda_target == Approx(model::magic_formula_peak_slip(p.tyre_lon_front)));
  CHECK(abs.settings().lambda_target == Approx(0.10).margin(0.005));
  // At standstill load the front locks first (bias 0.58 vs a 0.42 static load share), and the
  // pressure must turn the front axle's peak force mu Fz_f into brake torque.
  const double L = p.wheelbase();
  const double Fzf = p.mass * kGravity * p.lr / L;
  const double P = abs.peak_pressure(0.0, 0.0);
  CHECK(P * p.brakes.torque_per_pa * p.brakes.bias_front == Approx(1.05 * Fzf * p.wheel_radius).epsilon(1e-12));
}

TEST_CASE("ABS: PID direction, safe release and pass-through", "[control][abs]") {
  const model::VehicleParams p = model::av24();
  const double v = 60.0, R = p.wheel_radius;
  control::AbsInput in{v, v / R, v / R, p.brakes.pressure_max, -10.0};
  {
    control::AbsController a(p);
    in.omega_f = v * (1 - 0.05) / R;  // below target: more pressure than at the target
    const double low = a.step(in, 0.01).brake;
    a.reset();
    in.omega_f = v * (1 - 0.15) / R;  // above target: less
    const double high = a.step(in, 0.01).brake;
    CHECK(low > high);
    CHECK(low <= p.brakes.pressure_max);
  }
  {
    control::AbsController a(p);
    in.omega_f = v * (1 - 0.4) / R;  // runaway
    const control::AbsOutput o = a.step(in, 0.01);
    CHECK(o.released);
    CHECK(o.brake == Approx(a.settings().release_fraction * a.peak_pressure(v, -10.0)));
    CHECK(a.releases() == 1);
  }
  {
    control::AbsController a(p);
    in.omega_f = v / R;
    in.brake_request = 1.0e6;  // light braking: the ABS never brakes harder than requested
    CHECK(a.step(in, 0.01).brake <= 1.0e6);
    in.v = 1.0;  // below v_min: pass-through
    CHECK(a.step(in, 0.01).brake == 1.0e6);
    in.v = std::numeric_limits<double>::quiet_NaN();
    const double b = a.step(in, 0.01).brake;
    CHECK(std::isfinite(b));
  }
}

TEST_CASE("ABS closed loop: straight stop 250 -> 50 km/h near the friction limit, no lock",
          "[control][abs][closed_loop]") {
  // The dynamic model alone on flat road (no steering), ABS at 100 Hz behind a 10 ms delay line
  // (the simulator's actuation latency), full brake request.
  const model::VehicleParams p = model::av24();
  const model::DynamicSingleTrack dst(p);
  control::AbsController abs(p);
  auto x = dst.rolling_state(0, 0, 0, 250.0 / 3.6);
  // ABS period 10 ms = latency: the command issued at tick t applies over [t + 10, t + 20).
  double pending = 0.0;
  double brake = 0.0, max_lam = 0.0, se2 = 0.0;
  int n = 0;
  model::DynOutputs<double> out;
  for (int tick = 0; x[model::DynState::vx] > 50.0 / 3.6 && tick < 10000; ++tick) {
    (void)dst.derivative(x, model::DynamicSingleTrack::Input<double>(0, 0, brake), 6, {}, nullptr, nullptr, &out);
    if (tick % 10 == 0) {
      const control::AbsInput in{x[model::DynState::vx], x[model::DynState::omega_f], x[model::DynState::omega_r],
                                 p.brakes.pressure_max, out.ax};
      const control::AbsOutput o = abs.step(in, 0.01);
      brake = pending;
      pending = o.brake;
      const double lam = std::max(o.lambda_f, o.lambda_r);
      max_lam = std::max(max_lam, lam);
      if (tick >= 100) {
        se2 += (lam - abs.settings().lambda_target) * (lam - abs.settings().lambda_target);
        ++n;
      }
    }
    x = model::Rk4::step(dst, x, model::DynamicSingleTrack::Input<double>(0, 0, brake), 1e-3, 6, model::Road{});
  }
  // Friction-limited stop for this brake system: the front axle at its peak sets the pressure,
  // the rear gets the bias share (see peak_pressure); integrated over speed with drag.
  double ideal = 0.0, ax = -15.0;
  for (double v = 250.0 / 3.6; v > 50.0 / 3.6; v -= 0.01) {
    for (int it = 0; it < 4; ++it) {
      const double L = p.wheelbase(), q = 0.5 * p.rho_air * v * v, tr = p.mass * -ax * p.h_cog / L;
      const double Fzf = p.mass * kGravity * p.lr / L + q * p.cl_a_front + tr;
      const double Fzr = p.mass * kGravity * p.lf / L + q * p.cl_a_rear - tr;
      const double T = abs.peak_pressure(v, ax) * p.brakes.torque_per_pa;
      const double Fx = std::min(T * p.brakes.bias_front / p.wheel_radius, 1.05 * Fzf) +
                        std::min(T * (1 - p.brakes.bias_front) / p.wheel_radius, 1.05 * Fzr);
      ax = -(Fx + 0.5 * p.rho_air * p.cd_a * v * v + p.c_rr * (Fzf + Fzr)) / p.mass;
    }
    ideal += v * 0.01 / -ax;
  }
  const double dist = x[model::DynState::X];
  CHECK(x[model::DynState::vx] <= 50.0 / 3.6);
  CHECK(dist <= 1.05 * ideal);  // issue 6: within 5% of the friction-limited ideal
  CHECK(dist >= 0.98 * ideal);  // and not "better" than physics allows (2%: the quasi-static ideal)
  CHECK(max_lam < 0.3);         // issue 6: no lock
  CHECK(std::sqrt(se2 / n) <= 0.03);  // issue 6: slip-tracking RMS error
}
