// Control module of the scenario tool: the race driver chosen by scenario.controller, and the
// control experiments (issue: control).
#include <algorithm>
#include <cmath>

#include "ars/control/abs.hpp"
#include "ars/core/error.hpp"
#include "ars/model/integrators.hpp"
#include "ars/sim/race_driver.hpp"
#include "ars/track/embedded.hpp"
#include "scenario_runner.hpp"

namespace ars::apps {

namespace {

sim::RaceDriverSettings driver_settings(const RaceContext& ctx) {
  const sim::Scenario& sc = ctx.scenario;
  sim::RaceDriverSettings ds;
  ds.control_dt = 1.0 / sc.control_rate_hz;
  ds.longitudinal.v_max = sc.vmax_kph / 3.6;
  ds.lmpc = sc.controller == "lmpc";
  ds.lmpc_settings.delay = sc.actuation_latency + ctx.model.params().steering.dead_time;
  // Optional tuning knobs (scenario params, SI units); other modules' knobs are left alone.
  const auto knob = [&](const char* key, double& field) {
    if (const auto it = sc.params.find(key); it != sc.params.end()) field = it->second;
  };
  knob("pp_lookahead_min", ds.pure_pursuit.lookahead_min);
  knob("pp_lookahead_gain", ds.pure_pursuit.lookahead_gain);
  knob("lmpc_q_ey", ds.lmpc_settings.q_ey);
  knob("lmpc_q_epsi", ds.lmpc_settings.q_epsi);
  knob("lmpc_r_du", ds.lmpc_settings.r_du);
  knob("slip_feedforward_preview", ds.slip_feedforward_preview);
  // Simulated time is not wall time: a solve that the shared CI machine preempts would count as
  // a deadline miss and make runs irreproducible. The deadline check is exercised with injected
  // solve times (tests/control/test_manager.cpp); params.lmpc_wall_deadline = 1 turns it on.
  double wall = 0.0;
  knob("lmpc_wall_deadline", wall);
  ds.measure_solve_time = wall != 0.0;
  return ds;
}

}  // namespace

DriverBundle make_race_driver(RaceContext& ctx) {
  const sim::Scenario& sc = ctx.scenario;
  if (sc.controller != "pp" && sc.controller != "lmpc")
    throw InputError("scenario '" + sc.name + "': unknown controller '" + sc.controller + "' (known: pp, lmpc)");
  const sim::RaceDriverSettings ds = driver_settings(ctx);
  auto driver = std::make_shared<sim::RaceDriver<track::Track>>(ctx.track, ctx.profile, ctx.model.params(), ds);
  return {[driver](const sim::EgoObservation& o) { return (*driver)(o); },
          [driver](Summary& s) {
            s.set_int("controller_switches", driver->manager().switches());
            if (driver->lmpc() != nullptr) s.set_int("lmpc_failures", driver->lmpc_failures());
          }};
}

namespace {

sim::Scenario race(std::string name, std::string description, std::string track, std::string controller,
                   int laps, double vmax_kph) {
  sim::Scenario s = make_scenario(std::move(name), std::move(description), std::move(track), laps, vmax_kph);
  s.controller = std::move(controller);
  return s;
}

}  // namespace

double param(const sim::Scenario& sc, const char* key, double fallback) {
  const auto it = sc.params.find(key);
  return it == sc.params.end() ? fallback : it->second;
}

// Injected LMPC failure (kind "failover"): the LMPC reports an infeasible QP in
// [fail_from, fail_to) s; the manager must hand over to pure pursuit and back. max_cte_step_m is
// the largest |d(t) - d(t_switch)| within 2 s after any switch.
RunResult run_failover(const sim::Scenario& sc) {
  auto ctx = prepare_race(sc);
  sim::RaceDriverSettings ds = driver_settings(*ctx);
  ds.lmpc = true;
  ds.measure_solve_time = false;  // the failure is the injected one, not the machine's load
  sim::RaceDriver<track::Track> driver(ctx->track, ctx->profile, ctx->model.params(), ds);
  driver.inject_primary_failure(param(sc, "fail_from", 12.0), param(sc, "fail_to", 14.0));
  double d_switch = 0.0, t_switch = -1e9, max_step = 0.0;
  long seen = 0;
  const sim::RunStatus st = ctx->sim->run([&](const sim::EgoObservation& o) {
    const sim::Command c = driver(o);
    if (driver.manager().switches() != seen) {
      seen = driver.manager().switches();
      d_switch = o.frenet.d;
      t_switch = o.t;
    }
    if (o.t - t_switch <= 2.0) max_step = std::max(max_step, std::abs(o.frenet.d - d_switch));
    return c;
  });
  RunResult r = summarize(*ctx, st);
  r.summary.set_int("controller_switches", driver.manager().switches());
  r.summary.set("max_cte_step_m", max_step);
  r.summary.set_int("lmpc_failures", driver.lmpc_failures());
  return r;
}

// Straight-line ABS stop (kind "abs"): a 3 km straight, rolling at start_speed_kph, full brake
// request from the first control tick, ABS on the pressure; the run ends at stop_speed_kph.
RunResult run_abs(const sim::Scenario& sc) {
  using namespace track;
  const std::vector<Piece> pieces{straight(3000.0, RoadSection{8.0, 0.0}), arc(500.0, kPi, RoadSection{8.0, 0.0}),
                                  straight(3000.0, RoadSection{8.0, 0.0}, true),
                                  arc(500.0, kPi, RoadSection{8.0, 0.0})};
  const model::DynamicSingleTrack dst(load_vehicle(sc.vehicle));
  const model::VehicleParams& p = dst.params();
  RaceContext ctx{sc, Track(build_loop(pieces), "straight"), dst, {}, nullptr};
  sim::SimSettings ss = sim_settings(sc);
  ss.laps = 0;
  ctx.sim = std::make_unique<sim::Simulator>(ctx.track, ctx.model, ss);
  planning::SpeedProfileSettings ps;
  ps.v_max = sc.vmax_kph / 3.6;
  ctx.profile = sim::centreline_speed_profile(ctx.track, p, ps);
  const double v0 = sc.start_speed_kph / 3.6, v_stop = param(sc, "stop_speed_kph", 50.0) / 3.6;
  const Eigen::Vector2d p0 = ctx.track.position(200.0);
  ctx.sim->set_ego(ctx.model.rolling_state(p0.x(), p0.y(), ctx.track.heading(200.0), v0), 6);
  control::AbsSettings as;
  as.feed_forward = param(sc, "abs_feed_forward", 1.0) != 0.0;
  control::AbsController abs(p, as);
  const control::PurePursuit pp(control::PurePursuitSettings{p.wheelbase(), 8.0, 0.55, 80.0, 0.0, p.steering.delta_max});
  double s_start = 0.0, s_end = -1.0, max_slip = 0.0, se2 = 0.0;
  long n_err = 0;
  bool started = false;
  const sim::RunStatus st = ctx.sim->run([&](const sim::EgoObservation& o) {
    using model::DynState;
    const double vx = o.x[DynState::vx];
    if (!started) {
      s_start = o.frenet.s;
      started = true;
    }
    const double psi = o.x[DynState::psi];
    const Eigen::Vector2d pr =
        Eigen::Vector2d(o.x[DynState::X], o.x[DynState::Y]) - p.lr * Eigen::Vector2d(std::cos(psi), std::sin(psi));
    sim::Command c;
    c.gear = o.gear;
    c.delta = pp.step(ctx.track, pr, psi, vx, o.frenet.s - p.lr).delta;
    if (s_end < 0 && vx <= v_stop) s_end = o.frenet.s;
    if (s_end >= 0) return c;  // stopped braking: coast to the time limit
    control::AbsInput in{vx, o.x[DynState::omega_f], o.x[DynState::omega_r], p.brakes.pressure_max, o.out.ax};
    const control::AbsOutput a = abs.step(in, 1.0 / sc.control_rate_hz);
    c.brake = a.brake;
    const double lam = std::max(a.lambda_f, a.lambda_r);
    max_slip = std::max(max_slip, lam);
    // Tracking error once the ABS regulates (the first 0.1 s is the pressure rise).
    if (o.t > 0.1) {
      se2 += (lam - abs.settings().lambda_target) * (lam - abs.settings().lambda_target);
      ++n_err;
    }
    return c;
  });
  RunResult r = summarize(ctx, st);
  // Friction-limited ideals from v0 to v_stop, integrated over speed: every axle at its
  // longitudinal peak (mu = D0/Fz0) on its load including downforce, plus drag and rolling
  // resistance; and the same with the fixed brake bias, where the axle that locks first sets
  // the pressure (the limit of any single-line ABS on this car).
  const auto ideal = [&](bool bias_limited) {
    const control::AbsController ref(p);
    double dist = 0.0, ax = -15.0;
    const double dv = 0.01;
    for (double v = v0; v > v_stop; v -= dv) {
      const double q = 0.5 * p.rho_air * v * v;
      const double L = p.wheelbase();
      double Fx = 0.0;
      for (int it = 0; it < 4; ++it) {  // load transfer depends on the deceleration
        const double tr = p.mass * (-ax) * p.h_cog / L;
        const double Fzf = p.mass * kGravity * p.lr / L + q * p.cl_a_front + tr;
        const double Fzr = p.mass * kGravity * p.lf / L + q * p.cl_a_rear - tr;
        const double muf = p.tyre_lon_front.D0 / p.tyre_lon_front.Fz0, mur = p.tyre_lon_rear.D0 / p.tyre_lon_rear.Fz0;
        if (bias_limited) {
          const double P = ref.peak_pressure(v, ax);
          const double T = P * p.brakes.torque_per_pa;
          Fx = std::min(T * p.brakes.bias_front / p.wheel_radius, muf * Fzf) +
               std::min(T * (1 - p.brakes.bias_front) / p.wheel_radius, mur * Fzr);
        } else {
          Fx = muf * Fzf + mur * Fzr;
        }
        ax = -(Fx + 0.5 * p.rho_air * p.cd_a * v * v + p.c_rr * (Fzf + Fzr)) / p.mass;
      }
      dist += v * dv / -ax;
    }
    return dist;
  };
  const double d_stop = s_end >= 0 ? ctx.track.wrap_ds(s_end - s_start) : std::numeric_limits<double>::infinity();
  const double ideal_all = ideal(false), ideal_bias = ideal(true);
  Summary& s = r.summary;
  if (s_end >= 0 && st == sim::RunStatus::TimeLimit) s.status = "completed";  // the stop is the end
  s.set("stop_distance_m", d_stop);
  s.set("ideal_stop_distance_m", ideal_all);
  s.set("ideal_stop_distance_bias_limited_m", ideal_bias);
  s.set("stop_distance_ratio", d_stop / ideal_all);
  s.set("stop_distance_ratio_bias_limited", d_stop / ideal_bias);
  s.set("max_slip_ratio", max_slip);
  s.set("slip_rms_err", n_err > 0 ? std::sqrt(se2 / static_cast<double>(n_err)) : 0.0);
  s.set_int("abs_releases", abs.releases());
  return r;
}

// The paper's LVRC spin (kind "lvrc_spin"): braking from the main straight into the road
// course's first corner. params.ars_protections = 0 mimics ARS2's logic: an ABS tuned to a low
// slip target without feed-forward (it under-delivers the deceleration), RPM-only downshifts,
// and an LMPC on Rajamani's linear tyres (it keeps winding on steering as the front saturates).
// 1 is ars: the tuned ABS, the downshift protections and the grip-aware linearisation. The
// status is "completed" when the run shows the outcome its mode is expected to have (ARS2: a
// spin or leaving the track; ars: neither), so a regression in either direction fails.
RunResult run_lvrc(const sim::Scenario& sc) {
  auto ctx = prepare_race(sc);
  const bool ars = param(sc, "ars_protections", 1.0) != 0.0;
  sim::RaceDriverSettings ds = driver_settings(*ctx);
  ds.lmpc = true;
  ds.abs = true;
  // Each protection can be toggled alone (params abs_tuned, gear_protection, grip_aware_lmpc;
  // default: the mode's) to see which one the outcome hangs on.
  const bool abs_tuned = param(sc, "abs_tuned", ars ? 1.0 : 0.0) != 0.0;
  ds.gear_protection = param(sc, "gear_protection", ars ? 1.0 : 0.0) != 0.0;
  ds.lmpc_settings.tyre_linearisation = param(sc, "grip_aware_lmpc", ars ? 1.0 : 0.0) != 0.0;
  if (!abs_tuned) {
    ds.abs_settings.lambda_target = 0.03;
    ds.abs_settings.feed_forward = false;
    ds.abs_settings.kp_per_speed = 2.0e4;
  }
  sim::RaceDriver<track::Track> driver(ctx->track, ctx->profile, ctx->model.params(), ds);
  bool spun = false;
  double max_beta = 0.0, max_slip = 0.0;
  int downshifts = 0, gear_prev = -1;
  const sim::RunStatus st = ctx->sim->run([&](const sim::EgoObservation& o) {
    using model::DynState;
    const double beta = std::atan2(o.x[DynState::vy], std::max(std::abs(o.x[DynState::vx]), 1.0));
    max_beta = std::max(max_beta, std::abs(beta));
    // A spin: side slip past 15 deg or the car turned 30 deg off the road direction.
    if (std::abs(beta) > 0.26 || std::abs(o.frenet.heading_error) > 0.52) spun = true;
    max_slip = std::max({max_slip, o.out.slip_ratio_f(), o.out.slip_ratio_r()});
    const sim::Command c = driver(o);
    if (gear_prev > 0 && c.gear < gear_prev) ++downshifts;
    gear_prev = c.gear;
    return c;
  });
  RunResult r = summarize(*ctx, st);
  Summary& s = r.summary;
  const bool left = st == sim::RunStatus::LeftTrack || ctx->sim->events().track_limit_violations > 0;
  const bool expected = ars ? (!spun && !left) : (spun || left);
  const bool ran = st == sim::RunStatus::TimeLimit || st == sim::RunStatus::Completed || st == sim::RunStatus::LeftTrack;
  s.status = expected && ran ? "completed" : (expected ? s.status : "unexpected_outcome");
  s.set("spun", spun);
  s.set("left_track", left);
  s.set("ars_protections", ars);
  s.set("max_side_slip_deg", max_beta * 180.0 / kPi);
  s.set("max_slip_ratio", max_slip);
  s.set_int("downshifts", downshifts);
  s.set_int("controller_switches", driver.manager().switches());
  return r;
}

std::vector<ScenarioModule> control_modules() {
  ScenarioModule races;
  races.kind = "race";
  races.scenarios.push_back(race("pp_ims_205",
                                 "ARS1: pure pursuit on IMS at up to 205 km/h, one lap, look-ahead 8 m + 0.25 s v "
                                 "(issue 6: |CTE| <= 1 m)",
                                 "ims", "pp", 1, 205.0));
  races.scenarios.back().params = {{"pp_lookahead_min", 8.0}, {"pp_lookahead_gain", 0.25}};
  races.scenarios.push_back(race("lmpc_lvms_260",
                                 "ARS2: LMPC (PP backup) on LVMS's 20 deg banking at up to 260 km/h, one lap "
                                 "(issue 6: |CTE| <= 0.4 m, |heading error| <= 1 deg)",
                                 "lvms", "lmpc", 1, 260.0));
  races.scenarios.push_back(race("lmpc_road", "ARS2: LMPC (PP backup) on the road course at race pace, one lap "
                                              "(issue 6: |CTE| <= 0.5 m)",
                                 "road", "lmpc", 1, 200.0));
  {
    sim::Scenario f = race("mpc_failover",
                           "LMPC on LVMS with an injected solver failure from 12 to 14 s: the manager hands over to "
                           "pure pursuit and back (issue 6: no CTE step over 0.3 m)",
                           "lvms", "lmpc", 1, 240.0);
    f.kind = "failover";
    races.scenarios.push_back(f);
  }
  ScenarioModule failover{"failover", {races.scenarios.back()}, run_failover};
  races.scenarios.pop_back();
  sim::Scenario a;
  a.name = "abs_straight";
  a.description = "ABS: straight-line stop from 250 to 50 km/h with a full brake request (issue 6: within 5% of "
                  "the friction-limited stop, lambda < 0.3, slip RMS error <= 0.03)";
  a.kind = "abs";
  a.track = "straight";
  a.laps = 0;
  a.start_speed_kph = 250.0;
  a.vmax_kph = 300.0;
  a.t_max = 8.0;
  ScenarioModule abs_mod{"abs", {a}, run_abs};
  ScenarioModule lvrc{"lvrc_spin", {}, run_lvrc};
  for (const bool ars : {false, true}) {
    sim::Scenario l = race(ars ? "lvrc_spin_ars" : "lvrc_spin_ars2",
                           ars ? "The paper's LVRC spin with ars's protections (tuned ABS, no downshift at high slip, "
                                 "grip-aware LMPC): completed when the car neither spins nor leaves the track"
                               : "The paper's LVRC spin with ARS2's logic (under-delivering ABS, RPM-only downshift, "
                                 "linear-tyre LMPC): completed when it reproduces the spin or leaves the track",
                           "road", "lmpc", 0, 210.0);
    l.kind = "lvrc_spin";
    l.t_max = 30.0;
    l.start_speed_kph = 200.0;
    l.params = {{"ars_protections", ars ? 1.0 : 0.0}};
    lvrc.scenarios.push_back(l);
  }
  return {races, failover, abs_mod, lvrc};
}

}  // namespace ars::apps
