#pragma once
/// Runs scenarios and writes their results (summary, JSON, CSV log, plots). Shared by ars-sim and
/// the race demo.
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "ars/sim/scenario.hpp"

namespace ars::apps {

struct Summary {
  std::string scenario;
  std::uint64_t seed = 0;
  std::string track;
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
};

struct RunResult {
  Summary summary;
  sim::RunLog log;
  std::vector<std::vector<Eigen::Vector2d>> boundaries;  ///< left and right, for plots
};

/// Vehicle parameters by preset name ("av24") or YAML file (needs ars::io); throws InputError.
[[nodiscard]] model::VehicleParams load_vehicle(const std::string& preset_or_file);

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
/// Writes log.csv, summary.json and the SVG plots into dir; returns the written files.
std::vector<std::filesystem::path> write_outputs(const RunResult& r, const std::filesystem::path& dir);

}  // namespace ars::apps
