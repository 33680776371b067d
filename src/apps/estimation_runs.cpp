// Estimation module of the scenario tool: the state estimator in the loop and the localisation
// experiments (issue: estimation). The ESKF with its sensors lives in
// ars/sim/sim_estimator.hpp; here it is attached to race runs and scored.
#include <cmath>
#include <memory>
#include <string>

#include "ars/core/error.hpp"
#include "ars/sim/sim_estimator.hpp"
#include "scenario_runner.hpp"

namespace ars::apps {

namespace {

using sim::SimEstimator;
using sim::SimEstimatorConfig;

/// The estimation knobs a scenario may set in `params` (SI units, flags as 0/1): applied here,
/// checked by param_problems, listed on the generated range page.
struct EstimationKnob {
  sim::ParamSpec spec;
  void (*apply)(SimEstimatorConfig&, double);
};
const EstimationKnob kEstimationKnobs[] = {
    {{"wheel_odometry", 0, 1, "", "fuse single-track wheel odometry (ARS2) or not (ARS1)", ParamType::Flag},
     [](SimEstimatorConfig& c, double v) { c.wheel_odometry = v != 0.0; }},
    {{"imq", 0, 1, "", "IMQ-weighted updates (0: plain Kalman)", ParamType::Flag}, [](SimEstimatorConfig& c, double v) { c.imq = v != 0.0; }},
    {{"imq_paper", 0, 1, "", "the paper's Euclidean GNSS norm (0: Mahalanobis)", ParamType::Flag},
     [](SimEstimatorConfig& c, double v) {
       c.gnss_position_norm = v != 0.0 ? estimation::ImqNorm::Euclidean : estimation::ImqNorm::Mahalanobis;
     }},
    {{"imq_sigma", 0.5, 20.0, "std devs", "Mahalanobis IMQ threshold"}, [](SimEstimatorConfig& c, double v) { c.imq_sigma = v; }},
    {{"imq_heading_sigma", 0.0, 20.0, "std devs", "Mahalanobis IMQ threshold of the GNSS heading (0: the paper's)"},
     [](SimEstimatorConfig& c, double v) { c.imq_heading_sigma = v; }},
    {{"outlier_prob", 0.0, 0.5, "", "multipath jumps per GNSS fix"}, [](SimEstimatorConfig& c, double v) { c.outlier_prob = v; }},
    {{"denial_s", -1.0, 1e5, "m", "GNSS denial starts at this arc length (< 0: none)"},
     [](SimEstimatorConfig& c, double v) { c.denial_s = v; }},
    {{"denial_after", 0.0, 1e5, "s", "... at its first pass after this time"}, [](SimEstimatorConfig& c, double v) { c.denial_after = v; }},
    {{"denial_start_t", -1.0, 1e5, "s", "GNSS denial starts at this time instead (< 0: by denial_s)"},
     [](SimEstimatorConfig& c, double v) { c.denial_start_t = v; }},
    {{"denial_duration", 0.0, 600.0, "s", "GNSS denial length"}, [](SimEstimatorConfig& c, double v) { c.denial_duration = v; }},
    {{"top_outage_start", -1.0, 1e5, "s", "the Top receiver falls silent (< 0: never)"},
     [](SimEstimatorConfig& c, double v) { c.top_outage_start = v; }},
    {{"top_outage_duration", 0.0, 600.0, "s", "Top receiver outage length"},
     [](SimEstimatorConfig& c, double v) { c.top_outage_duration = v; }},
    {{"yaw_jumps", 0, 1000, "", "GNSS heading jumps on both receivers", ParamType::Integer},
     [](SimEstimatorConfig& c, double v) { c.yaw_jumps = static_cast<int>(v); }},
    {{"yaw_jump_deg", -45.0, 45.0, "deg", "size of each heading jump (alternating sign)"},
     [](SimEstimatorConfig& c, double v) { c.yaw_jump_size = v * kPi / 180.0; }},
    {{"yaw_jump_start", 0.0, 1e5, "s", "the first heading jump"}, [](SimEstimatorConfig& c, double v) { c.yaw_jump_start = v; }},
    {{"yaw_jump_period", 0.0, 1e4, "s", "time between heading jumps"},
     [](SimEstimatorConfig& c, double v) { c.yaw_jump_period = v; }},
    {{"yaw_jump_duration", 0.0, 600.0, "s", "how long each heading jump lasts"},
     [](SimEstimatorConfig& c, double v) { c.yaw_jump_duration = v; }},
    {{"warmup", 0.0, 600.0, "s", "metrics start after this"}, [](SimEstimatorConfig& c, double v) { c.warmup = v; }},
    {{"smooth_output", 0, 1, "", "rate-limit corrections in the controller's view", ParamType::Flag},
     [](SimEstimatorConfig& c, double v) { c.smooth_output = v != 0.0; }},
    {{"coast_until_fix", 0, 1, "", "coast until the filter's first fix (the DDS SIL's start)", ParamType::Flag},
     [](SimEstimatorConfig& c, double v) { c.coast_until_fix = v != 0.0; }},
    {{"wheel_scale", 0, 1, "", "calibrate the wheel-speed scale online", ParamType::Flag},
     [](SimEstimatorConfig& c, double v) { c.wheel_scale = v != 0.0; }},
    {{"wheel_slip_model", 0, 1, "", "front spin-up slip correction and braking std dev", ParamType::Flag},
     [](SimEstimatorConfig& c, double v) { c.wheel_slip_model = v != 0.0; }},
    {{"wheel_radius_error", -0.1, 0.1, "", "relative error of the wheel radius the filter assumes"},
     [](SimEstimatorConfig& c, double v) { c.wheels.radius_error = v; }},
};

SimEstimatorConfig config_from(const sim::Scenario& sc) {
  SimEstimatorConfig c;
  for (const EstimationKnob& k : kEstimationKnobs)
    if (const auto it = sc.params.find(k.spec.name); it != sc.params.end()) k.apply(c, it->second);
  return c;
}

}  // namespace

void add_estimator_metrics(const SimEstimator& est, Summary& s) {
  const auto& m = est.metrics();
  s.set("pos_rmse_m", m.pos.rmse());
  s.set("max_pos_dev_m", m.pos.max);
  s.set("max_pos_step_10ms_m", m.max_step_10ms);
  s.set("nees_in_band_fraction", m.nees.fraction_inside());
  s.set("nees_mean", m.nees.mean());
  s.set("heading_jerk_degps3", m.jerk.heading_jerk() * 180.0 / kPi);
  s.set("position_jerk_mps3", m.jerk.position_jerk());
  s.set("raw_heading_jerk_degps3", m.raw_jerk.heading_jerk() * 180.0 / kPi);
  s.set("raw_position_jerk_mps3", m.raw_jerk.position_jerk());
  s.set("truth_heading_jerk_degps3", m.truth_jerk.heading_jerk() * 180.0 / kPi);
  s.set("truth_position_jerk_mps3", m.truth_jerk.position_jerk());
  s.set("yaw_rmse_deg", m.yaw.rmse() * 180.0 / kPi);
  s.set("max_lat_err_m", m.lat.max);
  s.set("max_lon_err_m", m.lon.max);
  s.set("max_yaw_err_deg", m.yaw.max * 180.0 / kPi);
  s.set_counts("rejected_measurements", est.rejected_counts());
  s.set_int("imu_samples_merged", est.imu_samples_merged());
  s.set_int("failover_events", static_cast<long long>(est.failover().num_events()));
  {  // the kept switches themselves: time, from, to, why
    const auto& fo = est.failover();
    const std::size_t n = fo.num_events(), first = n > fo.kMaxEvents ? n - fo.kMaxEvents : 0;
    std::string log = "[";
    for (std::size_t i = first; i < n; ++i) {
      const auto& e = fo.event(i);
      log += std::string(i > first ? "," : "") + "{\"t\":" + std::to_string(e.t) + ",\"from\":\"" +
             estimation::to_string(e.from) + "\",\"to\":\"" + estimation::to_string(e.to) + "\",\"reason\":\"" +
             e.reason + "\"}";
    }
    s.set_json("failover_log", log + "]");
  }
  s.set("failover_step_m", m.failover_step);
  s.set("max_raw_step_10ms_m", m.max_raw_step_10ms);
  s.set("failover_raw_step_m", m.failover_raw_step);
  s.set_int("gnss_outliers_injected", est.gnss_outliers_sent());
  s.set("denial_start_s", est.denial_start());
  s.set("wheel_odometry", est.config().wheel_odometry);
  s.set("wheel_speed_scale", est.wheel_scale().scale());
}

namespace {

std::shared_ptr<SimEstimator> make_estimator(RaceContext& ctx) {
  return std::make_shared<SimEstimator>(*ctx.sim, ctx.track, ctx.model, config_from(ctx.scenario),
                                        ctx.scenario.seed);
}

/// A time-boxed localisation run on the estimate: reaching t_max is the planned end.
RunResult run_estimation(const sim::Scenario& sc) {
  const auto ctx = prepare_race(sc);
  DriverBundle driver = make_race_driver(*ctx);
  const auto est = make_estimator(*ctx);
  sim::EgoObservation seen;
  sim::RunStatus status = ctx->sim->run([&](const sim::EgoObservation& o) {
    seen = o;
    est->filter(seen);
    if (est->config().coast_until_fix && !est->localizer().initialised()) return coast_command(o);
    return driver.drive(seen);
  });
  if (status == sim::RunStatus::TimeLimit) status = sim::RunStatus::Completed;
  RunResult r = summarize(*ctx, status);
  if (driver.finish) driver.finish(r.summary);
  add_estimator_metrics(*est, r.summary);
  return r;
}

sim::Scenario make(std::string name, std::string description, std::string track, double t_max,
                   std::map<std::string, double> params) {
  return localisation_scenario("estimation", std::move(name), std::move(description), std::move(track), t_max,
                               std::move(params));
}

}  // namespace

sim::SimEstimatorConfig estimator_config(const sim::Scenario& sc) { return config_from(sc); }

sim::Scenario localisation_scenario(std::string kind, std::string name, std::string description, std::string track,
                                    double t_max, std::map<std::string, double> params) {
  const bool road = track == "road";
  sim::Scenario s;
  s.name = std::move(name);
  s.description = std::move(description);
  s.kind = std::move(kind);
  s.controller = "pp";
  s.estimator = true;
  s.track = std::move(track);
  s.laps = 0;  // time-boxed
  s.vmax_kph = 260.0;
  s.start_speed_kph = road ? 150.0 : 240.0;  // the road course's start follows a 70 m corner
  s.t_max = t_max;
  s.seed = 7;
  s.line = "centre";
  s.params = std::move(params);
  return s;
}

std::vector<sim::ParamSpec> estimation_params() {
  std::vector<sim::ParamSpec> out;
  for (const EstimationKnob& k : kEstimationKnobs) out.push_back(k.spec);
  return out;
}

EstimatorBundle attach_estimator(RaceContext& ctx) {
  const auto est = make_estimator(ctx);
  return {[est](sim::EgoObservation& o) { est->filter(o); }, [est](Summary& s) { add_estimator_metrics(*est, s); },
          [est] { return !est->config().coast_until_fix || est->localizer().initialised(); }};
}

std::vector<ScenarioModule> estimation_modules() {
  ScenarioModule m;
  m.kind = "estimation";
  m.run = run_estimation;
  m.params = driver_params(estimation_params());
  // LVMS: back straight from s ~ 1030 m, turn 1 arc from s ~ 450 m (see track::lvms()). Road
  // course: the main straight from the line to s ~ 540 m, the fast sweepers from s ~ 900 m.
  m.scenarios = {
      make("localize_lvms", "ESKF on RTK-fixed dual GNSS, 3 IMUs and wheel odometry driving LVMS at 250 km/h (clean)",
           "lvms", 30.0, {}),
      make("gnss_denial_straight", "6 s total GNSS denial on the LVMS back straight at speed", "lvms", 30.0,
           {{"denial_s", 1030.0}}),
      make("gnss_denial_turn", "6 s total GNSS denial in LVMS turn 1 at speed", "lvms", 22.0, {{"denial_s", 450.0}}),
      make("gnss_outliers", "5% multipath jumps of 2-20 m on both receivers, IMQ-weighted updates", "lvms", 30.0,
           {{"outlier_prob", 0.05}}),
      make("gnss_outliers_plain", "the same outliers with w == 1 (plain Kalman updates)", "lvms", 30.0,
           {{"outlier_prob", 0.05}, {"imq", 0.0}}),
      make("localize_road", "The same estimator on the road course (clean): braking zones, a hairpin, 13 m wide",
           "road", 40.0, {}),
      make("gnss_denial_road_straight", "6 s total GNSS denial on the road course's main straight, 130 to 230 km/h",
           "road", 40.0, {{"denial_s", 150.0}, {"denial_after", 1.0}}),
      make("gnss_denial_road_turn", "6 s total GNSS denial through the road course's fast sweepers at 150-165 km/h",
           "road", 40.0, {{"denial_s", 950.0}}),
      make("gnss_outliers_road", "5% multipath jumps of 2-20 m on the road course, IMQ-weighted updates", "road", 40.0,
           {{"outlier_prob", 0.05}}),
      make("gnss_failover_road", "NovAtel-Top silent for 5 s on the road course: Side takes over, Top returns smoothed",
           "road", 25.0, {{"top_outage_start", 10.0}, {"top_outage_duration", 5.0}}),
      make("gnss_failover", "NovAtel-Top silent for 5 s: Side takes over after 0.5 s, Top returns smoothed", "lvms",
           25.0, {{"top_outage_start", 10.0}, {"top_outage_duration", 5.0}}),
  };  // on the centreline (localisation_scenario): the denial windows are placed by its arc length
  return {m};
}

}  // namespace ars::apps
