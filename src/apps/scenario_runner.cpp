#include "scenario_runner.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>

#include "ars/planning/race_line.hpp"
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

std::vector<ScenarioModule> make_modules() {
  std::vector<ScenarioModule> m;
  for (auto&& part : {control_modules(), estimation_modules(), perception_modules(), h2h_modules(), can_modules(), lidar_modules(), smoother_modules()})
    for (auto& x : part) m.push_back(x);
  return m;
}

}  // namespace

const std::vector<ScenarioModule>& all_modules() {
  static const std::vector<ScenarioModule> modules = make_modules();
  return modules;
}

std::string scenario_param_problems(const sim::Scenario& sc) {
  std::string kinds;
  for (const auto& m : all_modules()) {
    if (m.kind == sc.kind) return sim::param_problems(sc, m.params);
    kinds += (kinds.empty() ? "" : ", ") + m.kind;
  }
  return "unknown kind '" + sc.kind + "' (known: " + kinds + ")";
}

RunResult run_race(const sim::Scenario& sc, const std::function<void(const sim::EgoObservation&)>& monitor,
                   const std::function<sim::Command(const sim::Command&, const sim::EgoObservation&)>& actuate) {
  const auto ctx = prepare_race(sc);
  DriverBundle driver = make_race_driver(*ctx);
  EstimatorBundle est;
  if (sc.estimator) est = attach_estimator(*ctx);
  return drive_race(*ctx, driver, est, monitor, actuate);
}

sim::Command coast_command(const sim::EgoObservation& o) {
  sim::Command c{};
  c.gear = o.gear;
  return c;
}

RunResult drive_race(RaceContext& ctx, DriverBundle& driver, EstimatorBundle& est,
                     const std::function<void(const sim::EgoObservation&)>& monitor,
                     const std::function<sim::Command(const sim::Command&, const sim::EgoObservation&)>& actuate) {
  sim::EgoObservation seen;
  const sim::RunStatus status = ctx.sim->run([&](const sim::EgoObservation& o) {
    if (monitor) monitor(o);
    if (!est.filter) return actuate ? actuate(driver.drive(o), o) : driver.drive(o);
    seen = o;
    est.filter(seen);
    if (est.ready && !est.ready()) return coast_command(o);
    const sim::Command c = driver.drive(seen);
    return actuate ? actuate(c, o) : c;  // the actuator path sees the truth, as a DBW would
  });
  RunResult r = summarize(ctx, status);
  if (driver.finish) driver.finish(r.summary);
  if (est.finish) est.finish(r.summary);
  r.ideal_lap_time_s = ctx.ideal_lap_time;
  r.summary.set("ideal_lap_time_s", ctx.ideal_lap_time);
  r.summary.set("planned_lap_time_s", ctx.line_profile.lap_time);
  return r;
}

const std::vector<sim::Scenario>& builtin_scenarios() {
  static const std::vector<sim::Scenario> all = [] {
    std::vector<sim::Scenario> v;
    v.push_back(make_scenario("demo_lvms", "The race demo: two laps of LVMS, pure pursuit and PID on the centreline", "lvms", 2, 250.0));
    // Pure pursuit on the raceline runs 2.8 m wide of it out of LVMS's turns and over the edge
    // three times in two laps; this run is the centreline one its description names.
    v.back().line = "centre";
    // The same with the estimator in the loop: the in-process reference of the DDS SIL run
    // (scripts/sil.sh), whose nodes drive on the published odometry.
    v.push_back(v.back());
    v.back().name = "demo_lvms_estimated";
    v.back().description = "demo_lvms on the ESKF's estimate (3 IMUs, dual RTK GNSS, wheel odometry): the SIL reference";
    v.back().estimator = true;
    // Its start as the SIL's: the bridge holds the plant coasting until the control node's
    // first command, which follows the first odometry.
    v.back().params["coast_until_fix"] = 1.0;
    v.push_back(make_scenario("ims_time_trial", "Two laps of IMS at up to 205 km/h, as ARS1's time trials (paper)", "ims", 2, 205.0));
    v.push_back(make_scenario("road_lap", "Two laps of the embedded road course at up to 195 km/h, pure pursuit on the centreline", "road", 2, 195.0));
    // Pure pursuit cuts the road course's hairpins by 1.5-2 m, more than the raceline's 0.5 m
    // edge clearance: on the raceline it leaves the track, so this run keeps the centreline.
    v.back().line = "centre";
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
  if (std::filesystem::exists(name_or_file)) {
    sim::Scenario sc = io::load_scenario(name_or_file);
    // The loader knows no kind's params; the kinds' own tables check them, named with the file.
    if (const std::string p = scenario_param_problems(sc); !p.empty()) throw InputError(name_or_file + ": " + p);
    return sc;
  }
#endif
  std::string names;
  for (const auto& s : builtin_scenarios()) names += (names.empty() ? "" : ", ") + s.name;
  throw InputError("unknown scenario '" + name_or_file + "' (built-in: " + names + "; or a YAML scenario file)");
}

planning::MinCurvatureSettings raceline_settings(const model::VehicleParams& p) {
  planning::MinCurvatureSettings st;
  st.iterative = true;
  st.width_opt = p.width + 1.0;
  return st;
}

namespace {

/// The scenario's uniform-mu limits with the car's downforce and drag (the opponents' profile,
/// and the ego's without grip_margin).
planning::VelocityProfileSettings mu_limits(const sim::Scenario& sc, const model::VehicleParams& p) {
  planning::SpeedProfileSettings ps;
  ps.mu = sc.mu;
  ps.ax_max = sc.ax_max;
  ps.ax_min = sc.ax_min;
  ps.v_max = sc.vmax_kph / 3.6;
  ps.downforce_per_mass = 0.5 * p.rho_air * (p.cl_a_front + p.cl_a_rear) / p.mass;
  ps.drag_per_mass = 0.5 * p.rho_air * p.cd_a / p.mass;
  return planning::to_ggv(ps);
}

}  // namespace

planning::VelocityProfileSettings profile_limits(const sim::Scenario& sc, const model::VehicleParams& p) {
  if (sc.grip_margin > 0) return planning::tyre_limit_settings(p, sc.grip_margin, sc.vmax_kph / 3.6);
  return mu_limits(sc, p);
}

planning::VelocityProfileSettings profile_limits(const sim::Scenario& sc, const model::VehicleParams& p,
                                                 double grip_scale) {
  sim::Scenario scaled = sc;
  if (scaled.grip_margin > 0)
    scaled.grip_margin = std::max(scaled.grip_margin * grip_scale, planning::kGripMarginMin);
  else
    scaled.mu *= grip_scale;
  return profile_limits(scaled, p);
}

std::vector<std::pair<double, planning::SpeedProfile>> grip_profiles(const RaceContext& ctx) {
  std::vector<std::pair<double, planning::SpeedProfile>> out;
  for (const double scale : {0.96, 0.92, 0.88, 0.84, 0.80, 0.76}) {
    if (ctx.scenario.grip_margin > 0 && ctx.scenario.grip_margin * scale < planning::kGripMarginMin) break;
    out.emplace_back(scale, planning::line_speed_profile(ctx.path(), profile_limits(ctx.scenario, ctx.model.params(), scale)));
  }
  return out;
}

namespace {

void build_line(RaceContext& ctx) {
  const sim::Scenario& sc = ctx.scenario;
  const auto& p = ctx.model.params();
  const planning::VelocityProfileSettings limits = profile_limits(sc, p);
  if (sc.line == "centre") {
    // Without grip_margin a centreline run keeps the centreline profile the opponents use.
    ctx.line_profile = sc.grip_margin > 0 ? planning::line_speed_profile(ctx.track, limits) : ctx.profile;
  } else if (sc.line == "raceline") {
    const planning::Raceline rl = planning::optimise_min_curvature(ctx.track, raceline_settings(p));
    ctx.line = planning::raceline_track(ctx.track, rl);
  } else if (sc.line == "inside" || sc.line == "outside") {
    ctx.line = planning::parallel_line(ctx.track, sc.line == "inside");
  } else if (std::filesystem::exists(sc.line)) {
    planning::RaceLine rl = planning::trajectory_line(ctx.track, planning::read_trajectory(sc.line), sc.line);
    ctx.line = std::move(rl.path);
    ctx.line_profile = std::move(rl.profile);
  } else {
    throw InputError("scenario '" + sc.name + "': line '" + sc.line +
                     "' is none of raceline, centre, inside, outside, nor an existing trajectory file");
  }
  if (ctx.line && ctx.line_profile.s.empty()) ctx.line_profile = planning::line_speed_profile(*ctx.line, limits);
  ctx.ideal_lap_time =
      planning::line_speed_profile(ctx.path(), planning::tyre_limit_settings(ctx.plant.params(), 1.0, 360.0 / 3.6))
          .lap_time;
}

}  // namespace

std::unique_ptr<RaceContext> prepare_race(const sim::Scenario& sc) {
  const model::DynamicSingleTrack nominal(load_vehicle(sc.vehicle));
  auto ctx = std::unique_ptr<RaceContext>(
      new RaceContext{sc, track::load(sc.track), nominal, {}, nullptr, std::nullopt, {}, nominal, 0.0});
  const auto& track = ctx->track;
  const auto& model = ctx->model;
  const auto& p = model.params();
  ctx->plant = model::DynamicSingleTrack(sim::plant_params(p, sc.plant));

  sim::SimSettings ss = sim_settings(sc);
  ss.actuation_latency += sc.plant.extra_latency;
  ss.steering_offset = sc.plant.steering_offset;
  ctx->sim = std::make_unique<sim::Simulator>(track, ctx->plant, ss);

  ctx->profile = planning::line_speed_profile(track, mu_limits(sc, p));
  for (const auto& o : sc.opponents) ctx->sim->add_opponent(o, ctx->profile);
  build_line(*ctx);

  // Start on the ego's line, just behind the start line, so the first lap is a full, timed lap.
  const track::Track& path = ctx->path();
  const double s0 = path.project(track.position(track.length() - 1.0)).s;
  const Eigen::Vector2d p0 = path.position(s0);
  const double v0 = std::min(sc.start_speed_kph / 3.6, ctx->line_profile.speed_at(s0, path.length()));
  ctx->sim->set_ego(model.rolling_state(p0.x(), p0.y(), path.heading(s0), v0), 1);
  return ctx;
}

RunResult run_scenario(const sim::Scenario& sc) {
  const auto wall0 = std::chrono::steady_clock::now();
  if (const std::string p = scenario_param_problems(sc); !p.empty())
    throw InputError("scenario '" + sc.name + "': " + p);
  RunResult r;
  if (sc.kind == "race") {
    r = run_race(sc);
  } else {
    for (const auto& m : all_modules())
      if (m.kind == sc.kind) r = m.run(sc);
  }
  r.summary.wall_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
  return r;
}

namespace {
std::string quoted(const std::string& s);
}  // namespace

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
  // Errors against the ego's own line: on a raceline run the centreline offset in the log's
  // "d" column is where the car is on the track, not how well it follows.
  const track::Track& path = ctx.path();
  r.line_name = ctx.line ? path.name() : "centreline";
  for (double sl = 0.0; sl < path.length(); sl += 2.0) r.line.push_back(path.position(sl));
  for (std::size_t i = 0; i < ctx.line_profile.s.size(); ++i) {
    r.profile_s.push_back(ctx.line_profile.s[i]);
    r.profile_kph.push_back(3.6 * ctx.line_profile.v[i]);
  }
  const auto x = r.log.column("x"), y = r.log.column("y"), psi = r.log.column("psi");
  if (ctx.line) {
    std::optional<double> hint;
    for (std::size_t i = 0; i < x.size(); ++i) {
      const track::FrenetPose f = path.project({x[i], y[i]}, psi[i], hint);
      hint = f.s;
      r.line_s.push_back(f.s);
      r.line_d.push_back(f.d);
      r.line_heading_err.push_back(f.heading_error);
    }
  } else {
    r.line_s = r.log.column("s");
    r.line_d = r.log.column("d");
    r.line_heading_err = r.log.column("heading_err");
  }
  const auto speed = r.log.column("speed_kph"), ay = r.log.column("ay");
  const auto& d = r.line_d;
  const auto& he = r.line_heading_err;
  if (!speed.empty()) {
    s.top_speed_kph = *std::max_element(speed.begin(), speed.end());
    s.cte_min_m = *std::min_element(d.begin(), d.end());
    s.cte_max_m = *std::max_element(d.begin(), d.end());
    for (std::size_t i = 0; i < he.size(); ++i) {
      s.heading_err_max_deg = std::max(s.heading_err_max_deg, std::abs(he[i]) * 180.0 / kPi);
      s.max_lat_acc_mps2 = std::max(s.max_lat_acc_mps2, std::abs(ay[i]));
    }
  }
  const std::string& line_name = r.line_name;  // const: std::quoted would win for a non-const string
  s.set_json("line", quoted(line_name));
  return r;
}

std::string json_number(double v, int digits) {
  if (!std::isfinite(v)) return "null";
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.*g", std::clamp(digits, 1, 17), v);
  return buf;
}

namespace {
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

void Summary::set(const std::string& key, double v) { put(extra, key, json_number(v)); }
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
  for (std::size_t i = 0; i < s.lap_times_s.size(); ++i) o << (i ? "," : "") << json_number(s.lap_times_s[i]);
  o << "],\"top_speed_kph\":" << json_number(s.top_speed_kph) << ",\"cte_min_m\":" << json_number(s.cte_min_m)
    << ",\"cte_max_m\":" << json_number(s.cte_max_m) << ",\"heading_err_max_deg\":" << json_number(s.heading_err_max_deg)
    << ",\"max_lat_acc_mps2\":" << json_number(s.max_lat_acc_mps2) << ",\"collisions\":" << s.collisions
    << ",\"track_limit_violations\":" << s.track_limit_violations << ",\"rejected_commands\":" << s.rejected_commands
    << ",\"sim_seconds\":" << json_number(s.sim_seconds) << ",\"wall_seconds\":" << json_number(s.wall_seconds);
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
    row(("lap " + std::to_string(i + 1) + " time [s]").c_str(), json_number(s.lap_times_s[i]));
  row("top speed [km/h]", json_number(s.top_speed_kph));
  row("cross-track error min [m]", json_number(s.cte_min_m));
  row("cross-track error max [m]", json_number(s.cte_max_m));
  row("heading error max [deg]", json_number(s.heading_err_max_deg));
  row("max lateral acc [m/s^2]", json_number(s.max_lat_acc_mps2));
  row("collisions", std::to_string(s.collisions));
  row("track-limit violations", std::to_string(s.track_limit_violations));
  row("rejected commands", std::to_string(s.rejected_commands));
  row("simulated [s]", json_number(s.sim_seconds));
  row("wall clock [s]", json_number(s.wall_seconds));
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
  const auto x = r.log.column("x"), y = r.log.column("y"), v = r.log.column("speed_kph"), ax = r.log.column("ax"),
             ay = r.log.column("ay");
  if (!r.line_s.empty() && !r.profile_s.empty()) {
    // The run against its plan: where on the line the car was, how far off it, and the planned
    // speed there beside the driven one.
    const auto t = r.log.column("t");
    const double L = r.profile_s.back() + (r.profile_s.back() - r.profile_s.front()) / static_cast<double>(r.profile_s.size() - 1);
    std::ofstream f(add(dir / "line.csv"));
    f << "t,line_s,line_d,line_heading_err,profile_kph,speed_kph\n";
    char buf[192];
    for (std::size_t i = 0; i < r.line_s.size() && i < t.size(); ++i) {
      const double q = r.line_s[i] / L * static_cast<double>(r.profile_s.size());
      const auto k = static_cast<std::size_t>(q) % r.profile_s.size(), k1 = (k + 1) % r.profile_s.size();
      const double w = q - std::floor(q);
      std::snprintf(buf, sizeof buf, "%.3f,%.3f,%.4f,%.5f,%.3f,%.3f\n", t[i], r.line_s[i], r.line_d[i],
                    r.line_heading_err[i], (1 - w) * r.profile_kph[k] + w * r.profile_kph[k1], v[i]);
      f << buf;
    }
    if (!f) throw std::runtime_error("cannot write " + (dir / "line.csv").string());
  }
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
    if (!r.line.empty()) {
      std::vector<double> lx, ly;
      for (const auto& q : r.line) { lx.push_back(q.x()); ly.push_back(q.y()); }
      lx.push_back(r.line.front().x());
      ly.push_back(r.line.front().y());
      f.line(lx, ly, r.line_name, "#1f1f1f");
    }
    f.colored_line(x, y, v, "driven, speed [km/h]");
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
  {
    plot::Figure f;
    f.title = "Speed along the " + r.line_name + ": planned profile and driven";
    f.xlabel = "s on the line [m]";
    f.ylabel = "speed [km/h]";
    f.scatter(r.line_s, v, "driven", "", 1.2);
    if (!r.profile_s.empty()) f.line(r.profile_s, r.profile_kph, "profile", "#d62728");
    f.save_svg(add(dir / "speed_vs_s.svg"));
  }
  {
    const auto label = [](const Summary& sm) {
      return sm.controller == "lmpc" ? std::string("LMPC")
                 : sm.controller == "pp" ? std::string("pure pursuit")
                 : sm.controller == "mppi" ? std::string("MPPI (LMPC backup)") : sm.controller;
    };
    plot::Figure f;
    f.title = "Cross-track error to the " + r.line_name + " vs speed";
    f.xlabel = "speed [km/h]";
    f.ylabel = "cross-track error [m]";
    if (compare) f.scatter(compare->log.column("speed_kph"), compare->line_d, label(compare->summary), "#d62728", 1.2);
    f.scatter(v, r.line_d, label(r.summary), "", 1.2);
    f.save_svg(add(dir / "cte_vs_speed.svg"));
  }
  scatter("g-g diagram", "a_y [m/s^2]", "a_x [m/s^2]", ay, ax, "driven", true, "gg.svg");
  if (!r.acc_t.empty()) {
    // The paper's ACC figure: the gap to the leader, and the normalised throttle and brake.
    plot::Figure g;
    g.title = "ACC: gap to the leader";
    g.xlabel = "t [s]";
    g.ylabel = "gap [m]";
    g.line(r.acc_t, r.acc_gap_m, "gap (centre to centre)");
    g.line({r.acc_t.front(), r.acc_t.back()}, {r.acc_d0_m, r.acc_d0_m}, "d_0", "#d62728");
    g.save_svg(add(dir / "acc_gap.svg"));
    const auto t = r.log.column("t"), thr = r.log.column("throttle"), brk = r.log.column("brake_pa");
    std::vector<double> brake_n(brk.size());
    const double p_max = std::max(1.0, *std::max_element(brk.begin(), brk.end()));
    for (std::size_t i = 0; i < brk.size(); ++i) brake_n[i] = brk[i] / p_max;
    plot::Figure c;
    c.title = "ACC: normalised throttle and brake";
    c.xlabel = "t [s]";
    c.ylabel = "command [-] (brake over the run's peak pressure)";
    c.line(t, thr, "throttle");
    c.line(t, brake_n, "brake", "#d62728");
    c.save_svg(add(dir / "acc_commands.svg"));
  }
  return files;
}

}  // namespace ars::apps
