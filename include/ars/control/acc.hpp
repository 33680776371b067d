#pragma once
/// @file acc.hpp
/// Adaptive cruise control of ARS2's Follow mode (paper, sec. ARS2 "Behavioral planning"):
///
///   v'_des = v_l + K_d (d - (d_0 + max(0, tau_des (v_e - v_l))))
///
/// with d the curvilinear (Frenet s) gap to the leader on the same line, v_l the leader's and
/// v_e the ego's speed, d_0 the target separation, tau_des the time gap and K_d the gap gain.
/// The preliminary v'_des is then limited to [0, v_line] (the line's own speed profile, and the
/// race-control cap) and its rate to the car's acceleration and braking limits, as the issue
/// asks; the paper gives the equation only.
///
/// At steady state (v_e = v_l, rate limits inactive) the gap settles to d_0: the max(0, .) term
/// adds a closing-speed margin only while the ego is faster than the leader.
/// acc_speed() is the pure equation; Acc adds the rate limiter's one state. No allocation.
#include <algorithm>
#include <cmath>

#include "ars/core/range_check.hpp"

namespace ars::control {

struct AccSettings {
  double k_d = 0.25;      ///< gap gain K_d [1/s], 0.01..5 (assumed: the paper gives no value)
  double d0 = 30.0;       ///< target separation d_0 [m], 1..500 (assumed)
  double tau_des = 0.6;   ///< time gap tau_des [s], 0..5 (assumed)
  double accel_max = 6.0; ///< rate limit of v_des upward [m/s^2], 0.1..30
  double decel_max = 12.0;///< rate limit of v_des downward [m/s^2], 0.1..30 (AV-24 brakes ~1.3 g)

  /// The range table (the ranges above), into rc; the DDS control node reads its keys' ranges here.
  void check(RangeCheck& rc) const {
    rc("k_d", k_d, 0.01, 5.0, "1/s")("d0", d0, 1.0, 500.0, "m")("tau_des", tau_des, 0.0, 5.0, "s")(
        "accel_max", accel_max, 0.1, 30.0, "m/s^2")("decel_max", decel_max, 0.1, 30.0, "m/s^2");
  }
  /// Throws std::invalid_argument naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    rc.throw_if_any("AccSettings");
  }
};

/// The paper's preliminary desired speed v'_des [m/s] (no limits applied).
/// `gap` [m] is the Frenet s distance from the ego to the leader, `v_lead` and `v_ego` [m/s].
template <class T>
[[nodiscard]] T acc_speed(const AccSettings& s, T gap, T v_lead, T v_ego) {
  using std::max;
  const T closing_margin = max(T(0), T(s.tau_des) * (v_ego - v_lead));
  return v_lead + T(s.k_d) * (gap - (T(s.d0) + closing_margin));
}

enum class AccStatus : unsigned char {
  Ok,
  NoLeader,     ///< no leader given: v_des follows the line (still rate limited)
  BadInput,     ///< a non-finite or negative input: v_des holds its last value
};

struct AccResult {
  double v_des = 0.0;        ///< limited desired speed [m/s]
  double v_prelim = 0.0;     ///< the paper's v'_des before limits [m/s] (NaN without a leader)
  bool rate_limited = false; ///< the acceleration or braking limit was active
  AccStatus status = AccStatus::Ok;
};

/// The ACC with its rate limiter. Call step() once per control cycle.
class Acc {
 public:
  explicit Acc(const AccSettings& s = {}) : s_((s.validate(), s)) {}

  /// Starts the rate limiter at `v` [m/s] (the ego's speed when the mode is entered).
  void reset(double v) { v_ = std::max(0.0, v); }

  /// One cycle of `dt` [s]: `v_line` [m/s] is the speed the line allows here (profile and cap);
  /// `has_leader` false when no car is ahead on the line.
  AccResult step(double gap, double v_lead, double v_ego, double v_line, bool has_leader, double dt) {
    return step(gap, v_lead, v_ego, v_line, has_leader, dt, s_.decel_max);
  }

  /// As above, with v_des falling no faster than `decel_limit` [m/s^2] either (and never faster
  /// than decel_max): the braking the tyres have left where the car is. In a corner they carry
  /// the cornering, and the rate limit alone would brake through the friction ellipse (a car
  /// ahead slowing for the same corner brings the ACC's target down at the tyres' full braking).
  /// A negative or non-finite limit is bad input.
  AccResult step(double gap, double v_lead, double v_ego, double v_line, bool has_leader, double dt,
                 double decel_limit) {
    AccResult r;
    if (!(decel_limit >= 0.0) || !std::isfinite(decel_limit)) {
      r.v_des = v_;
      r.status = AccStatus::BadInput;
      return r;
    }
    if (!std::isfinite(v_ego) || !std::isfinite(v_line) || !(dt > 0.0) || v_line < 0.0 ||
        (has_leader && (!std::isfinite(gap) || !std::isfinite(v_lead)))) {
      r.v_des = v_;
      r.status = AccStatus::BadInput;
      return r;
    }
    double target = v_line;
    if (has_leader) {
      r.v_prelim = acc_speed(s_, gap, v_lead, v_ego);
      target = std::clamp(r.v_prelim, 0.0, v_line);
    } else {
      r.v_prelim = std::nan("");
      r.status = AccStatus::NoLeader;
    }
    const double up = v_ + s_.accel_max * dt, down = v_ - std::min(s_.decel_max, decel_limit) * dt;
    r.rate_limited = target > up || target < down;
    v_ = std::clamp(target, std::max(0.0, down), up);
    r.v_des = v_;
    return r;
  }

  [[nodiscard]] double v_des() const { return v_; }
  [[nodiscard]] const AccSettings& settings() const { return s_; }

 private:
  AccSettings s_;
  double v_ = 0.0;
};

/// The safety envelope under any speed law that follows a car (the responsibility-sensitive
/// safety distance of Shalev-Shwartz, Shammah and Shashua 2017, "On a Formal Model of Safe and
/// Scalable Self-driving Cars", Definition 1, with no acceleration during the response time):
/// the ego, after `reaction`, brakes at `decel`; the car ahead may brake at up to `lead_decel`
/// from now. Both to a stop, the ego keeps `min_gap` of the bumper gap it has now.
struct SafeGapSettings {
  double decel = 8.0;       ///< [m/s^2] the braking the ego counts on, 0.5..20
  double lead_decel = 8.0;  ///< [m/s^2] the hardest braking assumed of the car ahead, decel..20
  double reaction = 0.1;    ///< [s] from the cap to the brakes (actuation and a control cycle), 0..2
  double min_gap = 2.0;     ///< [m] bumper to bumper left when both have stopped, 0..50

  void check(RangeCheck& rc) const {
    rc("decel", decel, 0.5, 20.0, "m/s^2")("lead_decel", lead_decel, decel, 20.0, "m/s^2")(
        "reaction", reaction, 0.0, 2.0, "s")("min_gap", min_gap, 0.0, 50.0, "m");
  }
  void validate() const {
    RangeCheck rc;
    check(rc);
    rc.throw_if_any("SafeGapSettings");
  }
};

/// The highest speed [m/s] at which the ego may be `gap` [m] (bumper to bumper, along the line)
/// behind a car at `v_lead` [m/s] and still stop `min_gap` short of it whatever that car does
/// within lead_decel: the positive root v of
///   v reaction + v^2 / (2 decel) = gap - min_gap + v_lead^2 / (2 lead_decel),
/// 0 where the right side is negative. With lead_decel >= decel the gap shrinks monotonically
/// while the ego is the faster, so the end state is the closest one (tests/test_acc.cpp checks
/// it against point masses). Non-finite input gives NaN: the caller's boundary rejects it.
template <class T>
[[nodiscard]] T safe_following_speed(const SafeGapSettings& s, T gap, T v_lead) {
  using std::sqrt;
  const T a = T(s.decel), rho = T(s.reaction);
  const T room = gap - T(s.min_gap) + v_lead * v_lead / (T(2) * T(s.lead_decel));
  if (!(room > T(0))) return room == room ? T(0) : room;
  // v = a (-rho + sqrt(rho^2 + 2 room / a))
  return a * (sqrt(rho * rho + T(2) * room / a) - rho);
}

}  // namespace ars::control
