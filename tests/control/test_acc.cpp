#include "optim/eigen_malloc_guard.hpp"  // first in every file of test_control (see test_lmpc.cpp)

// ACC (paper, ARS2): the equation against hand-computed values, the closed-loop gap against the
// steady state the equation implies (gap -> d_0 at equal speeds), and the limits.
#include <catch2/catch.hpp>

#include <limits>

#include <cmath>

#include "ars/control/acc.hpp"

using namespace ars::control;

TEMPLATE_TEST_CASE("acc: the paper's equation by hand", "[acc]", double, float) {
  AccSettings s;  // K_d 0.25 1/s, d_0 30 m, tau 0.6 s
  using T = TestType;
  // Closing at 5 m/s: margin 0.6 * 5 = 3 m, v' = 40 + 0.25 (50 - 33) = 44.25 m/s.
  CHECK(acc_speed<T>(s, T(50), T(40), T(45)) == Approx(44.25).epsilon(1e-6));
  // Opening (ego slower): no margin, v' = 40 + 0.25 (20 - 30) = 37.5 m/s.
  CHECK(acc_speed<T>(s, T(20), T(40), T(35)) == Approx(37.5).epsilon(1e-6));
  // At d_0 and equal speeds the ego is asked for the leader's speed exactly.
  CHECK(acc_speed<T>(s, T(30), T(40), T(40)) == Approx(40.0).epsilon(1e-6));
}

TEST_CASE("acc: in closed loop the gap settles at d_0 behind a constant-speed leader", "[acc]") {
  // Point masses: the leader at 40 m/s; the ego's speed follows v_des through a 0.3 s lag (the
  // longitudinal PID's closed loop, roughly). With e = gap - d_0 the loop is
  // e'' + (1 + K_d tau_des [closing only]) e'/tau_v + K_d/tau_v e = 0: damping ratio 1.8-2.1, no
  // overshoot, slowest pole about -0.27 1/s (3.7 s), so after 60 s e is ~1e-7 of its start;
  // 0.01 m and 0.01 m/s leave room for the 10 ms Euler steps and the rate limiter.
  AccSettings s;
  Acc acc(s);
  const double dt = 0.01, tau_v = 0.3, v_l = 40.0;
  double gap = 120.0, v_e = 55.0, min_gap = gap;
  acc.reset(v_e);
  for (int k = 0; k < 6000; ++k) {
    const AccResult r = acc.step(gap, v_l, v_e, 80.0, true, dt);
    REQUIRE(r.status == AccStatus::Ok);
    v_e += dt * (r.v_des - v_e) / tau_v;
    gap += dt * (v_l - v_e);
    min_gap = std::min(min_gap, gap);
  }
  CHECK(gap == Approx(s.d0).margin(0.01));
  CHECK(v_e == Approx(v_l).margin(0.01));
  CHECK(min_gap >= s.d0 - 1.0);  // the closing margin keeps the approach from undershooting
}

TEST_CASE("acc: a braking limit from the tyres slows v_des no faster than it", "[acc]") {
  AccSettings s;  // decel_max 12 m/s^2
  Acc acc(s);
  acc.reset(40.0);
  // A stopped car 5 m ahead asks for 0: with 3 m/s^2 left, v_des falls 0.3 m/s per 0.1 s step.
  AccResult r = acc.step(5.0, 0.0, 40.0, 50.0, true, 0.1, 3.0);
  CHECK(r.rate_limited);
  CHECK(r.v_des == Approx(40.0 - 0.3).margin(1e-12));
  r = acc.step(5.0, 0.0, 40.0, 50.0, true, 0.1, 3.0);
  CHECK(r.v_des == Approx(40.0 - 0.6).margin(1e-12));
  // A limit above decel_max changes nothing: decel_max stays the bound.
  r = acc.step(5.0, 0.0, 40.0, 50.0, true, 0.1, 100.0);
  CHECK(r.v_des == Approx(40.0 - 0.6 - 1.2).margin(1e-12));
  // Zero: v_des holds; negative or non-finite: bad input, v_des held.
  const double held = acc.step(5.0, 0.0, 40.0, 50.0, true, 0.1, 0.0).v_des;
  CHECK(held == Approx(40.0 - 1.8).margin(1e-12));
  for (double bad : {-1.0, std::nan(""), std::numeric_limits<double>::infinity()}) {
    const AccResult b = acc.step(5.0, 0.0, 40.0, 50.0, true, 0.1, bad);
    CHECK(b.status == AccStatus::BadInput);
    CHECK(b.v_des == held);
  }
}

TEST_CASE("acc: limits to [0, v_line], rate limits, no leader, bad input", "[acc]") {
  AccSettings s;
  Acc acc(s);
  acc.reset(30.0);
  // A leader 200 m ahead asks for far more than the line allows: capped at v_line, reached at
  // accel_max.
  AccResult r = acc.step(200.0, 40.0, 30.0, 35.0, true, 0.1);
  CHECK(r.v_prelim > 35.0);
  CHECK(r.rate_limited);
  CHECK(r.v_des == Approx(30.0 + s.accel_max * 0.1));
  for (int k = 0; k < 100; ++k) r = acc.step(200.0, 40.0, 30.0, 35.0, true, 0.1);
  CHECK(r.v_des == 35.0);
  // A stopped leader 5 m ahead: v' < 0, v_des falls at decel_max to 0, never below.
  double prev = r.v_des;
  for (int k = 0; k < 50; ++k) {
    r = acc.step(5.0, 0.0, 20.0, 35.0, true, 0.1);
    CHECK(r.v_des >= 0.0);
    CHECK(prev - r.v_des <= s.decel_max * 0.1 + 1e-12);
    prev = r.v_des;
  }
  CHECK(r.v_des == 0.0);
  // No leader: the line's speed, rate limited.
  r = acc.step(0.0, 0.0, 0.0, 10.0, false, 0.1);
  CHECK(r.status == AccStatus::NoLeader);
  CHECK(r.v_des == Approx(s.accel_max * 0.1));
  // Non-finite input holds the last output.
  const double held = r.v_des;
  r = acc.step(std::nan(""), 10.0, 10.0, 10.0, true, 0.1);
  CHECK(r.status == AccStatus::BadInput);
  CHECK(r.v_des == held);
  CHECK(acc.step(10.0, 10.0, 10.0, 10.0, true, 0.0).status == AccStatus::BadInput);
  AccSettings bad;
  bad.k_d = 0.0;
  bad.d0 = -1.0;
  CHECK_THROWS_WITH(Acc(bad), Catch::Contains("k_d") && Catch::Contains("d0"));
}

TEMPLATE_TEST_CASE("acc: the safe following speed by hand", "[acc][safe_gap]", double, float) {
  using T = TestType;
  SafeGapSettings s;  // 8 m/s^2 both, 0.1 s, 2 m
  // room = 30 - 2 + 20^2 / 16 = 53 m; v = 8 (sqrt(0.01 + 106 / 8) - 0.1) = 28.3228 m/s.
  CHECK(safe_following_speed<T>(s, T(30), T(20)) == Approx(8.0 * (std::sqrt(0.01 + 106.0 / 8.0) - 0.1)).epsilon(1e-6));
  // No reaction time: the stopping distances alone, v^2 = v_lead^2 + 2 a (gap - min_gap).
  s.reaction = 0.0;
  CHECK(safe_following_speed<T>(s, T(12), T(30)) == Approx(std::sqrt(900.0 + 160.0)).epsilon(1e-6));
  // Closer than min_gap behind a stopped car: stand still.
  CHECK(safe_following_speed<T>(s, T(1), T(0)) == T(0));
}

TEST_CASE("acc: from the safe following speed the ego stops min_gap short of a braking car", "[acc][safe_gap]") {
  // Point masses, 1 ms steps: the car ahead brakes at b in [0, lead_decel] from t = 0, the ego
  // keeps its speed for the reaction time and then brakes at decel. From the safe speed the
  // closest approach must be min_gap (the bound is reached when b = lead_decel), within the
  // trapezoidal stepping's error at the speeds' kinks (of order a dt^2, well under the 0.04 m
  // allowed); from 1 m/s more it must fall short of it by over 0.1 m.
  SafeGapSettings s;
  s.lead_decel = 10.0;
  const auto closest = [&](double gap, double v_e, double v_l, double b) {
    double g = gap, lo = gap;
    for (int k = 0; k < 200000 && (v_e > 0.0 || v_l > 0.0); ++k) {
      const double a_e = double(k) * 1e-3 >= s.reaction - 1e-9 ? s.decel : 0.0;
      const double ve1 = std::max(0.0, v_e - a_e * 1e-3), vl1 = std::max(0.0, v_l - b * 1e-3);
      g += 0.5 * ((vl1 + v_l) - (ve1 + v_e)) * 1e-3;
      v_e = ve1;
      v_l = vl1;
      lo = std::min(lo, g);
    }
    return lo;
  };
  for (const double gap : {3.0, 15.0, 60.0})
    for (const double v_l : {0.0, 20.0, 60.0}) {
      const double v = safe_following_speed(s, gap, v_l);
      for (const double b : {0.0, 4.0, 8.0, 10.0}) CHECK(closest(gap, v, v_l, b) >= s.min_gap - 0.04);
      CHECK(closest(gap, v, v_l, 10.0) == Approx(s.min_gap).margin(0.04));
      CHECK(closest(gap, v + 1.0, v_l, 10.0) < s.min_gap - 0.1);
    }
  SafeGapSettings bad;
  bad.lead_decel = 4.0;  // below decel: the end state would not be the closest one
  CHECK_THROWS_WITH(bad.validate(), Catch::Contains("lead_decel"));
}
