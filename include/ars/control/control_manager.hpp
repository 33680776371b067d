#pragma once
/// @file control_manager.hpp
/// Multi-mode lateral control manager: the LMPC runs as primary and pure pursuit as backup, both
/// computed every cycle. The design is ars's own: the paper prints pure pursuit as ARS1's and an
/// MPC as ARS2's lateral controller (secs. ARS1 and ARS2; the table of ARS1-3 differences) and
/// compares the two (sec. Experiments, "Planning and Control"), but describes no backup or
/// switching between them. The manager hands over to the backup when the primary fails (an
/// infeasible or failed QP, a non-finite command, a solve over its time budget, a steering
/// jump) and back once the primary has been healthy for a while, blending so the steering does
/// not step. Every switch is an event with its time and reason.
///
/// The solve time is measured by the caller and passed in, so tests can inject deadline misses
/// deterministically. No allocation after construction (the event log is preallocated; events
/// past its capacity are counted, not stored).
#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "ars/core/error.hpp"
#include "ars/core/range_check.hpp"

namespace ars::control {

enum class ControlMode : std::uint8_t {
  Primary,    ///< the primary's command goes out
  Backup,     ///< the backup's (blended in from the last output over takeover_blend)
  Returning,  ///< blending from the backup back to the primary
};

enum class SwitchReason : std::uint8_t {
  Infeasible,     ///< the primary reported an infeasible problem
  SolverFailure,  ///< the primary's solver failed (iterations, numerics, input)
  NotFinite,      ///< the primary's command was NaN or inf
  DeadlineMiss,   ///< the measured solve time exceeded the budget
  SteeringJump,   ///< the primary's command moved more than max_steer_jump in one cycle
  Recovered,      ///< healthy for healthy_time: back to the primary
};
inline constexpr std::size_t kNumSwitchReasons = 6;

[[nodiscard]] constexpr const char* to_string(SwitchReason r) noexcept {
  switch (r) {
    case SwitchReason::Infeasible: return "infeasible";
    case SwitchReason::SolverFailure: return "solver_failure";
    case SwitchReason::NotFinite: return "not_finite";
    case SwitchReason::DeadlineMiss: return "deadline_miss";
    case SwitchReason::SteeringJump: return "steering_jump";
    case SwitchReason::Recovered: return "recovered";
  }
  return "?";
}

[[nodiscard]] constexpr const char* to_string(ControlMode m) noexcept {
  switch (m) {
    case ControlMode::Primary: return "primary";
    case ControlMode::Backup: return "backup";
    case ControlMode::Returning: return "returning";
  }
  return "?";
}

struct SwitchEvent {
  double t = 0.0;  ///< [s]
  SwitchReason reason = SwitchReason::Recovered;
  ControlMode from = ControlMode::Primary;
  ControlMode to = ControlMode::Backup;
};

struct ControlManagerSettings {
  double deadline = 0.01;          ///< primary solve-time budget [s]
  double max_steer_jump = 0.05;    ///< largest primary command change per cycle still healthy [rad]
  double healthy_time = 1.0;       ///< primary fault-free this long before switching back [s]
  double blend_time = 0.5;         ///< backup -> primary blend [s]
  double takeover_blend = 0.05;    ///< last output -> backup blend when the primary fails [s]
  std::size_t event_capacity = 256;  ///< events stored; later ones are only counted

  /// The range table, into rc (names prefixed by `prefix` where a larger struct holds this one).
  /// The manager enforced signs only; the bounds are assumed, wide of any cycle it could run
  /// at: a deadline of 10 us .. 1 s, a jump of 1e-4 .. 1.2 rad (the vehicle table's largest
  /// steering angle), hold and blend times up to 60 s and 10 s, up to 1e6 events (reserved).
  void check(RangeCheck& rc, const std::string& prefix = {}) const {
    const auto n = [&](const char* f) { return prefix + f; };
    rc(n("deadline").c_str(), deadline, 1e-5, 1.0, "s")(n("max_steer_jump").c_str(), max_steer_jump, 1e-4, 1.2, "rad")(
        n("healthy_time").c_str(), healthy_time, 0.0, 60.0, "s")(n("blend_time").c_str(), blend_time, 0.0, 10.0, "s")(
        n("takeover_blend").c_str(), takeover_blend, 0.0, 10.0, "s")(
        n("event_capacity").c_str(), static_cast<double>(event_capacity), 0.0, 1e6);
  }
  /// Throws InputError naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    if (!rc.ok()) throw InputError("ControlManagerSettings: " + rc.errors());
  }
};

/// What the primary delivered this cycle.
struct PrimaryReport {
  double delta = 0.0;       ///< command [rad]
  bool solved = true;       ///< the solver reported success
  bool infeasible = false;  ///< ... or, if not, that the problem was infeasible
  double solve_time = 0.0;  ///< measured by the caller [s]
};

struct ManagerOutput {
  double delta = 0.0;          ///< command to send [rad], always finite
  ControlMode mode = ControlMode::Primary;
  double primary_weight = 1.0;  ///< share of the primary in delta [-]
};

class ControlManager {
 public:
  explicit ControlManager(const ControlManagerSettings& s = {}) : s_(s) {
    s.validate();
    events_.reserve(s.event_capacity);
  }

  /// One cycle at time t [s]: the primary's report and the backup's command [rad].
  [[nodiscard]] ManagerOutput step(double t, const PrimaryReport& p, double delta_backup) {
    const bool backup_ok = std::isfinite(delta_backup);
    if (!backup_ok) ++backup_not_finite_;
    const double backup = backup_ok ? delta_backup : last_out_;

    // Fault detection, most specific reason first.
    bool fault = true;
    SwitchReason why = SwitchReason::Recovered;
    if (!std::isfinite(p.delta)) {
      why = SwitchReason::NotFinite;
    } else if (!p.solved) {
      why = p.infeasible ? SwitchReason::Infeasible : SwitchReason::SolverFailure;
    } else if (!(p.solve_time <= s_.deadline)) {
      why = SwitchReason::DeadlineMiss;
    } else if (have_primary_ && std::abs(p.delta - last_primary_) > s_.max_steer_jump) {
      why = SwitchReason::SteeringJump;
    } else {
      fault = false;
    }
    if (std::isfinite(p.delta) && p.solved) {
      last_primary_ = p.delta;
      have_primary_ = true;
    }
    if (fault) last_fault_t_ = t;

    ManagerOutput out;
    switch (mode_) {
      case ControlMode::Primary:
        if (fault) to_backup(t, why);
        break;
      case ControlMode::Backup:
        if (!fault && t - last_fault_t_ >= s_.healthy_time) record(t, SwitchReason::Recovered, ControlMode::Returning);
        break;
      case ControlMode::Returning:
        if (fault) to_backup(t, why);
        break;
    }
    switch (mode_) {
      case ControlMode::Primary:
        out.delta = p.delta;
        out.primary_weight = 1.0;
        break;
      case ControlMode::Backup: {
        const double w = s_.takeover_blend > 0 ? std::clamp((t - t_switch_) / s_.takeover_blend, 0.0, 1.0) : 1.0;
        out.delta = (1.0 - w) * hold_ + w * backup;
        out.primary_weight = 0.0;
        break;
      }
      case ControlMode::Returning: {
        const double w = s_.blend_time > 0 ? std::clamp((t - t_switch_) / s_.blend_time, 0.0, 1.0) : 1.0;
        out.delta = (1.0 - w) * backup + w * p.delta;
        out.primary_weight = w;
        if (w >= 1.0) mode_ = ControlMode::Primary;  // the blend completes the switch back
        break;
      }
    }
    if (!std::isfinite(out.delta)) out.delta = last_out_;  // cannot happen with finite inputs; belt and braces
    out.mode = mode_;
    last_out_ = out.delta;
    return out;
  }

  [[nodiscard]] ControlMode mode() const { return mode_; }
  /// All switches so far (to the backup and back).
  [[nodiscard]] long switches() const { return switches_; }
  [[nodiscard]] long count(SwitchReason r) const { return counts_[static_cast<std::size_t>(r)]; }
  /// Stored events, oldest first (at most event_capacity).
  [[nodiscard]] const std::vector<SwitchEvent>& events() const { return events_; }
  /// Cycles where the backup itself gave a non-finite command (the last output was held).
  [[nodiscard]] long backup_not_finite() const { return backup_not_finite_; }
  [[nodiscard]] const ControlManagerSettings& settings() const { return s_; }

 private:
  void to_backup(double t, SwitchReason why) {
    hold_ = last_out_;
    record(t, why, ControlMode::Backup);
  }
  void record(double t, SwitchReason why, ControlMode to) {
    ++switches_;
    ++counts_[static_cast<std::size_t>(why)];
    if (events_.size() < events_.capacity()) events_.push_back({t, why, mode_, to});
    mode_ = to;
    t_switch_ = t;
  }

  ControlManagerSettings s_;
  ControlMode mode_ = ControlMode::Primary;
  double last_out_ = 0.0, last_primary_ = 0.0, hold_ = 0.0;
  bool have_primary_ = false;
  double last_fault_t_ = -1e300, t_switch_ = 0.0;
  long switches_ = 0, backup_not_finite_ = 0;
  std::array<long, kNumSwitchReasons> counts_{};
  std::vector<SwitchEvent> events_;
};

}  // namespace ars::control
