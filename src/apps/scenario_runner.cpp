#include "scenario_runner.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>

#include "ars/sim/race_driver.hpp"
#include "ars/core/error.hpp"
#include "ars/track/embedded.hpp"
#include "svg_plot.hpp"
#ifdef ARS_HAVE_IO
#include "ars/io/params_yaml.hpp"
#endif

namespace ars::apps {

sim::Scenario make_scenario(std::string name, std::string description, std::string track, int laps,
                           double vmax_kph) {
  sim::Scenario s;
  s.name = std::move(name);
  s.description = std::move(description);
  s.track = std::move(track);
  s.laps = laps;
  s.vmax_kph = vmax_kph;
  return s;
}

model::VehicleParams load_vehicle(const std::string& preset_or_file) {
  if (preset_or_file == "av24") return model::av24();
#ifdef ARS_HAVE_IO
  return io::load_vehicle_params(preset_or_file);
#else
  throw InputError("vehicle '" + preset_or_file + "': only the preset 'av24' is available (built without ars::io)");
#endif
}

namespace {

std::vector<ScenarioModule> all_modules() {
  std::vector<ScenarioModule> m;
  for (auto&& part : {control_modules(), estimation_modules(), perception_modules()})
    for (auto& x : part) m.push_back(x);
  return m;
}

RunResult run_race(const sim::Scenario& sc) {
  const auto ctx = prepare_race(sc);
  DriverBundle driver = make_race_driver(*ctx);
  EstimatorBundle est;
  if (sc.estimator) est = attach_estimator(*ctx);
  sim::EgoObservation seen;
  const sim::RunStatus status = ctx->sim->run([&](const sim::EgoObservation& o) {
    if (!est.filter) return driver.drive(o);
    seen = o;
    est.filter(seen);
    return driver.drive(seen);
  });
  RunResult r = summarize(*ctx, status);
  if (driver.finish) driver.finish(r.summary);
  if (est.finish) est.finish(r.summary);
  return r;
}

}  // namespace

const std::vector<sim::Scenario>& builtin_scenarios() {
  static const std::vector<sim::Scenario> all = [] {
    std::vector<sim::Scenario> v;
    v.push_back(make_scenario("demo_lvms", "The race demo: two laps of LVMS, pure pursuit and PID on the centreline", "lvms", 2, 250.0));
    v.push_back(make_scenario("ims_time_trial", "Two laps of IMS at up to 205 km/h, as ARS1's time trials (paper)", "ims", 2, 205.0));
    v.push_back(make_scenario("road_lap", "Two laps of the embedded road course at up to 195 km/h", "road", 2, 195.0));
    {
      sim::Scenario s = make_scenario("lvms_follow", "LVMS with a slower opponent on a parallel line (contact and limits counted)", "lvms", 2, 230.0);
      sim::OpponentSpec o;
      o.s0 = 150.0;
      o.lateral_offset = 4.0;
      o.speed_scale = 0.85;
      s.opponents.push_back(o);
      v.push_back(s);
    }
    for (const auto& m : all_modules())
      for (const auto& s : m.scenarios) v.push_back(s);
    return v;
  }();
  return all;
}

sim::Scenario find_scenario(const std::string& name_or_file) {
  for (const auto& s : builtin_scenarios())
    if (s.name == name_or_file) return s;
#ifdef ARS_HAVE_IO
  if (std::filesystem::exists(name_or_file)) return io::load_scenario(name_or_file);
#endif
  std::string names;
  for (const auto& s : builtin_scenarios()) names += (names.empty() ? "" : ", ") + s.name;
  throw InputError("unknown scenario '" + name_or_file + "' (built-in: " + names + "; or a YAML scenario file)");
}

sim::SimSettings sim_settings(const sim::Scenario& sc) {
  sim::SimSettings ss;
  ss.dt = sc.dt;
  ss.control_rate_hz = sc.control_rate_hz;
  ss.actuation_latency = sc.actuation_latency;
  ss.seed = sc.seed;
  ss.t_max = sc.t_max;
  ss.laps = sc.laps;
  return ss;
}

std::unique_ptr<RaceContext> prepare_race(const sim::Scenario& sc) {
  auto ctx = std::unique_ptr<RaceContext>(
      new RaceContext{sc, track::load(sc.track), model::DynamicSingleTrack(load_vehicle(sc.vehicle)), {}, nullptr});
  const auto& track = ctx->track;
  const auto& model = ctx->model;
  const auto& p = model.params();

  ctx->sim = std::make_unique<sim::Simulator>(track, model, sim_settings(sc));

  planning::SpeedProfileSettings ps;
  ps.mu = sc.mu;
  ps.ax_max = sc.ax_max;
  ps.ax_min = sc.ax_min;
  ps.v_max = sc.vmax_kph / 3.6;
  ctx->profile = sim::centreline_speed_profile(track, p, ps);
  for (const auto& o : sc.opponents) ctx->sim->add_opponent(o, ctx->profile);

  const double v0 = std::min(sc.start_speed_kph / 3.6, ctx->profile.speed_at(0.0, track.length()));
  // Start just behind the line so the first lap is a full, timed lap.
  const double s0 = track.length() - 1.0;
  const Eigen::Vector2d p0 = track.position(s0);
  ctx->sim->set_ego(model.rolling_state(p0.x(), p0.y(), track.heading(s0), v0), 1);
  return ctx;
}

RunResult run_scenario(const sim::Scenario& sc) {
  const auto wall0 = std::chrono::steady_clock::now();
  RunResult r;
  if (sc.kind == "race") {
    r = run_race(sc);
  } else {
    std::string kinds = "race";
    bool found = false;
    for (const auto& m : all_modules()) {
      if (!m.run) continue;
      kinds += ", " + m.kind;
      if (m.kind == sc.kind) {
        r = m.run(sc);
        found = true;
        break;
      }
    }
    if (!found) throw InputError("scenario '" + sc.name + "': unknown kind '" + sc.kind + "' (known: " + kinds + ")");
  }
  r.summary.wall_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
  return r;
}

RunResult summarize(const RaceContext& ctx, sim::RunStatus status) {
  const sim::Simulator& simulator = *ctx.sim;
  RunResult r;
  r.log = simulator.log();
  r.boundaries = {ctx.track.left_boundary(), ctx.track.right_boundary()};
  Summary& s = r.summary;
  s.scenario = ctx.scenario.name;
  s.seed = ctx.scenario.seed;
  s.track = ctx.track.name();
  s.controller = ctx.scenario.controller;
  s.status = sim::to_string(status);
  const auto& ev = simulator.events();
  s.lap_times_s = ev.lap_times;
  s.collisions = ev.collisions;
  s.track_limit_violations = ev.track_limit_violations;
  s.rejected_commands = ev.rejected_commands;
  s.sim_seconds = simulator.time();
  const auto speed = r.log.column("speed_kph"), d = r.log.column("d"), he = r.log.column("heading_err"),
             ay = r.log.column("ay");
  if (!speed.empty()) {
    s.top_speed_kph = *std::max_element(speed.begin(), speed.end());
    s.cte_min_m = *std::min_element(d.begin(), d.end());
    s.cte_max_m = *std::max_element(d.begin(), d.end());
    for (std::size_t i = 0; i < he.size(); ++i) {
      s.heading_err_max_deg = std::max(s.heading_err_max_deg, std::abs(he[i]) * 180.0 / kPi);
      s.max_lat_acc_mps2 = std::max(s.max_lat_acc_mps2, std::abs(ay[i]));
    }
  }
  return r;
}

namespace {
std::string num(double v) {
  if (!std::isfinite(v)) return "null";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}
std::string quoted(const std::string& s) {
  std::string o = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') o += '\\';
    if (static_cast<unsigned char>(c) < 0x20) { o += ' '; continue; }
    o += c;
  }
  return o + "\"";
}
/// Replaces a key already set, so a module can refine a figure without duplicating the key.
void put(std::vector<std::pair<std::string, std::string>>& extra, const std::string& key, std::string value) {
  for (auto& [k, v] : extra)
    if (k == key) {
      v = std::move(value);
      return;
    }
  extra.emplace_back(key, std::move(value));
}
}  // namespace

void Summary::set(const std::string& key, double v) { put(extra, key, num(v)); }
void Summary::set(const std::string& key, bool v) { put(extra, key, v ? "true" : "false"); }
void Summary::set_int(const std::string& key, long long v) { put(extra, key, std::to_string(v)); }
void Summary::set_counts(const std::string& key, const std::map<std::string, long long>& counts) {
  std::string o = "{";
  // Appends, not const char* + std::string: that form (an insert at the front of a temporary)
  // draws GCC 12's -Wrestrict false positive (GCC bug 105329) at -O3.
  for (const auto& [k, n] : counts) {
    if (o.size() > 1) o += ',';
    o += quoted(k);
    o += ':';
    o += std::to_string(n);
  }
  o += '}';
  put(extra, key, std::move(o));
}

void Summary::set_json(const std::string& key, std::string encoded) { put(extra, key, std::move(encoded)); }

std::string to_json(const Summary& s) {
  std::ostringstream o;
  o << "{\"scenario\":" << quoted(s.scenario) << ",\"seed\":" << s.seed << ",\"track\":" << quoted(s.track)
    << ",\"controller\":" << quoted(s.controller) << ",\"status\":" << quoted(s.status) << ",\"lap_times_s\":[";
  for (std::size_t i = 0; i < s.lap_times_s.size(); ++i) o << (i ? "," : "") << num(s.lap_times_s[i]);
  o << "],\"top_speed_kph\":" << num(s.top_speed_kph) << ",\"cte_min_m\":" << num(s.cte_min_m)
    << ",\"cte_max_m\":" << num(s.cte_max_m) << ",\"heading_err_max_deg\":" << num(s.heading_err_max_deg)
    << ",\"max_lat_acc_mps2\":" << num(s.max_lat_acc_mps2) << ",\"collisions\":" << s.collisions
    << ",\"track_limit_violations\":" << s.track_limit_violations << ",\"rejected_commands\":" << s.rejected_commands
    << ",\"sim_seconds\":" << num(s.sim_seconds) << ",\"wall_seconds\":" << num(s.wall_seconds);
  for (const auto& [k, v] : s.extra) o << "," << quoted(k) << ":" << v;
  o << "}";
  return o.str();
}

std::string to_table(const Summary& s) {
  std::ostringstream o;
  char buf[160];
  auto row = [&](const char* k, const std::string& v) {
    std::snprintf(buf, sizeof buf, "  %-26s %s\n", k, v.c_str());
    o << buf;
  };
  o << "scenario " << s.scenario << " on " << s.track << " (seed " << s.seed << "): " << s.status << "\n";
  if (!s.controller.empty()) row("controller", s.controller);
  for (std::size_t i = 0; i < s.lap_times_s.size(); ++i)
    row(("lap " + std::to_string(i + 1) + " time [s]").c_str(), num(s.lap_times_s[i]));
  row("top speed [km/h]", num(s.top_speed_kph));
  row("cross-track error min [m]", num(s.cte_min_m));
  row("cross-track error max [m]", num(s.cte_max_m));
  row("heading error max [deg]", num(s.heading_err_max_deg));
  row("max lateral acc [m/s^2]", num(s.max_lat_acc_mps2));
  row("collisions", std::to_string(s.collisions));
  row("track-limit violations", std::to_string(s.track_limit_violations));
  row("rejected commands", std::to_string(s.rejected_commands));
  row("simulated [s]", num(s.sim_seconds));
  row("wall clock [s]", num(s.wall_seconds));
  for (const auto& [k, v] : s.extra) row(k.c_str(), v);
  return o.str();
}

void print_summary(const Summary& s, bool json) {
  std::cout << (json ? to_json(s) + "\n" : to_table(s)) << std::flush;
}

std::vector<std::filesystem::path> write_outputs(const RunResult& r, const std::filesystem::path& dir,
                                                 const RunResult* compare) {
  std::filesystem::create_directories(dir);
  std::vector<std::filesystem::path> files;
  const auto add = [&](const std::filesystem::path& f) { files.push_back(f); return f; };
  r.log.write_csv(add(dir / "log.csv"));
  {
    std::ofstream js(add(dir / "summary.json"));
    js << to_json(r.summary) << '\n';
    if (!js) throw std::runtime_error("cannot write " + (dir / "summary.json").string());
  }
  const auto x = r.log.column("x"), y = r.log.column("y"), v = r.log.column("speed_kph"), s = r.log.column("s"),
             d = r.log.column("d"), ax = r.log.column("ax"), ay = r.log.column("ay");
  {
    plot::Figure f;
    f.title = "Driven line on " + r.summary.track + " coloured by speed";
    f.xlabel = "east [m]";
    f.ylabel = "north [m]";
    f.equal_aspect = true;
    for (const auto& b : r.boundaries) {
      std::vector<double> bx, by;
      for (const auto& q : b) { bx.push_back(q.x()); by.push_back(q.y()); }
      if (!b.empty()) { bx.push_back(b.front().x()); by.push_back(b.front().y()); }
      f.line(bx, by, "", "#9a9a9a");
    }
    f.colored_line(x, y, v, "speed [km/h]");
    f.save_svg(add(dir / "track_speed.svg"));
  }
  const auto scatter = [&](const char* title, const char* xl, const char* yl, const std::vector<double>& px,
                           const std::vector<double>& py, const char* label, bool equal, const char* file) {
    plot::Figure f;
    f.title = title;
    f.xlabel = xl;
    f.ylabel = yl;
    f.equal_aspect = equal;
    f.scatter(px, py, label, "", 1.2);
    f.save_svg(add(dir / file));
  };
  scatter("Speed along the lap", "s [m]", "speed [km/h]", s, v, "speed", false, "speed_vs_s.svg");
  {
    const auto label = [](const Summary& sm) {
      return sm.controller == "lmpc" ? std::string("LMPC") : sm.controller == "pp" ? std::string("pure pursuit") : sm.controller;
    };
    plot::Figure f;
    f.title = "Cross-track error vs speed";
    f.xlabel = "speed [km/h]";
    f.ylabel = "cross-track error [m]";
    if (compare) f.scatter(compare->log.column("speed_kph"), compare->log.column("d"), label(compare->summary), "#d62728", 1.2);
    f.scatter(v, d, label(r.summary), "", 1.2);
    f.save_svg(add(dir / "cte_vs_speed.svg"));
  }
  scatter("g-g diagram", "a_y [m/s^2]", "a_x [m/s^2]", ay, ax, "driven", true, "gg.svg");
  return files;
}

}  // namespace ars::apps
