// Pure Pursuit geometry, the ARS1 longitudinal switching law and gear hysteresis.
#include "optim/eigen_malloc_guard.hpp"  // first in every file of test_control (see test_lmpc.cpp)

#include <catch2/catch.hpp>

#include <cmath>
#include <utility>
#include <vector>

#include "ars/control/longitudinal.hpp"
#include "ars/control/pure_pursuit.hpp"
#include "ars/track/track.hpp"
#include "track_fixtures.hpp"

using namespace ars;

namespace {
track::Track circle(double R, int n = 400) { return test::circle_track(R, 5.0, n); }
}  // namespace

TEST_CASE("pure pursuit on a circle steers the Ackermann angle atan(L/R)", "[control][pure_pursuit]") {
  // On a circle of radius R, a target on the circle at chord L_fw sits at alpha = asin(L_fw/2R),
  // so delta = atan(2 L sin(alpha) / L_fw) = atan(L / R) whatever the look-ahead.
  const double R = 150.0;
  const track::Track c = circle(R);
  control::PurePursuitSettings s;
  s.wheelbase = 2.97;
  s.delta_max = 1.0;
  const control::PurePursuit pp(s);
  for (double v : {5.0, 30.0, 70.0}) {
    const double s_rear = 100.0;
    const Eigen::Vector2d p = c.position(s_rear);
    const double psi = c.heading(s_rear);
    const auto r = pp.step(c, p, psi, v, s_rear);
    // Spline interpolation of the 400-gon bounds the geometric error near 1e-5 rad.
    CHECK(r.delta == Approx(std::atan(s.wheelbase / R)).margin(2e-5));
    CHECK(std::abs(r.lookahead - (s.lookahead_min + s.lookahead_gain * v)) < 1e-12);
  }
}

TEST_CASE("pure pursuit steers back toward the path and saturates at its limit", "[control][pure_pursuit]") {
  const track::Track c = circle(300.0);
  const control::PurePursuit pp{};
  const double s0 = 50.0;
  const Eigen::Vector2d n = c.to_cartesian(s0, 1.0) - c.position(s0);  // unit left normal
  // Left of the line -> steer right (negative), right of it -> steer left.
  CHECK(pp.step(c, c.position(s0) + 2.0 * n, c.heading(s0), 30.0, s0).delta < 0.0);
  CHECK(pp.step(c, c.position(s0) - 2.0 * n, c.heading(s0), 30.0, s0).delta > 0.0);
  // Facing 90 degrees away from the path: atan(2L/L_fw) ~ 0.41 rad is clamped to delta_max.
  const auto r = pp.step(c, c.position(s0), c.heading(s0) + 1.6, 10.0, s0);
  CHECK(std::abs(r.delta) == Approx(pp.settings().delta_max));
}

TEST_CASE("longitudinal law: throttle above target, deadband coast, brake below", "[control][longitudinal]") {
  const model::VehicleParams p = model::av24();
  control::LongitudinalSettings s;
  s.deadband = 0.05;
  s.feed_forward = false;  // the switching law alone (paper, ARS1)
  control::LongitudinalController c(p, s);
  using M = control::LongitudinalCommand::Mode;
  const double vt = 50.0;
  CHECK(c.step(vt, 0, 45.0, 5000, 4.0, 0.01).mode == M::Throttle);
  c.reset();
  // e_v = -2 > -kappa_db v_target = -2.5: inside the deadband, neither pedal.
  const auto coast = c.step(vt, 0, 52.0, 5000, 4.0, 0.01);
  CHECK(coast.mode == M::Coast);
  CHECK(coast.throttle == 0.0);
  CHECK(coast.brake == 0.0);
  // e_v = -3 < -2.5: brake, with a pressure that grows with the error and never exceeds the max.
  const auto b1 = c.step(vt, 0, 53.0, 5000, 4.0, 0.01);
  c.reset();
  const auto b2 = c.step(vt, 0, 80.0, 5000, 4.0, 0.01);
  CHECK(b1.mode == M::Brake);
  CHECK(b2.brake > b1.brake);
  CHECK(b2.brake <= p.brakes.pressure_max);
  CHECK(b1.throttle == 0.0);
  // The race-control cap wins over the raceline speed.
  c.set_speed_cap(30.0);
  c.reset();
  CHECK(c.step(vt, 0, 40.0, 5000, 4.0, 0.01).mode == M::Brake);
}

TEST_CASE("longitudinal law: above a cap where the profile brakes, the brake PID acts without the deadband",
          "[control][longitudinal]") {
  const model::VehicleParams p = model::av24();
  control::LongitudinalSettings st;  // brake_on_profile, feed-forward, deadband 2 %
  st.brake_above_cap = true;
  control::LongitudinalController c(p, st);
  using M = control::LongitudinalCommand::Mode;
  c.set_speed_cap(44.7);
  // 0.6 m/s above the cap: inside the 2 % deadband (0.89 m/s). The profile (46 m/s here,
  // decelerating at 8 m/s^2) hands over to its braking within 0.2 s: brake now, at the PID's
  // pressure for the error alone, kp 0.6 MPa per m/s (no feed-forward: the cap is not braking).
  const auto b = c.step(46.0, -8.0, 45.3, 8000, 4.0, 0.01);
  CHECK(b.mode == M::Brake);
  CHECK(b.throttle == 0.0);
  CHECK(b.brake == Approx(6.0e5 * 0.6 + 1.0e5 * 0.6 * 0.01).epsilon(1e-9));  // kp e + ki e dt
  // A profile that does not decelerate: the deadband holds (coast), as before.
  c.reset();
  CHECK(c.step(46.0, 0.0, 45.3, 8000, 4.0, 0.01).mode == M::Coast);
  // Below the cap: nothing to slow for, whatever the profile does further on.
  c.reset();
  CHECK(c.step(46.0, -8.0, 44.0, 8000, 4.0, 0.01).mode == M::Throttle);
  // Off (the default): the paper's deadband coasts there.
  control::LongitudinalController plain(p);
  plain.set_speed_cap(44.7);
  CHECK(plain.step(46.0, -8.0, 45.3, 8000, 4.0, 0.01).mode == M::Coast);
}

TEST_CASE("longitudinal law: cap_handover brakes along the profile once it falls below the cap within the lead",
          "[control][longitudinal]") {
  const model::VehicleParams p = model::av24();
  using M = control::LongitudinalCommand::Mode;
  // Under a cap of 44 m/s at 44 m/s, the profile at 45 m/s braking at 10 m/s^2: it crosses the
  // cap in (45 - 44) / 10 = 0.1 s.
  const double cap = 44.0, v = 44.0, v_prof = 45.0, a_prof = -10.0;
  const double q = 0.5 * p.rho_air * v * v;
  const double resist = q * p.cd_a + p.c_rr * (p.mass * kGravity + q * (p.cl_a_front + p.cl_a_rear));
  // One step of a fresh law under the cap with the given lead.
  const auto first_command = [&](double lead) {
    control::LongitudinalSettings st;
    st.cap_handover = lead;
    control::LongitudinalController c(p, st);
    c.set_speed_cap(cap);
    return c.step(v_prof, a_prof, v, 6000, 4.0, 0.01);
  };
  // A lead beyond the crossing: the profile's branch at the cap's speed (e = 0), so the brake
  // pressure is the profile's feed-forward alone, the force m a less drag and rolling
  // resistance through the brakes' torque per pascal.
  for (const double lead : {0.15, 0.5}) {
    const auto cmd = first_command(lead);
    CHECK(cmd.mode == M::Brake);
    CHECK(cmd.throttle == 0.0);
    CHECK(cmd.brake * p.brakes.torque_per_pa / p.wheel_radius == Approx(-(p.mass * a_prof + resist)).epsilon(1e-9));
  }
  // A lead short of the crossing, and none (the default): the cap binds, the car holds its speed.
  for (const double lead : {0.05, 0.0}) {
    const auto cmd = first_command(lead);
    CHECK(cmd.mode != M::Brake);
    CHECK(cmd.brake == 0.0);
  }
  // A profile that is not braking never hands over, whatever the lead.
  control::LongitudinalSettings st;
  st.cap_handover = 1.0;
  control::LongitudinalController c(p, st);
  c.set_speed_cap(cap);
  CHECK(c.step(v_prof, 0.5, v, 6000, 4.0, 0.01).brake == 0.0);
  // Out of range: refused.
  st.cap_handover = 1.5;
  CHECK_THROWS(control::LongitudinalController(p, st));
}

TEST_CASE("longitudinal law: with cap_handover a car under a cap joins a braking curve without running above it",
          "[control][longitudinal]") {
  // A point mass on the law, its commands 0.06 s late (the actuation delay and the brakes'
  // build-up seen in the sweep's seed 61) and its braking capped at the tyres' 11 m/s^2, held
  // at a 44 m/s cap until the profile's 10 m/s^2 braking curve toward a 30 m/s corner crosses
  // it. Physically the car cannot get ahead of the curve by more than the delay's worth,
  // 10 m/s^2 x 0.06 s = 0.6 m/s, and with a lead of at least the delay it stays on or under it.
  const model::VehicleParams p = model::av24();
  const double a_curve = 10.0, v_apex = 30.0, s_apex = 400.0, cap = 44.0, dt = 0.01, G = 4.0;
  const auto profile = [&](double s) {
    const double v = std::sqrt(v_apex * v_apex + 2.0 * a_curve * std::max(s_apex - s, 0.0));
    return std::pair{std::min(v, 60.0), v < 60.0 && s < s_apex ? -a_curve : 0.0};
  };
  const auto worst_overshoot = [&](double lead) {
    control::LongitudinalSettings st;
    st.cap_handover = lead;
    control::LongitudinalController c(p, st);
    c.set_speed_cap(cap);
    std::vector<control::LongitudinalCommand> sent(6);  // the delay line, oldest first
    double s = 0.0, v = cap, worst = -1e9;
    for (int k = 0; s < s_apex; ++k) {
      const auto [v_p, a_p] = profile(s);
      const double rpm = v / p.wheel_radius * G * 60.0 / (2.0 * kPi);
      sent.push_back(c.step(v_p, a_p, v, rpm, G, dt));
      const control::LongitudinalCommand u = sent.front();
      sent.erase(sent.begin());
      const double q = 0.5 * p.rho_air * v * v;
      const double resist = q * p.cd_a + p.c_rr * (p.mass * kGravity + q * (p.cl_a_front + p.cl_a_rear));
      const double drive = u.throttle * p.powertrain.torque_map(rpm) * G * p.powertrain.efficiency / p.wheel_radius;
      const double brake = std::min(u.brake * p.brakes.torque_per_pa / p.wheel_radius, 11.0 * p.mass);
      v += (drive - brake - resist) / p.mass * dt;
      s += v * dt;
      worst = std::max(worst, v - profile(s).first);
    }
    return worst;
  };
  const double without = worst_overshoot(0.0), with = worst_overshoot(0.1);
  CHECK(without > 0.3);                 // the late join: above the curve by about the delay's worth
  CHECK(without < 10.0 * 0.06 + 0.15);  // and no more than that (the bound, plus a control step)
  CHECK(with < 0.05);                   // on or under the curve
}

TEST_CASE("throttle integrator does not wind up while saturated", "[control][longitudinal]") {
  const model::VehicleParams p = model::av24();
  control::LongitudinalController c(p);
  // 20 s far below target: the output saturates at 1 and the integrator must stop growing.
  for (int i = 0; i < 2000; ++i) (void)c.step(60.0, 0.0, 10.0, 5000, 4.0, 0.01);
  // Once at the target the output must leave saturation at once, not after unwinding.
  const auto at = c.step(60.0, 0.0, 60.0, 5000, 4.0, 0.01);
  CHECK(at.throttle < 0.7);
}

TEST_CASE("gear selection upshifts on rpm with hysteresis and a shift interval", "[control][gears]") {
  const model::VehicleParams p = model::av24();
  control::GearSelector g(p);
  const double k = p.powertrain.final_drive * 60.0 / (2 * kPi);
  const auto omega_at = [&](int gear, double rpm) { return rpm / (p.powertrain.gear_ratios[gear - 1] * k); };
  CHECK(g.step(3, omega_at(3, 7100), 0.01) == 4);      // above 7000 rpm: up
  CHECK(g.step(4, omega_at(4, 7100), 0.01) == 4);      // within 0.4 s of the last shift: hold
  for (int i = 0; i < 50; ++i) (void)g.step(4, omega_at(4, 6000), 0.01);
  CHECK(g.step(4, omega_at(4, 6000), 0.01) == 4);      // between the thresholds: hold
  CHECK(g.step(4, omega_at(4, 4000), 0.01) == 3);      // below 4200 rpm: down
  // best_gear keeps the engine below the upshift point.
  for (double v : {20.0, 40.0, 60.0, 80.0}) {
    const double w = v / p.wheel_radius;
    const int bg = g.best_gear(w);
    CHECK(w * p.powertrain.gear_ratios[bg - 1] * k < 7000.0 + 1e-9 * (bg == 6));
  }
}

TEST_CASE("gear protection: no downshift at high slip angle, lateral acceleration or rear slip",
          "[control][gears]") {
  const model::VehicleParams p = model::av24();
  const double k = p.powertrain.final_drive * 60.0 / (2 * kPi);
  const double w = 4000.0 / (p.powertrain.gear_ratios[3] * k);  // 4000 rpm in 4th: a downshift is due
  const control::GearSettings gs;
  struct Case { control::GearGuardInput in; bool blocked; };
  for (const Case c : {Case{{0.0, 0.0, 0.0, 0.0}, false},
                       Case{{gs.max_slip_angle * 1.1, 0.0, 0.0, 0.0}, true},
                       Case{{0.0, -gs.max_slip_angle * 1.1, 0.0, 0.0}, true},
                       Case{{0.0, 0.0, -gs.max_lat_acc * 1.1, 0.0}, true},
                       Case{{0.0, 0.0, 0.0, gs.max_rear_slip * 1.1}, true},
                       Case{{0.9 * gs.max_slip_angle, 0.0, 0.9 * gs.max_lat_acc, 0.9 * gs.max_rear_slip}, false}}) {
    control::GearSelector g(p, gs);
    const int next = g.step(4, w, 0.01, c.in);
    CHECK(next == (c.blocked ? 4 : 3));
    CHECK(g.blocked_downshifts() == (c.blocked ? 1 : 0));
    // Same inputs without the guard: the unprotected law downshifts (the ARS2 behaviour).
    control::GearSelector u(p, gs);
    CHECK(u.step(4, w, 0.01) == 3);
  }
  // Once the car is calm again the pending downshift happens at once (no interval was used up).
  control::GearSelector g(p, gs);
  CHECK(g.step(4, w, 0.01, {0.1, 0.0, 0.0, 0.0}) == 4);
  CHECK(g.step(4, w, 0.01, {}) == 3);
  // Upshifts are never blocked.
  const double w_hi = 7100.0 / (p.powertrain.gear_ratios[3] * k);
  control::GearSelector h(p, gs);
  CHECK(h.step(4, w_hi, 0.01, {0.2, 0.2, 30.0, 0.3}) == 5);
}
