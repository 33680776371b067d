#include "sweep.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <exception>
#include <limits>
#include <mutex>
#include <sstream>
#include <stdexcept>
#include <thread>

#include "ars/core/error.hpp"
#include "ars/core/rng.hpp"
#include "cli.hpp"
#include "scenario_runner.hpp"

namespace ars::apps {

sim::PlantOverrides draw_plant(std::uint64_t seed, const PlantRanges& r, double delta_max) {
  // A generator of its own per seed (not shared across runs): the draw does not depend on
  // which shard or thread runs the seed, nor on the order.
  Rng rng(seed * 0x9E3779B97F4A7C15ULL + 0x5EED);
  sim::PlantOverrides o;
  o.tyre_peak_scale = rng.uniform(r.tyre_peak_min, r.tyre_peak_max);
  o.mass_scale = rng.uniform(r.mass_min, r.mass_max);
  o.cornering_stiffness_scale = rng.uniform(r.stiffness_min, r.stiffness_max);
  o.extra_latency = rng.uniform(r.latency_min, r.latency_max);
  o.steering_offset = rng.uniform(-1.0, 1.0) * r.steering_offset_share * delta_max;
  return o;
}

std::vector<std::uint64_t> parse_seeds(const std::string& spec, std::size_t max_seeds) {
  std::vector<std::uint64_t> out;
  const auto seed_of = [&](const std::string& t) {
    if (t.empty() || t.find_first_not_of("0123456789") != std::string::npos || t.size() > 15)
      throw std::invalid_argument("--seeds: '" + t + "' is not a seed (0 .. 999999999999999)");
    return static_cast<std::uint64_t>(std::stoull(t));
  };
  std::stringstream ss(spec);
  std::string part;
  while (std::getline(ss, part, ',')) {
    const auto dash = part.find('-');
    const std::uint64_t a = seed_of(part.substr(0, dash));
    const std::uint64_t b = dash == std::string::npos ? a : seed_of(part.substr(dash + 1));
    if (b < a) throw std::invalid_argument("--seeds: range '" + part + "' runs backwards");
    if (b - a >= max_seeds || out.size() + (b - a + 1) > max_seeds)
      throw std::invalid_argument("--seeds: more than " + std::to_string(max_seeds) + " seeds");
    for (std::uint64_t k = a; k <= b; ++k) out.push_back(k);
  }
  if (out.empty()) throw std::invalid_argument("--seeds: no seed given");
  // A seed is a run: one listed twice would run twice and count twice in the summary.
  std::vector<std::uint64_t> sorted = out;
  std::sort(sorted.begin(), sorted.end());
  if (const auto dup = std::adjacent_find(sorted.begin(), sorted.end()); dup != sorted.end())
    throw std::invalid_argument("--seeds: seed " + std::to_string(*dup) + " is listed twice");
  return out;
}

std::pair<int, int> parse_shard(const std::string& spec) {
  const auto slash = spec.find('/');
  const auto bad = [&]() { return std::invalid_argument("--shard: '" + spec + "' is not I/N with 0 <= I < N <= 100000"); };
  if (slash == std::string::npos) throw bad();
  const std::string a = spec.substr(0, slash), b = spec.substr(slash + 1);
  for (const auto& t : {a, b})
    if (t.empty() || t.size() > 6 || t.find_first_not_of("0123456789") != std::string::npos) throw bad();
  const int i = std::stoi(a), n = std::stoi(b);
  if (!(n >= 1 && n <= 100000 && i < n)) throw bad();
  return {i, n};
}

namespace {

std::vector<sim::Scenario> sweep_targets(const std::string& target) {
  std::vector<sim::Scenario> out;
  if (target == "time_trial") {
    for (const char* n : {"time_trial_road", "time_trial_lvms", "time_trial_ims"}) out.push_back(find_scenario(n));
  } else {
    out.push_back(find_scenario(target));
  }
  for (const auto& s : out)
    if (s.kind != "time_trial")
      throw InputError("sweep: scenario '" + s.name + "' is of kind '" + s.kind + "', not a time trial");
  return out;
}

bool extra_true(const Summary& s, const char* key) {
  for (const auto& [k, v] : s.extra)
    if (k == key) return v == "true";
  return false;
}

}  // namespace

namespace {

/// A run's outputs into out_dir/seed_<N> when the sweep was given --out: a seed that failed is
/// looked at with the same log and plots as a single run's.
void write_run_outputs(const SweepSettings& s, std::uint64_t seed, const RunResult& r) {
  if (s.out_dir.empty()) return;
  (void)write_outputs(r, std::filesystem::path(s.out_dir) / ("seed_" + std::to_string(seed)));
}

/// This shard's seeds, in list order.
std::vector<std::uint64_t> shard_seeds(const SweepSettings& s) {
  if (!(s.threads >= 1 && s.threads <= 256)) throw InputError("sweep: threads must be in [1, 256]");
  if (!(s.shard_count >= 1 && s.shard_index >= 0 && s.shard_index < s.shard_count))
    throw InputError("sweep: shard must be I/N with 0 <= I < N");
  std::vector<std::uint64_t> seeds;
  for (std::size_t i = 0; i < s.seeds.size(); ++i)
    if (static_cast<int>(i % static_cast<std::size_t>(s.shard_count)) == s.shard_index) seeds.push_back(s.seeds[i]);
  return seeds;
}

}  // namespace

std::vector<SweepRun> run_sweep(const SweepSettings& s) {
  const std::vector<std::uint64_t> seeds = shard_seeds(s);
  const std::vector<sim::Scenario> targets = sweep_targets(s.target);
  std::vector<SweepRun> runs(seeds.size());
  parallel_runs(seeds.size(), s.threads, [&](std::size_t i) {
    const std::uint64_t seed = seeds[i];
    sim::Scenario sc = targets[seed % targets.size()];
    sc.seed = seed;
    for (const auto& [k, v] : s.params) sc.params[k] = v;
    sc.plant = draw_plant(seed, s.ranges, load_vehicle(sc.vehicle).steering.delta_max);
    const RunResult r = run_scenario(sc);
    write_run_outputs(s, sc.seed, r);
    SweepRun& o = runs[i];
    o.seed = seed;
    o.scenario = sc.name;
    o.plant = sc.plant;
    o.status = r.summary.status;
    o.track_limit_violations = r.summary.track_limit_violations;
    o.spun = extra_true(r.summary, "spun");
    o.cte_abs_max_m = std::max(std::abs(r.summary.cte_min_m), std::abs(r.summary.cte_max_m));
    o.lap_time_s = r.summary.lap_times_s.empty() ? std::numeric_limits<double>::infinity() : r.summary.lap_times_s.back();
    o.ideal_lap_time_s = r.ideal_lap_time_s;
  });
  return runs;
}

sim::Scenario h2h_sweep_scenario(std::uint64_t seed, const PlantRanges& ranges) {
  // A generator of its own, apart from the plant's: the traffic does not shift with the ranges.
  Rng rng(seed * 0xD1B54A32D192ED03ULL + 0x2A2A);
  sim::Scenario sc = find_scenario(seed % 2 == 0 ? "h2h_pass_lvms" : "h2h_pass_road");
  sc.name = std::string(seed % 2 == 0 ? "h2h_sweep_lvms" : "h2h_sweep_road");
  sc.seed = seed;
  sc.laps = 2;  // passes are scored within two laps
  const int n = 1 + static_cast<int>(rng.uniform(0.0, 3.0 - 1e-9));
  // One car per lane (0, +4, -4 m from the ego's line: the simulator's cars do not interact, so
  // two on one lane at different speeds would drive through each other), the first on ours.
  const double lanes[3] = {0.0, 4.0, -4.0};
  const bool swap = rng.uniform(0.0, 1.0) < 0.5;
  double s0 = rng.uniform(60.0, 150.0);
  sc.opponents.clear();
  for (int k = 0; k < n; ++k) {
    sim::OpponentSpec o;
    o.name = "car" + std::to_string(k);
    o.s0 = s0;
    o.lateral_offset = lanes[k == 0 ? 0 : (swap ? 3 - k : k)];
    o.speed_scale = rng.uniform(0.70, 0.95);
    sc.opponents.push_back(o);
    s0 += rng.uniform(40.0, 150.0);
  }
  sc.params["attack"] = rng.uniform(0.0, 1.0) < 0.75 ? 1.0 : 0.0;
  // Room for two laps behind the slowest car (no permission: no pass), and the approach.
  double slowest = 1.0;
  for (const auto& o : sc.opponents) slowest = std::min(slowest, o.speed_scale);
  sc.t_max = std::max(sc.t_max, 1.25 * 2.0 * (sc.track == "road" ? 125.0 : 40.0) / slowest + 60.0);
  sc.plant = draw_plant(seed, ranges, load_vehicle(sc.vehicle).steering.delta_max);
  return sc;
}

namespace {

double extra_number(const Summary& s, const char* key) {
  for (const auto& [k, v] : s.extra)
    if (k == key) return v == "null" ? std::numeric_limits<double>::infinity() : std::stod(v);
  throw InputError(std::string("sweep: the run's summary has no '") + key + "'");
}

}  // namespace

std::vector<H2hRun> run_h2h_sweep(const SweepSettings& s) {
  const std::vector<std::uint64_t> seeds = shard_seeds(s);
  std::vector<H2hRun> runs(seeds.size());
  parallel_runs(seeds.size(), s.threads, [&](std::size_t i) {
    sim::Scenario sc = h2h_sweep_scenario(seeds[i], s.ranges);
    for (const auto& [k, v] : s.params) sc.params[k] = v;
    const RunResult r = run_scenario(sc);
    write_run_outputs(s, sc.seed, r);
    H2hRun& o = runs[i];
    o.seed = seeds[i];
    o.scenario = sc.name;
    o.opponents = static_cast<int>(sc.opponents.size());
    o.attack = sc.params.at("attack") != 0.0;
    o.min_speed_scale = 1.0;
    for (const auto& op : sc.opponents) o.min_speed_scale = std::min(o.min_speed_scale, op.speed_scale);
    o.status = r.summary.status;
    o.collisions = r.summary.collisions;
    o.track_limit_violations = r.summary.track_limit_violations;
    o.passes = static_cast<int>(extra_number(r.summary, "passes"));
    o.laps_at_first_pass = extra_number(r.summary, "laps_at_first_pass");
    o.min_clearance_m = extra_number(r.summary, "min_clearance_m");
    o.time_behind_s = extra_number(r.summary, "time_behind_s");
    o.plant = sc.plant;
  });
  return runs;
}

namespace {
/// The drawn plant as JSON members (with the leading comma), the same keys in both sweeps' lines.
std::string plant_members(const sim::PlantOverrides& p) {
  std::ostringstream o;
  o << ",\"tyre_peak_scale\":" << json_number(p.tyre_peak_scale) << ",\"mass_scale\":" << json_number(p.mass_scale)
    << ",\"cornering_stiffness_scale\":" << json_number(p.cornering_stiffness_scale)
    << ",\"extra_latency_s\":" << json_number(p.extra_latency) << ",\"steering_offset_rad\":" << json_number(p.steering_offset);
  return o.str();
}
}  // namespace

std::string to_json_line(const H2hRun& r) {
  std::ostringstream o;
  o << "{\"seed\":" << r.seed << ",\"scenario\":\"" << r.scenario << "\",\"status\":\"" << r.status
    << "\",\"opponents\":" << r.opponents << ",\"attack\":" << (r.attack ? "true" : "false")
    << ",\"slowest_speed_scale\":" << json_number(r.min_speed_scale) << ",\"collisions\":" << r.collisions
    << ",\"track_limit_violations\":" << r.track_limit_violations << ",\"passes\":" << r.passes
    << ",\"laps_at_first_pass\":" << json_number(r.laps_at_first_pass) << ",\"min_clearance_m\":" << json_number(r.min_clearance_m)
    << ",\"time_behind_s\":" << json_number(r.time_behind_s) << plant_members(r.plant) << "}";
  return o.str();
}

std::string summary_json(const std::vector<H2hRun>& runs) {
  int failed = 0, collisions = 0, violations = 0, allowed = 0, passed = 0, clearance_under = 0;
  double time_behind = 0.0, min_clear = std::numeric_limits<double>::infinity();
  for (const auto& r : runs) {
    failed += r.status != "completed";
    collisions += r.collisions;
    violations += r.track_limit_violations;
    if (r.attack) {
      ++allowed;
      passed += r.passes >= 1 && r.laps_at_first_pass <= 2.0;
    }
    if (std::isfinite(r.min_clearance_m)) {
      min_clear = std::min(min_clear, r.min_clearance_m);
      clearance_under += r.min_clearance_m < 1.5;
    }
    time_behind += r.time_behind_s;
  }
  std::ostringstream o;
  o << "{\"summary\":true,\"runs\":" << runs.size() << ",\"not_completed\":" << failed << ",\"collisions\":" << collisions
    << ",\"track_limit_violations\":" << violations << ",\"attack_allowed\":" << allowed << ",\"passed_within_2_laps\":" << passed
    << ",\"pass_rate\":" << json_number(allowed > 0 ? double(passed) / allowed : 0.0)
    << ",\"min_clearance_m\":" << json_number(min_clear) << ",\"runs_under_1_5m\":" << clearance_under
    << ",\"time_behind_mean_s\":" << json_number(runs.empty() ? 0.0 : time_behind / double(runs.size())) << "}";
  return o.str();
}

std::string to_json_line(const SweepRun& r) {
  std::ostringstream o;
  o << "{\"seed\":" << r.seed << ",\"scenario\":\"" << r.scenario << "\",\"status\":\"" << r.status << '"'
    << plant_members(r.plant) << ",\"track_limit_violations\":" << r.track_limit_violations << ",\"spun\":" << (r.spun ? "true" : "false")
    << ",\"cte_abs_max_m\":" << json_number(r.cte_abs_max_m) << ",\"lap_time_s\":" << json_number(r.lap_time_s, 10)  // merge recomputes ratios from these
    << ",\"ideal_lap_time_s\":" << json_number(r.ideal_lap_time_s, 10) << ",\"lap_ratio\":" << json_number(r.lap_ratio()) << "}";
  return o.str();
}

bool is_summary_line(const std::string& line) { return line.rfind("{\"summary\":", 0) == 0; }

SweepRun parse_json_line(const std::string& line, const std::string& source, int lineno) {
  const auto fail = [&](const std::string& what) { throw ParseError(source, lineno, what); };
  const auto raw = [&](const char* key) {
    const std::string k = std::string("\"") + key + "\":";
    const auto p = line.find(k);
    if (p == std::string::npos) fail(std::string("no key '") + key + "'");
    const auto b = p + k.size();
    const auto e = line.find_first_of(",}", b);
    if (e == std::string::npos) fail(std::string("key '") + key + "' has no end");
    return line.substr(b, e - b);
  };
  const auto number = [&](const char* key) {
    const std::string v = raw(key);
    if (v == "null") return std::numeric_limits<double>::infinity();
    const std::optional<double> d = parse_finite(v);
    if (!d) fail(std::string("key '") + key + "': '" + v + "' is not a number");
    return *d;
  };
  const auto text = [&](const char* key) {
    const std::string v = raw(key);
    if (v.size() < 2 || v.front() != '"' || v.back() != '"') fail(std::string("key '") + key + "' is not a string");
    return v.substr(1, v.size() - 2);
  };
  if (line.empty() || line.front() != '{' || line.back() != '}') fail("not a JSON object on one line");
  SweepRun r;
  const double seed = number("seed");
  if (!(seed >= 0 && seed < 1e15) || seed != std::floor(seed)) fail("seed is not an integer in [0, 1e15)");
  r.seed = static_cast<std::uint64_t>(seed);
  r.scenario = text("scenario");
  r.status = text("status");
  r.plant.tyre_peak_scale = number("tyre_peak_scale");
  r.plant.mass_scale = number("mass_scale");
  r.plant.cornering_stiffness_scale = number("cornering_stiffness_scale");
  r.plant.extra_latency = number("extra_latency_s");
  r.plant.steering_offset = number("steering_offset_rad");
  const double v = number("track_limit_violations");
  if (!(v >= 0 && v < 1e9) || v != std::floor(v)) fail("track_limit_violations is not a count");
  r.track_limit_violations = static_cast<int>(v);
  const std::string spun = raw("spun");
  if (spun != "true" && spun != "false") fail("spun is not true or false");
  r.spun = spun == "true";
  r.cte_abs_max_m = number("cte_abs_max_m");
  r.lap_time_s = number("lap_time_s");
  r.ideal_lap_time_s = number("ideal_lap_time_s");
  return r;
}

std::string summary_json(const std::vector<SweepRun>& runs) {
  int failed = 0, spins = 0, with_violations = 0;
  long violations = 0;
  double worst_cte = 0.0;
  std::vector<double> ratios;
  for (const auto& r : runs) {
    failed += r.status != "completed";
    spins += r.spun;
    violations += r.track_limit_violations;
    with_violations += r.track_limit_violations > 0;
    worst_cte = std::max(worst_cte, r.cte_abs_max_m);
    if (std::isfinite(r.lap_ratio())) ratios.push_back(r.lap_ratio());
  }
  std::sort(ratios.begin(), ratios.end());
  const auto q = [&](double p) {
    if (ratios.empty()) return std::numeric_limits<double>::infinity();
    return ratios[static_cast<std::size_t>(std::lround(p * static_cast<double>(ratios.size() - 1)))];
  };
  std::ostringstream o;
  o << "{\"summary\":true,\"runs\":" << runs.size() << ",\"not_completed\":" << failed
    << ",\"track_limit_violations\":" << violations << ",\"runs_with_violations\":" << with_violations
    << ",\"spins\":" << spins << ",\"worst_cte_abs_m\":" << json_number(worst_cte) << ",\"lap_ratio_min\":" << json_number(q(0.0))
    << ",\"lap_ratio_median\":" << json_number(q(0.5)) << ",\"lap_ratio_p90\":" << json_number(q(0.9))
    << ",\"lap_ratio_max\":" << json_number(q(1.0)) << "}";
  return o.str();
}

}  // namespace ars::apps
