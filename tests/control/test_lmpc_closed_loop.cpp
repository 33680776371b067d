// The lateral LMPC in closed loop on LVMS: the race driver through the simulator from a rolling
// start at 200 km/h, scored on the truth against issue 6's bounds (|CTE| <= 0.4 m, heading error
// <= 1 deg, no CTE step over 0.3 m across an injected failure and its hand-back).
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>

#include "ars/control/lmpc.hpp"
#include "ars/model/dynamic_single_track.hpp"
#include "ars/sim/race_driver.hpp"
#include "ars/sim/simulator.hpp"
#include "ars/track/embedded.hpp"

using namespace ars;

namespace {
struct LoopStats {
  double max_abs_d = 0.0, max_abs_he = 0.0, max_step = 0.0;
  long switches = 0;
  sim::RunStatus status = sim::RunStatus::Running;
};

// Closed loop on LVMS from a rolling start at 200 km/h for t_end seconds; optionally an injected
// failure of the primary in [fail_from, fail_to). Errors counted after a 2 s settling time.
// mppi_rollouts > 0: the dynamic MPPI drives with that many rollouts, the LMPC as its backup.
LoopStats lvms_loop(double t_end, double fail_from = 1e9, double fail_to = -1e9, int mppi_rollouts = 0) {
  const track::Track tr = track::lvms();
  const model::DynamicSingleTrack model(model::av24());
  sim::SimSettings ss;
  ss.t_max = t_end;
  ss.laps = 0;
  sim::Simulator simr(tr, model, ss);
  planning::SpeedProfileSettings ps;
  ps.mu = 0.6;
  ps.v_max = 260.0 / 3.6;
  const planning::SpeedProfile prof = sim::centreline_speed_profile(tr, model.params(), ps);
  simr.set_ego(model.rolling_state(tr.position(0).x(), tr.position(0).y(), tr.heading(0), 200.0 / 3.6), 5);
  sim::RaceDriverSettings ds;
  ds.lmpc = true;
  ds.measure_solve_time = false;  // deterministic: no wall-clock deadline misses in a test
  ds.longitudinal.v_max = 260.0 / 3.6;
  ds.lmpc_settings.delay = ss.actuation_latency + model.params().steering.dead_time;
  if (mppi_rollouts > 0) {
    ds.mppi = true;
    ds.mppi_settings.mppi.rollouts = mppi_rollouts;
  }
  sim::RaceDriver<track::Track> drv(tr, prof, model.params(), ds);
  const control::ControlManager& manager = ds.mppi ? *drv.mppi_manager() : drv.manager();
  drv.inject_primary_failure(fail_from, fail_to);
  LoopStats st;
  double d_switch = 0.0, t_switch = -1e9;
  auto mode_prev = control::ControlMode::Primary;
  st.status = simr.run([&](const sim::EgoObservation& ob) {
    const sim::Command c = drv(ob);
    if (ob.t > 2.0) {
      st.max_abs_d = std::max(st.max_abs_d, std::abs(ob.frenet.d));
      st.max_abs_he = std::max(st.max_abs_he, std::abs(ob.frenet.heading_error));
    }
    const auto mode = manager.mode();
    if ((mode == control::ControlMode::Backup) != (mode_prev == control::ControlMode::Backup)) {
      d_switch = ob.frenet.d;
      t_switch = ob.t;
    }
    if (ob.t - t_switch < 2.0) st.max_step = std::max(st.max_step, std::abs(ob.frenet.d - d_switch));
    mode_prev = mode;
    return c;
  });
  st.switches = manager.switches();
  return st;
}
}  // namespace

TEST_CASE("closed loop: LMPC on LVMS's banking holds the line (issue 6)", "[control][lmpc][closed_loop]") {
  // 20 s from the start line cover the front stretch and turns 1-2 on 20 deg banking.
  const LoopStats st = lvms_loop(20.0);
  CHECK(st.status == sim::RunStatus::TimeLimit);
  CHECK(st.max_abs_d <= 0.4);                 // issue 6: |CTE| <= 0.4 m
  CHECK(st.max_abs_he <= 1.0 * kPi / 180.0);  // issue 6: |heading error| <= 1 deg
  CHECK(st.switches == 0);
}

TEST_CASE("closed loop: an injected LMPC failure hands over to pure pursuit without a CTE step",
          "[control][manager][closed_loop]") {
  // Failure from 8 s to 10 s (in turn 1): to the backup, then back after 1 s healthy + blend.
  const LoopStats st = lvms_loop(16.0, 8.0, 10.0);
  CHECK(st.status == sim::RunStatus::TimeLimit);
  CHECK(st.switches == 2);         // to the backup and back
  CHECK(st.max_step <= 0.3);       // issue 6: no CTE step over 0.3 m (2 s after each switch)
}

// The dynamic MPPI (issue 14) in the same loop, with 512 rollouts instead of the tracker's 1024
// to keep the sanitizer build's run short (256 leave LVMS at 200 km/h; the 1024-rollout figures
// are ars-sim's mppi_* runs). One run covers both checks: the line held on the banking, and an
// injected failure from 3 s to 4 s handed to the LMPC and back (1 s healthy + 0.5 s blend) with
// no CTE step.
TEST_CASE("closed loop: the dynamic MPPI holds LVMS's line and hands over to the LMPC without a CTE step (issue 14)",
          "[control][mppi][manager][closed_loop]") {
  const LoopStats st = lvms_loop(7.0, 3.0, 4.0, 512);
  CHECK(st.status == sim::RunStatus::TimeLimit);
  CHECK(st.max_abs_d <= 0.5);  // issue 14: CTE within +-0.5 m on LVMS
  CHECK(st.switches == 2);     // to the backup and back, and no other
  CHECK(st.max_step <= 0.3);   // issue 14: a CTE step <= 0.3 m at the handover
}
