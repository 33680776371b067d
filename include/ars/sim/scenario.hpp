#pragma once
/// @file scenario.hpp
/// A named, seeded closed-loop experiment: track, vehicle, driver limits, opponents and stop
/// conditions. Plain data, so scenarios can be defined in code or read from YAML (ars::io).
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "ars/sim/simulator.hpp"

namespace ars::sim {

struct Scenario {
  std::string name;
  std::string description;
  /// Which experiment runs: "race" (laps with the chosen controller) or a module's own kind
  /// ("estimation", "radar", "abs", ...), each with its own runner in the scenario tool.
  std::string kind = "race";
  std::string controller = "pp";    ///< lateral controller: "pp" (pure pursuit) or "lmpc"
  bool estimator = false;           ///< drive on the state estimate instead of ground truth
  std::string track = "lvms";       ///< embedded track name or racetrack-database CSV path
  std::string vehicle = "av24";     ///< vehicle preset name or YAML parameter file
  int laps = 2;
  double vmax_kph = 250.0;          ///< race-control speed cap [km/h]
  double start_speed_kph = 100.0;   ///< rolling start on the line [km/h]
  /// Friction ratio the speed profile plans with [-]. The AV-24 rear tyre peaks at 0.77; pure
  /// pursuit's lag through corners needs the remaining margin on flat road courses.
  double mu = 0.6;
  double ax_max = 8.0;              ///< profile acceleration limit [m/s^2]
  double ax_min = -12.0;            ///< profile braking limit [m/s^2]
  double t_max = 600.0;             ///< [s]
  std::uint64_t seed = 0;
  double dt = 1e-3;                 ///< [s]
  double control_rate_hz = 100.0;   ///< [Hz]
  double actuation_latency = 0.01;  ///< [s]
  std::vector<OpponentSpec> opponents;
  /// Knobs of a kind's experiment (denial start, outlier rate, ...), by name, in SI units. The
  /// runner of that kind documents and validates them; unknown names are an error there.
  std::map<std::string, double> params;
};

}  // namespace ars::sim
