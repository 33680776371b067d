#pragma once
/// @file simulator.hpp
/// Deterministic closed-loop race simulator: a fixed physics step, tasks (controllers, sensor
/// models) at their own rates, actuation latency and steering dead time, opponents on speed
/// profiles, collision and track-limit events, lap timing and a 100 Hz log of every signal.
#include <Eigen/Core>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <string>
#include <vector>

#include "ars/core/oriented_box.hpp"
#include "ars/core/range_check.hpp"
#include "ars/core/rng.hpp"
#include "ars/model/dynamic_single_track.hpp"
#include "ars/model/integrators.hpp"
#include "ars/planning/speed_profile.hpp"
#include "ars/sim/run_log.hpp"
#include "ars/track/track.hpp"

namespace ars::sim {

using EgoState = model::DynamicSingleTrack::State<double>;

/// Actuator command from the driver.
struct Command {
  double delta = 0.0;     ///< road-wheel angle [rad]
  double throttle = 0.0;  ///< pedal [0, 1]
  double brake = 0.0;     ///< line pressure [Pa]
  int gear = 1;           ///< 0 neutral, 1..6
  [[nodiscard]] bool valid() const {
    return std::isfinite(delta) && std::isfinite(throttle) && std::isfinite(brake) && gear >= 0 &&
           gear <= model::Powertrain::kNumGears;
  }
};

struct SimSettings {
  double dt = 1e-3;                 ///< physics step [s], in [1e-5, 0.01]
  double control_rate_hz = 100.0;   ///< driver rate [Hz], in [1, 1000]
  double log_rate_hz = 100.0;       ///< log rate [Hz], in [0.1, 1000]
  double actuation_latency = 0.01;  ///< command transport delay, all channels [s], in [0, 1]
  std::uint64_t seed = 0;           ///< seeds the simulator's RNG (sensor models draw from it)
  double t_max = 600.0;             ///< hard stop [s], in [0.001, 86400]
  int laps = 2;                     ///< stop after this many completed laps (0: run to t_max), in [0, 1000]
  double lost_margin = 25.0;        ///< |d| beyond the track edge that ends the run [m], in [0, 1000]
  /// Added to every road-wheel angle command the car receives [rad]: a misaligned steering
  /// sensor or rack, which the driver does not know about (plant mismatch runs). In [-0.05, 0.05].
  double steering_offset = 0.0;

  /// At most this many physics steps in one run (t_max / dt): 28 h of simulated time at 1 ms.
  static constexpr double kMaxSteps = 1e8;

  /// Every setting outside its range, and t_max / dt over kMaxSteps, "; "-separated by name
  /// (empty when all are in range).
  [[nodiscard]] std::string problems() const {
    RangeCheck rc;
    check(rc);
    return rc.errors();
  }
  /// The range table: records every setting outside its range into rc.
  void check(RangeCheck& rc) const {
    rc("dt", dt, 1e-5, 0.01, "s")("control_rate_hz", control_rate_hz, 1.0, 1000.0, "Hz")(
        "log_rate_hz", log_rate_hz, 0.1, 1000.0, "Hz")("actuation_latency", actuation_latency, 0.0, 1.0, "s")(
        "t_max", t_max, 1e-3, 86400.0, "s")("laps", laps, 0, 1000)("lost_margin", lost_margin, 0.0, 1000.0, "m")(
        "steering_offset", steering_offset, -0.05, 0.05, "rad");
    if (dt > 0.0 && !(t_max / dt <= kMaxSteps)) {
      char n[32];
      std::snprintf(n, sizeof n, "%.3g", t_max / dt);
      rc.fail("t_max / dt = " + std::string(n) + " physics steps; the limit is 1e8");
    }
  }
  /// Throws InputError naming every setting outside its range (problems()).
  void validate() const {
    if (const std::string p = problems(); !p.empty()) throw InputError("SimSettings: " + p);
  }
};

/// What the driver sees each control tick (ground truth until an estimator is plugged in).
struct EgoObservation {
  double t = 0.0;
  EgoState x = EgoState::Zero();
  int gear = 1;
  model::DynOutputs<double> out{};
  track::FrenetPose frenet{};
};

/// An opponent that follows the track at a fixed lateral offset on a scaled speed profile.
struct OpponentSpec {
  std::string name = "opponent";
  double s0 = 50.0;               ///< start arc length [m]
  double lateral_offset = 0.0;    ///< [m], left positive
  double speed_scale = 0.9;       ///< times the profile speed [-]
  double length = 4.9, width = 1.93;  ///< footprint [m]
  /// From this time on the opponent brakes at stop_decel to a standstill and stays there
  /// (a car halted by race control); < 0: never.
  double stop_time = -1.0;        ///< [s]
  double stop_decel = 8.0;        ///< [m/s^2], > 0
};

struct OpponentState {
  double s = 0.0, v = 0.0;        ///< [m], [m/s]
  Eigen::Vector2d p = Eigen::Vector2d::Zero();  ///< map position [m]
  double psi = 0.0;               ///< [rad]
};

enum class RunStatus { Running, Completed, TimeLimit, LeftTrack, NumericalFailure };

[[nodiscard]] inline const char* to_string(RunStatus s) {
  switch (s) {
    case RunStatus::Running: return "running";
    case RunStatus::Completed: return "completed";
    case RunStatus::TimeLimit: return "time_limit";
    case RunStatus::LeftTrack: return "left_track";
    case RunStatus::NumericalFailure: return "numerical_failure";
  }
  return "unknown";
}

struct SimEvents {
  std::vector<double> lap_times;      ///< [s]
  int collisions = 0;                 ///< contacts with an opponent (rising edges)
  int track_limit_violations = 0;     ///< a corner of the car left the track (rising edges)
  int rejected_commands = 0;          ///< non-finite or out-of-range commands, previous one held
};

class Simulator {
 public:
  using Task = std::function<void(const Simulator&)>;

  Simulator(const track::Track& track, const model::DynamicSingleTrack& model, const SimSettings& s = {})
      : track_(track), model_(model), s_(s), rng_(s.seed) {
    s.validate();
    control_every_ = ticks(1.0 / s.control_rate_hz, "control period");
    log_every_ = ticks(1.0 / s.log_rate_hz, "log period");
    const auto lat = static_cast<std::size_t>(std::lround(s.actuation_latency / s.dt));
    const auto dead = static_cast<std::size_t>(std::lround(model.params().steering.dead_time / s.dt));
    delay_throttle_ = lat;
    delay_steer_ = lat + dead;
    delay_line_.assign(delay_steer_ + 1, Command{});
    set_ego(model_.rolling_state(track.position(0).x(), track.position(0).y(), track.heading(0), 20.0), 1);
  }

  /// Places the ego car; the delay line fills with a coasting command in `gear`.
  void set_ego(const EgoState& x0, int gear) {
    x_ = x0;
    Command c;
    c.gear = gear;
    c.delta = x0[model::DynState::delta];
    std::fill(delay_line_.begin(), delay_line_.end(), c);
    cmd_ = c;
    applied_ = c;
    frenet_ = track_.project(position(), x_[model::DynState::psi]);
    s_prev_ = frenet_.s;
    // Laps are timed from the line: a car placed behind it starts the clock when it crosses.
    lap_start_t_ = 0.0;
    timing_ = frenet_.s < 0.5 * track_.length();
  }

  /// An opponent driving a speed profile (sampled along this track's arc length).
  void add_opponent(const OpponentSpec& spec, const planning::SpeedProfile& profile) {
    opp_specs_.push_back(spec);
    opp_profiles_.push_back(profile);
    OpponentState o;
    o.s = track_.wrap_s(spec.s0);
    o.v = spec.speed_scale * profile.speed_at(o.s, track_.length());
    place(o, spec);
    opps_.push_back(o);
    opp_contact_.push_back(false);
  }

  /// Runs `task` every 1/rate_hz seconds of simulated time, before the driver on shared ticks.
  void add_task(double rate_hz, Task task) {
    tasks_.push_back({ticks(1.0 / rate_hz, "task period"), std::move(task)});
  }

  /// Runs the closed loop: driver(const EgoObservation&) -> Command at the control rate.
  template <typename Driver>
  RunStatus run(Driver&& driver) {
    reserve_log();
    status_ = RunStatus::Running;
    while (status_ == RunStatus::Running) {
      for (auto& [every, task] : tasks_)
        if (tick_ % every == 0) task(*this);
      if (tick_ % control_every_ == 0) {
        const Command c = driver(observation());
        if (c.valid()) {
          cmd_ = c;
        } else {
          ++events_.rejected_commands;  // hold the last valid command: never a NaN on an actuator
        }
      }
      if (tick_ % log_every_ == 0) log_row();
      step_physics();
      ++tick_;
      check_stop();
    }
    log_row();
    return status_;
  }

  [[nodiscard]] double time() const { return static_cast<double>(tick_) * s_.dt; }
  [[nodiscard]] const EgoState& ego() const { return x_; }
  [[nodiscard]] Eigen::Vector2d position() const { return {x_[model::DynState::X], x_[model::DynState::Y]}; }
  [[nodiscard]] const track::FrenetPose& frenet() const { return frenet_; }
  [[nodiscard]] const model::DynOutputs<double>& outputs() const {
    if (!outputs_valid_) {
      (void)model_.derivative(x_, last_u_, applied_.gear, last_road_, nullptr, nullptr, &out_);
      outputs_valid_ = true;
    }
    return out_;
  }
  [[nodiscard]] const Command& applied_command() const { return applied_; }
  [[nodiscard]] const std::vector<OpponentState>& opponents() const { return opps_; }
  /// The opponents as added (footprint, offset, stop time), index-aligned with opponents().
  [[nodiscard]] const std::vector<OpponentSpec>& opponent_specs() const { return opp_specs_; }
  [[nodiscard]] const SimEvents& events() const { return events_; }
  [[nodiscard]] const RunLog& log() const { return log_; }
  [[nodiscard]] const track::Track& track() const { return track_; }
  [[nodiscard]] const model::DynamicSingleTrack& model() const { return model_; }
  [[nodiscard]] const SimSettings& settings() const { return s_; }
  [[nodiscard]] RunStatus status() const { return status_; }
  /// The simulator's generator: sensor tasks draw their noise here so a seed replays exactly.
  [[nodiscard]] Rng& rng() const { return rng_; }

  [[nodiscard]] EgoObservation observation() const {
    return {time(), x_, applied_.gear, outputs(), frenet_};
  }

 private:
  std::uint64_t ticks(double period, const char* what) const {
    const double n = std::round(period / s_.dt);
    if (n < 1.0) throw InputError(std::string("SimSettings: ") + what + " is shorter than the physics step");
    return static_cast<std::uint64_t>(n);
  }

  void step_physics() {
    using model::DynState;
    // Delay line as a ring: the slot k behind head_ holds the command issued k ticks ago.
    const std::size_t n = delay_line_.size();
    head_ = (head_ + 1) % n;
    delay_line_[head_] = cmd_;
    applied_ = delay_line_[(head_ + n - delay_throttle_) % n];
    applied_.delta = delay_line_[(head_ + n - delay_steer_) % n].delta + s_.steering_offset;

    const double s_now = frenet_.s;
    const model::Road road{track_.bank(s_now), 0.0, 1.0, track_.heading(s_now)};
    const model::DynamicSingleTrack::Input<double> u(applied_.delta, applied_.throttle, applied_.brake);
    x_ = model::Rk4::step(model_, x_, u, s_.dt, applied_.gear, road);
    x_[DynState::psi] = wrap_angle(x_[DynState::psi]);
    last_u_ = u;
    last_road_ = road;
    outputs_valid_ = false;  // derived outputs are evaluated on demand (control and log ticks)
    if (!x_.allFinite()) {
      status_ = RunStatus::NumericalFailure;
      return;
    }
    s_prev_ = frenet_.s;
    frenet_ = track_.project(position(), x_[DynState::psi], frenet_.s);
    lap_check();
    for (std::size_t i = 0; i < opps_.size(); ++i) {
      OpponentState& o = opps_[i];
      o.s = track_.wrap_s(o.s + o.v * s_.dt);
      const OpponentSpec& spec = opp_specs_[i];
      if (spec.stop_time >= 0.0 && time() >= spec.stop_time)
        o.v = std::max(0.0, o.v - spec.stop_decel * s_.dt);
      else
        o.v = spec.speed_scale * opp_profiles_[i].speed_at(o.s, track_.length());
      place(o, spec);
    }
    contact_checks();
  }

  void lap_check() {
    const double L = track_.length();
    if (s_prev_ > 0.75 * L && frenet_.s < 0.25 * L) {
      // Interpolate the crossing inside the step for sub-millisecond lap times.
      const double ds_step = frenet_.s + (L - s_prev_);
      const double frac = ds_step > 0 ? (L - s_prev_) / ds_step : 1.0;
      const double t_cross = time() + frac * s_.dt;  // tick_ not yet advanced: step ends at time()+dt
      if (timing_) events_.lap_times.push_back(t_cross - lap_start_t_);
      timing_ = true;
      lap_start_t_ = t_cross;
    }
  }

  void contact_checks() {
    using model::DynState;
    const auto& p = model_.params();
    // Track limits: the car's corners in Frenet coordinates (small-angle footprint rotation).
    const double se = std::sin(frenet_.heading_error), ce = std::cos(frenet_.heading_error);
    const double hl = 0.5 * p.length, hw = 0.5 * p.width;
    const double d_extent = hl * std::abs(se) + hw * std::abs(ce);
    const bool outside = frenet_.d + d_extent > track_.width_left(frenet_.s) ||
                         frenet_.d - d_extent < -track_.width_right(frenet_.s);
    if (outside && !was_outside_) ++events_.track_limit_violations;
    was_outside_ = outside;
    const double lost = s_.lost_margin;
    if (frenet_.d > track_.width_left(frenet_.s) + lost || frenet_.d < -track_.width_right(frenet_.s) - lost)
      status_ = RunStatus::LeftTrack;
    for (std::size_t i = 0; i < opps_.size(); ++i) {
      const bool contact = boxes_overlap({position(), x_[DynState::psi], hl, hw},
                                         {opps_[i].p, opps_[i].psi, 0.5 * opp_specs_[i].length, 0.5 * opp_specs_[i].width});
      if (contact && !opp_contact_[i]) ++events_.collisions;
      opp_contact_[i] = contact;
    }
  }

  void place(OpponentState& o, const OpponentSpec& spec) const {
    o.p = track_.to_cartesian(o.s, spec.lateral_offset);
    o.psi = track_.heading(o.s);
  }

  void check_stop() {
    if (status_ != RunStatus::Running) return;
    if (s_.laps > 0 && static_cast<int>(events_.lap_times.size()) >= s_.laps) status_ = RunStatus::Completed;
    else if (time() >= s_.t_max) status_ = RunStatus::TimeLimit;
  }

  void reserve_log() {
    if (log_.columns().empty()) {
      std::vector<std::string> cols{"t", "x", "y", "psi", "vx", "vy", "r", "s", "d", "heading_err",
                                    "delta_cmd", "delta", "throttle", "brake_pa", "gear", "rpm", "ax",
                                    "ay", "slip_ratio_f", "slip_ratio_r", "alpha_f", "alpha_r", "speed_kph",
                                    "bank"};
      for (std::size_t i = 0; i < opps_.size(); ++i) {
        const std::string n = "opp" + std::to_string(i);
        for (const char* c : {"_x", "_y", "_s", "_v"}) cols.push_back(n + c);
      }
      const auto rows = static_cast<std::size_t>(std::min(s_.t_max, 3600.0) * s_.log_rate_hz) + 2;
      log_ = RunLog(std::move(cols), rows);
      row_.resize(log_.columns().size());
    }
  }

  void log_row() {
    using model::DynState;
    const model::DynOutputs<double>& o = outputs();
    std::size_t k = 0;
    for (double v : {time(), x_[DynState::X], x_[DynState::Y], x_[DynState::psi], x_[DynState::vx],
                     x_[DynState::vy], x_[DynState::r], frenet_.s, frenet_.d, frenet_.heading_error, cmd_.delta,
                     x_[DynState::delta], applied_.throttle, applied_.brake, double(applied_.gear), o.engine_rpm,
                     o.ax, o.ay, o.slip_ratio_f(), o.slip_ratio_r(), o.alpha_f, o.alpha_r,
                     3.6 * std::hypot(x_[DynState::vx], x_[DynState::vy]), track_.bank(frenet_.s)})
      row_[k++] = v;
    for (const auto& opp : opps_)
      for (double v : {opp.p.x(), opp.p.y(), opp.s, opp.v}) row_[k++] = v;
    log_.append(row_);
  }

  const track::Track& track_;
  model::DynamicSingleTrack model_;
  SimSettings s_;
  mutable Rng rng_;
  EgoState x_ = EgoState::Zero();
  mutable model::DynOutputs<double> out_{};
  mutable bool outputs_valid_ = false;
  model::DynamicSingleTrack::Input<double> last_u_ = model::DynamicSingleTrack::Input<double>::Zero();
  model::Road last_road_{};
  track::FrenetPose frenet_{};
  double s_prev_ = 0.0;
  double lap_start_t_ = 0.0;
  Command cmd_{}, applied_{};
  std::vector<Command> delay_line_;
  std::size_t delay_throttle_ = 0, delay_steer_ = 0, head_ = 0;
  std::uint64_t control_every_ = 10, log_every_ = 10, tick_ = 0;
  std::vector<std::pair<std::uint64_t, Task>> tasks_;
  std::vector<OpponentSpec> opp_specs_;
  std::vector<planning::SpeedProfile> opp_profiles_;
  std::vector<OpponentState> opps_;
  std::vector<bool> opp_contact_;
  bool was_outside_ = false;
  bool timing_ = true;
  SimEvents events_;
  RunStatus status_ = RunStatus::Running;
  RunLog log_;
  std::vector<double> row_;
};

}  // namespace ars::sim
