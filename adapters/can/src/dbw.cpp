#include "ars/can/dbw.hpp"

#include "ars/model/params.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace ars::can {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;
constexpr double kKph = 1.0 / 3.6;       // [m/s] per km/h
constexpr double kMph = 0.44704;         // [m/s] per mph (exact, NIST)
constexpr double kKpa = 1000.0;          // [Pa] per kPa

// The CAN1-INDY names the stack relies on; a database without them is refused by name.
constexpr const char* kCommandMessages[CommandFrames::kCount] = {"steering_cmd", "accelerator_cmd", "brake_pressure_cmd",
                                                                 "gear_shift_cmd", "ct_report"};

/// A rolling counter's wrap value: its DBC maximum when given, else the field's raw maximum.
std::int64_t counter_max(const SignalCodec& c) {
  const Signal& s = c.signal();
  if (s.has_range() && s.maximum >= 1.0) return std::min<std::int64_t>(c.raw_max(), std::int64_t(std::floor(s.maximum)));
  return c.raw_max();
}

double clamp(double v, double lo, double hi) { return std::min(std::max(v, lo), hi); }

}  // namespace

bool ActuatorCommand::finite() const {
  return std::isfinite(delta) && std::isfinite(throttle) && std::isfinite(brake);
}

void DbwSettings::check(RangeCheck& rc) const {
  // The steering conversion is the vehicle model's: its ranges come from VehicleParams' table.
  const std::vector<RangeEntry> vehicle = range_table(model::av24());
  for (const auto& [name, v] : {std::pair{"steering.ratio", steering_ratio}, std::pair{"steering.delta_max", delta_max}}) {
    const RangeEntry r = find_range(vehicle, name);
    rc(name == std::string("steering.ratio") ? "steering_ratio" : "delta_max", v, r.lo, r.hi, r.unit.c_str());
  }
  rc("brake_max", brake_max, 1e5, 8.191e6, "Pa")("max_gear", max_gear, 1, 10)("veh_num", veh_num, 0, 255)(
      "cycle", cycle, 0.002, 0.1, "s");
}

void DbwSettings::validate() const {
  RangeCheck rc;
  check(rc);
  rc.throw_if_any("DbwSettings");
}

void SupervisorSettings::check(RangeCheck& rc) const {
  rc("command_timeout", command_timeout, 0.02, 1.0, "s")("dbw_timeout", dbw_timeout, 0.02, 1.0, "s")(
      "base_timeout", base_timeout, 0.1, 10.0, "s")("safe_stop_brake", safe_stop_brake, 1e5, 8e6, "Pa")(
      "safe_stop_brake_rate", safe_stop_brake_rate, 1e5, 1e8, "Pa/s");
}

void SupervisorSettings::validate() const {
  RangeCheck rc;
  check(rc);
  rc.throw_if_any("SupervisorSettings");
}

void EmulatorSettings::check(RangeCheck& rc) const {
  rc("heartbeat_timeout", heartbeat_timeout, 0.05, 5.0, "s")("stop_brake", stop_brake, 1e5, 8e6, "Pa");
}

void EmulatorSettings::validate() const {
  RangeCheck rc;
  check(rc);
  rc.throw_if_any("EmulatorSettings");
}

namespace {
std::array<MessageCodec, CommandFrames::kCount> command_codecs(const Database& db) {
  return {MessageCodec(db.at(kCommandMessages[0])), MessageCodec(db.at(kCommandMessages[1])), MessageCodec(db.at(kCommandMessages[2])),
          MessageCodec(db.at(kCommandMessages[3])), MessageCodec(db.at(kCommandMessages[4]))};
}
}  // namespace

DbwCommandEncoder::DbwCommandEncoder(const Database& db, const DbwSettings& s)
    : s_((s.validate(), s)),
      codec_(command_codecs(db)),
      i_steer_(codec_[0].index("steering_motor_ang_cmd")),
      i_steer_cnt_(codec_[0].index("steering_motor_cmd_counter")),
      i_acc_(codec_[1].index("acc_pedal_cmd")),
      i_acc_cnt_(codec_[1].index("acc_pedal_cmd_counter")),
      i_brk_(codec_[2].index("brake_pressure_cmd")),
      i_brk_cnt_(codec_[2].index("brk_pressure_cmd_counter")),
      i_gear_(codec_[3].index("desired_gear")),
      i_ct_state_(codec_[4].index("ct_state")),
      i_ct_cnt_(codec_[4].index("ct_state_rolling_counter")),
      i_track_ack_(codec_[4].index("track_cond_ack")),
      i_veh_ack_(codec_[4].index("veh_sig_ack")),
      i_veh_num_(codec_[4].index("veh_num")) {
  counter_index_ = {i_steer_cnt_, i_acc_cnt_, i_brk_cnt_, kNoCounter, i_ct_cnt_};
  const auto& cnt = counter_index_;
  for (std::size_t k = 0; k < CommandFrames::kCount; ++k) {
    if (codec_[k].size() > values_[k].size())
      throw std::invalid_argument("message '" + codec_[k].message().name + "' has more signals than the encoder holds (8)");
    counter_max_[k] = cnt[k] == kNoCounter ? 0 : counter_max(codec_[k].signal(cnt[k]));
  }
}

bool DbwCommandEncoder::encode(const ActuatorCommand& c, const CtStatus& ct, CommandFrames& out) {
  if (!c.finite()) {
    ++counts_.non_finite;
    return false;
  }
  ++counts_.cycles;
  // Physical limits first (the DBC's own ranges are wider than the car's), each counted.
  auto limit = [&](double v, double lo, double hi) {
    if (v < lo || v > hi) ++counts_.clamped;
    return clamp(v, lo, hi);
  };
  const double delta = limit(c.delta, -s_.delta_max, s_.delta_max);
  values_[0][i_steer_] = delta * s_.steering_ratio / kDeg;  // road wheel [rad] -> steering motor [deg]
  values_[1][i_acc_] = 100.0 * limit(c.throttle, 0.0, 1.0);  // [0, 1] -> [%]
  values_[2][i_brk_] = limit(c.brake, 0.0, s_.brake_max) / kKpa;  // [Pa] -> [kPa]
  values_[3][i_gear_] = double(std::clamp(c.gear, 0, s_.max_gear));
  if (c.gear < 0 || c.gear > s_.max_gear) ++counts_.clamped;
  values_[4][i_ct_state_] = double(ct.ct_state);
  values_[4][i_track_ack_] = double(ct.track_flag_ack);
  values_[4][i_veh_ack_] = double(ct.veh_flag_ack);
  values_[4][i_veh_num_] = double(s_.veh_num);
  const auto& cnt = counter_index_;
  for (std::size_t k = 0; k < CommandFrames::kCount; ++k) {
    if (cnt[k] != kNoCounter) values_[k][cnt[k]] = double(counter_[k]);
    const EncodeReport r = codec_[k].encode(std::span<const double>(values_[k].data(), codec_[k].size()), out.frames[k]);
    counts_.clamped += r.clamped;
    if (cnt[k] != kNoCounter) counter_[k] = counter_[k] >= counter_max_[k] ? 0 : counter_[k] + 1;
  }
  return true;
}

const char* to_string(FrameFault f) {
  switch (f) {
    case FrameFault::UnknownId: return "unknown_id";
    case FrameFault::Unused: return "unused";
    case FrameFault::WrongLength: return "wrong_length";
    case FrameFault::RemoteOrError: return "remote_or_error";
    case FrameFault::Invalid: return "invalid";
    case FrameFault::CounterGap: return "counter_gap";
    case FrameFault::kCount: break;
  }
  return "?";
}

ReportDecoder::ReportDecoder(const Database& db, const DbwSettings& s) : db_(&db), s_((s.validate(), s)) {
  struct Spec {
    ReportKind kind;
    const char* message;
    const char* counter;
    std::array<const char*, 8> fields;  // in the order decode() reads them
  };
  static const Spec kSpecs[] = {
      {ReportKind::WheelSpeed, "wheel_speed_report", nullptr, {"wheel_speed_FL", "wheel_speed_FR", "wheel_speed_RL", "wheel_speed_RR"}},
      {ReportKind::Steering, "steering_report", "steering_motor_fdbk_counter", {"steering_motor_ang_avg_fdbk", "steering_motor_fdbk_counter"}},
      {ReportKind::Accelerator, "accelerator_report", "acc_pedal_fdbk_counter", {"acc_pedal_fdbk", "acc_pedal_fdbk_counter"}},
      {ReportKind::Brake, "brake_pressure_report", "brk_pressure_fdbk_counter",
       {"brake_pressure_fdbk_front", "brake_pressure_fdbk_rear", "brk_pressure_fdbk_counter"}},
      {ReportKind::Powertrain1, "pt_report_1", nullptr,
       {"throttle_position", "current_gear", "engine_speed_rpm", "vehicle_speed_kmph", "engine_state", "gear_shift_status"}},
      {ReportKind::Powertrain2, "pt_report_2", nullptr,
       {"fuel_pressure_kPa", "engine_oil_pressure_kPa", "transmission_pressure_kPa", "coolant_temperature", "transmission_temperature"}},
      {ReportKind::Powertrain3, "pt_report_3", nullptr, {"engine_oil_temperature", "torque_wheels"}},
      {ReportKind::Misc, "misc_report", "raptor_rolling_counter",
       {"battery_voltage", "sys_state", "safety_switch_state", "mode_switch_state", "raptor_rolling_counter"}},
      {ReportKind::Diagnostic, "diagnostic_report", nullptr, {"motec_warning"}},
      {ReportKind::BaseSummary, "base_to_car_summary", nullptr,
       {"base_to_car_heartbeat", "track_flag", "veh_flag", "veh_rank", "lap_count", "lap_distance", "round_target_speed"}},
      {ReportKind::BaseTiming, "base_to_car_timing", nullptr, {"laps", "lap_time", "time_stamp"}},
  };
  entries_.reserve(std::size(kSpecs));
  for (const Spec& sp : kSpecs) {
    Entry e{sp.kind, MessageCodec(db.at(sp.message)), -1, 0};
    if (sp.counter) {
      e.counter_index = int(e.codec.index(sp.counter));
      e.counter_max = counter_max(e.codec.signal(std::size_t(e.counter_index)));
    }
    for (std::size_t k = 0; k < sp.fields.size() && sp.fields[k]; ++k) e.field[k] = e.codec.index(sp.fields[k]);
    if (e.codec.size() > v_.size()) throw std::invalid_argument(std::string("message '") + sp.message + "' has over 64 signals");
    entries_.push_back(std::move(e));
  }
}

void ReportDecoder::check_counter(Entry& e, const double* v) {
  if (e.counter_index < 0) return;
  const auto c = static_cast<std::int64_t>(v[e.counter_index]);
  if (e.last_counter >= 0) {
    const std::int64_t expected = e.last_counter >= e.counter_max ? 0 : e.last_counter + 1;
    if (c != expected) ++faults_[std::size_t(FrameFault::CounterGap)];
  }
  e.last_counter = c;
}

ReportKind ReportDecoder::decode(const CanFrame& f, double t) {
  if (!f.valid()) {
    ++faults_[std::size_t(FrameFault::Invalid)];
    return ReportKind::None;
  }
  if (f.remote || f.error) {
    ++faults_[std::size_t(FrameFault::RemoteOrError)];
    return ReportKind::None;
  }
  Entry* e = nullptr;
  for (auto& x : entries_)
    if (x.codec.message().id == f.id && x.codec.message().extended == f.extended) e = &x;
  if (!e) {
    ++faults_[std::size_t(db_->find(f.id, f.extended) ? FrameFault::Unused : FrameFault::UnknownId)];
    return ReportKind::None;
  }
  const DecodeStatus st = e->codec.decode(f, std::span<double>(v_.data(), e->codec.size()));
  if (st == DecodeStatus::WrongLength) {
    ++faults_[std::size_t(FrameFault::WrongLength)];
    return ReportKind::None;
  }
  if (st != DecodeStatus::Ok) {
    ++faults_[std::size_t(FrameFault::Invalid)];
    return ReportKind::None;
  }
  check_counter(*e, v_.data());
  ++decoded_;
  const MessageCodec& mc = e->codec;
  // Field k of the report, by the index resolved at construction (no name lookup per frame).
  auto val = [&](std::size_t k) { return v_[e->field[k]]; };
  auto ival = [&](std::size_t k) { return int(std::lround(v_[e->field[k]])); };
  switch (e->kind) {
    case ReportKind::WheelSpeed: r_.wheel_speed = {{val(0) * kKph, val(1) * kKph, val(2) * kKph, val(3) * kKph}, t}; break;
    case ReportKind::Steering: r_.steering = {{val(0) * kDeg / s_.steering_ratio, ival(1)}, t}; break;
    case ReportKind::Accelerator: r_.accelerator = {{val(0) / 100.0, ival(1)}, t}; break;
    case ReportKind::Brake: r_.brake = {{val(0) * kKpa, val(1) * kKpa, ival(2)}, t}; break;
    case ReportKind::Powertrain1:
      r_.powertrain = {{val(0) / 100.0, ival(1), val(2), val(3) * kKph, ival(4) != 0, ival(5)}, t};
      break;
    case ReportKind::Powertrain2: r_.powertrain2 = {{val(0) * kKpa, val(1) * kKpa, val(2) * kKpa, val(3), val(4)}, t}; break;
    case ReportKind::Powertrain3: r_.powertrain3 = {{val(0), val(1)}, t}; break;
    case ReportKind::Misc: r_.misc = {{val(0), ival(1), ival(2), ival(3), ival(4)}, t}; break;
    case ReportKind::Diagnostic: {
      DiagnosticReport d;
      std::uint32_t bit = 0;
      for (std::size_t i = 0; i < mc.size(); ++i) {
        if (mc.signal(i).signal().length == 1) {
          if (v_[i] != 0.0) d.flags |= 1u << bit;
          ++bit;
        }
      }
      d.motec_warning = ival(0);
      r_.diagnostic = {d, t};
      break;
    }
    case ReportKind::BaseSummary:
      r_.base_summary = {{ival(0), ival(1), ival(2), ival(3), ival(4), val(5), val(6) * kMph}, t};
      break;
    case ReportKind::BaseTiming:
      // The DBC gives both times in ms (factor 0.1).
      r_.base_timing = {{ival(0), val(1) * 1e-3, val(2) * 1e-3}, t};
      break;
    case ReportKind::None: break;
  }
  return e->kind;
}

std::string stop_reasons_string(std::uint32_t reasons) {
  std::string s;
  auto add = [&](std::uint32_t bit, const char* name) {
    if (!(reasons & bit)) return;
    if (!s.empty()) s += '+';
    s += name;
  };
  add(kLostController, "lost_controller");
  add(kLostDbw, "lost_dbw");
  add(kLostBase, "lost_base_station");
  add(kShutdown, "shutdown");
  return s.empty() ? "none" : s;
}

DbwSupervisor::DbwSupervisor(const SupervisorSettings& s, double t0)
    : s_((s.validate(), s)), t_cmd_(t0), t_steer_(t0), t_diag_(t0), t_heartbeat_(t0) {}

void DbwSupervisor::on_command(const ActuatorCommand& c, double t) {
  if (!c.finite()) {
    ++rejected_;  // the watchdog keeps running from the last good one
    return;
  }
  last_ = c;
  t_cmd_ = t;
}

void DbwSupervisor::on_reports(const Reports& r, double t) {
  (void)t;
  if (r.steering.seen()) t_steer_ = std::max(t_steer_, r.steering.t);
  if (r.diagnostic.seen()) t_diag_ = std::max(t_diag_, r.diagnostic.t);
  if (r.base_summary.seen() && r.base_summary.value.heartbeat != last_heartbeat_) {
    last_heartbeat_ = r.base_summary.value.heartbeat;
    t_heartbeat_ = std::max(t_heartbeat_, r.base_summary.t);
  }
}

void DbwSupervisor::engage(std::uint32_t reason, double t) {
  if ((reasons_ & reason) == reason) return;
  reasons_ |= reason;
  ++transitions_;
  if (mode_ == DbwMode::SafeStop) return;
  mode_ = DbwMode::SafeStop;
  t_stop_ = t;
  brake_at_stop_ = clamp(last_.brake, 0.0, 8e6);
}

void DbwSupervisor::shutdown(double t) { engage(kShutdown, t); }

ActuatorCommand DbwSupervisor::step(double t) {
  if (t - t_cmd_ > s_.command_timeout) engage(kLostController, t);
  if (t - t_steer_ > s_.dbw_timeout || t - t_diag_ > s_.dbw_timeout) engage(kLostDbw, t);
  if (t - t_heartbeat_ > s_.base_timeout) {
    if (s_.stop_on_base_loss) engage(kLostBase, t);
    else reasons_ |= kLostBase;  // a red flag for the planner, no stop of our own
  }
  if (mode_ == DbwMode::Nominal) return last_;
  // Safe stop: no throttle, steering and gear held, brake ramped from where it was (never
  // released below what the controller was already asking for) up to safe_stop_brake.
  ActuatorCommand c = last_;
  c.throttle = 0.0;
  const double ramp = s_.safe_stop_brake_rate * std::max(0.0, t - t_stop_);
  c.brake = std::max(brake_at_stop_, std::min(s_.safe_stop_brake, brake_at_stop_ + ramp));
  return c;
}

ActuatorCommand DbwSupervisor::final_command() const {
  ActuatorCommand c = last_;
  c.throttle = 0.0;
  c.brake = std::max(mode_ == DbwMode::SafeStop ? brake_at_stop_ : clamp(last_.brake, 0.0, 8e6), s_.safe_stop_brake);
  return c;
}

void DbwSupervisor::reset(double t) {
  mode_ = DbwMode::Nominal;
  reasons_ = 0;
  t_stop_ = -1.0;
  t_cmd_ = t_steer_ = t_diag_ = t_heartbeat_ = t;
  last_ = {};
}

// ---- emulator ------------------------------------------------------------------------------

namespace {
constexpr const char* kReportMessages[DbwEmulator::kReports] = {"wheel_speed_report", "steering_report", "accelerator_report",
                                                                "brake_pressure_report", "pt_report_1", "diagnostic_report",
                                                                "base_to_car_summary"};
std::array<MessageCodec, DbwEmulator::kReports> report_codecs(const Database& db) {
  return {MessageCodec(db.at(kReportMessages[0])), MessageCodec(db.at(kReportMessages[1])), MessageCodec(db.at(kReportMessages[2])),
          MessageCodec(db.at(kReportMessages[3])), MessageCodec(db.at(kReportMessages[4])), MessageCodec(db.at(kReportMessages[5])),
          MessageCodec(db.at(kReportMessages[6]))};
}
}  // namespace

DbwEmulator::DbwEmulator(const Database& db, const DbwSettings& s, const EmulatorSettings& e)
    : s_((s.validate(), s)), e_((e.validate(), e)), cmd_(command_codecs(db)), rep_(report_codecs(db)) {
  const char* counters[5] = {"steering_motor_cmd_counter", "acc_pedal_cmd_counter", "brk_pressure_cmd_counter", nullptr,
                             "ct_state_rolling_counter"};
  for (std::size_t k = 0; k < 5; ++k) {
    cnt_index_[k] = counters[k] ? int(cmd_[k].index(counters[k])) : -1;
    last_cnt_[k] = -1;
    if (cmd_[k].size() > v_[k].size()) throw std::invalid_argument("command message with over 8 signals");
  }
  for (const auto& r : rep_)
    if (r.size() > 32) throw std::invalid_argument("report message '" + r.message().name + "' with over 32 signals");
}

void DbwEmulator::receive(const CanFrame& f, double t) {
  for (std::size_t k = 0; k < 5; ++k) {
    if (cmd_[k].message().id != f.id || cmd_[k].message().extended != f.extended) continue;
    if (cmd_[k].decode(f, std::span<double>(v_[k].data(), cmd_[k].size())) != DecodeStatus::Ok) {
      ++unknown_;
      return;
    }
    if (cnt_index_[k] >= 0) {
      const auto c = static_cast<std::int64_t>(v_[k][std::size_t(cnt_index_[k])]);
      if (c == last_cnt_[k]) {
        ++stale_;  // a repeated counter means the sender is stuck: keep the last applied value
        return;
      }
      last_cnt_[k] = c;
    }
    const MessageCodec& mc = cmd_[k];
    const double* v = v_[k].data();
    switch (k) {
      case 0: cmd_applied_.delta = v[mc.index("steering_motor_ang_cmd")] * kDeg / s_.steering_ratio; break;
      case 1: cmd_applied_.throttle = clamp(v[mc.index("acc_pedal_cmd")] / 100.0, 0.0, 1.0); break;
      case 2: cmd_applied_.brake = clamp(v[mc.index("brake_pressure_cmd")] * kKpa, 0.0, s_.brake_max); break;
      case 3: cmd_applied_.gear = std::clamp(int(std::lround(v[mc.index("desired_gear")])), 0, s_.max_gear); break;
      case 4:
        t_heartbeat_ = t;
        heartbeat_lost_ = false;
        break;
      default: break;
    }
    ++applied_;
    return;
  }
  ++unknown_;
}

ActuatorCommand DbwEmulator::applied(double t) {
  if (t_heartbeat_ < 0.0) t_heartbeat_ = t;  // the timeout runs from the first call
  if (t - t_heartbeat_ > e_.heartbeat_timeout) heartbeat_lost_ = true;
  if (!heartbeat_lost_) return cmd_applied_;
  ActuatorCommand c = cmd_applied_;
  c.throttle = 0.0;
  c.brake = std::max(c.brake, e_.stop_brake);
  return c;
}

void DbwEmulator::reports(const VehicleFeedback& fb, std::array<CanFrame, kReports>& out) {
  std::array<double, 32> v{};
  auto fill = [&](std::size_t k, auto&& set) {
    const MessageCodec& mc = rep_[k];
    std::fill(v.begin(), v.end(), 0.0);
    set(mc);
    (void)mc.encode(std::span<const double>(v.data(), mc.size()), out[k]);
  };
  auto cnt = [&](std::size_t k) {
    const std::int64_t c = rep_cnt_[k];
    rep_cnt_[k] = c >= 255 ? 0 : c + 1;
    return double(c);
  };
  fill(0, [&](const MessageCodec& mc) {
    v[mc.index("wheel_speed_FL")] = fb.wheels.fl / kKph;
    v[mc.index("wheel_speed_FR")] = fb.wheels.fr / kKph;
    v[mc.index("wheel_speed_RL")] = fb.wheels.rl / kKph;
    v[mc.index("wheel_speed_RR")] = fb.wheels.rr / kKph;
  });
  fill(1, [&](const MessageCodec& mc) {
    v[mc.index("steering_motor_ang_avg_fdbk")] = fb.delta * s_.steering_ratio / kDeg;
    v[mc.index("steering_motor_fdbk_counter")] = cnt(1);
  });
  fill(2, [&](const MessageCodec& mc) {
    v[mc.index("acc_pedal_fdbk")] = 100.0 * fb.throttle;
    v[mc.index("acc_pedal_fdbk_counter")] = cnt(2);
  });
  fill(3, [&](const MessageCodec& mc) {
    v[mc.index("brake_pressure_fdbk_front")] = fb.brake_front / kKpa;
    v[mc.index("brake_pressure_fdbk_rear")] = fb.brake_rear / kKpa;
    v[mc.index("brk_pressure_fdbk_counter")] = cnt(3);
  });
  fill(4, [&](const MessageCodec& mc) {
    v[mc.index("throttle_position")] = 100.0 * fb.throttle;
    v[mc.index("current_gear")] = fb.gear;
    v[mc.index("engine_speed_rpm")] = fb.engine_rpm;
    v[mc.index("vehicle_speed_kmph")] = fb.speed / kKph;
    v[mc.index("engine_run_switch")] = 1;
    v[mc.index("engine_state")] = 1;
  });
  fill(5, [&](const MessageCodec& mc) {
    v[mc.index("adlink_hb_lost")] = heartbeat_lost_ ? 1 : 0;
  });
  fill(6, [&](const MessageCodec& mc) {
    v[mc.index("base_to_car_heartbeat")] = base_.heartbeat;
    v[mc.index("track_flag")] = base_.track_flag;
    v[mc.index("veh_flag")] = base_.veh_flag;
    v[mc.index("veh_rank")] = base_.veh_rank;
    v[mc.index("lap_count")] = base_.lap_count;
    v[mc.index("lap_distance")] = base_.lap_distance;
    v[mc.index("round_target_speed")] = base_.round_target_speed / kMph;
  });
}

}  // namespace ars::can
