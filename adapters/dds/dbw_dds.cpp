// The DDS side of ars-dbw-node (dbw_dds.hpp).
#include "dbw_dds.hpp"

#include <algorithm>
#include <cmath>
#include <memory>
#include <optional>

#include "convert.hpp"
#include "dds.hpp"

namespace ars::dds {

struct DbwDdsSide::Impl {
  explicit Impl(const DbwDdsSettings& s)
      : st(s),
        p(s.domain),
        steer_r(p, s.prefix + "/steering_cmd", Qos::Reliable),
        accel_r(p, s.prefix + "/accelerator_pedal_cmd", Qos::Reliable),
        brake_r(p, s.prefix + "/brake_cmd", Qos::Reliable),
        gear_r(p, s.prefix + "/gear_cmd", Qos::Reliable),
        ct_r(p, s.prefix + "/ct_report", Qos::Reliable),
        wheel_w(p, s.prefix + "/wheel_speed_report", Qos::SensorData),
        steer_w(p, s.prefix + "/steering_report", Qos::SensorData),
        pt_w(p, s.prefix + "/pt_report", Qos::SensorData),
        rc_w(p, s.prefix + "/race_control_report", Qos::Reliable),
        mode_w(p, s.mode_topic, Qos::Reliable) {
    if (s.sim_time) clock_r = std::make_unique<Reader<ClockMsg>>(p, s.clock_topic, Qos::Reliable);
  }
  /// The stamp of a report in slot k (wheel, steering, powertrain, race control): the system
  /// clock, or with sim_time the latest /clock, as a ROS node with use_sim_time stamps. /clock
  /// ticks at the control rate and the reports come at their own, so two of a kind can fall in
  /// one tick: the second is stamped 1 ms after the first (one stamp twice would be dropped by
  /// the estimator as a duplicate).
  /// (Running ahead of the clock instead puts them after the latest IMU sample: "future".)
  double stamp(double wall_s, std::size_t k) {
    if (!clock_r) return wall_s;
    update_clock();
    // Before the first /clock the simulator is at its start, t = 0: a report then is the
    // first sample of the run, which a lock-stepped estimator waits for.
    last_stamp[k] = std::max(sim_now.value_or(0.0), last_stamp[k] + 1e-3);
    return last_stamp[k];
  }

  void update_clock() {
    if (!clock_r) return;
    (void)clock_r->take([&](const ClockMsg& c, const dds_sample_info_t&) {
      const Converted<double> t = from_time(c.clock);
      if (t.ok()) sim_now = t.value;
    });
  }

  DbwDdsSettings st;
  Participant p;
  Reader<SteeringCmdMsg> steer_r;
  Reader<AcceleratorCmdMsg> accel_r;
  Reader<BrakeCmdMsg> brake_r;
  Reader<GearCmdMsg> gear_r;
  Reader<CtReportMsg> ct_r;
  std::optional<int> ct_state;
  Writer<WheelSpeedMsg> wheel_w;
  Writer<SteeringReportMsg> steer_w;
  Writer<PtReportMsg> pt_w;
  Writer<RaceControlMsg> rc_w;
  Writer<GearCmdMsg> mode_w;  // std_msgs/UInt8
  std::unique_ptr<Reader<ClockMsg>> clock_r;
  std::optional<double> sim_now;
  double last_stamp[4] = {-1e9, -1e9, -1e9, -1e9};  // per slot: wheel, steering, powertrain, race control
  DbwCommandMsgs msgs{};
  bool heard[4] = {false, false, false, false};
  std::uint64_t refused = 0, sent = 0;
  int last_mode = -1;
  double last_mode_t = -1e9;
};

DbwDdsSide::DbwDdsSide(const DbwDdsSettings& s) : impl_(std::make_unique<Impl>(s)) {}
DbwDdsSide::~DbwDdsSide() = default;

std::optional<can::ActuatorCommand> DbwDdsSide::take_command() {
  Impl& m = *impl_;
  int fresh = 0;
  fresh += m.steer_r.take([&](const SteeringCmdMsg& x, const dds_sample_info_t&) { m.msgs.steering = x, m.heard[0] = true; });
  fresh += m.accel_r.take([&](const AcceleratorCmdMsg& x, const dds_sample_info_t&) { m.msgs.accelerator = x, m.heard[1] = true; });
  fresh += m.brake_r.take([&](const BrakeCmdMsg& x, const dds_sample_info_t&) { m.msgs.brake = x, m.heard[2] = true; });
  fresh += m.gear_r.take([&](const GearCmdMsg& x, const dds_sample_info_t&) { m.msgs.gear = x, m.heard[3] = true; });
  if (fresh == 0 || !(m.heard[0] && m.heard[1] && m.heard[2] && m.heard[3])) return std::nullopt;
  const Converted<sim::Command> c = from_dbw(m.msgs, m.st.steering_ratio);
  if (!c.ok()) {
    ++m.refused;
    return std::nullopt;
  }
  return can::ActuatorCommand{c.value.delta, c.value.throttle, c.value.brake, c.value.gear};
}

void DbwDdsSide::publish(const can::Reports& r, can::ReportKind k, double wall_now) {
  Impl& m = *impl_;
  static constexpr const char* kFrame = "base_link";
  switch (k) {
    case can::ReportKind::WheelSpeed: {
      const auto& w = r.wheel_speed.value;
      WheelSpeedMsg msg;
      to_wheel_speed(m.stamp(wall_now, 0), {w.fl, w.fr, w.rl, w.rr}, kFrame, msg);
      m.wheel_w.write(msg);
      break;
    }
    case can::ReportKind::Steering: {
      SteeringReportMsg msg;
      to_steering_report(m.stamp(wall_now, 1), r.steering.value.delta, m.st.steering_ratio, kFrame, msg);
      m.steer_w.write(msg);
      break;
    }
    case can::ReportKind::Powertrain1: {
      const auto& pt = r.powertrain.value;
      PtReportMsg msg;
      to_pt_report(m.stamp(wall_now, 2), pt.engine_rpm, pt.gear, pt.speed, msg);
      m.pt_w.write(msg);
      break;
    }
    case can::ReportKind::BaseSummary: {
      const auto& b = r.base_summary.value;
      RaceControlMsg msg;
      to_race_control({m.stamp(wall_now, 3), b.heartbeat, b.track_flag, b.veh_flag, b.veh_rank, b.lap_count, b.lap_distance,
                       b.round_target_speed},
                      msg);
      m.rc_w.write(msg);
      break;
    }
    default:
      return;  // the other reports feed the watchdogs only
  }
  ++m.sent;
}

void DbwDdsSide::publish_mode(bool safe_stop, double t) {
  Impl& m = *impl_;
  const int mode = safe_stop ? 1 : 0;
  if (mode == m.last_mode && t - m.last_mode_t < 1.0) return;
  GearCmdMsg msg{};
  msg.data = static_cast<std::uint8_t>(mode);
  m.mode_w.write(msg);
  m.last_mode = mode;
  m.last_mode_t = t;
}

std::optional<int> DbwDdsSide::ct_state() {
  Impl& m = *impl_;
  (void)m.ct_r.take([&](const CtReportMsg& x, const dds_sample_info_t&) {
    const Converted<CtReportIn> c = from_ct_report(x);
    if (c.ok()) m.ct_state = c.value.ct_state;
    else ++m.refused;
  });
  return m.ct_state;
}

std::optional<double> DbwDdsSide::clock() {
  impl_->update_clock();
  return impl_->sim_now;
}

std::uint64_t DbwDdsSide::refused_commands() const { return impl_->refused; }
std::uint64_t DbwDdsSide::published() const { return impl_->sent; }

}  // namespace ars::dds
