// ars-sim: the scenario runner, the regression harness for the paper's experiments.
//   ars-sim list
//   ars-sim run NAME|FILE.yaml [--seed N] [--params FILE.yaml] [--json] [--out DIR]
//   ars-sim export-sensors NAME|FILE.yaml --out DIR [--seed N] [--duration S]
//   ars-sim sweep NAME|time_trial|h2h --seeds A-B [--threads N] [--shard I/N] [--json]
//   ars-sim sweep merge FILE...
#include <cmath>
#include <filesystem>
#include <fstream>
#include <thread>
#include <tuple>
#include <cstdio>
#include <initializer_list>
#include <iostream>
#include <utility>

#include "ars/core/bounded_io.hpp"
#include "ars/sim/radar.hpp"
#include "ars/sim/run_log.hpp"
#include "ars/sim/sensors.hpp"
#include "range_page.hpp"
#include "scenario_runner.hpp"
#include "sweep.hpp"
#include "tool_args.hpp"

namespace {
int usage(std::ostream& os, int code) {
  os << ars::apps::kSimUsage;
  return code;
}

/// sweep: time trials on plants drawn per seed (apps/sweep.hpp). One JSON line per run on
/// stdout in seed order, then the summary line (--json), or the summary as a table. merge: the
/// JSON lines of several shards' outputs, one summary over all. Exit 0 when every run completed
/// without a track-limit violation or a spin.
int sweep(const ars::apps::SimArgs& a) {
  using namespace ars::apps;
  if (a.command == "sweep" && a.sweep.target == "h2h") {
    // Head to head: one JSON line per run (--json), the summary always; exit 0 when every run
    // completed without a contact or a track-limit violation.
    const std::vector<H2hRun> runs = run_h2h_sweep(a.sweep);
    bool ok = true;
    for (const auto& r : runs) {
      if (a.json) std::cout << to_json_line(r) << "\n";
      ok = ok && r.status == "completed" && r.collisions == 0 && r.track_limit_violations == 0;
    }
    std::cout << summary_json(runs) << "\n";
    return ok ? 0 : 1;
  }
  std::vector<SweepRun> runs;
  bool json = a.json;
  if (a.command == "sweep-merge") {
    for (const std::string& file : a.merge_files) {
      std::ifstream in = ars::open_bounded(file, "sweep shard file", ars::FileLimits{256ull << 20, 1 << 16});
      ars::BoundedLines lines(in, 1 << 16);
      std::string line;
      int lineno = 0;
      while (lines.next(line)) {
        ++lineno;
        if (lines.too_long()) throw ars::ParseError(file, lineno, "line longer than 65536 characters");
        if (line.empty() || is_summary_line(line)) continue;
        runs.push_back(parse_json_line(line, file, lineno));
      }
    }
    json = true;
    for (const auto& r : runs) std::cout << to_json_line(r) << "\n";
  } else {
    runs = run_sweep(a.sweep);
    if (json)
      for (const auto& r : runs) std::cout << to_json_line(r) << "\n";
  }
  const std::string summary = summary_json(runs);
  if (json) {
    std::cout << summary << "\n";
  } else {
    for (const auto& r : runs)
      std::printf("seed %-6llu %-18s %-11s ratio %-8.4f |cte| %-6.3f viol %d%s\n",
                  static_cast<unsigned long long>(r.seed), r.scenario.c_str(), r.status.c_str(), r.lap_ratio(),
                  r.cte_abs_max_m, r.track_limit_violations, r.spun ? " SPUN" : "");
    std::cout << summary << "\n";
  }
  bool ok = true;
  for (const auto& r : runs) ok = ok && r.status == "completed" && r.track_limit_violations == 0 && !r.spun;
  return ok ? 0 : 1;
}

/// export-sensors: drives the scenario on ground truth (its driver, never the estimator) and
/// writes what the simulated sensors measured, one CSV per sensor (columns in the header line):
///   imu.csv       125 Hz IMU at the CoG, body frame (x forward, y left, z up), mount removed:
///                 t [s], gyro gx,gy,gz [rad/s], specific force ax,ay,az [m/s^2]; bias and noise
///   truth.csv     the CoG's true state at each imu.csv row: t, map ENU x,y,z [m], vx,vy,vz [m/s],
///                 ZYX roll,pitch,yaw [rad]
///   gnss.csv      20 Hz RTK fixes of the roof receiver ("top"): validity time t and arrival time
///                 t_arrival [s]; antenna position x,y,z and std devs sx,sy,sz [m]; antenna
///                 velocity vx,vy,vz and std devs [m/s]; dual-antenna heading (vehicle yaw) and
///                 its std dev [rad]; the antenna lever arm from the CoG, body frame [m]
///   radar.csv     one row per detection of the front (sensor 0) and rear (sensor 1) ARS548
///                 radars at 20 Hz: polar measurement, std devs and quality fields
///   ego.csv       the ego car's true planar pose and body velocity at each radar frame
///   opponents.csv every opponent's true position and velocity at each radar frame
int export_sensors(const ars::apps::SimArgs& a) {
  using namespace ars;
  sim::Scenario sc = apps::find_scenario(a.target);
  if (a.seed) sc.seed = *a.seed;
  if (a.duration) {
    sc.t_max = *a.duration;
    sc.laps = 0;
  }
  const std::string& out = a.out;
  const std::filesystem::path dir(out);
  std::filesystem::create_directories(dir);

  const auto ctx = apps::prepare_race(sc);
  apps::DriverBundle driver = apps::make_race_driver(*ctx);
  sim::Simulator& s = *ctx->sim;
  using sim::detail::sensor_seed;
  sim::ImuModel imu(sim::novatel_imu("imu", Eigen::Vector3d::Zero()), sensor_seed(sc.seed, 31));
  sim::GnssReceiver gnss(sim::gnss_top(), sensor_seed(sc.seed, 11));
  sim::RadarModelSettings rs;
  rs.seed = sc.seed * 7919 + 17;
  sim::RadarModel radar({perception::front_radar(), perception::rear_radar()}, rs);
  perception::RadarFrame frame;

  // One run log per file (RunLog writes the header line and the rows).
  sim::RunLog imu_csv({"t", "gx", "gy", "gz", "ax", "ay", "az"});
  sim::RunLog truth_csv({"t", "x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw"});
  sim::RunLog gnss_csv({"t", "t_arrival", "x", "y", "z", "sx", "sy", "sz", "vx", "vy", "vz", "svx", "svy", "svz",
                        "heading", "heading_std", "lever_x", "lever_y", "lever_z"});
  sim::RunLog radar_csv({"t", "sensor", "range", "azimuth", "elevation", "range_rate", "range_std", "azimuth_std",
                         "elevation_std", "range_rate_std", "rcs", "existence_probability", "multi_target_probability",
                         "ambiguous"});
  sim::RunLog ego_csv({"t", "x", "y", "psi", "vx", "vy", "yaw_rate"});
  sim::RunLog opp_csv({"t", "index", "x", "y", "vx", "vy"});
  const auto row = [](sim::RunLog& log, std::initializer_list<double> values) { log.append(values); };

  s.add_task(imu.spec().rate_hz, [&](const sim::Simulator& x) {
    const sim::TruthKinematics k = sim::truth_kinematics(x);
    const sim::ImuReading r = imu.sample(k);
    row(imu_csv, {r.t, r.gyro.x(), r.gyro.y(), r.gyro.z(), r.accel.x(), r.accel.y(), r.accel.z()});
    row(truth_csv, {k.t, k.p_map.x(), k.p_map.y(), k.p_map.z(), k.v_map.x(), k.v_map.y(), k.v_map.z(), k.roll,
                   k.pitch, k.yaw});
  });
  s.add_task(gnss.spec().rate_hz, [&](const sim::Simulator& x) {
    const sim::TruthKinematics k = sim::truth_kinematics(x);
    gnss.sample(k);
    const Eigen::Vector3d& l = gnss.spec().lever_arm;
    sim::GnssFix f;
    while (gnss.poll(k.t + gnss.spec().latency, f))  // the fix just measured (none in an outage)
      row(gnss_csv, {f.t, f.t_arrival, f.p_map.x(), f.p_map.y(), f.p_map.z(), f.p_std.x(), f.p_std.y(), f.p_std.z(),
                    f.v_map.x(), f.v_map.y(), f.v_map.z(), f.v_std.x(), f.v_std.y(), f.v_std.z(), f.heading,
                    f.heading_std, l.x(), l.y(), l.z()});
  });
  s.add_task(rs.rate_hz, [&](const sim::Simulator& x) {
    const perception::EgoKinematics e = sim::ground_truth_ego(x);
    row(ego_csv, {x.time(), e.x, e.y, e.psi, e.vx, e.vy, e.yaw_rate});
    for (std::size_t i = 0; i < x.opponents().size(); ++i) {
      const sim::OpponentState& o = x.opponents()[i];
      row(opp_csv, {x.time(), static_cast<double>(i), o.p.x(), o.p.y(), o.v * std::cos(o.psi), o.v * std::sin(o.psi)});
    }
    for (int sensor = 0; sensor < 2; ++sensor) {
      radar.measure(x, sensor, frame);
      for (const perception::RadarDetection& d : frame.detections)
        row(radar_csv, {frame.t, static_cast<double>(sensor), d.range, d.azimuth, d.elevation, d.range_rate,
                       d.range_std, d.azimuth_std, d.elevation_std, d.range_rate_std, d.rcs,
                       d.existence_probability, d.multi_target_probability, d.ambiguous ? 1.0 : 0.0});
    }
  });
  const sim::RunStatus st = s.run(driver.drive);
  for (const auto& [log, name] : {std::pair{&imu_csv, "imu.csv"}, {&truth_csv, "truth.csv"}, {&gnss_csv, "gnss.csv"},
                                   {&radar_csv, "radar.csv"}, {&ego_csv, "ego.csv"}, {&opp_csv, "opponents.csv"}}) {
    log->write_csv(dir / name);
    std::cerr << "wrote " << (dir / name).string() << "\n";
  }
  if (st != sim::RunStatus::Completed && st != sim::RunStatus::TimeLimit) {
    std::cerr << "ars-sim: export-sensors: the run ended with " << sim::to_string(st) << " at t = " << s.time()
              << " s\n";
    return 1;
  }
  return 0;
}
}  // namespace

int main(int argc, char** argv) {
  using namespace ars::apps;
  try {
    Args args(argc, argv);
    if (args.empty()) return usage(std::cerr, 2);
    const SimArgs a = parse_sim_args(args);
    if (a.command == "help") return usage(std::cout, 0);
    if (a.command == "list") {
      for (const auto& s : builtin_scenarios()) std::cout << s.name << "\t" << s.description << "\n";
      return 0;
    }
    if (a.command == "ranges") {
      std::cout << range_page();
      return 0;
    }
    if (a.command == "export-sensors") return export_sensors(a);
    if (a.command == "sweep" || a.command == "sweep-merge") return sweep(a);
    ars::sim::Scenario sc = find_scenario(a.target);
    if (a.seed) sc.seed = *a.seed;
    if (!a.params_file.empty()) apply_params_file(sc, a.params_file);
    const RunResult r = run_scenario(sc);
    print_summary(r.summary, a.json);
    if (!a.out.empty()) {
      for (const auto& f : write_outputs(r, a.out)) std::cerr << "wrote " << f.string() << "\n";
    }
    return r.summary.status == "completed" ? 0 : 1;
  } catch (const std::exception& e) {
    std::cerr << "ars-sim: " << e.what() << "\n";
    return 2;
  }
}
