#pragma once
/// The command lines of ars-raceline, ars-race-demo and ars-sim, parsed apart from running
/// them: the tools, the bad-input tests and the CLI fuzzer share these. Every numeric option has
/// its range in one table (OptionSpec), which the generated range page lists; each parser
/// throws std::invalid_argument naming the option and never touches a file.
#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "ars/planning/min_curvature.hpp"
#include "ars/sim/scenario.hpp"
#include "cli.hpp"
#include "sweep.hpp"

namespace ars::apps {

inline constexpr std::array kRacelineOptions{
    OptionSpec{"--width", 0.1, 20.0, "m", "optimisation width (default: the vehicle's width + 1 m)"},
    OptionSpec{"--kappa-max", 1e-3, 2.0, "1/m", "curvature limit of the line"},
    OptionSpec{"--step", 0.1, 100.0, "m", "optimisation step"},
    OptionSpec{"--step-out", 0.05, 100.0, "m", "output step"},
    OptionSpec{"--smooth", 0.0, 1000.0, "m", "reference smoothing length (0: the centreline as is)"},
    OptionSpec{"--step-prep", 0.05, 100.0, "m", "resampling step of the reference before smoothing"},
    OptionSpec{"--mu", 0.05, 3.0, "", "a uniform friction ratio for the vehicle (needs a --vehicle model)"},
    OptionSpec{"--margin", planning::kGripMarginMin, planning::kGripMarginMax, "",
               "the vehicle's own tyres at this share of their peak (needs a --vehicle model)"},
};

inline constexpr std::array kRaceDemoOptions{
    OptionSpec{"--laps", 1, 100, "", "laps to drive", true},
    OptionSpec{"--vmax", 10.0, 400.0, "km/h", "race-control speed cap"},
    OptionSpec{"--mu", 0.1, 1.5, "", "friction ratio the speed profile plans with"},
    OptionSpec{"--seed", 0, 9e15, "", "seed of the sensor noise and the opponents", true},
};

inline constexpr std::array kSimOptions{
    OptionSpec{"--seed", 0, 9e15, "", "run, export-sensors: the scenario's seed", true},
    OptionSpec{"--duration", 1e-3, 86400.0, "s", "export-sensors: simulated time (no lap limit)"},
    OptionSpec{"--threads", 1, 256, "", "sweep: worker threads", true},
};

/// The entry of `table` named `name` (a programming error if there is none).
template <std::size_t N>
[[nodiscard]] const OptionSpec& option(const std::array<OptionSpec, N>& table, std::string_view name) {
  for (const OptionSpec& o : table)
    if (name == o.name) return o;
  throw std::logic_error("no option table entry for " + std::string(name));
}

struct RacelineArgs {
  std::string track, out, vehicle = "tum_default";
  bool vehicle_given = false;
  planning::MinCurvatureSettings settings{};
  std::optional<double> width, mu, margin;
  bool help = false;
};
/// ars-raceline TRACK -o FILE [options]; the usage text is kRacelineUsage.
[[nodiscard]] RacelineArgs parse_raceline_args(Args& args);
extern const char* const kRacelineUsage;

struct RaceDemoArgs {
  sim::Scenario scenario;
  std::string out = "out";
  bool json = false;
  bool help = false;
};
/// ars-race-demo [options] over `base` (the demo scenario).
[[nodiscard]] RaceDemoArgs parse_race_demo_args(Args& args, sim::Scenario base);
extern const char* const kRaceDemoUsage;

struct SimArgs {
  std::string command;  ///< list, run, export-sensors, sweep, sweep-merge, help
  std::string target;   ///< the scenario name or file (run, export-sensors)
  std::optional<std::uint64_t> seed;
  std::optional<double> duration;  ///< [s]
  std::string out;
  std::string params_file;  ///< run: a scenario-format YAML whose params are set over the scenario's
  bool json = false;
  SweepSettings sweep{};
  std::vector<std::string> merge_files;
};
[[nodiscard]] SimArgs parse_sim_args(Args& args);
extern const char* const kSimUsage;
/// ars-sim run --params FILE: the `params` of FILE, a scenario-format YAML file (the params overlay
/// ars-tune writes, or any scenario file), set over sc.params; every other key of FILE is read and
/// checked but not applied. Throws InputError naming the file (and without ars::io). The knobs are
/// checked against sc's kind when the scenario runs.
void apply_params_file(sim::Scenario& sc, const std::string& file);

}  // namespace ars::apps
