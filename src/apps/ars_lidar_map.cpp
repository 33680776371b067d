// ars-lidar-map: builds a prior point-cloud map for LiDAR localisation (ARS3, issue 17) from the
// simulator: drives a track's closed-loop race scenario, attaches the three simulated Iris
// LiDARs (ars/sim/lidar.hpp), de-skews every sweep with the ground-truth twist, places it with
// the ground-truth pose at the sweep's end (the car's RTK poses, as a survey lap would use them)
// and keeps the first point of each map voxel; then writes the map as a PCD file
// (ars/perception/pcd_io.hpp) that estimation::VoxelHashMap (ars/estimation/lidar_registration.hpp)
// and PCL both read.
//
//   ars-lidar-map [--track NAME|FILE.csv | --scenario NAME|FILE.yaml] [--laps N | --duration S]
//                 [--voxel M] [--out FILE.pcd] [--ascii] [--seed N] [--lines N] [--max-points N]
//
// Returns from the opponents' boxes are dropped (their ground-truth label): a map is of the
// static scene. The ego is driven on the ground truth (no estimator).
#include <array>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "ars/estimation/lidar_registration.hpp"
#include "ars/perception/lidar_deskew.hpp"
#include "ars/perception/pcd_io.hpp"
#include "ars/sim/lidar.hpp"
#include "cli.hpp"
#include "scenario_runner.hpp"

namespace {

using namespace ars;

constexpr std::array kLidarMapOptions{
    apps::OptionSpec{"--laps", 1, 100, "", "laps to drive (default 1)", true},
    apps::OptionSpec{"--duration", 0.1, 3600.0, "s", "simulated time to drive instead of laps"},
    apps::OptionSpec{"--voxel", 0.05, 5.0, "m", "map voxel: the first point of each is kept (default 0.25)"},
    apps::OptionSpec{"--seed", 0, 9e15, "", "seed of the sensor noise (default: the scenario's)", true},
    apps::OptionSpec{"--lines", 2, 4096, "", "scan lines per sensor (default 32)", true},
    apps::OptionSpec{"--max-points", 1e3, 1e8, "", "map points at most (default 2e7)", true},
};

const char* const kUsage =
    "usage: ars-lidar-map [--track NAME|FILE.csv | --scenario NAME|FILE.yaml] [--laps N | --duration S]\n"
    "                     [--voxel M] [--out FILE.pcd] [--ascii] [--seed N] [--lines N] [--max-points N]\n"
    "  --track      ims, lvms, road (their race scenarios: ims_time_trial, demo_lvms, road_lap) or a\n"
    "               track CSV (driven on its centreline at up to 200 km/h); default road\n"
    "  --scenario   a race scenario by name or YAML file (instead of --track)\n"
    "  --out        the PCD file to write (default out/<track>_map.pcd); --ascii for DATA ascii\n";

const apps::OptionSpec& option(const char* name) {
  for (const apps::OptionSpec& o : kLidarMapOptions)
    if (std::string(name) == o.name) return o;
  throw std::logic_error(std::string("no option ") + name);
}

struct MapArgs {
  std::optional<std::string> track, scenario;
  std::optional<int> laps;
  std::optional<double> duration;
  double voxel = 0.25;  ///< [m]
  std::string out;
  bool ascii = false;
  std::optional<std::uint64_t> seed;
  int lines = 32;
  std::size_t max_points = 20'000'000;
  bool help = false;
};

MapArgs parse(apps::Args& args) {
  MapArgs a;
  while (!args.empty()) {
    const std::string o = args.next();
    if (o == "--help" || o == "-h") a.help = true;
    else if (o == "--track") a.track = args.value(o);
    else if (o == "--scenario") a.scenario = args.value(o);
    else if (o == "--laps") a.laps = static_cast<int>(args.number(option("--laps")));
    else if (o == "--duration") a.duration = args.number(option("--duration"));
    else if (o == "--voxel") a.voxel = args.number(option("--voxel"));
    else if (o == "--out" || o == "-o") a.out = args.value(o);
    else if (o == "--ascii") a.ascii = true;
    else if (o == "--seed") a.seed = static_cast<std::uint64_t>(args.number(option("--seed")));
    else if (o == "--lines") a.lines = static_cast<int>(args.number(option("--lines")));
    else if (o == "--max-points") a.max_points = static_cast<std::size_t>(args.number(option("--max-points")));
    else throw std::invalid_argument("unknown option '" + o + "'");
  }
  if (a.track && a.scenario) throw std::invalid_argument("--track and --scenario exclude each other");
  if (a.laps && a.duration) throw std::invalid_argument("--laps and --duration exclude each other");
  return a;
}

/// The race scenario to drive: a built-in track's, a scenario by name or file, or a track CSV's
/// centreline.
sim::Scenario pick_scenario(const MapArgs& a) {
  sim::Scenario sc;
  if (a.scenario) {
    sc = apps::find_scenario(*a.scenario);
  } else {
    const std::string track = a.track.value_or("road");
    if (track == "road") sc = apps::find_scenario("road_lap");
    else if (track == "lvms") sc = apps::find_scenario("demo_lvms");
    else if (track == "ims") sc = apps::find_scenario("ims_time_trial");
    else {
      sc = apps::make_scenario("lidar_map", "ars-lidar-map on " + track, track, 1, 200.0);
      sc.line = "centre";
    }
  }
  if (sc.kind != "race")
    throw std::invalid_argument("scenario '" + sc.name + "' is of kind '" + sc.kind +
                                "'; ars-lidar-map drives race scenarios");
  sc.estimator = false;  // the map is placed with, and driven on, the ground truth
  sc.laps = 1;
  if (a.laps) sc.laps = *a.laps;
  if (a.duration) {
    sc.laps = 0;  // no lap limit: the time limit ends the run
    sc.t_max = *a.duration;
  }
  if (a.seed) sc.seed = *a.seed;
  return sc;
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

int main(int argc, char** argv) {
  try {
    apps::Args args(argc, argv);
    const MapArgs a = parse(args);
    if (a.help) {
      std::cout << kUsage;
      return 0;
    }
    const auto t0 = std::chrono::steady_clock::now();
    const sim::Scenario sc = pick_scenario(a);
    const auto ctx = apps::prepare_race(sc);
    apps::DriverBundle driver = apps::make_race_driver(*ctx);
    apps::EstimatorBundle no_estimator;

    const sim::LidarWorld world(ctx->track);
    sim::LidarSettings ls;
    ls.lines = a.lines;
    ls.seed = sc.seed + 1;
    sim::LidarModel model(sim::av21_lidar_mounts(), ls);

    estimation::VoxelFilter filter(a.voxel);
    std::vector<perception::PcdPoint> map;
    std::vector<perception::LidarPoint> deskewed;
    long long scans = 0, returns = 0, opponent_returns = 0, dropped_full = 0;
    model.attach(*ctx->sim, world, [&](const perception::LidarScan& scan) {
      ++scans;
      perception::deskew(scan, model.mounts()[static_cast<std::size_t>(scan.sensor)], scan.truth_twist, deskewed);
      for (const perception::LidarPoint& p : deskewed) {
        ++returns;
        if (p.label == perception::LidarLabel::Opponent) {
          ++opponent_returns;
          continue;
        }
        const Eigen::Vector3d q = scan.truth_map_vehicle * p.position();
        if (filter.insert(q) != estimation::VoxelInsert::Kept) continue;
        if (map.size() >= a.max_points) {
          ++dropped_full;
          continue;
        }
        map.push_back({static_cast<float>(q.x()), static_cast<float>(q.y()), static_cast<float>(q.z()), p.intensity});
      }
    });
    const auto t_run = std::chrono::steady_clock::now();
    const apps::RunResult r = apps::drive_race(*ctx, driver, no_estimator);
    const double run_s = seconds_since(t_run);

    const std::string out = a.out.empty() ? "out/" + ctx->track.name() + "_map.pcd" : a.out;
    const std::filesystem::path out_path(out);
    if (out_path.has_parent_path()) std::filesystem::create_directories(out_path.parent_path());
    perception::write_pcd(out_path, map, a.ascii ? perception::PcdData::Ascii : perception::PcdData::Binary);

    Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity()), hi = -lo;
    for (const perception::PcdPoint& p : map) {
      const Eigen::Vector3d v(p.x, p.y, p.z);
      lo = lo.cwiseMin(v);
      hi = hi.cwiseMax(v);
    }
    if (map.empty()) lo = hi = Eigen::Vector3d::Zero();
    std::printf("scenario     %s on %s (%.1f m), %s after %.1f s simulated\n", sc.name.c_str(), ctx->track.name().c_str(),
                ctx->track.length(), r.summary.status.c_str(), r.summary.sim_seconds);
    std::printf("scans        %lld sweeps of the %d sensors, %lld returns (%lld on opponents, dropped)\n", scans,
                static_cast<int>(model.mounts().size()), returns, opponent_returns);
    std::printf("map points   %zu at a %.3f m voxel%s\n", map.size(), a.voxel,
                dropped_full > 0 ? " (--max-points reached: the rest dropped)" : "");
    std::printf("extent       x %.1f .. %.1f m, y %.1f .. %.1f m, z %.2f .. %.2f m (%.1f x %.1f x %.2f m)\n", lo.x(),
                hi.x(), lo.y(), hi.y(), lo.z(), hi.z(), hi.x() - lo.x(), hi.y() - lo.y(), hi.z() - lo.z());
    std::printf("written      %s (PCD v0.7, DATA %s, %ju bytes)\n", out.c_str(), a.ascii ? "ascii" : "binary",
                static_cast<std::uintmax_t>(std::filesystem::file_size(out_path)));
    std::printf("wall time    %.1f s (the run with its scans %.1f s)\n", seconds_since(t0), run_s);
    return r.summary.status == "completed" || r.summary.status == "time_limit" ? 0 : 1;
  } catch (const std::exception& e) {
    std::cerr << "ars-lidar-map: " << e.what() << "\n" << kUsage;
    return 2;
  }
}
