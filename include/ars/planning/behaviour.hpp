#pragma once
/// @file behaviour.hpp
/// ARS2's behavioural planner (paper, sec. ARS2 "Behavioral planning"): from the tracked
/// opponents, the ego's state and race control it picks the mode,
///   - Follow: ACC behind the car ahead on the ego's line (free running when there is none);
///   - Attack: overtake on the passing line (the parallel line, or the Frenet planner's path);
///   - Defend: hold the assigned line while a car is close behind;
///   - Stop: race control's red flag, brake to a stop in lane;
/// and the line and speed cap that go with it. The paper names Follow and Attack and says the
/// choice rests on race control and the rules; Defend, Stop and the transition rules below are
/// this library's, written for the IAC's rules (passes only with permission, red flag = stop).
///
/// Transitions are decided on thresholds with hysteresis and a minimum dwell in each mode (a
/// red flag is the exception: Stop is entered at once). Every transition is logged with its
/// reason in a fixed-size ring; no allocation after construction.
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <span>
#include <string>

#include "ars/core/range_check.hpp"

namespace ars::planning {

enum class TrackFlag : std::uint8_t { Green, Yellow, Red };

/// Race control's input: on the car the CAN message base_to_car_summary (track_flag, veh_flag,
/// round_target_speed); in the simulator a struct the scenario scripts over time.
struct RaceControl {
  TrackFlag flag = TrackFlag::Green;
  bool attack_allowed = false;   ///< permission to overtake (the IAC's attacker/defender flags)
  double speed_cap = std::numeric_limits<double>::infinity();  ///< [m/s], the yellow cap or target speed
};

enum class BehaviourMode : std::uint8_t { Follow, Attack, Defend, Stop };
[[nodiscard]] inline const char* to_string(BehaviourMode m) {
  switch (m) {
    case BehaviourMode::Follow: return "follow";
    case BehaviourMode::Attack: return "attack";
    case BehaviourMode::Defend: return "defend";
    case BehaviourMode::Stop: return "stop";
  }
  return "?";
}

/// A tracked opponent in the track's Frenet frame, relative to the ego.
struct OpponentFrenet {
  int id = -1;
  double ds = 0.0;  ///< along-track distance, opponent minus ego, wrapped to (-L/2, L/2] [m]
  double d = 0.0;   ///< its lateral offset from the centreline [m], left positive
  double v = 0.0;   ///< its speed along the track [m/s]
};

struct BehaviourSettings {
  double follow_range = 200.0;       ///< a car this close ahead on our line is the leader [m], 10..1000
  double line_halfwidth = 2.0;       ///< |d_car - d_line| under this: the car is on that line [m], 0.5..5
  double attack_gap = 80.0;          ///< attack when the leader is this close [m], 5..500
  double attack_exit_gap = 110.0;    ///< ... and give up when it is this far again (hysteresis) [m]
  double attack_speed_margin = 2.0;  ///< the line must be this much faster than the leader [m/s], 0..30
  double pass_clear_behind = 15.0;   ///< the passing line must be free from this far behind [m], 0..200
  double pass_clear_ahead = 40.0;    ///< ... to this far ahead [m], 0..500
  double pass_done_gap = 15.0;       ///< the pass is done when the car is this far behind [m], 0..200
  /// The lane change back after a pass, which must also be over before the next place two cars
  /// do not fit side by side (step's room_ahead) [s], 0..30.
  double pass_merge_time = 1.5;
  double defend_range = 40.0;        ///< a car this close behind: defend [m], 0..500
  double min_dwell = 1.0;            ///< least time in a mode before the next change [s], 0..30
  /// Without attack permission the leader is the nearest car ahead on any lane, not only on
  /// ours: the IAC passes only with permission, whichever lane the other car holds.
  bool no_pass_without_permission = true;

  void validate() const {
    RangeCheck()("follow_range", follow_range, 10, 1000, "[m]")("line_halfwidth", line_halfwidth, 0.5, 5, "[m]")(
        "attack_gap", attack_gap, 5, 500, "[m]")("attack_exit_gap", attack_exit_gap, attack_gap, 1000, "[m]")(
        "attack_speed_margin", attack_speed_margin, 0, 30, "[m/s]")("pass_clear_behind", pass_clear_behind, 0, 200, "[m]")(
        "pass_clear_ahead", pass_clear_ahead, 0, 500, "[m]")("pass_done_gap", pass_done_gap, 0, 200, "[m]")("pass_merge_time", pass_merge_time, 0, 30, "[s]")(
        "defend_range", defend_range, 0, 500, "[m]")("min_dwell", min_dwell, 0, 30, "[s]")
        .throw_if_any("BehaviourSettings");
  }
};

/// The road ahead, as far as passing goes (PassZones in planning/pass_zones.hpp).
struct PassRoom {
  /// [m] how far the ego may drive before the next stretch where two cars do not fit side by
  /// side (0 inside one): an attack starts only if its pass and the merge back end within it,
  /// and one that no longer would is given up.
  double room_ahead = std::numeric_limits<double>::infinity();
  /// Whether a lane change may begin here (the racing line leaves the tyres side grip): the
  /// attack's move out and the moves back wait for it.
  bool lane_change_ok = true;
  /// Whether a move back onto the racing line may begin where lane_change_ok is false (with
  /// pass zones it waits; with the lane-change rule alone a car still on the passing line goes
  /// back where it can: that line may be the inside of a turn the steering does not reach).
  bool move_back_anywhere = false;
};

/// What the planner decided this cycle.
struct BehaviourDecision {
  BehaviourMode mode = BehaviourMode::Follow;
  bool passing_line = false;     ///< drive the passing line (else the racing line)
  bool has_leader = false;       ///< a car ahead on the line being driven
  int leader_id = -1;
  double gap = 0.0;              ///< to the leader [m]
  double v_lead = 0.0;           ///< [m/s]
  double speed_cap = std::numeric_limits<double>::infinity();  ///< race control's cap [m/s]; 0 in Stop
};

struct BehaviourTransition {
  double t = 0.0;
  BehaviourMode from = BehaviourMode::Follow, to = BehaviourMode::Follow;
  const char* reason = "";
};

class BehaviourPlanner {
 public:
  static constexpr std::size_t kLogSize = 256;

  explicit BehaviourPlanner(const BehaviourSettings& s = {}) : s_((s.validate(), s)) {}

  /// One cycle at time t [s]. `d_line` and `d_pass` [m]: the lateral offsets of the racing and
  /// passing lines at the ego; `v_line` [m/s] the racing line's speed here; `road`: where passes
  /// and lane changes fit (the default: anywhere).
  BehaviourDecision step(double t, double d_line, double d_pass, double v_line, std::span<const OpponentFrenet> cars,
                         const RaceControl& rc, const PassRoom& road = {}) {
    const double room_ahead = road.room_ahead;
    const bool may_move_back = road.lane_change_ok || road.move_back_anywhere;
    BehaviourDecision out;
    out.speed_cap = rc.speed_cap;
    const bool dwell_over = t - t_mode_ >= s_.min_dwell;
    const double d_own = passing_ ? d_pass : d_line;
    const Nearest ahead_own = nearest_ahead(cars, d_own, !rc.attack_allowed);
    const Nearest ahead_racing = nearest_ahead(cars, d_line);

    // Red flag first, at once, from any mode; Stop is left on green only.
    if (rc.flag == TrackFlag::Red) {
      go(BehaviourMode::Stop, t, "red flag");
    } else if (mode_ == BehaviourMode::Stop) {
      if (rc.flag == TrackFlag::Green && dwell_over) go(BehaviourMode::Follow, t, "green flag after stop");
    } else if (mode_ == BehaviourMode::Attack) {
      const OpponentFrenet* tgt = find_target(cars);
      const bool passed = tgt && tgt->ds < -s_.pass_done_gap;
      if (!rc.attack_allowed || rc.flag != TrackFlag::Green) {
        go(BehaviourMode::Follow, t, rc.flag != TrackFlag::Green ? "yellow flag: attack aborted" : "attack permission withdrawn");
      } else if (tgt && !passed && dwell_over && passing_line_blocked(cars, d_pass, v_line)) {
        go(BehaviourMode::Follow, t, "passing line blocked ahead: attack aborted");
      } else if (tgt && !passed && dwell_over && !pass_fits(room_ahead, tgt->ds, tgt->v, v_line)) {
        // Still behind or alongside: the ACC takes the target as the leader (below) and drops
        // the ego behind it before the corner, instead of both arriving there side by side.
        yielding_ = true;
        go(BehaviourMode::Follow, t, "the pass would not end before the next corner: attack aborted");
      } else if (passed) {
        if (dwell_over && may_move_back && line_clear(cars, d_line) && no_sandwich(cars, d_line)) {
          passing_ = false;
          go(BehaviourMode::Follow, t, "pass complete, back on the racing line");
        }
      } else if (dwell_over && (!tgt || tgt->ds > s_.attack_exit_gap)) {
        go(BehaviourMode::Follow, t, "attack target out of reach");
      }
    } else if (dwell_over) {
      const bool can_attack = rc.attack_allowed && rc.flag == TrackFlag::Green && road.lane_change_ok && ahead_racing.found &&
                              ahead_racing.gap < s_.attack_gap && v_line - ahead_racing.v > s_.attack_speed_margin &&
                              line_clear(cars, d_pass) && pass_completes(cars, d_pass, ahead_racing.gap, ahead_racing.v, v_line) &&
                              pass_fits(room_ahead, ahead_racing.gap, ahead_racing.v, v_line);
      if (can_attack) {
        target_ = ahead_racing.id;
        passing_ = true;
        yielding_ = false;
        go(BehaviourMode::Attack, t, "leader within attack gap, passing line clear, attack allowed");
      } else if (passing_ && may_move_back && (yielding_ ? slot_free(cars, d_line) : line_clear(cars, d_line)) &&
                 no_sandwich(cars, d_line)) {
        // An aborted attack returns to the racing line once it is free; one given up before a
        // corner as soon as no car is beside or just behind on it: behind the car it gave up
        // on, the ACC keeps the gap.
        passing_ = false;
        yielding_ = false;
      } else if (mode_ == BehaviourMode::Follow && !ahead_own.found && car_behind(cars, d_own)) {
        go(BehaviourMode::Defend, t, "car close behind");
      } else if (mode_ == BehaviourMode::Defend && (ahead_own.found || !car_behind(cars, d_own))) {
        go(BehaviourMode::Follow, t, ahead_own.found ? "leader ahead" : "no car close behind");
      }
    }
    if (mode_ == BehaviourMode::Stop) out.speed_cap = 0.0;
    if (rc.flag == TrackFlag::Yellow) out.speed_cap = std::min(out.speed_cap, rc.speed_cap);
    out.mode = mode_;
    out.passing_line = passing_;
    // On the passing line after an attack given up before a corner, any car ahead leads, the
    // one on the racing line too: the ego falls in behind it rather than racing it there.
    const bool given_up = passing_ && yielding_ && mode_ != BehaviourMode::Attack;
    const Nearest lead = nearest_ahead(cars, passing_ ? d_pass : d_line, !rc.attack_allowed || given_up, given_up);
    out.has_leader = lead.found;
    out.leader_id = lead.id;
    out.gap = lead.gap;
    out.v_lead = lead.v;
    return out;
  }

  [[nodiscard]] BehaviourMode mode() const { return mode_; }
  [[nodiscard]] std::size_t transitions() const { return n_log_; }
  /// Transition k (0 = oldest kept); the ring keeps the last kLogSize.
  [[nodiscard]] const BehaviourTransition& transition(std::size_t k) const {
    const std::size_t first = n_log_ > kLogSize ? n_log_ - kLogSize : 0;
    return log_[(first + k) % kLogSize];
  }
  [[nodiscard]] std::size_t logged() const { return n_log_ < kLogSize ? n_log_ : kLogSize; }

 private:
  struct Nearest {
    bool found = false;
    int id = -1;
    double gap = 0.0, v = 0.0;
  };
  /// The nearest car ahead on the line at d, or on any lane when `any_lane` and either the
  /// settings forbid passing without permission or `force` holds.
  Nearest nearest_ahead(std::span<const OpponentFrenet> cars, double d, bool any_lane = false, bool force = false) const {
    const bool all = any_lane && (s_.no_pass_without_permission || force);
    Nearest n;
    for (const auto& c : cars)
      if (c.ds > 0.0 && c.ds <= s_.follow_range && (all || std::abs(c.d - d) < s_.line_halfwidth) && (!n.found || c.ds < n.gap))
        n = {true, c.id, c.ds, c.v};
    return n;
  }
  /// Whether a pass of the car `gap` ahead at speed v_lead, at the line's speed, ends before we
  /// catch a car on the passing line: the pass takes T = (gap + pass_done_gap) / (v_line -
  /// v_lead); each car ahead on the passing line must still be pass_done_gap ahead after it.
  bool pass_completes(std::span<const OpponentFrenet> cars, double d_pass, double gap, double v_lead, double v_line) const {
    const double closing = v_line - v_lead;
    if (!(closing > 0.0)) return false;
    const double T = (std::max(gap, 0.0) + s_.pass_done_gap) / closing;
    for (const auto& c : cars)
      if (c.ds > 0.0 && c.ds <= s_.follow_range && std::abs(c.d - d_pass) < s_.line_halfwidth &&
          c.ds - std::max(0.0, v_line - c.v) * T < s_.pass_done_gap)
        return false;
    return true;
  }
  /// Whether the pass of the car `gap` ahead at v_lead, at the line's speed v_line, and the merge
  /// back end within `room` [m] of the ego's travel: T = (gap + pass_done_gap) / (v_line - v_lead)
  /// as pass_completes, then pass_merge_time, all at v_line (an upper bound on the ego's speed).
  bool pass_fits(double room, double gap, double v_lead, double v_line) const {
    if (!(room < std::numeric_limits<double>::infinity())) return true;
    const double closing = v_line - v_lead;
    if (!(closing > 0.0)) return false;
    const double T = (std::max(gap, -s_.pass_done_gap) + s_.pass_done_gap) / closing + s_.pass_merge_time;
    return v_line * T <= room;
  }
  /// Merging onto the line at d is safe from behind: no car behind on it within defend_range is
  /// faster than the car ahead on it (within follow_range) that we would then follow. Else the
  /// car behind closes on us once we slow to the one ahead.
  bool no_sandwich(std::span<const OpponentFrenet> cars, double d) const {
    const Nearest ahead = nearest_ahead(cars, d);
    if (!ahead.found) return true;
    for (const auto& c : cars)
      if (c.ds < 0.0 && c.ds > -s_.defend_range && std::abs(c.d - d) < s_.line_halfwidth && c.v > ahead.v) return false;
    return true;
  }
  /// A car on the passing line within pass_clear_ahead that the line's speed would run into.
  bool passing_line_blocked(std::span<const OpponentFrenet> cars, double d_pass, double v_line) const {
    for (const auto& c : cars)
      if (c.id != target_ && c.ds > 0.0 && c.ds < s_.pass_clear_ahead && std::abs(c.d - d_pass) < s_.line_halfwidth &&
          c.v < v_line - s_.attack_speed_margin)
        return true;
    return false;
  }
  /// No car on the line at d from pass_clear_behind behind to pass_done_gap ahead.
  bool slot_free(std::span<const OpponentFrenet> cars, double d) const {
    for (const auto& c : cars)
      if (std::abs(c.d - d) < s_.line_halfwidth && c.ds > -s_.pass_clear_behind && c.ds < s_.pass_done_gap) return false;
    return true;
  }
  bool line_clear(std::span<const OpponentFrenet> cars, double d) const {
    for (const auto& c : cars)
      if (std::abs(c.d - d) < s_.line_halfwidth && c.ds > -s_.pass_clear_behind && c.ds < s_.pass_clear_ahead) return false;
    return true;
  }
  bool car_behind(std::span<const OpponentFrenet> cars, double d) const {
    for (const auto& c : cars)
      if (c.ds < 0.0 && c.ds > -s_.defend_range && std::abs(c.d - d) < s_.line_halfwidth) return true;
    return false;
  }
  /// The attack's target among this cycle's cars; null when it is not seen.
  const OpponentFrenet* find_target(std::span<const OpponentFrenet> cars) const {
    for (const auto& c : cars)
      if (c.id == target_) return &c;
    return nullptr;
  }
  void go(BehaviourMode m, double t, const char* why) {
    if (m == mode_) return;
    log_[n_log_ % kLogSize] = {t, mode_, m, why};
    ++n_log_;
    mode_ = m;
    t_mode_ = t;
  }

  BehaviourSettings s_;
  BehaviourMode mode_ = BehaviourMode::Follow;
  bool passing_ = false;
  bool yielding_ = false;  ///< on the passing line after giving up a pass before a corner
  int target_ = -1;
  double t_mode_ = -std::numeric_limits<double>::infinity();
  std::array<BehaviourTransition, kLogSize> log_{};
  std::size_t n_log_ = 0;
};

}  // namespace ars::planning
