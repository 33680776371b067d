// Command-line parsing of the ars tools (tool_args.hpp).
#include "tool_args.hpp"

#include <algorithm>
#include <stdexcept>
#include <thread>
#include <tuple>

#include "ars/core/error.hpp"
#include "scenario_runner.hpp"
#ifdef ARS_HAVE_IO
#include "ars/io/params_yaml.hpp"
#endif

namespace ars::apps {

const char* const kRacelineUsage =
    "usage: ars-raceline TRACK -o RACELINE.csv [--vehicle tum_default|av24|FILE.yaml] [--iterative]\n"
    "                    [--width W] [--kappa-max K] [--step S] [--step-out S] [--smooth L]\n"
    "                    [--step-prep S] [--mu MU | --margin M]\n"
    "  --margin M     a vehicle preset on its own tyres at M of their peak [0.5, 1] (1: the ideal lap)\n"
    "  --mu MU        instead, a uniform friction ratio MU for the vehicle preset\n"
    "  --step S       optimisation step [m] (3)     --step-out S  output step [m] (2)\n"
    "  --smooth L     reference smoothing length [m] (0: the centreline as is)\n"
    "  --step-prep S  resampling step of the reference before smoothing [m] (1)\n"
    "  TRACK: an embedded track (ims, lvms, road) or a racetrack-database CSV\n"
    "  ranges of every option: docs/ranges.md\n";

RacelineArgs parse_raceline_args(Args& args) {
  RacelineArgs r;
  planning::MinCurvatureSettings& st = r.settings;
  const auto num = [&](const std::string& a) { return args.number(option(kRacelineOptions, a)); };
  while (!args.empty()) {
    const std::string a = args.next();
    if (a == "-o" || a == "--output") r.out = args.value(a);
    else if (a == "--vehicle") { r.vehicle = args.value(a); r.vehicle_given = true; }
    else if (a == "--iterative") st.iterative = true;
    else if (a == "--width") r.width = num(a);
    else if (a == "--kappa-max") st.kappa_max = num(a);
    else if (a == "--step") st.step_opt = num(a);
    else if (a == "--step-out") st.step_out = num(a);
    else if (a == "--smooth") st.reference.smoothing_length = num(a);
    else if (a == "--step-prep") st.reference.step_prep = num(a);
    else if (a == "--mu") r.mu = num(a);
    else if (a == "--margin") r.margin = num(a);
    else if (a == "-h" || a == "--help") { r.help = true; return r; }
    else if (!a.empty() && a[0] == '-') throw std::invalid_argument("unknown option '" + a + "'");
    else if (a.empty()) throw std::invalid_argument("an empty argument where TRACK was expected");
    else if (r.track.empty()) r.track = a;
    else throw std::invalid_argument("more than one TRACK given ('" + r.track + "', '" + a + "')");
  }
  if (r.track.empty()) throw std::invalid_argument("no TRACK given");
  if (r.out.empty()) throw std::invalid_argument("no output file given (-o RACELINE.csv)");
  if (r.mu && r.margin) throw std::invalid_argument("--mu and --margin exclude each other");
  // The tum_default profile (the default, or named with --vehicle) has its own friction: a --mu
  // or --margin would be ignored.
  if ((r.mu || r.margin) && r.vehicle == "tum_default")
    throw std::invalid_argument(std::string(r.mu ? "--mu" : "--margin") + " needs --vehicle with a vehicle model, not "
                                "tum_default (that profile has its own friction and would ignore it)");
  return r;
}

const char* const kRaceDemoUsage =
    "usage: ars-race-demo [--track NAME|FILE.csv] [--laps N] [--vmax KPH] [--mu MU] [--seed N]\n"
    "                     [--controller pp|lmpc] [--estimator on|off]\n"
    "                     [--line raceline|centre|inside|outside|TRAJECTORY.csv] [--out DIR] [--json]\n"
    "  ranges of every option: docs/ranges.md\n";

RaceDemoArgs parse_race_demo_args(Args& args, sim::Scenario base) {
  RaceDemoArgs r{std::move(base)};
  sim::Scenario& sc = r.scenario;
  const auto num = [&](const std::string& a) { return args.number(option(kRaceDemoOptions, a)); };
  while (!args.empty()) {
    const std::string a = args.next();
    if (a == "--track") {
      sc.track = args.value(a);
    } else if (a == "--laps") {
      sc.laps = static_cast<int>(num(a));
    } else if (a == "--vmax") {
      sc.vmax_kph = num(a);
    } else if (a == "--mu") {
      sc.mu = num(a);
    } else if (a == "--seed") {
      sc.seed = static_cast<std::uint64_t>(num(a));
    } else if (a == "--controller") {
      sc.controller = args.value(a);
      if (sc.controller != "pp" && sc.controller != "lmpc" && sc.controller != "mppi")
        throw std::invalid_argument("--controller must be pp, lmpc or mppi");
    } else if (a == "--estimator") {
      const std::string v = args.value(a);
      if (v != "on" && v != "off") throw std::invalid_argument("--estimator must be on or off");
      sc.estimator = v == "on";
    } else if (a == "--line") {
      sc.line = args.value(a);  // checked when the run is prepared, with the known names
    } else if (a == "--out") {
      r.out = args.value(a);
    } else if (a == "--json") {
      r.json = true;
    } else if (a == "-h" || a == "--help") {
      r.help = true;
      return r;
    } else {
      throw std::invalid_argument("unknown option '" + a + "'");
    }
  }
  sc.t_max = std::max(sc.t_max, 120.0 * sc.laps);
  return r;
}

const char* const kSimUsage =
    "usage: ars-sim list\n"
    "       ars-sim run NAME|FILE.yaml [--seed N] [--params FILE.yaml] [--json] [--out DIR]\n"
    "       ars-sim export-sensors NAME|FILE.yaml --out DIR [--seed N] [--duration S]\n"
    "       ars-sim sweep NAME|time_trial|h2h --seeds A-B[,C...] [--threads N] [--shard I/N]\n"
    "                     [--param KNOB=VALUE ...] [--out DIR] [--json]\n"
    "       ars-sim sweep merge FILE...\n"
    "       ars-sim ranges        (the accepted range of every key and option, as docs/ranges.md)\n";

namespace {

void parse_sweep(Args& args, SimArgs& r) {
  if (args.empty()) throw std::invalid_argument("sweep needs a time-trial scenario, 'time_trial', 'h2h' or 'merge'");
  const std::string target = args.name("sweep's scenario");
  if (target == "merge") {
    r.command = "sweep-merge";
    if (args.empty()) throw std::invalid_argument("sweep merge needs the JSON-lines files of the shards");
    while (!args.empty()) r.merge_files.push_back(args.name("a shard file"));
    return;
  }
  SweepSettings& s = r.sweep;
  s.target = target;
  s.threads = static_cast<int>(std::clamp(std::thread::hardware_concurrency(), 1u, 256u));
  while (!args.empty()) {
    const std::string a = args.next();
    if (a == "--seeds") {
      s.seeds = parse_seeds(args.value(a));
    } else if (a == "--threads") {
      s.threads = static_cast<int>(args.number(option(kSimOptions, a)));
    } else if (a == "--shard") {
      std::tie(s.shard_index, s.shard_count) = parse_shard(args.value(a));
    } else if (a == "--param") {
      const std::string kv = args.value(a);
      const auto eq = kv.find('=');
      if (eq == std::string::npos || eq == 0) throw std::invalid_argument("--param needs KEY=VALUE, got '" + kv + "'");
      const std::string key = kv.substr(0, eq);
      // The time trials take the driver's knobs; the head-to-head sweep also its own kind's
      // (checked against the h2h table below, unknown keys included).
      if (target != "h2h" && !is_driver_knob(key))
        throw std::invalid_argument("--param: '" + key + "' is not one of the driver's knobs");
      const std::optional<double> v = parse_finite(kv.substr(eq + 1));
      if (!v) throw std::invalid_argument("--param " + key + ": '" + kv.substr(eq + 1) + "' is not a number");
      s.params[key] = *v;
    } else if (a == "--json") {
      r.json = true;
    } else if (a == "--out") {
      s.out_dir = args.value(a);
    } else {
      throw std::invalid_argument("unknown option '" + a + "'");
    }
  }
  if (s.seeds.empty()) throw std::invalid_argument("sweep needs --seeds (e.g. 1-50)");
  // The knobs' ranges, before any run starts (run_scenario would refuse each run alike).
  sim::Scenario probe;
  probe.kind = target == "h2h" ? "h2h" : "time_trial";
  probe.params = s.params;
  if (const std::string p = scenario_param_problems(probe); !p.empty()) throw std::invalid_argument("--param: " + p);
}

}  // namespace

SimArgs parse_sim_args(Args& args) {
  SimArgs r;
  if (args.empty()) throw std::invalid_argument("no command given");
  r.command = args.next();
  if (r.command == "-h" || r.command == "--help") {
    r.command = "help";
    return r;
  }
  if (r.command == "list" || r.command == "ranges") {
    if (!args.empty()) throw std::invalid_argument(r.command + " takes no arguments");
    return r;
  }
  if (r.command == "sweep") {
    parse_sweep(args, r);
    return r;
  }
  if (r.command != "run" && r.command != "export-sensors") throw std::invalid_argument("unknown command '" + r.command + "'");
  const bool run = r.command == "run";
  if (args.empty()) throw std::invalid_argument(r.command + " needs a scenario name or file");
  r.target = args.name(r.command + "'s scenario name or file");
  while (!args.empty()) {
    const std::string a = args.next();
    if (a == "--seed") {
      r.seed = static_cast<std::uint64_t>(args.number(option(kSimOptions, a)));
    } else if (a == "--out") {
      r.out = args.value(a);
    } else if (run && a == "--json") {
      r.json = true;
    } else if (run && a == "--params") {
      r.params_file = args.value(a);
    } else if (!run && a == "--duration") {
      r.duration = args.number(option(kSimOptions, a));
    } else {
      throw std::invalid_argument("unknown option '" + a + "'");
    }
  }
  if (!run && r.out.empty()) throw std::invalid_argument("export-sensors needs --out DIR");
  return r;
}

void apply_params_file(sim::Scenario& sc, const std::string& file) {
#ifdef ARS_HAVE_IO
  for (const auto& [key, v] : io::load_scenario(file).params) sc.params[key] = v;
#else
  (void)sc;
  throw InputError("--params " + file + ": reading YAML needs ars::io (yaml-cpp), which this build lacks");
#endif
}

}  // namespace ars::apps
