// Control module of the scenario tool: the race driver chosen by scenario.controller, and the
// control experiments (issue: control).
#include <algorithm>
#include <cmath>

#include "ars/control/abs.hpp"
#include "ars/core/error.hpp"
#include "ars/model/integrators.hpp"
#include "ars/planning/behaviour.hpp"
#include "ars/sim/race_driver.hpp"
#include "ars/track/embedded.hpp"
#include "scenario_runner.hpp"

namespace ars::apps {

namespace {

/// The race driver's tuning knobs in scenario.params (SI units; flags are 0/1): one table for
/// applying them, for checking them (param_problems) and for the generated range page.
struct DriverKnob {
  sim::ParamSpec spec;
  void (*apply)(sim::RaceDriverSettings&, double);
};
const DriverKnob kDriverKnobs[] = {
    {{"pp_lookahead_min", 1.0, 100.0, "m", "pure pursuit look-ahead at standstill"},
     [](sim::RaceDriverSettings& d, double v) { d.pure_pursuit.lookahead_min = v; }},
    {{"pp_lookahead_gain", 0.0, 3.0, "s", "pure pursuit look-ahead growth with speed"},
     [](sim::RaceDriverSettings& d, double v) { d.pure_pursuit.lookahead_gain = v; }},
    {{"lmpc_q_ey", 0.0, 1e4, "1/m^2", "LMPC weight on the lateral error"},
     [](sim::RaceDriverSettings& d, double v) { d.lmpc_settings.q_ey = v; }},
    {{"lmpc_q_epsi", 0.0, 1e5, "1/rad^2", "LMPC weight on the heading error"},
     [](sim::RaceDriverSettings& d, double v) { d.lmpc_settings.q_epsi = v; }},
    {{"lmpc_r_du", 0.0, 1e6, "1/rad^2", "LMPC weight on steering steps"},
     [](sim::RaceDriverSettings& d, double v) { d.lmpc_settings.r_du = v; }},
    {{"slip_feedforward_preview", 0.0, 2.0, "s", "curvature preview of the backup's slip feed-forward"},
     [](sim::RaceDriverSettings& d, double v) { d.slip_feedforward_preview = v; }},
    {{"speed_preview", 0.0, 2.0, "s", "speed target taken this far ahead on the profile"},
     [](sim::RaceDriverSettings& d, double v) { d.preview = v; }},
    {{"tc_peak_share", 0.0, 1.2, "", "traction control: share of the rear slip peak allowed"},
     [](sim::RaceDriverSettings& d, double v) { d.tc_peak_share = v; }},
    {{"tc_band", 0.01, 5.0, "", "traction control: throttle fade band above the limit"},
     [](sim::RaceDriverSettings& d, double v) { d.tc_band = v; }},
    {{"tc_fixed_slip", 0.0, 0.2, "", "> 0: the fixed-threshold traction control at this slip"},
     [](sim::RaceDriverSettings& d, double v) { d.tc_fixed_slip = v; }},
    {{"abs", 0.0, 1.0, "", "brake through the ABS (else the slip guard)", ParamType::Flag},
     [](sim::RaceDriverSettings& d, double v) { d.abs = v != 0.0; }},
    {{"brake_on_profile", 0.0, 1.0, "", "brake when the profile decelerates", ParamType::Flag},
     [](sim::RaceDriverSettings& d, double v) { d.longitudinal.brake_on_profile = v != 0.0; }},
    {{"brake_above_cap", 0.0, 1.0, "", "brake above a speed cap where the profile decelerates", ParamType::Flag},
     [](sim::RaceDriverSettings& d, double v) { d.longitudinal.brake_above_cap = v != 0.0; }},
    {{"cap_handover", 0.0, 1.0, "s", "a speed cap hands over to the profile's braking this long before it crosses"},
     [](sim::RaceDriverSettings& d, double v) { d.longitudinal.cap_handover = v; }},
    {{"grip_adaptation", 0.0, 1.0, "", "estimate the grip online and switch profiles", ParamType::Flag},
     [](sim::RaceDriverSettings& d, double v) { d.grip_adaptation = v != 0.0; }},
    {{"grip_min_samples", 1.0, 1e6, "", "excited samples before the first profile switch", ParamType::Integer},
     [](sim::RaceDriverSettings& d, double v) { d.grip_min_samples = std::lround(v); }},
    {{"grip_excitation", 0.05, 1.0, "", "normalised slip a grip sample needs"},
     [](sim::RaceDriverSettings& d, double v) { d.grip.min_excitation = v; }},
    {{"grip_time_constant", 0.01, 10.0, "s", "low-pass of the grip estimate"},
     [](sim::RaceDriverSettings& d, double v) { d.grip.time_constant = v; }},
    {{"grip_urgent", 0.0, 0.5, "", "grip shortfall that switches profile at once"},
     [](sim::RaceDriverSettings& d, double v) { d.grip_urgent = v; }},
    {{"grip_tolerance", 0.0, 0.5, "", "grip shortfall below the active profile that switches it down (on a straight)"},
     [](sim::RaceDriverSettings& d, double v) { d.grip_tolerance = v; }},
    {{"grip_start_scale", 0.5, 1.0, "", "grip scale of the profile the run starts on"},
     [](sim::RaceDriverSettings& d, double v) { d.grip_start_scale = v; }},
    {{"mppi_rollouts", 64.0, 65536.0, "", "MPPI rollouts K", ParamType::Integer},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_settings.mppi.rollouts = d.mppi_kinematic_settings.mppi.rollouts = static_cast<int>(std::lround(v)); }},
    {{"mppi_horizon", 5.0, 200.0, "", "MPPI horizon steps T", ParamType::Integer},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_settings.mppi.horizon = d.mppi_kinematic_settings.mppi.horizon = static_cast<int>(std::lround(v)); }},
    {{"mppi_dt", 0.005, 0.05, "s", "MPPI prediction step"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_settings.mppi.dt = d.mppi_kinematic_settings.mppi.dt = v; }},
    {{"mppi_iterations", 1.0, 10.0, "", "MPPI iterations per control step", ParamType::Integer},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_settings.mppi.iterations = d.mppi_kinematic_settings.mppi.iterations = static_cast<int>(std::lround(v)); }},
    {{"mppi_threads", 1.0, 64.0, "", "MPPI thread pool size", ParamType::Integer},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_settings.mppi.threads = d.mppi_kinematic_settings.mppi.threads = static_cast<int>(std::lround(v)); }},
    {{"mppi_lambda", 1e-3, 1e6, "", "MPPI temperature lambda [cost units]"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_settings.mppi.lambda = d.mppi_kinematic_settings.mppi.lambda = v; }},
    {{"mppi_control_cost_scale", 0.0, 1.0, "", "MPPI control-cost term gamma / lambda"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_settings.mppi.control_cost_scale = d.mppi_kinematic_settings.mppi.control_cost_scale = v; }},
    {{"mppi_sigma_steer", 1e-5, 0.2, "rad", "MPPI steering noise"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_settings.mppi.sigma[0] = d.mppi_kinematic_settings.mppi.sigma[0] = v; }},
    {{"mppi_sigma_pedal", 1e-4, 1.0, "", "MPPI signed-pedal noise"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_settings.mppi.sigma[1] = v; }},
    {{"mppi_w_cte", 0.0, 1e6, "1/m^2", "MPPI weight on the distance to the line"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_settings.cost.w_cte = d.mppi_kinematic_settings.cost.w_cte = v; }},
    {{"mppi_w_speed", 0.0, 1e6, "s^2/m^2", "MPPI weight on the speed error"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_settings.cost.w_speed = d.mppi_kinematic_settings.cost.w_speed = v; }},
    {{"mppi_w_bound", 0.0, 1e9, "1/m^2", "MPPI soft track-bound barrier weight"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_settings.cost.w_bound = d.mppi_kinematic_settings.cost.w_bound = v; }},
    {{"mppi_steer_noise_lat_acc", 0.0, 100.0, "m/s^2", "MPPI steering noise as lateral acceleration (0: fixed)"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_settings.steer_noise_lat_acc = d.mppi_kinematic_settings.steer_noise_lat_acc = v; }},
    {{"mppi_bound_margin", 0.0, 10.0, "m", "MPPI soft track-bound zone inside the hard limit"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_settings.cost.bound_margin = d.mppi_kinematic_settings.cost.bound_margin = v; }},
    {{"mppi_car_half_width", 0.0, 5.0, "m", "MPPI hard limit: the track edge moved in by this"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_settings.cost.car_half_width = d.mppi_kinematic_settings.cost.car_half_width = v; }},
    {{"mppi_w_rate_steer", 0.0, 1e6, "s^2/rad^2", "MPPI weight on the steering rate"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_settings.cost.w_rate[0] = d.mppi_kinematic_settings.cost.w_rate[0] = v; }},
    {{"mppi_w_rate_throttle", 0.0, 1e6, "s^2", "MPPI weight on the pedal rate"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_settings.cost.w_rate[1] = v; }},
    {{"mppi_w_slip", 0.0, 1e12, "", "MPPI weight on slip angle and ratio beyond their limits"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_settings.cost.w_slip_angle = d.mppi_settings.cost.w_slip_ratio = v; }},
    {{"mppi_slip_peak_share", 0.1, 2.0, "", "MPPI slip limits as a share of the tyres' peak slips"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_settings.slip_peak_share = v; }},
    {{"mppi_steer_noise_max", 1e-4, 0.3, "rad", "MPPI steering noise schedule's cap"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_settings.steer_noise_max = d.mppi_kinematic_settings.steer_noise_max = v; }},
    {{"mppi_kinematic", 0.0, 1.0, "", "the kinematic MPPI (steering, acceleration; the PID pair) in place of the dynamic",
      ParamType::Flag},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_kinematic = v != 0.0; }},
    {{"mppi_sigma_accel", 1e-3, 20.0, "m/s^2", "kinematic MPPI: acceleration noise"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_kinematic_settings.mppi.sigma[1] = v; }},
    {{"mppi_w_rate_accel", 0.0, 1e6, "s^6/m^2", "kinematic MPPI: weight on the acceleration rate"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_kinematic_settings.cost.w_rate[1] = v; }},
    {{"mppi_accel_min", -100.0, 0.0, "m/s^2", "kinematic MPPI: deceleration bound of the plan"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_kinematic_settings.accel_min = v; }},
    {{"mppi_accel_max", 0.0, 100.0, "m/s^2", "kinematic MPPI: acceleration bound of the plan"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_kinematic_settings.accel_max = v; }},
    {{"mppi_speed_ramp", 0.0, 100.0, "m/s^2", "kinematic MPPI: its speed reference rises from the car's speed at most this fast (0: the profile)"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_kinematic_settings.speed_ramp_accel = v; }},
    {{"mppi_delay", 0.0, 1.0, "s", "kinematic MPPI: delay compensation (default: latency + steering dead time + lag)"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_kinematic_settings.delay = v; }},
    {{"mppi_dynamic_delay", 0.0, 1.0, "s", "dynamic MPPI: delay compensation (default 0: off)"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_settings.delay = v; }},
    {{"mppi_speed_preview", 0.0, 2.0, "s", "kinematic MPPI: the PID's target is the plan's speed this far ahead"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_kinematic_settings.speed_preview = v; }},
    {{"mppi_terminal_scale", 0.0, 1e3, "", "MPPI terminal weight in steps"},
     [](sim::RaceDriverSettings& d, double v) { d.mppi_settings.cost.terminal_scale = d.mppi_kinematic_settings.cost.terminal_scale = v; }},
    // Simulated time is not wall time: a solve that the shared CI machine preempts would count
    // as a deadline miss and make runs irreproducible. The deadline check is exercised with
    // injected solve times (tests/control/test_manager.cpp); lmpc_wall_deadline = 1 turns it on.
    {{"lmpc_wall_deadline", 0.0, 1.0, "", "check the LMPC's wall-clock solve time", ParamType::Flag},
     [](sim::RaceDriverSettings& d, double v) { d.measure_solve_time = v != 0.0; }},
};

}  // namespace

bool is_driver_knob(const std::string& key) {
  return std::any_of(std::begin(kDriverKnobs), std::end(kDriverKnobs), [&](const DriverKnob& k) { return key == k.spec.name; });
}

std::vector<sim::ParamSpec> driver_params(std::vector<sim::ParamSpec> own) {
  for (const DriverKnob& k : kDriverKnobs) own.push_back(k.spec);
  return own;
}

namespace {

sim::RaceDriverSettings driver_settings(const RaceContext& ctx) {
  const sim::Scenario& sc = ctx.scenario;
  sim::RaceDriverSettings ds;
  ds.control_dt = 1.0 / sc.control_rate_hz;
  ds.longitudinal.v_max = sc.vmax_kph / 3.6;
  // The MPPI drives with the LMPC (and pure pursuit behind it) as its backup.
  ds.lmpc = sc.controller == "lmpc" || sc.controller == "mppi";
  ds.mppi = sc.controller == "mppi";
  ds.mppi_settings.mppi.seed = sc.seed;
  ds.lmpc_settings.delay = sc.actuation_latency + ctx.model.params().steering.dead_time;
  ds.mppi_kinematic_settings.delay = ds.lmpc_settings.delay + ctx.model.params().steering.tau;
  ds.measure_solve_time = false;  // deterministic runs unless lmpc_wall_deadline says otherwise
  // Other modules' params are left alone; the settings' own constructors range-check these.
  for (const DriverKnob& k : kDriverKnobs)
    if (const auto it = sc.params.find(k.spec.name); it != sc.params.end()) k.apply(ds, it->second);
  return ds;
}

}  // namespace

namespace {

/// The MPPI's figures of a run: its handovers, failed steps by status and solve times.
template <typename Driver>
void mppi_keys(const Driver& d, Summary& s) {
  s.set_json("mppi_model", d.mppi_kinematic() != nullptr ? "\"kinematic\"" : "\"dynamic\"");
  s.set_int("mppi_switches", d.mppi_manager()->switches());
  std::map<std::string, long long> fails;
  for (const control::MppiStatus st : {control::MppiStatus::NonFiniteState, control::MppiStatus::AllRolloutsInfeasible,
                                       control::MppiStatus::DeadlineOverrun})
    fails[control::to_string(st)] = d.mppi_failures(st);
  s.set_counts("mppi_failures", fails);
  s.set("mppi_mean_solve_ms", 1e3 * d.mppi_mean_solve_time());
  s.set("mppi_max_solve_ms", 1e3 * d.mppi_max_solve_time());
}

template <control::FollowablePath Path>
DriverBundle driver_on(RaceContext& ctx, const Path& path) {
  const sim::Scenario& sc = ctx.scenario;
  if (sc.controller != "pp" && sc.controller != "lmpc" && sc.controller != "mppi")
    throw InputError("scenario '" + sc.name + "': unknown controller '" + sc.controller + "' (known: pp, lmpc, mppi)");
  const sim::RaceDriverSettings ds = driver_settings(ctx);
  auto driver = std::make_shared<sim::RaceDriver<Path>>(path, ctx.line_profile, ctx.model.params(), ds);
  if (ds.grip_adaptation) driver->set_grip_profiles(grip_profiles(ctx));
  const bool adapt = ds.grip_adaptation;
  return {[driver](const sim::EgoObservation& o) { return (*driver)(o); },
          [driver, adapt](Summary& s) {
            s.set_int("controller_switches", driver->manager().switches());
            if (driver->lmpc() != nullptr) s.set_int("lmpc_failures", driver->lmpc_failures());
            if (driver->mppi_manager() != nullptr) mppi_keys(*driver, s);
            if (adapt) {
              s.set("grip_estimate", driver->grip_estimate());
              s.set("profile_grip_scale", driver->profile_scale());
            }
          },
          [driver](double v) { driver->set_speed_cap(v); }, [driver]() { return driver->profile_scale(); }};
}

}  // namespace

DriverBundle make_race_driver(RaceContext& ctx) { return driver_on(ctx, ctx.path()); }
DriverBundle make_race_driver(RaceContext& ctx, const planning::OffsetPath<track::Track>& path) {
  return driver_on(ctx, path);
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
  sim::RaceDriver<track::Track> driver(ctx->path(), ctx->line_profile, ctx->model.params(), ds);
  driver.inject_primary_failure(param(sc, "fail_from", 12.0), param(sc, "fail_to", 14.0));
  // The primary's manager: the MPPI's over its backup where it drives, else the LMPC's.
  const control::ControlManager& manager = driver.mppi_manager() != nullptr ? *driver.mppi_manager() : driver.manager();
  double d_switch = 0.0, t_switch = -1e9, max_step = 0.0;
  long seen = 0;
  const sim::RunStatus st = ctx->sim->run([&](const sim::EgoObservation& o) {
    const sim::Command c = driver(o);
    if (manager.switches() != seen) {
      seen = manager.switches();
      d_switch = o.frenet.d;
      t_switch = o.t;
    }
    if (o.t - t_switch <= 2.0) max_step = std::max(max_step, std::abs(o.frenet.d - d_switch));
    return c;
  });
  RunResult r = summarize(*ctx, st);
  r.summary.set_int("controller_switches", manager.switches());
  r.summary.set("max_cte_step_m", max_step);
  r.summary.set_int("lmpc_failures", driver.lmpc_failures());
  if (driver.mppi_manager() != nullptr) mppi_keys(driver, r.summary);
  return r;
}

// MPPI race (kind "mppi", issue 14): a race run with the dynamic MPPI as the primary (the LMPC
// and pure pursuit behind it), then, unless compare_lmpc = 0, the same scenario under the LMPC
// for the lap-time comparison on the same line and profile. lap_time_ratio is the MPPI's last
// lap over the LMPC's.
RunResult run_mppi(const sim::Scenario& sc_in) {
  if (sc_in.controller != "mppi") throw InputError("scenario '" + sc_in.name + "': kind mppi needs controller: mppi");
  // speed_kph: the speed cap the profile is planned with, in place of the scenario's vmax_kph
  // (a speed sweep without a scenario file per speed).
  sim::Scenario sc = sc_in;
  sc.vmax_kph = param(sc_in, "speed_kph", sc_in.vmax_kph);
  RunResult r = run_race(sc);
  if (param(sc, "compare_lmpc", 1.0) != 0.0) {
    sim::Scenario ref = sc;
    ref.controller = "lmpc";
    const RunResult l = run_race(ref);
    const auto& mine = r.summary.lap_times_s;
    const auto& theirs = l.summary.lap_times_s;
    r.summary.set_json("lmpc_status", "\"" + l.summary.status + "\"");
    r.summary.set("lmpc_lap_time_s", theirs.empty() ? -1.0 : theirs.back());
    r.summary.set("lmpc_cte_max_abs_m", std::max(std::abs(l.summary.cte_min_m), std::abs(l.summary.cte_max_m)));
    r.summary.set("lap_time_ratio", mine.empty() || theirs.empty() ? -1.0 : mine.back() / theirs.back());
  }
  r.summary.set("cte_max_abs_m", std::max(std::abs(r.summary.cte_min_m), std::abs(r.summary.cte_max_m)));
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
  RaceContext ctx{sc, Track(build_loop(pieces), "straight"), dst, {}, nullptr, std::nullopt, {}, dst, 0.0};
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
  sim::RaceDriver<track::Track> driver(ctx->path(), ctx->line_profile, ctx->model.params(), ds);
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

// Time trial (kind "time_trial"): a race run on the scenario's line, reporting the flying lap
// (the last one completed; the first starts rolling just behind the line) against the ideal lap
// on the same line at the plant's tyre peak (RaceContext::ideal_lap_time), a spin (side slip over
// 15 deg at any time) and the largest combined tyre utilisation per axle: the force over its
// friction ellipse, sqrt((F_x / (mu_x F_z))^2 + (F_y / (mu_y F_z))^2) with mu = D0 / Fz0 of the
// plant's curves (1 = at the peak).
RunResult run_time_trial(const sim::Scenario& sc) {
  const model::VehicleParams plant = sim::plant_params(load_vehicle(sc.vehicle), sc.plant);
  const auto util = [](double Fx, double Fy, double Fz, const model::MagicFormula& lon, const model::MagicFormula& lat) {
    if (!(Fz > 1.0)) return 0.0;
    const double ux = Fx / (lon.D0 / lon.Fz0 * Fz), uy = Fy / (lat.D0 / lat.Fz0 * Fz);
    return std::hypot(ux, uy);
  };
  bool spun = false;
  double max_beta = 0.0, util_f = 0.0, util_r = 0.0;
  RunResult r = run_race(sc, [&](const sim::EgoObservation& o) {
    using model::DynState;
    const double beta = std::atan2(o.x[DynState::vy], std::max(std::abs(o.x[DynState::vx]), 1.0));
    max_beta = std::max(max_beta, std::abs(beta));
    if (std::abs(beta) > 15.0 * kPi / 180.0) spun = true;
    util_f = std::max(util_f, util(o.out.Fx_f, o.out.Fy_f, o.out.Fz_f, plant.tyre_lon_front, plant.tyre_lat_front));
    util_r = std::max(util_r, util(o.out.Fx_r, o.out.Fy_r, o.out.Fz_r, plant.tyre_lon_rear, plant.tyre_lat_rear));
  });
  Summary& s = r.summary;
  const double lap = s.lap_times_s.empty() ? std::numeric_limits<double>::infinity() : s.lap_times_s.back();
  s.set("lap_time_s", lap);
  s.set("ideal_lap_time_s", r.ideal_lap_time_s);
  s.set("lap_ratio", lap / r.ideal_lap_time_s);
  s.set("spun", spun);
  s.set("max_side_slip_deg", max_beta * 180.0 / kPi);
  s.set("max_tyre_utilisation_front", util_f);
  s.set("max_tyre_utilisation_rear", util_r);
  s.set("grip_margin", sc.grip_margin);
  s.set("plant_nominal", sc.plant.nominal());
  return r;
}

// Race control (kind "race_control", issue 13): the IAC's flags scripted over time -- yellow
// (a speed cap), then red (stop), then green -- through the behaviour planner
// (planning/behaviour.hpp), whose decision caps the driver's speed. On red the cap follows the
// straight-line braking curve to a stop point fixed at the flag, s_red + D(v_red) along the
// line, so the car stops on its line in the least distance the plan's braking allows:
//   D(v) = integral_0^v u du / (a_brake(u) + c_d u^2)   (level-ground a_brake of the ego's own
// profile limits, c_d its drag per mass).
// Scored: the yellow cap (reached within the braking limit's time plus 1 s, and held after), the
// stop (distance from the red flag against D(v_red): at most 1.1 D), the lateral offset from the
// line at the stop, and the resume on green (the lap is completed).
RunResult run_race_control(const sim::Scenario& sc) {
  const double t_yellow = param(sc, "yellow_at", 6.0), cap_yellow = param(sc, "yellow_kph", 150.0) / 3.6;
  const double t_red = param(sc, "red_at", 16.0), t_green = param(sc, "green_at", 26.0);
  if (!(t_yellow < t_red && t_red < t_green))
    throw InputError("scenario '" + sc.name + "': the flags must come in order, yellow_at < red_at < green_at");
  const auto ctx = prepare_race(sc);
  DriverBundle driver = make_race_driver(*ctx);
  EstimatorBundle est;
  if (sc.estimator) est = attach_estimator(*ctx);
  const model::VehicleParams& p = ctx->model.params();
  const planning::VelocityProfileSettings limits = profile_limits(sc, p);
  // D(v) and the braking time T(v) from v down to 0 on a 0.25 m/s grid up to the cap (at most
  // 1000 rows: v_max <= kMaxSpeedCap).
  constexpr double kDv = 0.25;
  std::vector<double> dist{0.0}, time{0.0};
  for (double v = kDv; v <= limits.v_max + kDv; v += kDv) {
    const double u = v - 0.5 * kDv, a = limits.ggv.ax_brake(u) + limits.drag_per_mass * u * u;
    dist.push_back(dist.back() + u * kDv / a);
    time.push_back(time.back() + kDv / a);
  }
  const auto on_grid = [&](const std::vector<double>& table, double v) {
    const double f = std::clamp(v / kDv, 0.0, static_cast<double>(table.size() - 1));
    const auto i = std::min(static_cast<std::size_t>(f), table.size() - 2);
    return table[i] + (f - static_cast<double>(i)) * (table[i + 1] - table[i]);
  };
  const auto braking_distance = [&](double v) { return on_grid(dist, v); };
  const auto speed_for_distance = [&](double r) {  // the inverse of D on the same grid
    if (r <= 0.0) return 0.0;
    const auto it = std::upper_bound(dist.begin(), dist.end(), r);
    if (it == dist.end()) return kDv * static_cast<double>(dist.size() - 1);
    const auto i = static_cast<std::size_t>(it - dist.begin()) - 1;
    return kDv * (static_cast<double>(i) + (r - dist[i]) / (dist[i + 1] - dist[i]));
  };
  planning::BehaviourPlanner behaviour;
  constexpr double kCapMargin = 0.5;  // [m/s]
  const double v_cap = sc.vmax_kph / 3.6, L = ctx->path().length();
  double s_travel = 0.0, s_prev = -1.0;  // distance along the line since the start [m]
  double v_yellow0 = -1.0, t_yellow_reached = -1.0, yellow_over = 0.0;
  double v_red = -1.0, s_red = 0.0, s_stop_target = 0.0, t_stopped = -1.0, stop_distance = -1.0, stop_offset = 0.0;
  double t_resumed = -1.0;
  RunResult r = drive_race(*ctx, driver, est, [&](const sim::EgoObservation& o) {
    using S = model::DynState;
    const double v = std::hypot(o.x[S::vx], o.x[S::vy]);
    const track::FrenetPose on_line = ctx->path().project({o.x[S::X], o.x[S::Y]});
    if (s_prev >= 0.0) {
      double ds = on_line.s - s_prev;
      if (ds < -0.5 * L) ds += L;
      if (ds > 0.5 * L) ds -= L;
      s_travel += ds;
    }
    s_prev = on_line.s;
    planning::RaceControl rc;
    rc.flag = o.t >= t_green ? planning::TrackFlag::Green
              : o.t >= t_red ? planning::TrackFlag::Red
              : o.t >= t_yellow ? planning::TrackFlag::Yellow : planning::TrackFlag::Green;
    if (o.t >= t_yellow && o.t < t_red) rc.speed_cap = cap_yellow;
    const planning::BehaviourDecision dec = behaviour.step(o.t, on_line.d, on_line.d, v, {}, rc);
    // A race-control cap is a limit, not a target: the speed loop overshoots its target by up
    // to 0.5 m/s settling (1.8 km/h measured at 150 km/h), so it aims that far below.
    double cap = std::min(v_cap, std::isfinite(dec.speed_cap) ? std::max(dec.speed_cap - kCapMargin, 0.0) : dec.speed_cap);
    if (rc.flag == planning::TrackFlag::Yellow) {
      if (v_yellow0 < 0.0) v_yellow0 = v;
      if (t_yellow_reached < 0.0 && v <= cap_yellow) t_yellow_reached = o.t;
      if (t_yellow_reached >= 0.0) yellow_over = std::max(yellow_over, v - cap_yellow);
    }
    if (dec.mode == planning::BehaviourMode::Stop) {
      if (v_red < 0.0) {
        v_red = v;
        s_red = s_travel;
        s_stop_target = s_travel + braking_distance(v);
      }
      cap = speed_for_distance(s_stop_target - s_travel);
      if (t_stopped < 0.0 && v < 0.5) {
        t_stopped = o.t;
        stop_distance = s_travel - s_red;
        stop_offset = on_line.d;
      }
    }
    if (o.t >= t_green && t_resumed < 0.0 && v > 20.0) t_resumed = o.t;
    driver.set_speed_cap(cap);
  });
  Summary& s = r.summary;
  // The least time from the speed at the flag down to the cap at the braking limit [s].
  const double t_min = std::max(on_grid(time, v_yellow0) - on_grid(time, cap_yellow), 0.0);
  s.set("yellow_cap_kph", cap_yellow * 3.6);
  s.set("yellow_speed_at_flag_kph", v_yellow0 * 3.6);
  s.set("yellow_reached_s", t_yellow_reached >= 0.0 ? t_yellow_reached - t_yellow : -1.0);
  s.set("yellow_min_time_s", t_min);
  // How much later than the braking limit allows the cap was reached (issue 13: at most 1 s).
  s.set("yellow_late_s", t_yellow_reached >= 0.0 ? t_yellow_reached - t_yellow - t_min : 1e9);
  s.set("yellow_max_over_cap_kph", yellow_over * 3.6);
  s.set("red_speed_kph", v_red * 3.6);
  s.set("stop_distance_m", stop_distance);
  s.set("braking_distance_m", v_red >= 0.0 ? braking_distance(v_red) : -1.0);
  s.set("stop_ratio", v_red > 0.0 && stop_distance >= 0.0 ? stop_distance / braking_distance(v_red) : -1.0);
  s.set("stop_line_offset_m", stop_offset);
  s.set("stopped_s", t_stopped >= 0.0 ? t_stopped - t_red : -1.0);
  s.set("resumed_s", t_resumed >= 0.0 ? t_resumed - t_green : -1.0);
  s.set_int("behaviour_transitions", static_cast<long long>(behaviour.transitions()));
  return r;
}

/// The time-trial scenarios of issue 12: LMPC plus PID on the raceline with the estimator in the
/// loop, planned at the tyres' peak less a margin.
sim::Scenario time_trial(std::string name, std::string description, std::string track) {
  sim::Scenario s = make_scenario(std::move(name), std::move(description), std::move(track), 2, 330.0);
  s.kind = "time_trial";
  s.controller = "lmpc";
  s.estimator = true;
  s.line = "raceline";
  s.grip_margin = 0.97;
  s.start_speed_kph = 330.0;  // capped at the profile's speed at the start: a flying start
  s.t_max = 400.0;
  s.params = grip_adaptive_params();
  return s;
}

std::map<std::string, double> grip_adaptive_params() {
  // The LMPC's grip-aware linearisation holds the corner exits at 90 % of the slip peak, which
  // the default (75 %, for pure pursuit) leaves on the table.
  // Grip adaptation starts on the plan for 12 % less grip than the model and moves up as soon as
  // the estimate shows it (a flying lap's first corners come before any evidence), and moves down
  // at once when it falls 3 % below the plan. Its samples start at a normalised slip of 0.45, not
  // 0.35: less of the cornering stiffness in the estimate (a plant whose peak fell more than its
  // stiffness reads high), while the cautious start plan still excites the tyres that far
  // (0.4 and 0.45 keep the 50-run mismatch sweep clean; 0.5 costs LVMS 0.8 % of lap).
  return {{"tc_peak_share", 0.9}, {"grip_adaptation", 1.0}, {"grip_start_scale", 0.88}, {"grip_urgent", 0.03},
          {"grip_excitation", 0.45}};
}

std::vector<ScenarioModule> control_modules() {
  ScenarioModule races;
  races.kind = "race";
  races.params = driver_params(estimation_params());
  races.scenarios.push_back(race("pp_ims_205",
                                 "ARS1: pure pursuit on IMS at up to 205 km/h, one lap, look-ahead 8 m + 0.25 s v "
                                 "(issue 6: |CTE| <= 1 m)",
                                 "ims", "pp", 1, 205.0));
  races.scenarios.back().params = {{"pp_lookahead_min", 8.0}, {"pp_lookahead_gain", 0.25}};
  races.scenarios.push_back(race("lmpc_lvms_260",
                                 "ARS2: LMPC (PP backup) on LVMS's 20 deg banking at up to 260 km/h, one lap "
                                 "(issue 6: |CTE| <= 0.4 m, |heading error| <= 1 deg)",
                                 "lvms", "lmpc", 1, 260.0));
  // Issue 6's heading bound is side slip on the centreline; on the tighter raceline the car
  // carries 1.05 deg at 260 km/h, a property of the line, not of the tracking.
  races.scenarios.back().line = "centre";
  races.scenarios.push_back(race("lmpc_road", "ARS2: LMPC (PP backup) on the road course at race pace, one lap "
                                              "(issue 6: |CTE| <= 0.5 m)",
                                 "road", "lmpc", 1, 200.0));
  {
    sim::Scenario f = race("mpc_failover",
                           "LMPC on LVMS with an injected solver failure from 12 to 14 s: the manager hands over to "
                           "pure pursuit and back (issue 6: no CTE step over 0.3 m)",
                           "lvms", "lmpc", 1, 240.0);
    f.kind = "failover";
    f.line = "centre";  // its issue-6 bound was set on the centreline
    races.scenarios.push_back(f);
  }
  ScenarioModule failover{"failover", {races.scenarios.back()}, run_failover,
                          driver_params({{"fail_from", 0.0, 1e5, "s", "injected LMPC failure starts"},
                                         {"fail_to", 0.0, 1e5, "s", "injected LMPC failure ends"}})};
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
  ScenarioModule abs_mod{"abs", {a}, run_abs,
                         {{"stop_speed_kph", 1.0, 400.0, "km/h", "the stop ends at this speed"},
                          {"abs_feed_forward", 0.0, 1.0, "", "the ABS's pressure feed-forward", ParamType::Flag}}};
  ScenarioModule lvrc{"lvrc_spin", {}, run_lvrc,
                      driver_params({{"ars_protections", 0.0, 1.0, "", "1: ars's protections, 0: ARS2's logic", ParamType::Flag},
                                     {"abs_tuned", 0.0, 1.0, "", "the tuned ABS (default: the mode's)", ParamType::Flag},
                                     {"gear_protection", 0.0, 1.0, "", "no downshift at high slip (default: the mode's)", ParamType::Flag},
                                     {"grip_aware_lmpc", 0.0, 1.0, "", "the LMPC's grip-aware linearisation (default: the mode's)",
                                      ParamType::Flag}})};
  for (const bool ars : {false, true}) {
    sim::Scenario l = race(ars ? "lvrc_spin_ars" : "lvrc_spin_ars2",
                           ars ? "The paper's LVRC spin with ars's protections (tuned ABS, no downshift at high slip, "
                                 "grip-aware LMPC): completed when the car neither spins nor leaves the track"
                               : "The paper's LVRC spin with ARS2's logic (under-delivering ABS, RPM-only downshift, "
                                 "linear-tyre LMPC): completed when it reproduces the spin or leaves the track",
                           "road", "lmpc", 0, 210.0);
    l.kind = "lvrc_spin";
    l.line = "centre";  // the paper's spin: braking on the centreline into the first corner
    l.t_max = 30.0;
    l.start_speed_kph = 200.0;
    l.params = {{"ars_protections", ars ? 1.0 : 0.0}};
    lvrc.scenarios.push_back(l);
  }
  ScenarioModule tt{"time_trial", {}, run_time_trial, driver_params(estimation_params())};
  tt.scenarios.push_back(time_trial("time_trial_road", "Time trial: a flying lap of the road course on the raceline at the "
                                    "tyre limit (issue 12: within 3% of the ideal lap, 0 violations, no spin)", "road"));
  tt.scenarios.push_back(time_trial("time_trial_lvms", "Time trial: a flying lap of LVMS on the raceline at the tyre limit "
                                    "(issue 12: within 3% of the ideal lap)", "lvms"));
  tt.scenarios.push_back(time_trial("time_trial_ims", "Time trial: a flying lap of IMS on the raceline at the tyre limit "
                                    "(issue 12: within 3% of the ideal lap)", "ims"));
  {
    sim::Scenario m = time_trial("time_trial_road_mismatch",
                                 "Time trial on the road course with a plant the controllers do not know: tyre peak "
                                 "-10%, mass +5%, cornering stiffness -15%, +20 ms latency, 1% steering offset "
                                 "(issue 12: 0 violations, |CTE| <= 1 m, within 6% of the plant's ideal)",
                                 "road");
    m.plant.tyre_peak_scale = 0.90;
    m.plant.mass_scale = 1.05;
    m.plant.cornering_stiffness_scale = 0.85;
    m.plant.extra_latency = 0.020;
    m.plant.steering_offset = 0.01 * model::av24().steering.delta_max;
    tt.scenarios.push_back(m);
  }
  std::vector<sim::ParamSpec> mppi_params = estimation_params();
  mppi_params.push_back({"compare_lmpc", 0.0, 1.0, "", "also run the LMPC for the lap-time ratio", ParamType::Flag});
  mppi_params.push_back({"speed_kph", 10.0, 400.0, "km/h", "speed cap of the run (replaces the scenario's vmax_kph)"});
  ScenarioModule mppi_mod{"mppi", {}, run_mppi, driver_params(mppi_params)};
  {
    sim::Scenario m = race("mppi_road",
                           "ARS3: the dynamic MPPI (LMPC backup) on the road course's raceline with the estimator, one "
                           "lap at up to 200 km/h (issue 14: peak >= 200 km/h, 0 violations, lap within 2% of the "
                           "LMPC's on the same line and profile)",
                           "road", "mppi", 1, 200.0);
    m.kind = "mppi";
    m.line = "raceline";
    m.estimator = true;
    m.grip_margin = 0.97;
    m.start_speed_kph = 150.0;
    m.t_max = 200.0;
    mppi_mod.scenarios.push_back(m);
    sim::Scenario o = race("mppi_lvms_260",
                           "ARS3: the dynamic MPPI (LMPC backup) on LVMS's 20 deg banking at up to 260 km/h with the "
                           "estimator, one lap (issue 14: |CTE| <= 0.5 m)",
                           "lvms", "mppi", 1, 260.0);
    o.kind = "mppi";
    o.line = "centre";
    o.estimator = true;
    o.start_speed_kph = 200.0;
    o.t_max = 100.0;
    mppi_mod.scenarios.push_back(o);
    // The paper's first ARS3 run: the kinematic MPPI at 72 km/h on LVMS (sec. Experiments).
    sim::Scenario k = race("mppi_kinematic_lvms",
                           "ARS3: the kinematic MPPI (steering and acceleration, the PID pair for throttle and brake; "
                           "LMPC backup) on LVMS's centreline with the estimator, one lap at the paper's 72 km/h "
                           "(issue 14: 0 violations, 0 collisions; speed_kph raises the cap)",
                           "lvms", "mppi", 1, 72.0);
    k.kind = "mppi";
    k.line = "centre";
    k.estimator = true;
    k.start_speed_kph = 72.0;
    k.t_max = 200.0;
    k.params = {{"mppi_kinematic", 1.0}};
    mppi_mod.scenarios.push_back(k);
  }
  {
    sim::Scenario f = race("mppi_failover",
                           "The dynamic MPPI on LVMS with an injected failure from 12 to 14 s: the manager hands over "
                           "to the LMPC and back (issue 14: no CTE step over 0.3 m)",
                           "lvms", "mppi", 1, 240.0);
    f.kind = "failover";
    f.line = "centre";
    f.estimator = true;
    failover.scenarios.push_back(f);
  }
  sim::Scenario rcf = race("race_control_flags",
                           "Race control on LVMS: yellow (150 km/h cap) at 6 s, red at 16 s, green at 26 s "
                           "(issue 13: the cap within 1 s of the braking limit, the stop within 1.1x the braking "
                           "distance, in lane, and the lap resumed)",
                           "lvms", "pp", 1, 250.0);
  rcf.kind = "race_control";
  rcf.line = "centre";
  rcf.t_max = 120.0;
  std::vector<sim::ParamSpec> rc_params = estimation_params();
  for (const sim::ParamSpec& f : {sim::ParamSpec{"yellow_at", 0.0, 1e5, "s", "yellow flag from"},
                                  sim::ParamSpec{"yellow_kph", 10.0, 400.0, "km/h", "the yellow flag's speed cap"},
                                  sim::ParamSpec{"red_at", 0.0, 1e5, "s", "red flag from (the yellow ends)"},
                                  sim::ParamSpec{"green_at", 0.0, 1e5, "s", "green flag from (the red ends)"}})
    rc_params.push_back(f);
  ScenarioModule race_control{"race_control", {rcf}, run_race_control, driver_params(rc_params)};
  return {races, failover, abs_mod, lvrc, tt, race_control, mppi_mod};
}

}  // namespace ars::apps
