// ars-localization-node: IMU (three units), GNSS (NovAtel Top and Bottom: BESTPOS, BESTVEL,
// HEADING2) and the DBW's wheel-speed and steering reports in; nav_msgs/Odometry out at the IMU
// rate. The estimator is ars::estimation::Localizer, the object the simulator's closed-loop
// scenarios are scored with (ESKF, IMQ-weighted updates, Top/Side failover, wheel odometry).
//
// Inputs are processed in time order: each batch taken from DDS is sorted by stamp (IMU, then
// GNSS, then the wheel reports at a shared stamp, the order the car's drivers publish in). In
// lock-step the batch is everything the bridge says it published up to the step (SimSync).
#include <algorithm>
#include <chrono>
#include <iostream>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "ars/sim/sim_estimator.hpp"
#include "convert.hpp"
#include "node_common.hpp"
#include "scenario_runner.hpp"

namespace {

using namespace ars;
using namespace ars::dds;

enum Kind : int { kImu0 = 0, kImu1 = 1, kImu2 = 2, kGnssPos = 3, kGnssVel = 4, kGnssHdg = 5, kSteer = 6, kWheel = 7 };

struct Item {
  double t = 0.0;  ///< header stamp: when the sample reached the computer [s]
  int kind = 0;
  int unit = 0;    ///< receiver for GNSS
  ImuSampleIn imu{};
  GnssPositionIn pos{};
  GnssVelocityIn vel{};
  GnssHeadingIn hdg{};
  WheelSpeedIn wheel{};
  double steer = 0.0;
};

int run(int argc, char** argv) {
  const NodeArgs args = parse_node_args(argc, argv, "ars-localization-node", false);
  Config c = args.load();
  const bool lockstep = c.flag("lockstep", true);
  const std::string imu_topic[3] = {c.topic("topics.imu.0", "/novatel_top/rawimu"), c.topic("topics.imu.1", "/novatel_bottom/rawimu"),
                                    c.topic("topics.imu.2", "/vectornav/imu")};
  std::string pos_topic[2], vel_topic[2], hdg_topic[2];
  const char* rx_name[2] = {"novatel_top", "novatel_bottom"};
  for (int i = 0; i < 2; ++i) {
    pos_topic[i] = c.topic("topics.bestpos." + std::to_string(i), std::string("/") + rx_name[i] + "/bestpos");
    vel_topic[i] = c.topic("topics.bestvel." + std::to_string(i), std::string("/") + rx_name[i] + "/bestvel");
    hdg_topic[i] = c.topic("topics.heading2." + std::to_string(i), std::string("/") + rx_name[i] + "/heading2");
  }
  const std::string wheel_topic = c.topic("topics.wheel_speed", "/raptor_dbw_interface/wheel_speed_report");
  const std::string steer_topic = c.topic("topics.steering_report", "/raptor_dbw_interface/steering_report");
  const std::string odom_topic = c.topic("topics.odometry", "/odometry/filtered");
  const std::string sync_topic = c.topic("topics.sync", "/ars/sim/sync"), ack_topic = c.topic("topics.ack", "/ars/sim/ack");
  const double lat0 = c.number("origin.lat_deg", 36.2719, -90, 90), lon0 = c.number("origin.lon_deg", -115.0104, -180, 180);
  const double h0 = c.number("origin.height_m", 600.0, -1e4, 1e5);
  GnssWireSettings wire;
  wire.gps_week0 = static_cast<std::uint16_t>(c.integer("gnss.gps_week0", wire.gps_week0, 0, 60000));
  wire.v_std_fixed = c.number("gnss.v_std_fixed", wire.v_std_fixed, 1e-4, 10.0);
  wire.v_std_float = c.number("gnss.v_std_float", wire.v_std_float, 1e-4, 10.0);
  wire.v_std_single = c.number("gnss.v_std_single", wire.v_std_single, 1e-4, 10.0);
  const double steering_ratio = c.number("steering_ratio", 15.0, find_range(range_table(model::av24()), "steering.ratio"));
  const std::string vehicle = c.text("vehicle", "av24");
  const double step_timeout_s = c.number("step_timeout_s", 10.0, 0.1, 600.0);
  sim::SimEstimatorConfig est_cfg;  // the estimator settings of the closed-loop scenarios
  est_cfg.wheel_odometry = c.flag("localizer.wheel_odometry", est_cfg.wheel_odometry);
  est_cfg.imq = c.flag("localizer.imq", est_cfg.imq);
  est_cfg.smooth_output = c.flag("localizer.smooth_output", est_cfg.smooth_output);
  // The scenario knob's range (estimation_params), the same a scenario file's params.imq_sigma has.
  const auto knob = [](const std::string& name) {
    for (const sim::ParamSpec& k : apps::estimation_params())
      if (name == k.name) return RangeEntry{k.name, k.lo, k.hi, k.unit};
    throw std::logic_error("no estimation knob " + name);
  };
  est_cfg.imq_sigma = c.number("localizer.imq_sigma", est_cfg.imq_sigma, knob("imq_sigma"));
  const std::vector<std::string> loop = lockstep_nodes(c);
  const double discovery_s = c.number("discovery_timeout_s", 20.0, 0.1, 600.0);
  const std::uint32_t P = has_node(loop, "perception") ? 1 : 0, C = has_node(loop, "control") ? 1 : 0;
  (void)P, (void)C;
  c.finish();

  const model::VehicleParams params = apps::load_vehicle(vehicle);
  const model::DynamicSingleTrack car(params);
  estimation::Localizer<3> loc(sim::localizer_settings(est_cfg), params, car.front_tyre(), car.rear_tyre());
  const geo::LocalEnuFrame<double> frame(lat0 * kPi / 180.0, lon0 * kPi / 180.0, h0);
  GnssEpochAssembler gnss_asm[2] = {GnssEpochAssembler(estimation::GnssSource::Top), GnssEpochAssembler(estimation::GnssSource::Side)};

  install_stop_handlers();
  const Participant pp(args.domain_id());
  std::vector<std::unique_ptr<Reader<ImuMsg>>> imu_r;
  for (const auto& t : imu_topic) imu_r.push_back(std::make_unique<Reader<ImuMsg>>(pp, t, Qos::SensorData));
  std::vector<std::unique_ptr<Reader<BestPosMsg>>> pos_r;
  std::vector<std::unique_ptr<Reader<BestVelMsg>>> vel_r;
  std::vector<std::unique_ptr<Reader<Heading2Msg>>> hdg_r;
  for (int i = 0; i < 2; ++i) {
    pos_r.push_back(std::make_unique<Reader<BestPosMsg>>(pp, pos_topic[i], Qos::SensorData));
    vel_r.push_back(std::make_unique<Reader<BestVelMsg>>(pp, vel_topic[i], Qos::SensorData));
    hdg_r.push_back(std::make_unique<Reader<Heading2Msg>>(pp, hdg_topic[i], Qos::SensorData));
  }
  Reader<WheelSpeedMsg> wheel_r(pp, wheel_topic, Qos::SensorData);
  Reader<SteeringReportMsg> steer_r(pp, steer_topic, Qos::SensorData);
  Reader<SimSyncMsg> sync_r(pp, sync_topic, Qos::LockStep);
  Writer<OdometryMsg> odom_w(pp, odom_topic, Qos::Reliable);
  Writer<StepAckMsg> ack_w(pp, ack_topic, Qos::LockStep);
  const auto attach_sensors = [&](WaitSet& w) {  // every reader take_all() takes
    for (auto& r : imu_r) w.attach(*r);
    for (std::size_t i = 0; i < 2; ++i) {
      w.attach(*pos_r[i]);
      w.attach(*vel_r[i]);
      w.attach(*hdg_r[i]);
    }
    w.attach(wheel_r);
    w.attach(steer_r);
  };
  WaitSet ws(pp);
  attach_sensors(ws);
  if (lockstep) ws.attach(sync_r);  // an untaken sync would keep the wait from ever blocking
  WaitSet step_ws(pp);              // the sensor readers only
  attach_sensors(step_ws);
  if (lockstep) {
    // Nothing may be lost at the start: our writers must know every reader of the loop first.
    wait_readers(odom_topic, [&] { return odom_w.matched(); }, 1 + P + C, discovery_s);
    wait_readers(ack_topic, [&] { return ack_w.matched(); }, 1 + P + C, discovery_s);
    for (int i = 0; i < 3; ++i) wait_writers(imu_topic[i], [&, i] { return imu_r[static_cast<std::size_t>(i)]->matched(); }, 1, discovery_s);
    for (int i = 0; i < 2; ++i) {
      const auto k = static_cast<std::size_t>(i);
      wait_writers(pos_topic[i], [&, k] { return pos_r[k]->matched(); }, 1, discovery_s);
      wait_writers(vel_topic[i], [&, k] { return vel_r[k]->matched(); }, 1, discovery_s);
      wait_writers(hdg_topic[i], [&, k] { return hdg_r[k]->matched(); }, 1, discovery_s);
    }
    wait_writers(wheel_topic, [&] { return wheel_r.matched(); }, 1, discovery_s);
    wait_writers(steer_topic, [&] { return steer_r.matched(); }, 1, discovery_s);
    wait_writers(sync_topic, [&] { return sync_r.matched(); }, 1, discovery_s);
    // Ready (a StepAck of sequence 0): every reader knows its writers, so that nothing the
    // bridge publishes from step 1 on is lost to a discovery still under way.
    send_ack(ack_w, TimeMsg{}, 0, "localization", 0);
  }

  NodeStats stats("ars-localization-node");
  std::vector<Item> pending;
  pending.reserve(8192);
  auto refuse = [&](const char* stream, Refusal r) { stats.rejected(std::string(stream) + "_" + to_string(r)); };
  auto push = [&](Item it) {
    if (pending.size() >= 8192) {
      stats.rejected("queue_full");  // a stalled loop: the oldest are processed first below
      return;
    }
    pending.push_back(it);
  };
  auto take_all = [&] {
    for (int i = 0; i < 3; ++i)
      (void)imu_r[static_cast<std::size_t>(i)]->take([&](const ImuMsg& m, const dds_sample_info_t& info) {
        stats.received("imu", info.source_timestamp);
        const auto s = from_imu(m);
        if (!s.ok()) return refuse("imu", s.refusal);
        Item it;
        it.t = s.value.t;
        it.kind = i;
        it.imu = s.value;
        push(it);
      });
    // One GNSS log of receiver k: converted, stamped with its arrival, queued as `kind`.
    const auto take_gnss = [&](auto& reader, const char* stream, int kind, int k, auto convert, auto store) {
      (void)reader.take([&](const auto& m, const dds_sample_info_t& info) {
        stats.received(stream, info.source_timestamp);
        const auto v = convert(m);
        const auto t = from_time(m.header.stamp);
        if (!v.ok() || !t.ok()) return refuse(stream, v.ok() ? t.refusal : v.refusal);
        Item it;
        it.t = t.value;
        it.kind = kind;
        it.unit = k;
        store(it, v.value);
        push(it);
      });
    };
    for (int k = 0; k < 2; ++k) {
      const auto i = static_cast<std::size_t>(k);
      take_gnss(*pos_r[i], "bestpos", kGnssPos, k, [&](const BestPosMsg& m) { return from_bestpos(m, frame, wire); },
                [](Item& it, const GnssPositionIn& v) { it.pos = v; });
      take_gnss(*vel_r[i], "bestvel", kGnssVel, k, [&](const BestVelMsg& m) { return from_bestvel(m, wire); },
                [](Item& it, const GnssVelocityIn& v) { it.vel = v; });
      take_gnss(*hdg_r[i], "heading2", kGnssHdg, k, [&](const Heading2Msg& m) { return from_heading2(m, wire); },
                [](Item& it, const GnssHeadingIn& v) { it.hdg = v; });
    }
    (void)steer_r.take([&](const SteeringReportMsg& m, const dds_sample_info_t& info) {
      stats.received("steering_report", info.source_timestamp);
      const auto s = from_steering_report(m, steering_ratio);
      if (!s.ok()) return refuse("steering_report", s.refusal);
      Item it;
      it.t = s.value.first;
      it.kind = kSteer;
      it.steer = s.value.second;
      push(it);
    });
    (void)wheel_r.take([&](const WheelSpeedMsg& m, const dds_sample_info_t& info) {
      stats.received("wheel_speed", info.source_timestamp);
      const auto w = from_wheel_speed(m);
      if (!w.ok()) return refuse("wheel_speed", w.refusal);
      Item it;
      it.t = w.value.t;
      it.kind = kWheel;
      it.wheel = w.value;
      push(it);
    });
  };

  double steer = 0.0, last_t = -1.0;
  OdometryMsg odom;
  // Everything pending, in time order; one odometry per IMU instant once initialised.
  auto process = [&] {
    std::stable_sort(pending.begin(), pending.end(), [](const Item& a, const Item& b) {
      return a.t < b.t || (a.t == b.t && a.kind < b.kind);
    });
    std::size_t i = 0;
    while (i < pending.size()) {
      const double t = pending[i].t;
      if (t < last_t) stats.rejected("out_of_order");  // still handed on: the library refuses what it must
      bool imu_here = false;
      for (; i < pending.size() && pending[i].t == t; ++i) {
        const Item& it = pending[i];
        switch (it.kind) {
          case kImu0: case kImu1: case kImu2:
            loc.imu(it.kind, it.imu.t, it.imu.gyro, it.imu.accel);
            imu_here = true;
            break;
          case kGnssPos:
            if (auto m = gnss_asm[it.unit].add(it.pos)) loc.gnss(*m);
            break;
          case kGnssVel:
            if (auto m = gnss_asm[it.unit].add(it.vel)) loc.gnss(*m);
            break;
          case kGnssHdg:
            if (auto m = gnss_asm[it.unit].add(it.hdg)) loc.gnss(*m);
            break;
          case kSteer: steer = it.steer; break;
          case kWheel: loc.wheels({it.wheel.t, it.wheel.speed, steer}); break;
          default: break;
        }
      }
      loc.tick(t);
      last_t = std::max(last_t, t);
      if (imu_here && loc.initialised()) {
        to_odometry(loc.output(t), t, "map", "base_link", odom);
        odom_w.write(odom);
        stats.sent("odometry");
      }
    }
    pending.clear();
  };

  std::uint64_t got[10] = {};  // received per stream, for the lock-step barrier
  auto received_counts = [&] {
    got[0] = imu_r[0]->received();
    got[1] = imu_r[1]->received();
    got[2] = imu_r[2]->received();
    got[3] = std::min({pos_r[0]->received(), vel_r[0]->received(), hdg_r[0]->received()});
    got[4] = std::min({pos_r[1]->received(), vel_r[1]->received(), hdg_r[1]->received()});
    got[5] = std::min(wheel_r.received(), steer_r.received());
  };
  const auto step_timeout = std::chrono::milliseconds(static_cast<long long>(step_timeout_s * 1000));
  std::vector<SimSyncMsg> syncs;
  syncs.reserve(64);
  while (!stop_requested()) {
    (void)ws.wait(std::chrono::milliseconds(20));
    take_all();
    if (!lockstep) {
      process();
    } else {
      syncs.clear();
      (void)sync_r.take([&](const SimSyncMsg& s, const dds_sample_info_t&) { syncs.push_back(s); });
      for (const SimSyncMsg& s : syncs) {
        const bool ok = wait_until(
            [&] {
              take_all();
              received_counts();
              return got[0] >= s.imu_top && got[1] >= s.imu_bottom && got[2] >= s.imu_vectornav && got[3] >= s.gnss_top &&
                     got[4] >= s.gnss_bottom && got[5] >= s.wheel_speed;
            },
            step_timeout, step_ws);
        if (!ok) throw DdsError("step " + std::to_string(s.sequence) + ": the samples the bridge published did not all arrive within " +
                                std::to_string(step_timeout_s) + " s");
        process();
        send_ack(ack_w, s.stamp, s.sequence, "localization", odom_w.sent());
      }
    }
    const auto now = std::chrono::steady_clock::now();
    if (stats.due(now)) {
      std::cerr << stats.line(now) << "; gnss_incomplete " << gnss_asm[0].incomplete() + gnss_asm[1].incomplete() << "\n";
    }
  }
  std::cout << "{\"node\":\"localization\",\"counts\":" << stats.totals_json() << ",\"filter_rejected\":{";
  bool first = true;
  for (const auto& [reason, n] : loc.rejected_counts()) {
    std::cout << (first ? "" : ",") << '"' << reason << "\":" << n;
    first = false;
  }
  std::cout << "},\"gnss_incomplete\":" << gnss_asm[0].incomplete() + gnss_asm[1].incomplete() << "}" << std::endl;
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return ars::dds::node_main("ars-localization-node", run, argc, argv); }
