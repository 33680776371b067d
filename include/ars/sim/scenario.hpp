#pragma once
/// @file scenario.hpp
/// A named, seeded closed-loop experiment: track, vehicle, driver limits, opponents and stop
/// conditions. Plain data, so scenarios can be defined in code or read from YAML (ars::io).
#include <cmath>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "ars/core/range_check.hpp"
#include "ars/planning/speed_profile.hpp"
#include "ars/sim/simulator.hpp"

namespace ars::sim {

/// How the simulated car differs from the model the estimator and the controllers assume. The
/// defaults are no difference; scenario YAML sets them under `plant:`. Ranges are checked by
/// plant_params below.
struct PlantOverrides {
  double tyre_peak_scale = 1.0;            ///< D0 of all four Magic Formula curves [-], 0.5 .. 1.5
  double mass_scale = 1.0;                 ///< mass and yaw inertia [-], 0.5 .. 2
  double cornering_stiffness_scale = 1.0;  ///< B C D of the lateral curves [-], 0.5 .. 1.5
  double extra_latency = 0.0;              ///< actuation latency on top of the scenario's [s], 0 .. 0.2
  double steering_offset = 0.0;            ///< added to the road-wheel angle the car gets [rad], |.| <= 0.05
  /// The range table (the ranges above), into rc.
  void check(RangeCheck& rc) const {
    rc("plant.tyre_peak_scale", tyre_peak_scale, 0.5, 1.5)("plant.mass_scale", mass_scale, 0.5, 2.0)(
        "plant.cornering_stiffness_scale", cornering_stiffness_scale, 0.5, 1.5)(
        "plant.extra_latency", extra_latency, 0.0, 0.2, "s")("plant.steering_offset", steering_offset, -0.05, 0.05, "rad");
  }
  [[nodiscard]] bool nominal() const {
    return tyre_peak_scale == 1.0 && mass_scale == 1.0 && cornering_stiffness_scale == 1.0 &&
           extra_latency == 0.0 && steering_offset == 0.0;
  }
};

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
  /// The line the race driver follows: "raceline" (minimum curvature, planned at start-up),
  /// "centre", "inside" or "outside" (the parallel racelines), or the path of a trajectory CSV
  /// written by ars-raceline (its speed profile is used as it is).
  std::string line = "raceline";
  /// > 0: plan the speed profile at this share of the tyres' own peak (tyre_limit_settings in
  /// planning/speed_profile.hpp; 0.5 .. 1), ignoring mu, ax_max and ax_min. 0: use those.
  double grip_margin = 0.0;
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
  PlantOverrides plant{};
  /// Knobs of a kind's experiment (denial start, outlier rate, ...), by name, in SI units. The
  /// runner of that kind documents and validates them; unknown names are an error there.
  std::map<std::string, double> params;
};

/// One knob a scenario may set under `params`, as the runner of a kind declares it: the table is
/// what param_problems checks and what the generated range page (docs/ranges.md) lists.
struct ParamSpec {
  enum class Type { Real, Integer, Flag };
  const char* name;
  double lo, hi;     ///< accepted range, inclusive (a flag's is 0 .. 1)
  const char* unit;  ///< "" for a ratio or a count
  const char* what;
  Type type = Type::Real;
};

/// Every problem of sc.params against `known`, "; "-separated (empty when there is none): a
/// name that is not known (the known names are listed), a value outside its range, a flag that
/// is not 0 or 1, a count that is not whole. Keys are named as the scenario file writes them.
[[nodiscard]] inline std::string param_problems(const Scenario& sc, const std::vector<ParamSpec>& known) {
  std::string out;
  const auto add = [&](const std::string& m) { out += (out.empty() ? "" : "; ") + m; };
  for (const auto& [key, v] : sc.params) {
    const ParamSpec* spec = nullptr;
    for (const ParamSpec& k : known)
      if (key == k.name) spec = &k;
    if (spec == nullptr) {
      std::string names;
      for (const ParamSpec& k : known) names += (names.empty() ? "" : ", ") + std::string(k.name);
      add("unknown key 'params." + key + "' for kind '" + sc.kind + "' (known: " + (names.empty() ? "none" : names) + ")");
      continue;
    }
    RangeCheck rc;
    rc(("params." + key).c_str(), v, spec->lo, spec->hi, spec->unit);
    if (!rc.ok()) add(rc.errors());
    else if (spec->type == ParamSpec::Type::Flag && v != 0.0 && v != 1.0)
      add("params." + key + " is a flag: 0 or 1");
    else if (spec->type == ParamSpec::Type::Integer && v != std::floor(v))
      add("params." + key + " must be a whole number");
  }
  return out;
}

/// The simulator settings a scenario asks for (step, rates, latency, seed, stop conditions; the
/// plant's extra latency is the runner's to add). SimSettings::validate() holds their ranges.
[[nodiscard]] inline SimSettings sim_settings(const Scenario& sc) {
  SimSettings ss;
  ss.dt = sc.dt;
  ss.control_rate_hz = sc.control_rate_hz;
  ss.actuation_latency = sc.actuation_latency;
  ss.seed = sc.seed;
  ss.t_max = sc.t_max;
  ss.laps = sc.laps;
  return ss;
}

/// An opponent's ranges, its keys under `prefix` (opponents.N in a scenario file).
inline void check_opponent(const OpponentSpec& o, const std::string& prefix, RangeCheck& rc) {
  rc((prefix + ".s0").c_str(), o.s0, -1e5, 1e5, "m")((prefix + ".lateral_offset").c_str(), o.lateral_offset, -100.0, 100.0, "m")(
      (prefix + ".speed_scale").c_str(), o.speed_scale, 0.0, 2.0)((prefix + ".length").c_str(), o.length, 0.2, 10.0, "m")(
      (prefix + ".width").c_str(), o.width, 0.1, 3.0, "m");
}

/// At most this many opponents in a scenario: a full grid is 33 cars.
inline constexpr std::size_t kMaxOpponents = 64;

/// Every numeric key of a scenario against its range, by the key a scenario file uses: the
/// profile's limits here, the simulator's (SimSettings::check), the plant's, the opponents'.
/// The kinds' own `params` are checked against their tables (param_problems) by the runner.
inline void check_scenario(const Scenario& s, RangeCheck& rc) {
  rc("vmax_kph", s.vmax_kph, 1.0, 3.6 * planning::kMaxSpeedCap, "km/h")(
      "start_speed_kph", s.start_speed_kph, 0.1, 3.6 * planning::kMaxSpeedCap, "km/h")("mu", s.mu, 0.05, 3.0)(
      "ax_max", s.ax_max, 0.1, 30.0, "m/s^2")("ax_min", s.ax_min, -60.0, -0.1, "m/s^2")(
      "seed", static_cast<double>(s.seed), 0.0, 9e15);
  if (s.grip_margin != 0.0) rc("grip_margin", s.grip_margin, planning::kGripMarginMin, planning::kGripMarginMax);
  sim_settings(s).check(rc);
  s.plant.check(rc);
  if (s.opponents.size() > kMaxOpponents)
    rc.fail("opponents lists " + std::to_string(s.opponents.size()) + " cars; the limit is " + std::to_string(kMaxOpponents));
  for (std::size_t i = 0; i < s.opponents.size() && i < kMaxOpponents; ++i)
    check_opponent(s.opponents[i], "opponents." + std::to_string(i), rc);
}

/// The plant's vehicle parameters: `nominal` with the overrides applied. Throws InputError naming
/// an override outside its range. The cornering stiffness of a Magic Formula curve is B C D, so
/// with D scaled by the peak factor, B is scaled by (stiffness factor / peak factor).
[[nodiscard]] inline model::VehicleParams plant_params(model::VehicleParams p, const PlantOverrides& o) {
  RangeCheck rc;
  o.check(rc);
  if (!rc.ok()) throw InputError(rc.errors());
  for (model::MagicFormula* mf : {&p.tyre_lat_front, &p.tyre_lat_rear, &p.tyre_lon_front, &p.tyre_lon_rear})
    mf->D0 *= o.tyre_peak_scale;
  for (model::MagicFormula* mf : {&p.tyre_lat_front, &p.tyre_lat_rear})
    mf->B *= o.cornering_stiffness_scale / o.tyre_peak_scale;
  p.mass *= o.mass_scale;
  p.Iz *= o.mass_scale;
  p.validate();
  return p;
}

}  // namespace ars::sim
