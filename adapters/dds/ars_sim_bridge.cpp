// ars-sim-bridge: the simulator as the car, over DDS. It publishes the car's sensors with the
// car's messages and topics (three IMUs, both NovAtel receivers, wheel speeds, steering and
// powertrain reports, the two ARS548 radars) and applies the DBW commands it receives.
//
// Lock-step (the default, for tests): at every control tick the bridge publishes /clock and an
// ars_msgs/SimSync with the number of samples it has published per stream, then waits until
// every node in the loop has acknowledged the step (ars_msgs/StepAck, with the number of
// messages it has published) and it has received that many; only then does simulated time move
// on. The run is then as deterministic as the in-process one. Real time (--realtime): the
// simulation is paced to the wall clock and the latest command is applied, as on the car.
//
// At the end it prints one JSON line: the race summary of the in-process runs (laps, CTE range,
// ...), the localisation error of the received odometry against the truth, per-stream counts.
//
// Over CAN (--can DBW_NODE --dbc FILE [--can-log FILE], real time only): the commands take the
// car's own path. The bridge starts ars-dbw-node on one end of a socketpair and is the DBW on
// the other (can::DbwEmulator): the control node's DDS commands go through the node to CAN
// frames, the emulator applies them to the plant, and the wheel-speed, steering and powertrain
// reports and the base station's heartbeat go back as frames, which the node publishes on DDS.
// The commands are applied once the node reports its watchdogs armed (/ars/dbw_mode nominal),
// as autonomy is engaged on the car. The node runs on the simulator's /clock (--sim-time): it
// forwards each command at once, so in lock-step the bridge also waits for the command frames
// of the step before it moves on, and the run is as repeatable as the DDS one.
#include <algorithm>
#include <array>
#include <chrono>
#include <functional>
#include <map>
#include <cstdio>
#include <iostream>
#include <limits>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "ars/core/error.hpp"
#include "ars/estimation/metrics.hpp"
#include "ars/sim/radar.hpp"
#include "ars/sim/sim_estimator.hpp"
#include "cli.hpp"
#include "convert.hpp"
#include "node_common.hpp"
#include "scenario_runner.hpp"
#ifdef ARS_BRIDGE_CAN
#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include "ars/can/dbc.hpp"
#include "ars/can/dbw.hpp"
#include "ars/can/transport.hpp"
extern char** environ;
#endif

namespace {

using namespace ars;
using namespace ars::dds;

struct BridgeConfig {
  std::string scenario = "demo_lvms_estimated";
  int laps = 0;  ///< 0: the scenario's
  bool lockstep = true;
  bool radar = true;
  std::vector<std::string> nodes{"localization", "perception", "control"};
  double step_timeout_s = 10.0;     ///< a node that does not acknowledge a step within this fails the run [s]
  double discovery_timeout_s = 20.0;
  double origin_lat_deg = 36.2719, origin_lon_deg = -115.0104, origin_height_m = 600.0;  // LVMS
  GnssWireSettings gnss{};
  double steering_ratio = 15.0;
  struct Topics {
    std::string imu[3] = {"/novatel_top/rawimu", "/novatel_bottom/rawimu", "/vectornav/imu"};
    std::string bestpos[2] = {"/novatel_top/bestpos", "/novatel_bottom/bestpos"};
    std::string bestvel[2] = {"/novatel_top/bestvel", "/novatel_bottom/bestvel"};
    std::string heading2[2] = {"/novatel_top/heading2", "/novatel_bottom/heading2"};
    std::string wheel_speed = "/raptor_dbw_interface/wheel_speed_report";
    std::string steering_report = "/raptor_dbw_interface/steering_report";
    std::string pt_report = "/raptor_dbw_interface/pt_report";
    std::string radar[2] = {"/radar_front/detections", "/radar_rear/detections"};
    std::string steering_cmd = "/raptor_dbw_interface/steering_cmd";
    std::string accelerator_cmd = "/raptor_dbw_interface/accelerator_pedal_cmd";
    std::string brake_cmd = "/raptor_dbw_interface/brake_cmd";
    std::string gear_cmd = "/raptor_dbw_interface/gear_cmd";
    std::string odometry = "/odometry/filtered";
    std::string clock = "/clock";
    std::string sync = "/ars/sim/sync";
    std::string ack = "/ars/sim/ack";
  } topics;
};

BridgeConfig read_config(Config& c) {
  BridgeConfig b;
  b.scenario = c.text("scenario", b.scenario);
  b.laps = static_cast<int>(c.integer("laps", 0, 0, 100));
  b.lockstep = c.text("mode", "lockstep") == "lockstep";
  b.radar = c.flag("radar", b.radar);
  b.step_timeout_s = c.number("step_timeout_s", b.step_timeout_s, 0.1, 600.0);
  b.discovery_timeout_s = c.number("discovery_timeout_s", b.discovery_timeout_s, 0.1, 600.0);
  b.origin_lat_deg = c.number("origin.lat_deg", b.origin_lat_deg, -90.0, 90.0);
  b.origin_lon_deg = c.number("origin.lon_deg", b.origin_lon_deg, -180.0, 180.0);
  b.origin_height_m = c.number("origin.height_m", b.origin_height_m, -1e4, 1e5);
  b.gnss.gps_week0 = static_cast<std::uint16_t>(c.integer("gnss.gps_week0", b.gnss.gps_week0, 0, 60000));
  b.steering_ratio = c.number("steering_ratio", b.steering_ratio, find_range(range_table(model::av24()), "steering.ratio"));
  const std::string nodes = c.text("nodes", "localization,perception,control");
  b.nodes.clear();
  std::stringstream ss(nodes);
  for (std::string n; std::getline(ss, n, ',');) {
    if (n != "localization" && n != "perception" && n != "control")
      throw ConfigError(c.file() + ": nodes: '" + n + "' is not one of localization, perception, control");
    b.nodes.push_back(n);
  }
  auto& t = b.topics;
  for (int i = 0; i < 3; ++i) t.imu[i] = c.topic("topics.imu." + std::to_string(i), t.imu[i]);
  for (int i = 0; i < 2; ++i) {
    t.bestpos[i] = c.topic("topics.bestpos." + std::to_string(i), t.bestpos[i]);
    t.bestvel[i] = c.topic("topics.bestvel." + std::to_string(i), t.bestvel[i]);
    t.heading2[i] = c.topic("topics.heading2." + std::to_string(i), t.heading2[i]);
    t.radar[i] = c.topic("topics.radar." + std::to_string(i), t.radar[i]);
  }
  t.odometry = c.topic("topics.odometry", t.odometry);
  c.finish();
  return b;
}

/// The sensor suite's sink: every sample goes on the wire at once, and is counted.
std::int64_t stamp_ns(const TimeMsg& t) { return static_cast<std::int64_t>(t.sec) * 1000000000LL + t.nanosec; }

struct Publisher {
  const BridgeConfig& cfg;
  const geo::LocalEnuFrame<double>& frame;
  const model::VehicleParams& params;
  std::vector<std::unique_ptr<Writer<ImuMsg>>> imu_w;
  std::vector<std::unique_ptr<Writer<BestPosMsg>>> bestpos;
  std::vector<std::unique_ptr<Writer<BestVelMsg>>> bestvel;
  std::vector<std::unique_ptr<Writer<Heading2Msg>>> heading2;
  std::unique_ptr<Writer<WheelSpeedMsg>> wheel;
  std::unique_ptr<Writer<SteeringReportMsg>> steering;
  double t_now = 0.0;
  std::uint32_t gnss_seq = 0;
  std::uint64_t counts[7] = {};  // imu x3, gnss top, gnss bottom, wheel, radar
  /// The last IMU samples' stamps and publication times [ns], for the IMU-to-odometry latency.
  std::array<std::pair<std::int64_t, std::int64_t>, 64> published{};
  std::size_t n_published = 0;

  static constexpr const char* kImuFrames[3] = {"novatel_top_imu", "novatel_bottom_imu", "vectornav_imu"};

  void imu_sample(int i, const sim::ImuReading& r) {
    t_now = r.t;  // the fixes polled right after this sample arrive now
    ImuMsg m;
    to_imu({r.t, r.gyro, r.accel}, kImuFrames[i], m);
    imu_w[static_cast<std::size_t>(i)]->write(m);
    published[n_published++ % published.size()] = {stamp_ns(m.header.stamp), wall_ns()};
    ++counts[i];
  }
  /// The in-process localizer fed the same samples (the reference the node is scored against).
  sim::LocalizerSink<3>* reference = nullptr;
  void imu(int i, const sim::ImuReading& r) {
    imu_sample(i, r);
    if (reference) reference->imu(i, r);
  }
  void gnss(estimation::GnssSource src, const sim::GnssFix& f) {
    if (reference) reference->gnss(src, f);
    const int k = src == estimation::GnssSource::Top ? 0 : 1;
    GnssFixOut o;
    o.t = f.t;
    o.solution = f.solution == sim::GnssSolution::Fixed   ? GnssSolutionType::Fixed
                 : f.solution == sim::GnssSolution::Float ? GnssSolutionType::Float
                 : f.solution == sim::GnssSolution::Single ? GnssSolutionType::Single
                                                           : GnssSolutionType::None;
    o.p_map = f.p_map;
    o.p_std = f.p_std;
    o.v_map = f.v_map;
    o.heading = f.heading;
    o.heading_std = f.heading_std;
    const char* fid = k == 0 ? "gps_top" : "gps_bottom";
    BestPosMsg p;
    to_bestpos(o, t_now, frame, cfg.gnss, fid, gnss_seq, p);
    BestVelMsg v;
    to_bestvel(o, t_now, cfg.gnss, fid, gnss_seq, v);
    Heading2Msg h;
    to_heading2(o, t_now, cfg.gnss, fid, gnss_seq, h);
    ++gnss_seq;
    bestpos[static_cast<std::size_t>(k)]->write(p);
    bestvel[static_cast<std::size_t>(k)]->write(v);
    heading2[static_cast<std::size_t>(k)]->write(h);
    ++counts[3 + k];
  }
  void tick(double t) {
    t_now = t;
    if (reference) reference->tick(t);
  }
  /// Set in CAN mode: the wheel speeds and the steering angle go out as the DBW's report frames.
  std::function<void(const sim::WheelSpeedReading&)> wheels_over_can{};
  void wheels(const sim::WheelSpeedReading& w) {
    if (reference) reference->wheels(w);
    if (wheels_over_can) {
      wheels_over_can(w);
      ++counts[5];
      return;
    }
    // The steering report first: the localizer pairs each wheel report with the latest angle.
    SteeringReportMsg s;
    to_steering_report(w.t, w.steer, cfg.steering_ratio, "base_link", s);
    steering->write(s);
    WheelSpeedMsg m;
    to_wheel_speed(w.t, w.speed, "base_link", m);
    wheel->write(m);
    ++counts[5];
  }
};

#ifdef ARS_BRIDGE_CAN
/// The CAN half of the loop: ars-dbw-node as a child on a socketpair, this end the DBW.
struct CanLink {
  can::Database db;
  can::FdTransport bus{-1};
  can::DbwEmulator emu;
  pid_t node = -1;
  std::string node_out;
  std::uint64_t rx = 0, tx = 0, tx_failed = 0;
  can::BaseToCarSummary base{};
  can::VehicleFeedback fb{};

  CanLink(const std::string& node_path, const std::string& dbc, const std::string& log, int domain, double steering_ratio)
      : db(can::load_dbc(dbc)), emu(db, settings(steering_ratio), can::EmulatorSettings{}) {
    steering_id = db.at("steering_cmd").id;
    auto [mine, theirs] = can::FdTransport::pair();
    bus = std::move(mine);
    node_out = "/tmp/ars_sim_bridge_dbw_" + std::to_string(::getpid()) + ".json";
    // --sim-time: the reports carry the simulator's /clock, as the nodes' own stamps do.
    std::vector<std::string> a{node_path, "run", "--dbc", dbc, "--fd", "3", "--dds", "--domain", std::to_string(domain),
                               "--sim-time", "--steering-ratio", std::to_string(steering_ratio)};
    if (!log.empty()) a.insert(a.end(), {"--record", log});
    std::vector<char*> argv;
    for (auto& s : a) argv.push_back(s.data());
    argv.push_back(nullptr);
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_adddup2(&fa, theirs.fd(), 3);
    posix_spawn_file_actions_addopen(&fa, 1, node_out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int rc = posix_spawn(&node, argv[0], &fa, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&fa);
    if (rc != 0) throw DdsError("cannot start " + node_path + " (" + std::to_string(rc) + ")");
  }
  static can::DbwSettings settings(double ratio) {
    can::DbwSettings s;
    s.steering_ratio = ratio;
    return s;
  }
  /// Every frame waiting, into the emulator.
  void drain(double t) {
    can::CanFrame f;
    while (bus.receive(f, 0.0) == can::IoStatus::Ok) take(f, t);
  }
  /// Lock-step: blocks until `n` steering command frames have come in all (one per command the
  /// control node sent: the node forwards each at once on the simulator's clock), or timeout_s.
  bool wait_steering(std::uint64_t n, double timeout_s, double t) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    can::CanFrame f;
    while (steer_frames < n) {
      const double left = std::chrono::duration<double>(deadline - std::chrono::steady_clock::now()).count();
      if (left <= 0.0) return false;
      if (bus.receive(f, std::min(left, 0.1)) == can::IoStatus::Ok) take(f, t);
    }
    drain(t);
    return true;
  }
  void take(const can::CanFrame& f, double t) {
    ++rx;
    if (f.id == steering_id && !f.extended) ++steer_frames;
    emu.receive(f, t);
  }
  std::uint32_t steering_id = 0;
  std::uint64_t steer_frames = 0;
  /// One cycle of reports, with the base station's heartbeat moving on.
  void report(const sim::WheelSpeedReading& w) {
    fb.wheels = {w.speed[0], w.speed[1], w.speed[2], w.speed[3]};
    fb.delta = w.steer;
    base.heartbeat = (base.heartbeat + 1) % 16;
    emu.set_base(base);
    std::array<can::CanFrame, can::DbwEmulator::kReports> frames;
    emu.reports(fb, frames);
    for (const auto& fr : frames) (bus.send(fr) == can::IoStatus::Ok ? tx : tx_failed)++;
  }
  /// Stops the node (SIGTERM: its last act is a safe-stop frame set) and returns its summary.
  std::string finish() {
    if (node < 0) return "null";
    ::kill(node, SIGTERM);
    int st = 0;
    (void)::waitpid(node, &st, 0);
    node = -1;
    std::FILE* f = std::fopen(node_out.c_str(), "r");
    std::string line;
    if (f) {
      char buf[4096];
      while (std::fgets(buf, sizeof buf, f)) line = buf;
      std::fclose(f);
      std::remove(node_out.c_str());
    }
    while (!line.empty() && (line.back() == '\n' || line.back() == '\r')) line.pop_back();
    return line.empty() || line[0] != '{' ? "null" : line;
  }
  ~CanLink() { (void)finish(); }
  CanLink(const CanLink&) = delete;
  CanLink& operator=(const CanLink&) = delete;
};
#endif

int run(int argc, char** argv) {
  apps::Args args(argc, argv);
  std::string config_path, summary_path;
  std::optional<int> domain, laps;
  std::optional<std::string> scenario;
  bool realtime = false;
  std::string can_node, dbc, can_log;
  while (!args.empty()) {
    const std::string a = args.next();
    if (a == "--config") config_path = args.value(a);
    else if (a == "--domain") domain = static_cast<int>(args.integer(a));
    else if (a == "--laps") laps = static_cast<int>(args.integer(a));
    else if (a == "--scenario") scenario = args.value(a);
    else if (a == "--summary") summary_path = args.value(a);
    else if (a == "--realtime") realtime = true;
    else if (a == "--can") can_node = args.value(a);
    else if (a == "--dbc") dbc = args.value(a);
    else if (a == "--can-log") can_log = args.value(a);
    else throw std::invalid_argument("unknown option '" + a + "' (ars-sim-bridge [--config FILE] [--domain ID] [--laps N] [--scenario NAME] [--realtime] [--summary FILE] [--can DBW_NODE --dbc FILE [--can-log FILE]])");
  }
  if (can_node.empty() != dbc.empty()) throw std::invalid_argument("--can and --dbc go together");
  if (!can_log.empty() && can_node.empty()) throw std::invalid_argument("--can-log needs --can");
#ifndef ARS_BRIDGE_CAN
  if (!can_node.empty()) throw std::invalid_argument("--can: this bridge was built without ars::can");
#endif

  Config cfg_file = config_path.empty() ? Config() : Config::load(config_path);
  BridgeConfig cfg = read_config(cfg_file);
  if (scenario) cfg.scenario = *scenario;
  if (laps) {
    if (*laps < 1 || *laps > 100) throw std::invalid_argument("--laps must be in [1, 100]");
    cfg.laps = *laps;
  }
  if (realtime) cfg.lockstep = false;

  sim::Scenario sc = apps::find_scenario(cfg.scenario);
  if (cfg.laps > 0) sc.laps = cfg.laps;
  const auto ctx = apps::prepare_race(sc);
  const geo::LocalEnuFrame<double> frame(cfg.origin_lat_deg * kPi / 180.0, cfg.origin_lon_deg * kPi / 180.0, cfg.origin_height_m);

  install_stop_handlers();
  const int domain_id = domain ? *domain : domain_from_env(0);
  const Participant pp(domain_id);
#ifdef ARS_BRIDGE_CAN
  std::unique_ptr<CanLink> can_link;
  if (!can_node.empty()) can_link = std::make_unique<CanLink>(can_node, dbc, can_log, domain_id, cfg.steering_ratio);
#endif
  const bool over_can = !can_node.empty();
  Reader<GearCmdMsg> dbw_mode_r(pp, "/ars/dbw_mode", Qos::Reliable);  // ars-dbw-node's mode (CAN mode)
  [[maybe_unused]] bool dbw_armed = false, dbw_safe_stop = false;
  Publisher pub{cfg, frame, ctx->model.params(), {}, {}, {}, {}, {}, {}};
  for (int i = 0; i < 3; ++i) pub.imu_w.push_back(std::make_unique<Writer<ImuMsg>>(pp, cfg.topics.imu[i], Qos::SensorData));
  for (int i = 0; i < 2; ++i) {
    pub.bestpos.push_back(std::make_unique<Writer<BestPosMsg>>(pp, cfg.topics.bestpos[i], Qos::SensorData));
    pub.bestvel.push_back(std::make_unique<Writer<BestVelMsg>>(pp, cfg.topics.bestvel[i], Qos::SensorData));
    pub.heading2.push_back(std::make_unique<Writer<Heading2Msg>>(pp, cfg.topics.heading2[i], Qos::SensorData));
  }
  pub.wheel = std::make_unique<Writer<WheelSpeedMsg>>(pp, cfg.topics.wheel_speed, Qos::SensorData);
  pub.steering = std::make_unique<Writer<SteeringReportMsg>>(pp, cfg.topics.steering_report, Qos::SensorData);
  Writer<PtReportMsg> pt(pp, cfg.topics.pt_report, Qos::SensorData);
  std::vector<std::unique_ptr<Writer<DetectionListMsg>>> radar_w;
  for (int i = 0; i < 2; ++i) radar_w.push_back(std::make_unique<Writer<DetectionListMsg>>(pp, cfg.topics.radar[i], Qos::SensorData));
  Writer<ClockMsg> clock(pp, cfg.topics.clock, Qos::Reliable);
  Writer<SimSyncMsg> sync(pp, cfg.topics.sync, Qos::LockStep);
  Reader<SteeringCmdMsg> steer_r(pp, cfg.topics.steering_cmd, Qos::Reliable);
  Reader<AcceleratorCmdMsg> accel_r(pp, cfg.topics.accelerator_cmd, Qos::Reliable);
  Reader<BrakeCmdMsg> brake_r(pp, cfg.topics.brake_cmd, Qos::Reliable);
  Reader<GearCmdMsg> gear_r(pp, cfg.topics.gear_cmd, Qos::Reliable);
  Reader<OdometryMsg> odom_r(pp, cfg.topics.odometry, Qos::Reliable);
  Reader<StepAckMsg> ack_r(pp, cfg.topics.ack, Qos::LockStep);
  Reader<OpponentListMsg> opp_r(pp, "/ars/opponents", Qos::Reliable);  // for the radar-to-opponents latency
  std::array<std::pair<std::int64_t, std::int64_t>, 16> radar_published{};  // (stamp, wall) [ns]
  std::size_t n_radar_published = 0;
  std::vector<double> radar_latency_us;

  // The car's sensors, the same models and seeds as the in-process estimator's.
  const sim::SimEstimatorConfig est_cfg = apps::estimator_config(sc);
  // The library's localizer on the same sample streams in this process, called as the
  // in-process scenarios call it (once per control step): the node's odometry must match it, so
  // the wire, the node's queueing and its lock-step lose nothing (tests/dds/sil_compare.sh).
  estimation::Localizer<3> reference(sim::localizer_settings(est_cfg), ctx->model.params(), ctx->model.front_tyre(),
                                     ctx->model.rear_tyre());
  sim::LocalizerSink<3> reference_sink{reference};
  pub.reference = &reference_sink;
  estimation::ErrorStats reference_err;
  sim::SensorSuite<Publisher> sensors(*ctx->sim, ctx->track, ctx->model, est_cfg, sc.seed, pub);
  std::unique_ptr<sim::RadarModel> radar;
  perception::RadarFrame rframe;
  auto dl = std::make_unique<DetectionListMsg>();  // 35 KB: not on the stack
  if (cfg.radar) {
    radar = std::make_unique<sim::RadarModel>(std::vector<perception::RadarMount>{perception::front_radar(), perception::rear_radar()});
    rframe.detections.reserve(800);
    ctx->sim->add_task(20.0, [&](const sim::Simulator& s) {
      for (int k = 0; k < 2; ++k) {
        radar->measure(s, k, rframe);
        if (to_detection_list(rframe, radar->mounts()[static_cast<std::size_t>(k)], k == 0 ? "radar_front" : "radar_rear", *dl) !=
            Refusal::None)
          throw ars::InputError("radar frame with more than 800 detections");
        radar_w[static_cast<std::size_t>(k)]->write(*dl);
      }
      radar_published[n_radar_published++ % radar_published.size()] = {stamp_ns(dl->header.stamp), wall_ns()};
      ++pub.counts[6];
    });
  }

  // Discovery: every node must be up and matched before the car moves (a type or QoS mismatch
  // never matches, and is reported here by topic).
  const auto discovery = std::chrono::milliseconds(static_cast<long long>(cfg.discovery_timeout_s * 1000));
  const std::size_t n_nodes = cfg.nodes.size();
  auto need = [&](const std::string& node) { return std::find(cfg.nodes.begin(), cfg.nodes.end(), node) != cfg.nodes.end(); };
  struct Check {
    std::string topic;
    std::function<std::uint32_t()> matched;
    std::uint32_t want;
  };
  std::vector<Check> checks{{cfg.topics.sync, [&] { return sync.matched(); }, static_cast<std::uint32_t>(n_nodes)},
                            {cfg.topics.ack, [&] { return ack_r.matched(); }, static_cast<std::uint32_t>(n_nodes)}};
  if (need("localization")) {
    for (int i = 0; i < 3; ++i) checks.push_back({cfg.topics.imu[i], [&, i] { return pub.imu_w[static_cast<std::size_t>(i)]->matched(); }, 1});
    for (int i = 0; i < 2; ++i) checks.push_back({cfg.topics.bestpos[i], [&, i] { return pub.bestpos[static_cast<std::size_t>(i)]->matched(); }, 1});
    if (!over_can) checks.push_back({cfg.topics.wheel_speed, [&] { return pub.wheel->matched(); }, 1});
    checks.push_back({cfg.topics.odometry, [&] { return odom_r.matched(); }, 1});
  }
  if (over_can) checks.push_back({"/ars/dbw_mode", [&] { return dbw_mode_r.matched(); }, 1});
  if (need("control") && !over_can) {
    checks.push_back({cfg.topics.steering_cmd, [&] { return steer_r.matched(); }, 1});
    checks.push_back({cfg.topics.accelerator_cmd, [&] { return accel_r.matched(); }, 1});
    checks.push_back({cfg.topics.brake_cmd, [&] { return brake_r.matched(); }, 1});
    checks.push_back({cfg.topics.gear_cmd, [&] { return gear_r.matched(); }, 1});
  }
  if (need("perception") && cfg.radar) checks.push_back({cfg.topics.radar[0], [&] { return radar_w[0]->matched(); }, 1});
  for (const auto& c : checks)
    if (!wait_until([&] { return c.matched() >= c.want || stop_requested(); }, discovery) || stop_requested())
      throw DdsError("discovery: " + c.topic + " has " + std::to_string(c.matched()) + " of " + std::to_string(c.want) +
                     " peers after " + std::to_string(cfg.discovery_timeout_s) + " s (a node is down, or its type or QoS does not match)");

  // Every node says it is ready (StepAck sequence 0) once its readers know their writers.
  if (cfg.lockstep) {
    std::map<std::string, bool> ready;
    if (!wait_until(
            [&] {
              (void)ack_r.take([&](const StepAckMsg& a, const dds_sample_info_t&) {
                if (a.sequence == 0) ready[a.node] = true;
              });
              return ready.size() >= n_nodes || stop_requested();
            },
            discovery) ||
        stop_requested()) {
      std::string missing;
      for (const auto& n : cfg.nodes)
        if (!ready.count(n)) missing += " " + n;
      throw DdsError("discovery: not ready after " + std::to_string(cfg.discovery_timeout_s) + " s:" + missing);
    }
  }
  NodeStats stats("ars-sim-bridge");
  DbwCommandMsgs cmd_msgs;
  std::uint64_t n_steer = 0, n_accel = 0, n_brake = 0, n_gear = 0;
  sim::Command cmd{};
  cmd.gear = 0;
  bool have_cmd = false;
  std::uint64_t refused_cmds = 0;
  auto take_commands = [&] {
    n_steer += static_cast<std::uint64_t>(steer_r.take([&](const SteeringCmdMsg& m, const dds_sample_info_t&) { cmd_msgs.steering = m; }));
    n_accel += static_cast<std::uint64_t>(accel_r.take([&](const AcceleratorCmdMsg& m, const dds_sample_info_t&) { cmd_msgs.accelerator = m; }));
    n_brake += static_cast<std::uint64_t>(brake_r.take([&](const BrakeCmdMsg& m, const dds_sample_info_t&) { cmd_msgs.brake = m; }));
    n_gear += static_cast<std::uint64_t>(gear_r.take([&](const GearCmdMsg& m, const dds_sample_info_t&) { cmd_msgs.gear = m; }));
  };
  // Localisation scored as the in-process estimator scores it: at each control tick the latest
  // estimate against the truth now (after the warm-up).
  estimation::ErrorStats pos_err;
  OdometryIn odom{};
  bool have_odom = false;
  std::vector<double> latency_us;  // IMU sample published -> odometry of that sample received
  // ... -> that odometry written (its DDS source time stamp, the same system clock): the node's
  // part alone. The bridge takes odometry only between its physics steps, so the figure above
  // also holds however long a step of this process took; this one does not.
  std::vector<double> written_us;
  auto take_opponents = [&] {
    (void)opp_r.take([&](const OpponentListMsg& m, const dds_sample_info_t&) {
      const std::int64_t ns = stamp_ns(m.header.stamp), now = wall_ns();
      for (const auto& entry : radar_published)
        if (entry.first == ns && entry.second > 0 && radar_latency_us.size() < 1000000) {
          radar_latency_us.push_back(static_cast<double>(now - entry.second) * 1e-3);
          break;
        }
    });
  };
  auto take_odometry = [&] {
    take_opponents();
    (void)odom_r.take([&](const OdometryMsg& m, const dds_sample_info_t& info) {
      stats.received("odometry", info.source_timestamp);
      const std::int64_t ns = stamp_ns(m.header.stamp), now = wall_ns();
      for (const auto& [stamp, wall] : pub.published)
        if (stamp == ns && wall > 0 && latency_us.size() < 1000000) {
          latency_us.push_back(static_cast<double>(now - wall) * 1e-3);
          if (info.source_timestamp > 0) written_us.push_back(static_cast<double>(info.source_timestamp - wall) * 1e-3);
          break;
        }
      const Converted<OdometryIn> o = from_odometry(m);
      if (!o.ok()) {
        stats.rejected(std::string("odometry_") + to_string(o.refusal));
        return;
      }
      odom = o.value;
      have_odom = true;
    });
  };
  std::map<std::string, std::uint64_t> acked;  // node -> messages it says it sent
  double min_gap = std::numeric_limits<double>::infinity();
  std::uint64_t seq = 0;
  const auto step_timeout = std::chrono::milliseconds(static_cast<long long>(cfg.step_timeout_s * 1000));
  WaitSet step_ws(pp);  // the readers the step wait takes
  step_ws.attach(ack_r);
  step_ws.attach(steer_r);
  step_ws.attach(accel_r);
  step_ws.attach(brake_r);
  step_ws.attach(gear_r);
  step_ws.attach(odom_r);
  step_ws.attach(opp_r);
#ifdef ARS_BRIDGE_CAN
  if (can_link) pub.wheels_over_can = [&](const sim::WheelSpeedReading& w) { can_link->report(w); };
#endif
  const auto t_wall0 = std::chrono::steady_clock::now();
  const sim::RunStatus status = ctx->sim->run([&](const sim::EgoObservation& o) -> sim::Command {
    if (stop_requested()) throw DdsError("stopped by a signal");
    ++seq;
    ClockMsg ck{};
    ck.clock = to_time(o.t);
    clock.write(ck);
    SimSyncMsg s{};
    s.stamp = to_time(o.t);
    s.sequence = seq;
    s.imu_top = pub.counts[0];
    s.imu_bottom = pub.counts[1];
    s.imu_vectornav = pub.counts[2];
    s.gnss_top = pub.counts[3];
    s.gnss_bottom = pub.counts[4];
    s.wheel_speed = pub.counts[5];
    s.radar = pub.counts[6];
    sync.write(s);
    if (!over_can) {  // over CAN the powertrain report is a DBW frame the node publishes
      PtReportMsg ptm;
      to_pt_report(o.t, o.out.engine_rpm, o.gear, o.x[model::DynState::vx], ptm);
      pt.write(ptm);
    }
    if (cfg.lockstep) {
      // Every node acknowledges this step, and what each says it sent has arrived.
      std::map<std::string, bool> done;
      const bool ok = wait_until(
          [&] {
            (void)ack_r.take([&](const StepAckMsg& a, const dds_sample_info_t&) {
              if (a.sequence == seq) {
                done[a.node] = true;
                acked[a.node] = a.sent;
              }
            });
            take_commands();
            take_odometry();
            if (done.size() < n_nodes) return false;
            if (need("control") && !over_can &&
                (n_steer < acked["control"] || n_accel < acked["control"] || n_brake < acked["control"] || n_gear < acked["control"]))
              return false;
            if (need("localization") && odom_r.received() < acked["localization"]) return false;
            return true;
          },
          step_timeout, step_ws);
#ifdef ARS_BRIDGE_CAN
      // Over CAN the step's command is the one the node forwards: wait for its frames too.
      if (ok && can_link && need("control") && !can_link->wait_steering(acked["control"], cfg.step_timeout_s, o.t))
        throw DdsError("step " + std::to_string(seq) + " (t = " + std::to_string(o.t) + " s): the DBW node forwarded " +
                       std::to_string(can_link->steer_frames) + " of " + std::to_string(acked["control"]) +
                       " commands within " + std::to_string(cfg.step_timeout_s) + " s");
#endif
      if (!ok) {
        std::string missing;
        for (const auto& n : cfg.nodes)
          if (!done.count(n)) missing += " " + n;
        throw DdsError("step " + std::to_string(seq) + " (t = " + std::to_string(o.t) + " s) not acknowledged within " +
                       std::to_string(cfg.step_timeout_s) + " s by:" + (missing.empty() ? " (messages missing)" : missing));
      }
    } else {
      // Real time: until this tick's wall time, take what arrives as it arrives (the latency
      // figures are then the path's, not this loop's period).
      const auto due = t_wall0 + std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(o.t));
      do {
        take_commands();
        take_odometry();
        const auto now = std::chrono::steady_clock::now();
        if (now >= due) break;
        (void)step_ws.wait(std::min<std::chrono::nanoseconds>(due - now, std::chrono::milliseconds(2)));
      } while (true);
    }
#ifdef ARS_BRIDGE_CAN
    if (can_link) {
      (void)dbw_mode_r.take([&](const GearCmdMsg& m, const dds_sample_info_t&) {
        if (m.data == 0) dbw_armed = true;
        if (m.data == 1 && dbw_armed) dbw_safe_stop = true;
      });
      can_link->fb.speed = o.x[model::DynState::vx];
      can_link->fb.engine_rpm = o.out.engine_rpm;
      can_link->fb.gear = o.gear;
      can_link->drain(o.t);
      const can::ActuatorCommand a = can_link->emu.applied(o.t);
      can_link->fb.throttle = a.throttle;
      can_link->fb.brake_front = can_link->fb.brake_rear = a.brake;
      if (dbw_armed && can_link->emu.applied_commands() > 0) {
        cmd = sim::Command{a.delta, a.throttle, a.brake, a.gear};
        have_cmd = true;
      }
    }
#endif
    if (!over_can && need("control") && n_steer > 0 && n_accel > 0 && n_brake > 0 && n_gear > 0) {
      const Converted<sim::Command> c = from_dbw(cmd_msgs, cfg.steering_ratio);
      if (c.ok()) {
        cmd = c.value;
        have_cmd = true;
      } else {
        ++refused_cmds;
        stats.rejected(std::string("command_") + to_string(c.refusal));
      }
    }
    // The gap to the nearest car ahead, centre to centre along the track (the truth), as the
    // in-process ACC runs score it.
    for (const auto& op : ctx->sim->opponents()) {
      const double L = ctx->track.length(), ds0 = op.s - o.frenet.s;
      const double ds = ds0 - L * std::floor(ds0 / L + 0.5);
      if (ds > -5.0) min_gap = std::min(min_gap, std::abs(ds));
    }
    if (reference.initialised()) {
      const estimation::LocalizerOutput e = reference.output(o.t);
      if (o.t >= est_cfg.warmup) reference_err.add(std::hypot(e.p_map.x() - o.x[model::DynState::X], e.p_map.y() - o.x[model::DynState::Y]));
    }
    if (have_odom && o.t >= est_cfg.warmup)
      pos_err.add(std::hypot(odom.x - o.x[model::DynState::X], odom.y - o.x[model::DynState::Y]));
    const auto now = std::chrono::steady_clock::now();
    if (stats.due(now)) std::cerr << stats.line(now) << "\n";
    if (!have_cmd) {
      sim::Command hold{};  // nothing commanded yet: coast, steering centred
      hold.gear = o.gear;
      return hold;
    }
    return cmd;
  });
  apps::RunResult r = apps::summarize(*ctx, status);
  r.summary.wall_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_wall0).count();
  r.summary.set("pos_rmse_m", pos_err.rmse());
  r.summary.set("pos_max_m", pos_err.max);
  r.summary.set("reference_pos_rmse_m", reference_err.rmse());
  r.summary.set("reference_pos_max_m", reference_err.max);
  r.summary.set_int("steps", static_cast<long long>(seq));
  if (!ctx->sim->opponents().empty()) r.summary.set("min_gap_m", min_gap);
  r.summary.set_int("refused_commands", static_cast<long long>(refused_cmds));
  r.summary.set_int("imu_sent", static_cast<long long>(pub.counts[0] + pub.counts[1] + pub.counts[2]));
  r.summary.set_int("gnss_epochs_sent", static_cast<long long>(pub.counts[3] + pub.counts[4]));
  r.summary.set_int("radar_cycles_sent", static_cast<long long>(pub.counts[6]));
  r.summary.set_int("odometry_received", static_cast<long long>(odom_r.received()));
  r.summary.set_int("commands_received", static_cast<long long>(n_steer));
  if (!latency_us.empty()) {
    std::sort(latency_us.begin(), latency_us.end());
    const auto pct = [&](double p) { return latency_us[static_cast<std::size_t>(p * static_cast<double>(latency_us.size() - 1))]; };
    r.summary.set("imu_to_odometry_p50_us", pct(0.5));
    r.summary.set("imu_to_odometry_p99_us", pct(0.99));
    r.summary.set_int("imu_to_odometry_samples", static_cast<long long>(latency_us.size()));
  }
  if (!written_us.empty()) {
    std::sort(written_us.begin(), written_us.end());
    const auto pct = [&](double p) { return written_us[static_cast<std::size_t>(p * static_cast<double>(written_us.size() - 1))]; };
    r.summary.set("imu_to_odometry_written_p50_us", pct(0.5));
    r.summary.set("imu_to_odometry_written_p99_us", pct(0.99));
  }
  if (!radar_latency_us.empty()) {
    std::sort(radar_latency_us.begin(), radar_latency_us.end());
    const auto pct = [&](double p) {
      return radar_latency_us[static_cast<std::size_t>(p * static_cast<double>(radar_latency_us.size() - 1))];
    };
    r.summary.set("radar_to_opponents_p50_us", pct(0.5));
    r.summary.set("radar_to_opponents_p99_us", pct(0.99));
  }
  r.summary.set_json("bridge", stats.totals_json());
#ifdef ARS_BRIDGE_CAN
  if (can_link) {
    std::ostringstream c;
    c << "{\"frames_rx\":" << can_link->rx << ",\"frames_tx\":" << can_link->tx << ",\"frames_tx_failed\":" << can_link->tx_failed
      << ",\"applied_commands\":" << can_link->emu.applied_commands() << ",\"stale_commands\":" << can_link->emu.stale_commands()
      << ",\"unknown_frames\":" << can_link->emu.unknown_frames() << ",\"heartbeat_lost\":" << (can_link->emu.heartbeat_lost() ? "true" : "false")
      << ",\"armed\":" << (dbw_armed ? "true" : "false") << ",\"safe_stop\":" << (dbw_safe_stop ? "true" : "false")
      << ",\"dbw_node\":" << can_link->finish() << "}";
    r.summary.set_json("can", c.str());
  }
#endif
  const std::string json = apps::to_json(r.summary);
  std::cout << json << std::endl;
  if (!summary_path.empty()) {
    std::FILE* f = std::fopen(summary_path.c_str(), "w");
    if (!f) throw std::runtime_error("cannot write " + summary_path);
    std::fprintf(f, "%s\n", json.c_str());
    std::fclose(f);
  }
  return status == sim::RunStatus::Completed ? 0 : 3;
}

}  // namespace

int main(int argc, char** argv) { return ars::dds::node_main("ars-sim-bridge", run, argc, argv); }
