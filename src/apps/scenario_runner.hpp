#pragma once
/// Runs scenarios and writes their results (summary, JSON, CSV log, plots). Shared by ars-sim and
/// the race demo.
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "ars/planning/min_curvature.hpp"
#include "ars/planning/offset_path.hpp"
#include "ars/planning/speed_profile.hpp"
#include "ars/sim/scenario.hpp"
#include "ars/track/track.hpp"

namespace ars::sim {
struct SimEstimatorConfig;       // ars/sim/sim_estimator.hpp
class SimEstimator;             // ars/sim/sim_estimator.hpp
class RadarPerception;           // ars/sim/radar.hpp
struct RadarPerceptionSettings;  // ars/sim/radar.hpp
class LidarPerception;           // ars/sim/lidar_perception.hpp
struct LidarPerceptionSettings;  // ars/sim/lidar_perception.hpp
}  // namespace ars::sim

namespace ars::apps {

struct Summary {
  std::string scenario;
  std::uint64_t seed = 0;
  std::string track;
  std::string controller;  ///< the race driver's lateral controller ("pp", "lmpc"), or the kind's own
  std::string status;
  std::vector<double> lap_times_s;
  double top_speed_kph = 0.0;
  double cte_min_m = 0.0, cte_max_m = 0.0;
  double heading_err_max_deg = 0.0;
  double max_lat_acc_mps2 = 0.0;
  int collisions = 0;
  int track_limit_violations = 0;
  int rejected_commands = 0;
  double sim_seconds = 0.0;
  double wall_seconds = 0.0;
  /// A kind's own figures, in insertion order: key and an already-encoded JSON value.
  std::vector<std::pair<std::string, std::string>> extra;

  void set(const std::string& key, double v);
  void set(const std::string& key, bool v);
  void set_int(const std::string& key, long long v);
  /// An object of counts, e.g. rejected measurements per reason.
  void set_counts(const std::string& key, const std::map<std::string, long long>& counts);
  /// A value the caller has encoded as JSON already (an array of event objects, ...).
  void set_json(const std::string& key, std::string encoded);
};

struct RunResult {
  Summary summary;
  sim::RunLog log;
  std::vector<std::vector<Eigen::Vector2d>> boundaries;  ///< left and right, for plots
  /// The ego's line (the raceline, a parallel line or the centreline), for plots.
  std::vector<Eigen::Vector2d> line;
  std::string line_name;
  /// Per log row: arc length, cross-track and heading error on the ego's line [m, m, rad].
  std::vector<double> line_s, line_d, line_heading_err;
  /// The ego's planned speed profile along its line: s [m] and v [km/h].
  std::vector<double> profile_s, profile_kph;
  double ideal_lap_time_s = 0.0;  ///< RaceContext::ideal_lap_time of a race run; 0 for other kinds
  /// The ACC's gap to its leader over time (radar runs with acc): t [s], gap [m] (truth, centre
  /// to centre along the track), and the target separation d_0 [m]; plotted with the commands.
  std::vector<double> acc_t, acc_gap_m;
  double acc_d0_m = 0.0;
};

/// Everything a closed-loop run on a track needs, built from a scenario: the track, the model, the
/// simulator with the ego car on its line just behind the start and the opponents placed, the
/// centreline speed profile (the opponents') and the ego's line with its own profile. Modules
/// add their sensor tasks to `sim` before running it.
struct RaceContext {
  sim::Scenario scenario;
  track::Track track;
  model::DynamicSingleTrack model;  ///< what the estimator and the controllers assume
  planning::SpeedProfile profile;   ///< along the centreline (opponents, centreline runs)
  std::unique_ptr<sim::Simulator> sim;
  std::optional<track::Track> line;  ///< the ego's line (scenario.line); empty: the centreline
  planning::SpeedProfile line_profile;  ///< the ego's speed profile along path()
  /// What the simulator drives: model with scenario.plant applied (the same without overrides).
  model::DynamicSingleTrack plant{};
  /// [s] path()'s lap at the plant's own tyre peak (tyre_limit_settings, margin 1, 360 km/h cap),
  /// the figure ars-raceline prints for the same car and line.
  double ideal_lap_time = 0.0;

  [[nodiscard]] const track::Track& path() const { return line ? *line : track; }
};
[[nodiscard]] std::unique_ptr<RaceContext> prepare_race(const sim::Scenario& sc);
using sim::sim_settings;  // (ars/sim/scenario.hpp)
/// The common summary keys of a finished run (laps, speeds, errors, events) and its log.
[[nodiscard]] RunResult summarize(const RaceContext& ctx, sim::RunStatus status);

/// A driver for a race run and what it adds to the summary when the run ends.
struct DriverBundle {
  std::function<sim::Command(const sim::EgoObservation&)> drive;
  std::function<void(Summary&)> finish;
  std::function<void(double)> set_speed_cap;  ///< [m/s], the longitudinal controller's cap (ACC, race control)
  std::function<double()> grip_scale;  ///< the grip scale of the profile being driven (1: the main one)
};
/// The lateral and longitudinal driver named by scenario.controller (control module).
[[nodiscard]] DriverBundle make_race_driver(RaceContext& ctx);
/// The same driver on a local plan: ctx.path() shifted by the Frenet planner's offsets. `path`
/// must outlive the bundle (the driver holds it by reference).
[[nodiscard]] DriverBundle make_race_driver(RaceContext& ctx, const planning::OffsetPath<track::Track>& path);

/// A race run (kind "race", and the base of the time trials): the driver of make_race_driver,
/// the estimator when the scenario asks for it, and `monitor` (may be empty) called with the
/// ground-truth observation every control tick. Adds ideal_lap_time_s to the summary.
[[nodiscard]] RunResult run_race(const sim::Scenario& sc,
                                 const std::function<void(const sim::EgoObservation&)>& monitor = {},
                                 const std::function<sim::Command(const sim::Command&, const sim::EgoObservation&)>& actuate = {});

/// sc.params[key], or `fallback` where the scenario does not set it (control_runs.cpp).
[[nodiscard]] double param(const sim::Scenario& sc, const char* key, double fallback);
/// The race driver's knobs for racing a plant it does not know: the LMPC's traction control at
/// 90 % of the slip peak and grip adaptation from a cautious start (the time trials', issue 12).
[[nodiscard]] std::map<std::string, double> grip_adaptive_params();
/// Whether `key` is one of the race driver's tuning knobs in scenario.params (control_runs.cpp).
[[nodiscard]] bool is_driver_knob(const std::string& key);
using ParamType = sim::ParamSpec::Type;
/// `own` followed by the race driver's knobs: the params of a kind whose runner drives with it.
[[nodiscard]] std::vector<sim::ParamSpec> driver_params(std::vector<sim::ParamSpec> own = {});
/// The estimator's knobs in scenario.params (estimation_runs.cpp), for kinds that run it.
[[nodiscard]] std::vector<sim::ParamSpec> estimation_params();

/// A state estimator attached to a race run (estimation module): it adds its sensor tasks to
/// the simulator, and `filter` replaces the ground truth in the driver's observation by the
/// estimate.
struct EstimatorBundle {
  std::function<void(sim::EgoObservation&)> filter;
  std::function<void(Summary&)> finish;
  /// False while the race loops must coast (coast_command): with the estimator knob
  /// coast_until_fix, until the filter's first fix.
  std::function<bool()> ready;
};
/// The command of a car whose estimate is not up yet: throttle and brake off, steering centred,
/// the gear held.
[[nodiscard]] sim::Command coast_command(const sim::EgoObservation& o);
[[nodiscard]] EstimatorBundle attach_estimator(RaceContext& ctx);
/// The loop of run_race on a context already prepared, with its driver and estimator (est may
/// be empty): `monitor` sees the ground truth every control tick before the driver runs (a
/// kind's runner sets the driver's speed cap there), the driver sees the estimate, `actuate`
/// the truth. The summary gets the driver's and estimator's keys, the ideal and planned laps.
[[nodiscard]] RunResult drive_race(RaceContext& ctx, DriverBundle& driver, EstimatorBundle& est,
                                   const std::function<void(const sim::EgoObservation&)>& monitor = {},
                                   const std::function<sim::Command(const sim::Command&, const sim::EgoObservation&)>& actuate = {});
/// The simulated front and rear radars, the detection pipeline and the tracker of a race run
/// (perception module), as a 20 Hz task of ctx.sim. On the estimate: the radar frames are placed
/// from the estimate the driver got (the truth until the estimator's first fix).
struct PerceptionBundle {
  std::shared_ptr<sim::RadarPerception> perception;
  /// The three LiDARs whose boxes go into the same tracker (attach_perception with LiDAR
  /// settings), or null.
  std::shared_ptr<sim::LidarPerception> lidar;
  /// Call every control tick with the ground truth and the estimate (after est.filter).
  std::function<void(const sim::EgoObservation& truth, const sim::EgoObservation& seen)> observe;
};
[[nodiscard]] PerceptionBundle attach_perception(RaceContext& ctx, const sim::RadarPerceptionSettings& ps, bool on_estimate);
/// The same with the three LiDARs (ARS3's radar-LiDAR perception, sim/lidar_perception.hpp):
/// their 10 Hz sweeps' boxes go into the radar's tracker, which then expects tracks in their
/// fields of view too (the full circle: a car beside the ego, between the radars' fields of
/// view, is seen). `t_max` [s] sizes the LiDAR metrics' per-box samples.
[[nodiscard]] PerceptionBundle attach_perception(RaceContext& ctx, const sim::RadarPerceptionSettings& ps, bool on_estimate,
                                                 const sim::LidarPerceptionSettings& ls, double t_max);
/// The estimator configuration a race run's scenario asks for (its params), as attach_estimator
/// uses it: the DDS simulator bridge builds the same sensors from it.
[[nodiscard]] sim::SimEstimatorConfig estimator_config(const sim::Scenario& sc);

/// The estimator's figures (errors, NEES, jerk, rejections, failover) into a summary.
void add_estimator_metrics(const sim::SimEstimator& est, Summary& s);

/// A module's scenarios and the runner for their kind.
struct ScenarioModule {
  std::string kind;
  std::vector<sim::Scenario> scenarios;
  std::function<RunResult(const sim::Scenario&)> run;
  /// Every key the kind accepts under `params`; run_scenario refuses any other (param_problems).
  std::vector<sim::ParamSpec> params;
};
/// Every module's, in listing order (built once).
[[nodiscard]] const std::vector<ScenarioModule>& all_modules();
/// sc.params checked against the table of sc.kind (param_problems), or the unknown kind named;
/// empty when all is well.
[[nodiscard]] std::string scenario_param_problems(const sim::Scenario& sc);
/// One per module, each defined in its own file (control_runs.cpp, estimation_runs.cpp,
/// perception_runs.cpp).
[[nodiscard]] std::vector<ScenarioModule> control_modules();
[[nodiscard]] std::vector<ScenarioModule> estimation_modules();
[[nodiscard]] std::vector<ScenarioModule> perception_modules();
[[nodiscard]] std::vector<ScenarioModule> h2h_modules();  ///< head to head: the Frenet planner in the loop
[[nodiscard]] std::vector<ScenarioModule> can_modules();  ///< empty without ars::can
[[nodiscard]] std::vector<ScenarioModule> lidar_modules();  ///< LiDAR localisation (lidar_runs.cpp)
[[nodiscard]] std::vector<ScenarioModule> smoother_modules();  ///< empty without ars::smoother

/// The ego's speed profile along path() re-planned at lower grip: scale x the scenario's margin
/// (or mu), for scales 0.96 down to 0.76 (RaceDriver::set_grip_profiles).
[[nodiscard]] std::vector<std::pair<double, planning::SpeedProfile>> grip_profiles(const RaceContext& ctx);
/// The scenario's speed-profile limits for a car: its tyres at grip_margin, or the uniform mu
/// with its downforce and drag.
[[nodiscard]] planning::VelocityProfileSettings profile_limits(const sim::Scenario& sc, const model::VehicleParams& p);
/// The same at `grip_scale` of the scenario's grip (its grip_margin or mu times the scale; a
/// margin no lower than planning::kGripMarginMin): the limits of the driver's grip-adapted plans.
[[nodiscard]] planning::VelocityProfileSettings profile_limits(const sim::Scenario& sc, const model::VehicleParams& p,
                                                               double grip_scale);

/// The minimum-curvature settings the race scenarios plan their raceline with, the same as
/// `ars-raceline TRACK --vehicle av24 --iterative` for that car: iterative, width = car + 1 m.
[[nodiscard]] planning::MinCurvatureSettings raceline_settings(const model::VehicleParams& p);

/// Vehicle parameters by preset name ("av24") or YAML file (needs ars::io); throws InputError.
[[nodiscard]] model::VehicleParams load_vehicle(const std::string& preset_or_file);

/// A scenario of kind "race" with the common fields set (the rest at their defaults).
[[nodiscard]] sim::Scenario make_scenario(std::string name, std::string description, std::string track, int laps,
                                          double vmax_kph);

/// A time-boxed localisation run of `kind` (the estimation, LiDAR and smoother modules'): pure
/// pursuit on the centreline at up to 260 km/h from a rolling start (240 km/h, 150 on the road
/// course, whose start follows a 70 m corner), estimator in the loop, seed 7, t_max [s].
[[nodiscard]] sim::Scenario localisation_scenario(std::string kind, std::string name, std::string description,
                                                  std::string track, double t_max, std::map<std::string, double> params);

/// Built-in scenarios, in listing order.
[[nodiscard]] const std::vector<sim::Scenario>& builtin_scenarios();
/// A built-in scenario by name, or a YAML scenario file path; throws InputError otherwise.
[[nodiscard]] sim::Scenario find_scenario(const std::string& name_or_file);

[[nodiscard]] RunResult run_scenario(const sim::Scenario& sc);

/// A number as the JSON outputs write it (6 significant digits by default), null for a
/// non-finite one.
[[nodiscard]] std::string json_number(double v, int digits = 6);

/// One JSON object with the keys documented in the README.
[[nodiscard]] std::string to_json(const Summary& s);
/// A human-readable table.
[[nodiscard]] std::string to_table(const Summary& s);
/// Prints the summary to stdout: one JSON object, or the table.
void print_summary(const Summary& s, bool json);
/// Writes log.csv, summary.json and the SVG plots into dir; returns the written files. With
/// `compare` (the same scenario under another controller), the cross-track-error plot shows both,
/// as the paper's "Cross-Track Errors" figure does for PP and LMPC.
std::vector<std::filesystem::path> write_outputs(const RunResult& r, const std::filesystem::path& dir,
                                                 const RunResult* compare = nullptr);

}  // namespace ars::apps
