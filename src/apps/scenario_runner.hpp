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

#include "ars/planning/speed_profile.hpp"
#include "ars/sim/scenario.hpp"
#include "ars/track/track.hpp"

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
};

/// Everything a closed-loop run on a track needs, built from a scenario: the track, the model, the
/// simulator with the ego car on the start line and the opponents placed, and the centreline
/// speed profile. Modules add their sensor tasks to `sim` before running it.
struct RaceContext {
  sim::Scenario scenario;
  track::Track track;
  model::DynamicSingleTrack model;
  planning::SpeedProfile profile;
  std::unique_ptr<sim::Simulator> sim;
};
[[nodiscard]] std::unique_ptr<RaceContext> prepare_race(const sim::Scenario& sc);
/// The simulator settings a scenario asks for (step, rates, latency, seed, stop conditions).
[[nodiscard]] sim::SimSettings sim_settings(const sim::Scenario& sc);
/// The common summary keys of a finished run (laps, speeds, errors, events) and its log.
[[nodiscard]] RunResult summarize(const RaceContext& ctx, sim::RunStatus status);

/// A driver for a race run and what it adds to the summary when the run ends.
struct DriverBundle {
  std::function<sim::Command(const sim::EgoObservation&)> drive;
  std::function<void(Summary&)> finish;
};
/// The lateral and longitudinal driver named by scenario.controller (control module).
[[nodiscard]] DriverBundle make_race_driver(RaceContext& ctx);

/// A state estimator attached to a race run (estimation module): it adds its sensor tasks to
/// the simulator, and `filter` replaces the ground truth in the driver's observation by the
/// estimate.
struct EstimatorBundle {
  std::function<void(sim::EgoObservation&)> filter;
  std::function<void(Summary&)> finish;
};
[[nodiscard]] EstimatorBundle attach_estimator(RaceContext& ctx);

/// A module's scenarios and the runner for their kind.
struct ScenarioModule {
  std::string kind;
  std::vector<sim::Scenario> scenarios;
  std::function<RunResult(const sim::Scenario&)> run;
};
/// One per module, each defined in its own file (control_runs.cpp, estimation_runs.cpp,
/// perception_runs.cpp).
[[nodiscard]] std::vector<ScenarioModule> control_modules();
[[nodiscard]] std::vector<ScenarioModule> estimation_modules();
[[nodiscard]] std::vector<ScenarioModule> perception_modules();

/// Vehicle parameters by preset name ("av24") or YAML file (needs ars::io); throws InputError.
[[nodiscard]] model::VehicleParams load_vehicle(const std::string& preset_or_file);

/// A scenario of kind "race" with the common fields set (the rest at their defaults).
[[nodiscard]] sim::Scenario make_scenario(std::string name, std::string description, std::string track, int laps,
                                          double vmax_kph);

/// Built-in scenarios, in listing order.
[[nodiscard]] const std::vector<sim::Scenario>& builtin_scenarios();
/// A built-in scenario by name, or a YAML scenario file path; throws InputError otherwise.
[[nodiscard]] sim::Scenario find_scenario(const std::string& name_or_file);

[[nodiscard]] RunResult run_scenario(const sim::Scenario& sc);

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
