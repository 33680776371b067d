// LiDAR module of the scenario tool (issue 17): localisation with the three simulated Iris
// LiDARs registered against a surveyed prior map and fused into the ESKF
// (ars/sim/lidar_localization.hpp), through a long GNSS denial at race speed. Each run is
// repeated without the LiDAR (the same seed, sensors and denial) for comparison, and the
// summary carries both: the LiDAR's figures under their own keys, the comparison's under
// no_lidar_*.
#include <cmath>
#include <memory>
#include <string>

#include "ars/core/error.hpp"
#include "ars/sim/lidar_localization.hpp"
#include "ars/sim/sim_estimator.hpp"
#include "scenario_runner.hpp"

namespace ars::apps {

namespace {

/// The LiDAR knobs a scenario may set in `params` (SI units, flags 0/1).
struct LidarKnobs {
  bool lidar = true;    ///< LiDAR in the fusion (0: the comparison run alone)
  bool compare = true;  ///< also run without the LiDAR and report no_lidar_*
  sim::LidarLocalizationSettings settings{};
  estimation::PoseFusionSettings pose{};
};

struct LidarKnob {
  sim::ParamSpec spec;
  void (*apply)(LidarKnobs&, double);
};
const LidarKnob kLidarKnobs[] = {
    {{"lidar", 0, 1, "", "LiDAR map registration in the fusion", ParamType::Flag}, [](LidarKnobs& k, double v) { k.lidar = v != 0.0; }},
    {{"lidar_compare", 0, 1, "", "also run without the LiDAR (no_lidar_* keys)", ParamType::Flag},
     [](LidarKnobs& k, double v) { k.compare = v != 0.0; }},
    {{"lidar_lines", 2, 4096, "", "scan lines per sensor", ParamType::Integer},
     [](LidarKnobs& k, double v) { k.settings.lines = static_cast<int>(v); }},
    {{"lidar_latency", 0.0, 0.4, "s", "sweep end to fusion"}, [](LidarKnobs& k, double v) { k.settings.latency = v; }},
    {{"lidar_survey_spacing", 0.5, 100.0, "m", "map survey stations along the centreline"},
     [](LidarKnobs& k, double v) { k.settings.survey_spacing = v; }},
    {{"lidar_cov_scale", 1.0, 1e6, "", "variance multiplier on the registration's covariance"},
     [](LidarKnobs& k, double v) { k.pose.covariance_scale = v; }},
    {{"lidar_min_std_position", 1e-4, 10.0, "m", "position std dev floor of a LiDAR pose"},
     [](LidarKnobs& k, double v) { k.pose.min_std_position = v; }},
    {{"lidar_min_std_rotation", 1e-6, 1.0, "rad", "rotation std dev floor of a LiDAR pose"},
     [](LidarKnobs& k, double v) { k.pose.min_std_rotation = v; }},
};

LidarKnobs knobs_from(const sim::Scenario& sc) {
  LidarKnobs k;
  for (const LidarKnob& kn : kLidarKnobs)
    if (const auto it = sc.params.find(kn.spec.name); it != sc.params.end()) kn.apply(k, it->second);
  return k;
}

struct LidarRun {
  RunResult result;
  std::shared_ptr<sim::SimEstimator> est;
  std::shared_ptr<sim::LidarLocalization> lidar;  ///< empty without the LiDAR
};

/// One time-boxed run on the estimate, with or without the LiDAR.
LidarRun run_once(const sim::Scenario& sc, const LidarKnobs& k, bool with_lidar) {
  const auto ctx = prepare_race(sc);
  DriverBundle driver = make_race_driver(*ctx);
  sim::SimEstimatorConfig cfg = estimator_config(sc);
  cfg.pose = k.pose;
  LidarRun out;
  out.est = std::make_shared<sim::SimEstimator>(*ctx->sim, ctx->track, ctx->model, cfg, sc.seed);
  if (with_lidar)
    out.lidar = std::make_shared<sim::LidarLocalization>(*ctx->sim, ctx->track, *out.est, k.settings, sc.seed);
  sim::EgoObservation seen;
  sim::RunStatus status = ctx->sim->run([&](const sim::EgoObservation& o) {
    seen = o;
    out.est->filter(seen);
    if (out.est->config().coast_until_fix && !out.est->localizer().initialised()) return coast_command(o);
    return driver.drive(seen);
  });
  if (status == sim::RunStatus::TimeLimit) status = sim::RunStatus::Completed;
  out.result = summarize(*ctx, status);
  if (driver.finish) driver.finish(out.result.summary);
  add_estimator_metrics(*out.est, out.result.summary);
  return out;
}

void add_lidar_keys(const sim::LidarLocalization& l, Summary& s) {
  const sim::LidarLocalizationStats& st = l.stats();
  s.set_int("lidar_sweeps", st.sweeps);
  s.set_int("lidar_registered", st.registered);
  s.set_int("lidar_degenerate", st.degenerate);
  s.set_int("lidar_fused", st.fused);
  s.set_int("lidar_before_init", st.before_init);
  s.set_int("lidar_dropped_queue_full", st.dropped_queue_full);
  s.set_counts("lidar_failed", st.failed);
  s.set_counts("lidar_rejected", st.rejected);
  s.set("lidar_reg_lon_rmse_m", st.reg_lon.rmse());
  s.set("lidar_reg_lon_max_m", st.reg_lon.max);
  s.set("lidar_reg_lat_rmse_m", st.reg_lat.rmse());
  s.set("lidar_reg_lat_max_m", st.reg_lat.max);
  s.set("lidar_reg_yaw_rmse_deg", st.reg_yaw.rmse() * 180.0 / kPi);
  s.set("lidar_reg_yaw_max_deg", st.reg_yaw.max * 180.0 / kPi);
  s.set("lidar_reg_nees_mean", st.reg_nees.mean());
  s.set("lidar_reg_nees_in_band_fraction", st.reg_nees.fraction_inside());
  s.set("lidar_reg_ms_mean", st.reg_ms_mean());
  s.set("lidar_reg_ms_max", st.reg_ms_max);
  s.set_int("lidar_map_points", static_cast<long long>(st.map_points));
  s.set_int("lidar_map_voxels", static_cast<long long>(st.map_voxels));
  s.set("lidar_map_build_s", st.map_build_s);
}

RunResult run_lidar_localize(const sim::Scenario& sc) {
  const LidarKnobs k = knobs_from(sc);
  LidarRun main = run_once(sc, k, k.lidar);
  if (main.lidar) add_lidar_keys(*main.lidar, main.result.summary);
  if (k.lidar && k.compare) {
    const LidarRun ref = run_once(sc, k, false);
    const sim::SimEstimatorMetrics& m = ref.est->metrics();
    Summary& s = main.result.summary;
    s.set_json("no_lidar_status", "\"" + ref.result.summary.status + "\"");
    s.set("no_lidar_max_lat_err_m", m.lat.max);
    s.set("no_lidar_max_lon_err_m", m.lon.max);
    s.set("no_lidar_max_pos_dev_m", m.pos.max);
    s.set("no_lidar_max_yaw_err_deg", m.yaw.max * 180.0 / kPi);
    s.set("no_lidar_pos_rmse_m", m.pos.rmse());
    s.set_int("no_lidar_track_limit_violations", ref.result.summary.track_limit_violations);
  }
  return std::move(main.result);
}

sim::Scenario make_lidar_scenario(std::string name, std::string description, std::string track, double t_max,
                                  std::map<std::string, double> params) {
  return localisation_scenario("lidar_localize", std::move(name), std::move(description), std::move(track), t_max,
                               std::move(params));
}

}  // namespace

std::vector<ScenarioModule> lidar_modules() {
  ScenarioModule m;
  m.kind = "lidar_localize";
  m.run = run_lidar_localize;
  std::vector<sim::ParamSpec> own = estimation_params();
  for (const LidarKnob& k : kLidarKnobs) own.push_back(k.spec);
  m.params = driver_params(own);
  // GNSS off from t = 5 s for 30 s at race speed; 5 s after it to see the return.
  const std::map<std::string, double> denial{{"denial_start_t", 5.0}, {"denial_duration", 30.0}};
  m.scenarios = {
      make_lidar_scenario("lidar_localize_lvms",
           "LiDAR map registration, IMU and wheel odometry through 30 s of GNSS denial at 240-260 km/h on LVMS "
           "(walls, pit-wall gaps, light poles, the gantry); the same run without LiDAR for comparison",
           "lvms", 40.0, denial),
      make_lidar_scenario("lidar_localize_road",
           "LiDAR map registration, IMU and wheel odometry through 30 s of GNSS denial on the road course; the "
           "same run without LiDAR for comparison",
           "road", 40.0, denial),
      make_lidar_scenario("gnss_yaw_jumps_road",
                          "Three 2 deg jumps of the GNSS dual-antenna heading (3 s each, the paper's up to three "
                          "a lap) on the road course, GNSS otherwise good, the heading weighed by its Mahalanobis "
                          "distance; with LiDAR in the fusion, and without",
                          "road", 40.0, {{"yaw_jumps", 3}, {"yaw_jump_deg", 2.0}, {"imq_heading_sigma", 3.0}}),
  };
  return {m};
}

}  // namespace ars::apps
