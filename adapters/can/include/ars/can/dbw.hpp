#pragma once
/// The IAC car's drive-by-wire interface on CAN1, on top of its DBC (CAN1-INDY family).
///
/// - DbwCommandEncoder turns the library's actuator command (sim::Command's units) into the
///   five frames the Raptor DBW expects every cycle, each with its rolling counter.
/// - ReportDecoder turns report frames into typed, time-stamped reports, checks rolling
///   counters and counts every frame it cannot use by reason.
/// - DbwSupervisor holds the watchdogs (lost controller, lost DBW, lost base station) and
///   produces the safe stop: throttle 0, brake ramped to a set pressure, steering held.
/// - DbwEmulator is the DBW's side, for the simulator and for tests: it applies commands whose
///   counters advance and stops the car when the autonomy heartbeat stops.
///
/// Nothing here touches a socket or a clock: time comes in as an argument [s], so the same code
/// runs on the car, in the simulator and in tests. No allocation after construction.
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "ars/core/range_check.hpp"
#include "ars/can/codec.hpp"
#include "ars/can/dbc.hpp"

namespace ars::can {

/// What the controller asks of the car, in the library's units (as ars::sim::Command).
struct ActuatorCommand {
  double delta = 0.0;     ///< road-wheel angle [rad]
  double throttle = 0.0;  ///< pedal [0, 1]
  double brake = 0.0;     ///< brake line pressure [Pa]
  int gear = 1;           ///< 0 neutral, 1..6

  [[nodiscard]] bool finite() const;
};

/// Unit conversions and limits between ActuatorCommand and the DBC's signals.
struct DbwSettings {
  double steering_ratio = 15.0;  ///< steering-motor angle per road-wheel angle [-], VehicleParams steering.ratio's range
  double delta_max = 0.279;      ///< road-wheel angle limit [rad], VehicleParams steering.delta_max's range
  double brake_max = 6.0e6;      ///< brake command limit [Pa], 1e5..8.191e6 (the DBC's 13-bit kPa field)
  int max_gear = 6;              ///< highest gear the car has [-], 1..10
  int veh_num = 0;               ///< car number sent in ct_report [-], 0..255
  double cycle = 0.01;           ///< command period [s], 0.002..0.1 (the DBW expects 100 Hz)

  /// Throws std::invalid_argument naming every field out of its range.
  void validate() const;
  /// The range table, into rc (the steering ranges are the vehicle model's own).
  void check(RangeCheck& rc) const;
};

/// The control state the car reports to race control in ct_report.
struct CtStatus {
  int ct_state = 0;         ///< the team's control-state code [-], 0..65535
  int track_flag_ack = 0;   ///< track flag last received, looped back [-]
  int veh_flag_ack = 0;     ///< vehicle flag last received, looped back [-]
};

/// One cycle's command frames, in the order they go out.
struct CommandFrames {
  static constexpr std::size_t kCount = 5;
  std::array<CanFrame, kCount> frames{};  ///< steering, accelerator, brake, gear, ct_report
};

struct EncoderCounts {
  std::uint64_t cycles = 0;
  std::uint64_t clamped = 0;     ///< signals clamped into range (a command past a limit)
  std::uint64_t non_finite = 0;  ///< commands refused because a field was NaN or infinite
};

class DbwCommandEncoder {
 public:
  /// Resolves the five command messages and their signals in `db` by name; throws
  /// std::out_of_range naming what is missing, std::invalid_argument for bad settings.
  DbwCommandEncoder(const Database& db, const DbwSettings& s);

  /// Encodes one cycle and advances every rolling counter, wrapping at the counter's DBC
  /// maximum. A non-finite command writes nothing and returns false (counted); values past a
  /// limit are clamped (counted).
  [[nodiscard]] bool encode(const ActuatorCommand& c, const CtStatus& ct, CommandFrames& out);

  [[nodiscard]] const EncoderCounts& counts() const { return counts_; }
  [[nodiscard]] const DbwSettings& settings() const { return s_; }
  /// The counter value the next frame of message `i` (0..4, CommandFrames order) will carry.
  [[nodiscard]] std::int64_t next_counter(std::size_t i) const { return counter_[i]; }

 private:
  DbwSettings s_;
  std::array<MessageCodec, CommandFrames::kCount> codec_;
  std::array<std::array<double, 8>, CommandFrames::kCount> values_{};
  std::size_t i_steer_, i_steer_cnt_, i_acc_, i_acc_cnt_, i_brk_, i_brk_cnt_, i_gear_;
  std::size_t i_ct_state_, i_ct_cnt_, i_track_ack_, i_veh_ack_, i_veh_num_;
  static constexpr std::size_t kNoCounter = std::size_t(-1);
  std::array<std::size_t, CommandFrames::kCount> counter_index_{};  ///< each message's counter signal
  std::array<std::int64_t, CommandFrames::kCount> counter_{};
  std::array<std::int64_t, CommandFrames::kCount> counter_max_{};
  EncoderCounts counts_;
};

/// A report and when it arrived.
template <class T>
struct Stamped {
  T value{};
  double t = -1.0;   ///< receive time [s]; < 0 before the first
  [[nodiscard]] bool seen() const { return t >= 0.0; }
};

struct WheelSpeedReport { double fl = 0, fr = 0, rl = 0, rr = 0; };  ///< [m/s]
struct SteeringReport { double delta = 0; int counter = 0; };       ///< road-wheel angle [rad] (motor angle / ratio)
struct AcceleratorReport { double throttle = 0; int counter = 0; };  ///< pedal [0, 1]
struct BrakeReport { double front = 0, rear = 0; int counter = 0; };  ///< line pressures [Pa]
struct PowertrainReport {
  double throttle = 0;      ///< throttle position [0, 1]
  int gear = 0;
  double engine_rpm = 0;    ///< [rpm]
  double speed = 0;         ///< vehicle speed [m/s]
  bool engine_running = false;
  int gear_shift_status = 0;
};
struct PowertrainReport2 {
  double fuel_pressure = 0, oil_pressure = 0, transmission_pressure = 0;  ///< [Pa]
  double coolant_temperature = 0, transmission_temperature = 0;          ///< [degC]
};
struct PowertrainReport3 { double oil_temperature = 0; double wheel_torque = 0; };  ///< [degC], [N m]
struct MiscReport { double battery_voltage = 0; int sys_state = 0; int safety_switch = 0; int mode_switch = 0; int counter = 0; };
struct DiagnosticReport { std::uint32_t flags = 0; int motec_warning = 0; };  ///< bit i: the i-th one-bit fault signal in DBC order
struct BaseToCarSummary {
  int heartbeat = 0, track_flag = 0, veh_flag = 0, veh_rank = 0, lap_count = 0;
  double lap_distance = 0;       ///< [m]
  double round_target_speed = 0; ///< [m/s] (the DBC's field is mph)
};
struct BaseToCarTiming { int laps = 0; double lap_time = 0; double time_stamp = 0; };  ///< [s], [s]

struct Reports {
  Stamped<WheelSpeedReport> wheel_speed;
  Stamped<SteeringReport> steering;
  Stamped<AcceleratorReport> accelerator;
  Stamped<BrakeReport> brake;
  Stamped<PowertrainReport> powertrain;
  Stamped<PowertrainReport2> powertrain2;
  Stamped<PowertrainReport3> powertrain3;
  Stamped<MiscReport> misc;
  Stamped<DiagnosticReport> diagnostic;
  Stamped<BaseToCarSummary> base_summary;
  Stamped<BaseToCarTiming> base_timing;
};

enum class ReportKind : std::uint8_t {
  None, WheelSpeed, Steering, Accelerator, Brake, Powertrain1, Powertrain2, Powertrain3, Misc, Diagnostic, BaseSummary, BaseTiming,
};

/// Why a received frame was not used (or was used with a doubt, for CounterGap).
enum class FrameFault : std::uint8_t {
  UnknownId,      ///< not in the DBC
  Unused,         ///< in the DBC, not a report the stack reads
  WrongLength,    ///< DLC differs from the DBC's
  RemoteOrError,  ///< remote request or error frame
  Invalid,        ///< identifier or length out of range
  CounterGap,     ///< a rolling counter skipped or repeated (the report is still used)
  kCount
};
[[nodiscard]] const char* to_string(FrameFault f);

class ReportDecoder {
 public:
  ReportDecoder(const Database& db, const DbwSettings& s);

  /// Decodes one received frame at time t [s]; returns the report it updated, or None (the
  /// fault is counted).
  ReportKind decode(const CanFrame& f, double t);

  [[nodiscard]] const Reports& reports() const { return r_; }
  [[nodiscard]] std::uint64_t faults(FrameFault f) const { return faults_[std::size_t(f)]; }
  [[nodiscard]] std::uint64_t decoded() const { return decoded_; }

 private:
  struct Entry {
    ReportKind kind;
    MessageCodec codec;
    int counter_index;         ///< signal index of the rolling counter, -1 if none
    std::int64_t counter_max;
    std::int64_t last_counter = -1;
    std::array<std::size_t, 8> field{};  ///< signal indices of the report's fields, resolved once
  };
  void check_counter(Entry& e, const double* v);

  const Database* db_;
  DbwSettings s_;
  std::vector<Entry> entries_;  // fixed after construction
  std::array<double, 64> v_{};
  Reports r_;
  std::array<std::uint64_t, std::size_t(FrameFault::kCount)> faults_{};
  std::uint64_t decoded_ = 0;
};

struct SupervisorSettings {
  double command_timeout = 0.1;        ///< no command for longer starts the safe stop [s], 0.02..1
  double dbw_timeout = 0.1;            ///< no steering_report or diagnostic_report for longer [s], 0.02..1
  double base_timeout = 1.0;           ///< heartbeat unchanged for longer counts as a red flag [s], 0.1..10 (assumed; set the series' rule)
  bool stop_on_base_loss = true;       ///< also safe-stop on that red flag (nothing else may be listening)
  double safe_stop_brake = 2.0e6;      ///< brake pressure the safe stop ramps to [Pa], 1e5..8e6 (assumed)
  double safe_stop_brake_rate = 4.0e6; ///< its ramp rate [Pa/s], 1e5..1e8 (assumed)

  void validate() const;
  void check(RangeCheck& rc) const;  ///< the range table, into rc
};

enum class DbwMode : std::uint8_t { Nominal, SafeStop };
/// Why the safe stop is on: a bit set of these.
enum StopReason : std::uint32_t {
  kLostController = 1u << 0,
  kLostDbw = 1u << 1,
  kLostBase = 1u << 2,
  kShutdown = 1u << 3,
};
[[nodiscard]] std::string stop_reasons_string(std::uint32_t reasons);

/// The node's watchdogs. Call on_command for each command that arrives, on_reports after each
/// decoded frame, and step once per command cycle; step's output is what goes on the bus.
/// The safe stop latches: once on it stays on until reset() (a person restarts autonomy).
class DbwSupervisor {
 public:
  /// `t0` [s] is the start: the timeouts run from it until the first message of each kind.
  DbwSupervisor(const SupervisorSettings& s, double t0);

  /// A command from the controller at time t; a non-finite one is refused and counted.
  void on_command(const ActuatorCommand& c, double t);
  /// Reports as the decoder holds them after a frame at time t.
  void on_reports(const Reports& r, double t);
  /// Requests the safe stop (a signal, the end of a run).
  void shutdown(double t);
  /// The command to send at time t [s].
  [[nodiscard]] ActuatorCommand step(double t);
  /// The safe stop at the end of its ramp (throttle 0, full safe-stop brake, steering held):
  /// what a node sends last before it exits.
  [[nodiscard]] ActuatorCommand final_command() const;
  void reset(double t);

  [[nodiscard]] DbwMode mode() const { return mode_; }
  [[nodiscard]] std::uint32_t reasons() const { return reasons_; }
  [[nodiscard]] double safe_stop_since() const { return t_stop_; }  ///< [s], < 0 when nominal
  [[nodiscard]] bool red_flag() const { return (reasons_ & kLostBase) != 0; }
  [[nodiscard]] std::uint64_t rejected_commands() const { return rejected_; }
  [[nodiscard]] std::uint64_t transitions() const { return transitions_; }

 private:
  void engage(std::uint32_t reason, double t);

  SupervisorSettings s_;
  ActuatorCommand last_{};
  double t_cmd_, t_steer_, t_diag_, t_heartbeat_;
  int last_heartbeat_ = -1;
  DbwMode mode_ = DbwMode::Nominal;
  std::uint32_t reasons_ = 0;
  double t_stop_ = -1.0;
  double brake_at_stop_ = 0.0;
  std::uint64_t rejected_ = 0, transitions_ = 0;
};

struct EmulatorSettings {
  double heartbeat_timeout = 0.5;  ///< ct_report counter unchanged for longer: the DBW stops the car [s], 0.05..5 (assumed)
  double stop_brake = 3.0e6;       ///< brake pressure of that stop [Pa], 1e5..8e6 (assumed)
  void validate() const;
  void check(RangeCheck& rc) const;  ///< the range table, into rc
};

/// The car's state the emulated DBW reports.
struct VehicleFeedback {
  WheelSpeedReport wheels;   ///< [m/s]
  double speed = 0;          ///< [m/s]
  double engine_rpm = 0;     ///< [rpm]
  int gear = 1;
  double delta = 0;          ///< measured road-wheel angle [rad]
  double throttle = 0;       ///< applied pedal [0, 1]
  double brake_front = 0, brake_rear = 0;  ///< [Pa]
};

/// The Raptor DBW's behaviour as the stack sees it: each command message is applied only when
/// its rolling counter has moved since the last one applied (a stale repeat is ignored and
/// counted); when the ct_report counter stops moving for heartbeat_timeout the DBW cuts the
/// throttle and brakes to stop_brake until the heartbeat returns.
class DbwEmulator {
 public:
  DbwEmulator(const Database& db, const DbwSettings& s, const EmulatorSettings& e);

  void receive(const CanFrame& f, double t);
  /// What the DBW applies to the plant at time t.
  [[nodiscard]] ActuatorCommand applied(double t);
  /// The report frames of one cycle (wheel speeds, steering, accelerator, brake, powertrain,
  /// diagnostics); race control is set with set_base and sent with them.
  static constexpr std::size_t kReports = 7;
  void reports(const VehicleFeedback& v, std::array<CanFrame, kReports>& out);
  void set_base(const BaseToCarSummary& b) { base_ = b; }

  [[nodiscard]] std::uint64_t stale_commands() const { return stale_; }
  [[nodiscard]] std::uint64_t unknown_frames() const { return unknown_; }
  [[nodiscard]] bool heartbeat_lost() const { return heartbeat_lost_; }
  [[nodiscard]] std::uint64_t applied_commands() const { return applied_; }

 private:
  DbwSettings s_;
  EmulatorSettings e_;
  std::array<MessageCodec, 5> cmd_;      // steering, accelerator, brake, gear, ct_report
  std::array<int, 5> cnt_index_{};       // counter signal index (-1: none)
  std::array<std::int64_t, 5> last_cnt_{};
  std::array<std::array<double, 8>, 5> v_{};
  std::array<MessageCodec, kReports> rep_;  // wheel, steering, accelerator, brake, pt1, diag, base
  std::array<std::int64_t, kReports> rep_cnt_{};
  ActuatorCommand cmd_applied_{};
  double t_heartbeat_ = -1.0;
  bool heartbeat_lost_ = false;
  BaseToCarSummary base_{};
  std::uint64_t stale_ = 0, unknown_ = 0, applied_ = 0;
};

}  // namespace ars::can
