// libFuzzer target: the command-line parsers of ars-raceline, ars-race-demo and ars-sim
// (tool_args.hpp). The input is an argument list, one argument per line ('\n' or '\0' ends one;
// at most kMaxArgs arguments of at most kMaxArgLen bytes, the rest is dropped, so one input stays
// cheap). The first argument names the tool, as argv[0] does: its first byte picks the parser
// ('r' raceline, 'd' race demo, 's' sim, any other byte by its value mod 3), and the rest are the
// tool's arguments. A parser may refuse any input with std::invalid_argument (or ars::InputError);
// anything else escaping, a crash or a sanitizer report is a finding, and so is an accepted command
// line that breaks what the option tables (kRacelineOptions, kRaceDemoOptions, kSimOptions) and
// the parsers promise: checked below, trapping on a failure. Nothing here runs a simulation or
// reads a file.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "ars/core/error.hpp"
#include "ars/sim/scenario.hpp"
#include "cli.hpp"
#include "scenario_runner.hpp"
#include "tool_args.hpp"

namespace {

namespace apps = ars::apps;

constexpr std::size_t kMaxArgs = 64;
constexpr std::size_t kMaxArgLen = 256;
// parse_seeds accepts up to 1e6 seeds per --seeds, 20-30 ms under ASan + UBSan; each repetition
// of the option expands its list again (the last one wins), so 30 of them in one input take
// about 0.6 s. The fuzzer passes at most this many --seeds options to the sweep parser: one input
// then stays under 100 ms.
constexpr int kMaxSeedsOptions = 2;

void check(bool ok) {
  if (!ok) __builtin_trap();
}

/// Whether v lies in the option's inclusive range, is finite and, for an integer option, whole.
bool in_range(const apps::OptionSpec& o, double v) {
  if (!std::isfinite(v) || !(v >= o.lo && v <= o.hi)) return false;
  return !o.integer || v == std::floor(v);
}

template <std::size_t N>
bool in_range(const std::array<apps::OptionSpec, N>& table, std::string_view name, double v) {
  return in_range(apps::option(table, name), v);
}

template <std::size_t N>
bool in_range(const std::array<apps::OptionSpec, N>& table, std::string_view name, const std::optional<double>& v) {
  return !v || in_range(table, name, *v);
}

std::vector<std::string> split_args(const std::uint8_t* data, std::size_t size) {
  std::vector<std::string> out;
  std::string cur;
  bool open = false;  // an argument has started (possibly empty: "\n\n" is an empty argument)
  for (std::size_t i = 0; i < size && out.size() < kMaxArgs; ++i) {
    const char c = static_cast<char>(data[i]);
    if (c == '\n' || c == '\0') {
      out.push_back(cur);
      cur.clear();
      open = false;
    } else {
      if (cur.size() < kMaxArgLen) cur.push_back(c);
      open = true;
    }
  }
  if (open && out.size() < kMaxArgs) out.push_back(cur);
  return out;
}

void fuzz_raceline(std::vector<std::string> v) {
  apps::Args args(std::move(v));
  const apps::RacelineArgs r = apps::parse_raceline_args(args);
  const auto& t = apps::kRacelineOptions;
  const ars::planning::MinCurvatureSettings def{};
  const ars::planning::MinCurvatureSettings& st = r.settings;
  // Every value is its default (all inside the table) or a parsed one inside its range.
  check(in_range(t, "--kappa-max", st.kappa_max));
  check(in_range(t, "--step", st.step_opt));
  check(in_range(t, "--step-out", st.step_out));
  check(in_range(t, "--smooth", st.reference.smoothing_length));
  check(in_range(t, "--step-prep", st.reference.step_prep));
  check(in_range(t, "--width", r.width));
  check(in_range(t, "--mu", r.mu));
  check(in_range(t, "--margin", r.margin));
  // What no option sets keeps its default.
  check(st.width_opt == def.width_opt && st.max_iterations == def.max_iterations && st.iter_tol == def.iter_tol);
  check(st.structure == def.structure && st.band_tol == def.band_tol && st.regularisation == def.regularisation);
  check(r.vehicle_given || r.vehicle == "tum_default");
  if (r.help) return;  // the usage text is printed, nothing runs
  check(!r.track.empty() && r.track[0] != '-');
  check(!r.out.empty());
  check(!(r.mu && r.margin));
  // --mu and --margin act on a vehicle preset's own model: the tum_default profile (the default,
  // or named) has its own friction and would ignore them silently.
  check(!(r.mu || r.margin) || (r.vehicle_given && r.vehicle != "tum_default"));
}

void fuzz_race_demo(std::vector<std::string> v) {
  ars::sim::Scenario base;
  base.name = "demo";
  const ars::sim::Scenario def = base;
  apps::Args args(std::move(v));
  const apps::RaceDemoArgs r = apps::parse_race_demo_args(args, base);
  const ars::sim::Scenario& sc = r.scenario;
  const auto& t = apps::kRaceDemoOptions;
  // The base's values lie inside the table, so these hold whether or not the option was given.
  check(in_range(t, "--laps", sc.laps));
  check(in_range(t, "--vmax", sc.vmax_kph));
  check(in_range(t, "--mu", sc.mu));
  check(in_range(t, "--seed", static_cast<double>(sc.seed)) && sc.seed <= 9'000'000'000'000'000ULL);
  check(sc.controller == "pp" || sc.controller == "lmpc");
  // What no option sets is the base's.
  check(sc.name == def.name && sc.description == def.description && sc.kind == def.kind && sc.vehicle == def.vehicle);
  check(sc.start_speed_kph == def.start_speed_kph && sc.grip_margin == def.grip_margin);
  check(sc.ax_max == def.ax_max && sc.ax_min == def.ax_min && sc.dt == def.dt);
  check(sc.control_rate_hz == def.control_rate_hz && sc.actuation_latency == def.actuation_latency);
  check(sc.opponents.empty() && sc.params.empty());
  if (r.help) return;
  check(std::isfinite(sc.t_max) && sc.t_max >= def.t_max && sc.t_max >= 120.0 * sc.laps);
}

void fuzz_sim(std::vector<std::string> v) {
  // Each --seeds may expand to 1e6 seeds: pass at most kMaxSeedsOptions of them (the rest of the
  // input is dropped from the first one over).
  int seeds_options = 0;
  for (std::size_t i = 0; i < v.size(); ++i)
    if (v[i] == "--seeds" && ++seeds_options > kMaxSeedsOptions) {
      v.resize(i);
      break;
    }
  apps::Args args(std::move(v));
  const apps::SimArgs r = apps::parse_sim_args(args);
  const auto& t = apps::kSimOptions;
  const std::string& c = r.command;
  check(c == "list" || c == "ranges" || c == "help" || c == "run" || c == "export-sensors" || c == "sweep" ||
        c == "sweep-merge");
  const bool run = c == "run", exp = c == "export-sensors", sweep = c == "sweep", merge = c == "sweep-merge";
  // --seed only for run and export-sensors, --duration only for export-sensors; both in range.
  check(!r.seed || run || exp);
  check(!r.seed || (in_range(t, "--seed", static_cast<double>(*r.seed)) && *r.seed <= 9'000'000'000'000'000ULL));
  check(!r.duration || exp);
  check(in_range(t, "--duration", r.duration));
  check(!r.json || run || sweep);
  check(r.out.empty() || run || exp);
  check(r.target.empty() || run || exp);
  if (exp) check(!r.out.empty());
  check(merge == !r.merge_files.empty());
  const apps::SweepSettings def{};
  const apps::SweepSettings& s = r.sweep;
  if (!sweep) {
    check(s.target == def.target && s.seeds.empty() && s.threads == def.threads && s.params.empty());
    check(s.shard_index == def.shard_index && s.shard_count == def.shard_count);
    return;
  }
  check(s.target != "merge" && !s.seeds.empty() && s.seeds.size() <= 1'000'000);
  check(in_range(t, "--threads", s.threads));
  check(s.shard_count >= 1 && s.shard_count <= 100000 && s.shard_index >= 0 && s.shard_index < s.shard_count);
  for (const auto& [key, value] : s.params) check(apps::is_driver_knob(key) && std::isfinite(value));
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  std::vector<std::string> v = split_args(data, size);
  if (v.empty()) return 0;
  const std::string tool = v.front();
  v.erase(v.begin());
  const unsigned char pick = tool.empty() ? 0 : static_cast<unsigned char>(tool[0]);
  const int which = pick == 'r' ? 0 : pick == 'd' ? 1 : pick == 's' ? 2 : pick % 3;
  try {
    if (which == 0) fuzz_raceline(std::move(v));
    else if (which == 1) fuzz_race_demo(std::move(v));
    else fuzz_sim(std::move(v));
  } catch (const std::invalid_argument&) {
  } catch (const ars::InputError&) {
  }
  return 0;
}
