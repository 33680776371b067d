// ars-control-node: odometry, the wheel-speed, steering and powertrain reports, opponents and
// race control in; the four DBW commands out (/raptor_dbw_interface/{steering,accelerator_pedal,
// brake,gear}_cmd) and an ars_msgs/ControllerStatus. The driver is the race driver of the
// closed-loop scenarios (pure pursuit or the LMPC under the control manager, the PID pair on
// the line's speed profile, ABS, traction control, gears) on the scenario's line and profile.
//
// Safety: once driving, odometry older than odometry_timeout_s (100 ms) starts a safe stop:
// throttle 0, the brake ramped to brake_stop_kpa at brake_ramp_kpa_s, the steering held. It
// latches. Before the first odometry the node commands the same stop without latching.
#include <algorithm>
#include <array>
#include <limits>
#include <span>
#include <chrono>
#include <cmath>
#include <iostream>
#include <optional>
#include <string>
#include <vector>

#include "ars/control/acc.hpp"
#include "ars/planning/behaviour.hpp"
#include "convert.hpp"
#include "node_common.hpp"
#include "scenario_runner.hpp"

namespace {

using namespace ars;
using namespace ars::dds;

int run(int argc, char** argv) {
  const NodeArgs args = parse_node_args(argc, argv, "ars-control-node", true);
  Config c = args.load();
  const bool lockstep = c.flag("lockstep", true);
  std::string sc_name = c.text("scenario", "demo_lvms_estimated");
  if (args.scenario) sc_name = *args.scenario;
  const double odom_timeout = c.number("odometry_timeout_s", 0.1, 0.005, 5.0);
  const double brake_ramp = c.number("safe_stop.brake_ramp_kpa_s", 2000.0, 10.0, 1e5) * 1e3;  // [Pa/s]
  const double brake_stop = c.number("safe_stop.brake_kpa", 2000.0, 100.0, 2e4) * 1e3;         // [Pa]
  // Keys that set a library setting take its range from that setting's own table.
  const double steering_ratio = c.number("steering_ratio", 15.0, find_range(range_table(model::av24()), "steering.ratio"));
  const double control_rate = c.number("rate_hz", 100.0, find_range(range_table(sim::SimSettings{}), "control_rate_hz"));
  const std::string t_odom = c.topic("topics.odometry", "/odometry/filtered");
  const std::string t_wheel = c.topic("topics.wheel_speed", "/raptor_dbw_interface/wheel_speed_report");
  const std::string t_steer_rep = c.topic("topics.steering_report", "/raptor_dbw_interface/steering_report");
  const std::string t_pt = c.topic("topics.pt_report", "/raptor_dbw_interface/pt_report");
  const std::string t_opp = c.topic("topics.opponents", "/ars/opponents");
  const std::string t_rc = c.topic("topics.race_control", "/raptor_dbw_interface/race_control_report");
  const std::string t_steer = c.topic("topics.steering_cmd", "/raptor_dbw_interface/steering_cmd");
  const std::string t_accel = c.topic("topics.accelerator_cmd", "/raptor_dbw_interface/accelerator_pedal_cmd");
  const std::string t_brake = c.topic("topics.brake_cmd", "/raptor_dbw_interface/brake_cmd");
  const std::string t_gear = c.topic("topics.gear_cmd", "/raptor_dbw_interface/gear_cmd");
  const std::string t_status = c.topic("topics.status", "/ars/controller_status");
  const std::string c_behaviour_topic = c.topic("topics.behaviour", "/ars/behaviour_status");
  const std::string t_clock = c.topic("topics.clock", "/clock");
  const std::string t_sync = c.topic("topics.sync", "/ars/sim/sync"), t_ack = c.topic("topics.ack", "/ars/sim/ack");
  const double step_timeout_s = c.number("step_timeout_s", 10.0, 0.1, 600.0);
  // Race control's raw codes (the public DBC has no value tables for them: configuration).
  const auto rc_red = static_cast<int>(c.integer("race_control.red_flag", 1, 0, 255));
  const auto rc_yellow = static_cast<int>(c.integer("race_control.yellow_flag", 3, 0, 255));
  const auto rc_attack = static_cast<int>(c.integer("race_control.attack_vehicle_flag", -1, -1, 255));  // -1: never
  const double rc_timeout = c.number("race_control.timeout_s", 1.0, 0.05, 60.0);
  const bool acc_on = c.flag("acc.enabled", false);
  control::AccSettings acc_s;
  const std::vector<RangeEntry> acc_ranges = range_table(acc_s);
  acc_s.d0 = c.number("acc.d0_m", acc_s.d0, find_range(acc_ranges, "d0"));
  acc_s.k_d = c.number("acc.k_d", acc_s.k_d, find_range(acc_ranges, "k_d"));
  acc_s.tau_des = c.number("acc.tau_s", acc_s.tau_des, find_range(acc_ranges, "tau_des"));
  const std::vector<std::string> loop = lockstep_nodes(c);
  const double discovery_s = c.number("discovery_timeout_s", 20.0, 0.1, 600.0);
  // The car team's state codes in ct_report (the series defines them; configuration).
  const auto ct_nominal = static_cast<int>(c.integer("ct_report.state_driving", 1, 0, 255));
  const auto ct_waiting = static_cast<int>(c.integer("ct_report.state_waiting", 0, 0, 255));
  const auto ct_stopping = static_cast<int>(c.integer("ct_report.state_safe_stop", 2, 0, 255));
  const auto veh_num = static_cast<int>(c.integer("ct_report.veh_num", 0, 0, 255));
  const std::string t_ct = c.topic("topics.ct_report", "/raptor_dbw_interface/ct_report");
  const std::uint32_t P = has_node(loop, "perception") ? 1 : 0, C = has_node(loop, "control") ? 1 : 0;
  (void)C;
  const bool wait_perception = P == 1;
  c.finish();

  // The scenario's line, profile and driver, exactly as the in-process runs build them.
  const sim::Scenario sc = apps::find_scenario(sc_name);
  const auto ctx = apps::prepare_race(sc);
  apps::DriverBundle driver = apps::make_race_driver(*ctx);
  const model::DynamicSingleTrack& car = ctx->model;
  const model::VehicleParams& params = car.params();

  install_stop_handlers();
  const Participant pp(args.domain_id());
  Reader<OdometryMsg> odom_r(pp, t_odom, Qos::Reliable);
  Reader<WheelSpeedMsg> wheel_r(pp, t_wheel, Qos::SensorData);
  Reader<SteeringReportMsg> steer_rep_r(pp, t_steer_rep, Qos::SensorData);
  Reader<PtReportMsg> pt_r(pp, t_pt, Qos::SensorData);
  Reader<OpponentListMsg> opp_r(pp, t_opp, Qos::Reliable);
  Reader<RaceControlMsg> rc_r(pp, t_rc, Qos::Reliable);
  Reader<ClockMsg> clock_r(pp, t_clock, Qos::Reliable);
  Reader<SimSyncMsg> sync_r(pp, t_sync, Qos::LockStep);
  Reader<StepAckMsg> ack_r(pp, t_ack, Qos::LockStep);
  Writer<SteeringCmdMsg> steer_w(pp, t_steer, Qos::Reliable);
  Writer<AcceleratorCmdMsg> accel_w(pp, t_accel, Qos::Reliable);
  Writer<BrakeCmdMsg> brake_w(pp, t_brake, Qos::Reliable);
  Writer<GearCmdMsg> gear_w(pp, t_gear, Qos::Reliable);
  Writer<CtReportMsg> ct_w(pp, t_ct, Qos::Reliable);
  int rc_track_raw = 0, rc_veh_raw = 0;  // the flags as received, looped back in ct_report
  Writer<ControllerStatusMsg> status_w(pp, t_status, Qos::Reliable);
  Writer<BehaviourStatusMsg> behaviour_w(pp, c_behaviour_topic, Qos::Reliable);
  Writer<StepAckMsg> ack_w(pp, t_ack, Qos::LockStep);
  WaitSet ws(pp);
  ws.attach(odom_r);
  if (lockstep) ws.attach(sync_r);
  else ws.attach(clock_r);
  WaitSet step_ws(pp);  // what take_inputs() and the ack take
  step_ws.attach(odom_r);
  step_ws.attach(wheel_r);
  step_ws.attach(steer_rep_r);
  step_ws.attach(pt_r);
  step_ws.attach(opp_r);
  step_ws.attach(rc_r);
  step_ws.attach(ack_r);
  if (lockstep) {
    wait_readers(t_steer, [&] { return steer_w.matched(); }, 1, discovery_s);
    wait_readers(t_accel, [&] { return accel_w.matched(); }, 1, discovery_s);
    wait_readers(t_brake, [&] { return brake_w.matched(); }, 1, discovery_s);
    wait_readers(t_gear, [&] { return gear_w.matched(); }, 1, discovery_s);
    wait_readers(t_ack, [&] { return ack_w.matched(); }, 2 + P, discovery_s);  // the bridge, us, perception
    wait_writers(t_odom, [&] { return odom_r.matched(); }, 1, discovery_s);
    wait_writers(t_wheel, [&] { return wheel_r.matched(); }, 1, discovery_s);
    wait_writers(t_steer_rep, [&] { return steer_rep_r.matched(); }, 1, discovery_s);
    wait_writers(t_pt, [&] { return pt_r.matched(); }, 1, discovery_s);
    if (P) wait_writers(t_opp, [&] { return opp_r.matched(); }, 1, discovery_s);
    wait_writers(t_sync, [&] { return sync_r.matched(); }, 1, discovery_s);
    wait_writers(t_ack, [&] { return ack_r.matched(); }, 2 + P, discovery_s);  // localization, us, perception
    // Ready (a StepAck of sequence 0): every reader knows its writers, so that nothing the
    // bridge publishes from step 1 on is lost to a discovery still under way.
    send_ack(ack_w, TimeMsg{}, 0, "control", 0);
  }

  NodeStats stats("ars-control-node");
  OdometryIn odom{};
  bool have_odom = false;
  WheelSpeedIn wheel{};
  bool have_wheel = false;
  double steer_meas = 0.0, rpm = 0.0;
  int gear = 1;
  std::uint32_t opponents = 0;
  // The latest confirmed opponents (the behaviour planner's input) and race control.
  constexpr std::size_t kMaxCars = 16;
  std::array<ars_msgs_msg_dds__Opponent_, kMaxCars> cars_msg{};
  std::size_t n_cars = 0;
  planning::RaceControl rc{};
  double rc_t = -1.0;  // [s] node time of the last race-control report; <0: none yet
  auto take_inputs = [&] {
    take_odometry(odom_r, stats, odom, have_odom);
    (void)wheel_r.take([&](const WheelSpeedMsg& m, const dds_sample_info_t& info) {
      stats.received("wheel_speed", info.source_timestamp);
      const auto w = from_wheel_speed(m);
      if (!w.ok()) return stats.rejected(std::string("wheel_speed_") + to_string(w.refusal));
      wheel = w.value;
      have_wheel = true;
    });
    (void)steer_rep_r.take([&](const SteeringReportMsg& m, const dds_sample_info_t& info) {
      stats.received("steering_report", info.source_timestamp);
      const auto s = from_steering_report(m, steering_ratio);
      if (!s.ok()) return stats.rejected(std::string("steering_report_") + to_string(s.refusal));
      steer_meas = s.value.second;
    });
    (void)pt_r.take([&](const PtReportMsg& m, const dds_sample_info_t& info) {
      stats.received("pt_report", info.source_timestamp);
      if (!std::isfinite(m.engine_rpm) || m.engine_rpm < 0 || m.engine_rpm > 20000 || m.current_gear < 0 ||
          m.current_gear > model::Powertrain::kNumGears)
        return stats.rejected("pt_report_out_of_range");
      rpm = m.engine_rpm;
      gear = m.current_gear;
    });
    (void)opp_r.take([&](const OpponentListMsg& m, const dds_sample_info_t& info) {
      stats.received("opponents", info.source_timestamp);
      opponents = m.opponents._length;
      n_cars = 0;
      for (std::uint32_t i = 0; i < m.opponents._length && n_cars < kMaxCars; ++i) {
        const auto& o = m.opponents._buffer[i];
        if (!o.confirmed) continue;
        if (!std::isfinite(o.s) || !std::isfinite(o.d) || !std::isfinite(o.v)) {
          stats.rejected("opponent_non_finite");
          continue;
        }
        cars_msg[n_cars++] = o;
      }
    });
    (void)rc_r.take([&](const RaceControlMsg& m, const dds_sample_info_t& info) {
      stats.received("race_control", info.source_timestamp);
      if (!std::isfinite(m.round_target_speed) || m.round_target_speed < 0.0f || m.round_target_speed > 300.0f)
        return stats.rejected("race_control_out_of_range");
      rc.flag = m.track_flag == rc_red      ? planning::TrackFlag::Red
                : m.track_flag == rc_yellow ? planning::TrackFlag::Yellow
                                            : planning::TrackFlag::Green;
      rc.attack_allowed = rc_attack >= 0 && m.veh_flag == rc_attack;
      rc_track_raw = m.track_flag;
      rc_veh_raw = m.veh_flag;
      // round_target_speed is mph (the DBC); 0 means no target.
      rc.speed_cap = m.round_target_speed > 0.0f ? static_cast<double>(m.round_target_speed) * 0.44704
                                                 : std::numeric_limits<double>::infinity();
      rc_t = odom.t;
    });
  };

  planning::BehaviourPlanner planner;
  control::Acc acc(acc_s);
  bool acc_had_leader = false;
  const double v_cap_scenario = sc.vmax_kph / 3.6;
  double applied_cap = v_cap_scenario;
  std::array<planning::OpponentFrenet, kMaxCars> cars{};
  const double L = ctx->track.length();
  auto wrap_ds = [L](double ds) { return ds - L * std::floor(ds / L + 0.5); };
  sim::Command last{};
  last.gear = 0;
  bool driving = false, safe_stop = false;
  double stop_brake = 0.0;
  std::uint8_t counter = 0;
  std::uint64_t cycles = 0;
  double s_hint = -1.0, s_line_hint = -1.0;
  DbwCommandMsgs out;
  // One control cycle at time t: the observation from the latest inputs, then the commands.
  auto cycle = [&](double t) {
    sim::Command cmd{};
    const bool fresh = have_odom && t - odom.t <= odom_timeout + 1e-9;
    if (driving && !fresh && !safe_stop) {
      safe_stop = true;
      stats.rejected("safe_stop_stale_odometry");
      std::cerr << "ars-control-node: odometry " << (have_odom ? std::to_string(t - odom.t) + " s old" : "missing")
                << " at t = " << t << " s: safe stop\n";
    }
    if (fresh && !safe_stop) {
      driving = true;
      sim::EgoObservation o;
      o.t = t;
      using S = model::DynState;
      o.x[S::X] = odom.x;
      o.x[S::Y] = odom.y;
      o.x[S::psi] = odom.yaw;
      o.x[S::vx] = odom.vx;
      o.x[S::vy] = odom.vy;
      o.x[S::r] = odom.yaw_rate;
      if (have_wheel) {
        o.x[S::omega_f] = 0.5 * (wheel.speed[0] + wheel.speed[1]) / params.wheel_radius;
        o.x[S::omega_r] = 0.5 * (wheel.speed[2] + wheel.speed[3]) / params.wheel_radius;
      } else {
        o.x[S::omega_f] = o.x[S::omega_r] = odom.vx / params.wheel_radius;
      }
      o.x[S::delta] = steer_meas;
      o.gear = gear;
      o.frenet = ctx->track.project(Eigen::Vector2d(odom.x, odom.y), odom.yaw,
                                    s_hint >= 0 ? std::optional<double>(s_hint) : std::nullopt);
      s_hint = o.frenet.s;
      // The slips, loads and accelerations the driver's TC, ABS and gear guard read, from the
      // model at the estimated state and the last command (what the simulator reports as truth).
      const double sn = o.frenet.s;
      const model::Road road{ctx->track.bank(sn), 0.0, 1.0, ctx->track.heading(sn)};
      model::DynamicSingleTrack::Input<double> u(last.delta, last.throttle, last.brake);
      (void)car.derivative<double>(o.x, u, std::max(gear, 1), road, nullptr, nullptr, &o.out);
      o.out.engine_rpm = rpm;
      // Behaviour (ARS2): race control and the opponents decide the speed cap; in Follow with
      // a leader on our line the ACC sets it (acc.enabled).
      for (std::size_t i = 0; i < n_cars; ++i)
        cars[i] = {static_cast<int>(cars_msg[i].id), wrap_ds(cars_msg[i].s - o.frenet.s), cars_msg[i].d, cars_msg[i].v};
      planning::RaceControl rc_now = rc;
      if (rc_t >= 0 && t - rc_t > rc_timeout) rc_now = planning::RaceControl{};  // stale: no flag, no cap
      const track::FrenetPose on_line = ctx->path().project(Eigen::Vector2d(odom.x, odom.y), odom.yaw,
                                                            s_line_hint >= 0 ? std::optional<double>(s_line_hint) : std::nullopt);
      s_line_hint = on_line.s;
      const double v_line = std::min(v_cap_scenario, ctx->line_profile.speed_at(on_line.s, ctx->path().length()));
      const planning::BehaviourDecision dec =
          planner.step(t, o.frenet.d, o.frenet.d, v_line, std::span<const planning::OpponentFrenet>(cars.data(), n_cars), rc_now);
      double cap = std::min(v_cap_scenario, dec.speed_cap);
      if (acc_on && dec.has_leader) {
        if (!acc_had_leader) acc.reset(std::hypot(odom.vx, odom.vy));
        cap = std::min(cap, acc.step(dec.gap, dec.v_lead, std::hypot(odom.vx, odom.vy), v_line, true, 1.0 / control_rate).v_des);
      }
      acc_had_leader = acc_on && dec.has_leader;
      if (cap != applied_cap) {
        driver.set_speed_cap(cap);
        applied_cap = cap;
      }
      BehaviourStatusMsg bs{};
      set_header(bs.header, t, "map");
      bs.mode = static_cast<std::uint8_t>(dec.mode);
      bs.leader_id = dec.has_leader ? static_cast<std::uint32_t>(dec.leader_id) : 0xffffffffu;
      bs.gap_m = dec.has_leader ? dec.gap : 0.0;
      bs.speed_cap_mps = cap;
      behaviour_w.write(bs);
      cmd = driver.drive(o);
      if (!cmd.valid()) {
        stats.rejected("driver_invalid_command");
        safe_stop = true;
      }
    }
    if (!fresh || safe_stop) {
      // Throttle 0, the brake ramped, the steering held at its last command.
      stop_brake = std::min(brake_stop, stop_brake + brake_ramp / control_rate);
      cmd = sim::Command{last.delta, 0.0, stop_brake, std::max(last.gear, 1)};
    }
    try {
      to_dbw(cmd, steering_ratio, counter, out);
    } catch (const ars::InputError&) {  // a command the wire cannot carry: stop, never send it
      stats.rejected("command_unsendable");
      safe_stop = true;
      stop_brake = std::min(brake_stop, stop_brake + brake_ramp / control_rate);
      cmd = sim::Command{0.0, 0.0, stop_brake, 1};
      to_dbw(cmd, steering_ratio, counter, out);
    }
    ++counter;
    last = cmd;
    steer_w.write(out.steering);
    accel_w.write(out.accelerator);
    brake_w.write(out.brake);
    gear_w.write(out.gear);
    ControllerStatusMsg st{};
    set_header(st.header, t, "map");
    st.controller = const_cast<char*>(sc.controller.c_str());
    st.status = safe_stop ? 2 : (driving ? 0 : 1);
    st.safe_stop = safe_stop;
    st.cte_m = 0.0;
    st.switches = 0;
    status_w.write(st);
    CtReportMsg ct;
    to_ct_report({t, safe_stop ? ct_stopping : (driving ? ct_nominal : ct_waiting), rc_track_raw, rc_veh_raw, veh_num,
                  static_cast<int>(counter % 256)},
                 ct);
    ct_w.write(ct);
    stats.sent("commands");
    ++cycles;
  };

  const auto step_timeout = std::chrono::milliseconds(static_cast<long long>(step_timeout_s * 1000));
  double next_t = 0.0;
  std::vector<SimSyncMsg> syncs;
  syncs.reserve(64);
  std::map<std::string, std::pair<std::uint64_t, std::uint64_t>> acks;  // node -> (sequence, sent)
  while (!stop_requested()) {
    (void)ws.wait(std::chrono::milliseconds(20));
    take_inputs();
    if (lockstep) {
      syncs.clear();
      (void)sync_r.take([&](const SimSyncMsg& s, const dds_sample_info_t&) { syncs.push_back(s); });
      for (const SimSyncMsg& s : syncs) {
        // Localisation (and perception) first: their outputs for this step must be here.
        const bool ok = wait_until(
            [&] {
              (void)ack_r.take([&](const StepAckMsg& a, const dds_sample_info_t&) {
                acks[a.node] = {a.sequence, a.sent};
              });
              take_inputs();
              const auto l = acks.find("localization");
              if (l == acks.end() || l->second.first < s.sequence || odom_r.received() < l->second.second) return false;
              if (!wait_perception) return true;
              const auto p = acks.find("perception");
              return p != acks.end() && p->second.first >= s.sequence && opp_r.received() >= p->second.second;
            },
            step_timeout, step_ws);
        if (!ok) throw DdsError("step " + std::to_string(s.sequence) + ": no acknowledgement from localization" +
                                std::string(wait_perception ? "/perception" : "") + " within " + std::to_string(step_timeout_s) + " s");
        const auto t = from_time(s.stamp);
        if (!t.ok()) throw DdsError("SimSync with a bad stamp");
        cycle(t.value);
        send_ack(ack_w, s.stamp, s.sequence, "control", cycles);
      }
    } else {
      // Simulated (or real) time from /clock: one cycle per control period.
      (void)clock_r.take([&](const ClockMsg& m, const dds_sample_info_t&) {
        const auto t = from_time(m.clock);
        if (!t.ok() || t.value + 1e-9 < next_t) return;
        cycle(t.value);
        next_t = t.value + 1.0 / control_rate;
      });
    }
    const auto now = std::chrono::steady_clock::now();
    if (stats.due(now)) std::cerr << stats.line(now) << "; opponents " << opponents << (safe_stop ? "; SAFE STOP" : "") << "\n";
  }
  apps::Summary sum;
  if (driver.finish) driver.finish(sum);
  std::cout << "{\"node\":\"control\",\"cycles\":" << cycles << ",\"safe_stop\":" << (safe_stop ? "true" : "false")
            << ",\"counts\":" << stats.totals_json() << "}" << std::endl;
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return ars::dds::node_main("ars-control-node", run, argc, argv); }
