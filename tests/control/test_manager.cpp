// Control manager: fault detection per reason, handover blends without steps, recovery after the
// healthy time, and the event log. Driven by scripted primary reports, so every switch time is
// known in advance.
#include "optim/eigen_malloc_guard.hpp"  // first in every file of test_control (see test_lmpc.cpp)

#include <catch2/catch.hpp>

#include <cmath>
#include <limits>

#include "ars/control/control_manager.hpp"

using namespace ars::control;

namespace {
constexpr double kDt = 0.01;
PrimaryReport ok(double d) { return {d, true, false, 0.001}; }
}  // namespace

TEST_CASE("manager: each fault kind switches to the backup with its reason", "[control][manager]") {
  struct Case {
    PrimaryReport bad;
    SwitchReason why;
  };
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (const Case c : {Case{{0.0, false, true, 0.001}, SwitchReason::Infeasible},
                       Case{{0.0, false, false, 0.001}, SwitchReason::SolverFailure},
                       Case{{nan, true, false, 0.001}, SwitchReason::NotFinite},
                       Case{{0.0, true, false, 0.02}, SwitchReason::DeadlineMiss},  // budget 10 ms
                       Case{{0.2, true, false, 0.001}, SwitchReason::SteeringJump}}) {
    ControlManager m;
    for (int i = 0; i < 10; ++i) CHECK(m.step(i * kDt, ok(0.0), 0.01).delta == 0.0);
    const ManagerOutput o = m.step(0.1, c.bad, 0.01);
    CHECK(o.mode == ControlMode::Backup);
    CHECK(std::isfinite(o.delta));
    CHECK(m.switches() == 1);
    CHECK(m.count(c.why) == 1);
    REQUIRE(m.events().size() == 1);
    CHECK(m.events()[0].reason == c.why);
    CHECK(m.events()[0].t == 0.1);
    CHECK(m.events()[0].from == ControlMode::Primary);
    CHECK(m.events()[0].to == ControlMode::Backup);
  }
}

TEST_CASE("manager: handover and return are continuous and timed by the settings", "[control][manager]") {
  ControlManagerSettings s;
  s.healthy_time = 0.5;
  s.blend_time = 0.2;
  s.takeover_blend = 0.05;
  ControlManager m(s);
  const double primary = 0.05, backup = 0.03;
  double last = 0.0, max_step = 0.0;
  int first_primary_after = -1;
  for (int i = 0; i < 200; ++i) {
    const double t = i * kDt;
    // Primary fails in [0.3, 0.6) s.
    const PrimaryReport r = (t >= 0.3 - 1e-9 && t < 0.6 - 1e-9) ? PrimaryReport{0.0, false, true, 0.0} : ok(primary);
    const ManagerOutput o = m.step(t, r, backup);
    if (i > 0) max_step = std::max(max_step, std::abs(o.delta - last));
    last = o.delta;
    if (t > 0.6 && o.mode == ControlMode::Primary && first_primary_after < 0) first_primary_after = i;
    if (t >= 0.36 && t < 0.6) CHECK(o.delta == Approx(backup));  // fully on the backup after the takeover blend
  }
  // Steps: the takeover blends 0.02 rad over 5 cycles, the return over 20: <= 0.004 rad/cycle.
  CHECK(max_step <= 0.02 / 5 + 1e-12);
  // Last fault at 0.59 s; switch back at 0.59 + 0.5 = 1.09 s; primary alone after the 0.2 s
  // blend, at 1.29 s (one cycle later if the blend weight rounds just below 1).
  CHECK(first_primary_after >= 129);
  CHECK(first_primary_after <= 130);
  CHECK(m.switches() == 2);
  CHECK(m.count(SwitchReason::Infeasible) == 1);
  CHECK(m.count(SwitchReason::Recovered) == 1);
  CHECK(m.events()[1].t == Approx(1.09));
}

TEST_CASE("manager: a fault while returning goes back to the backup; NaN backup holds", "[control][manager]") {
  ControlManagerSettings s;
  s.healthy_time = 0.1;
  s.blend_time = 0.5;
  ControlManager m(s);
  (void)m.step(0.0, ok(0.0), 0.0);
  (void)m.step(0.01, {0.0, false, false, 0.0}, 0.0);  // fail
  int i = 2;
  for (; m.mode() != ControlMode::Returning && i < 100; ++i) (void)m.step(i * kDt, ok(0.0), 0.0);
  REQUIRE(m.mode() == ControlMode::Returning);
  (void)m.step(i * kDt, {0.0, true, false, 1.0}, 0.0);  // deadline miss during the blend
  CHECK(m.mode() == ControlMode::Backup);
  CHECK(m.count(SwitchReason::DeadlineMiss) == 1);
  CHECK(m.switches() == 3);
  const ManagerOutput o = m.step((i + 1) * kDt, {0.0, false, false, 0.0}, std::numeric_limits<double>::quiet_NaN());
  CHECK(std::isfinite(o.delta));
  CHECK(m.backup_not_finite() == 1);
  CHECK_THROWS_AS(ControlManager([] { ControlManagerSettings b; b.deadline = 0; return b; }()), ars::InputError);
}
