#pragma once
/// @file longitudinal.hpp
/// Longitudinal speed control of ARS1 (paper, sec. ARS1): a throttle PID and a brake PID chosen by
/// the speed error e_v = v_target - v, throttle when e_v > 0, brake when e_v < -kappa_db v_target,
/// coasting in the deadband between. Model feed-forward covers drag and the target acceleration;
/// conditional integration keeps the integrators from winding up while saturated.
/// Deviation: where the profile itself decelerates harder than drag and rolling resistance do
/// (the feed-forward force is negative), the brake PID runs on both signs of e_v, with no
/// deadband and no throttle. At the limit, the deadband's coasting before the brake bites costs
/// ~0.2 s per braking zone, and a throttle blip below the profile speed only adds to the
/// pressure the next tick needs. With brake_above_cap, the same under a speed cap that the car
/// is above while the profile decelerates (no feed-forward then: the cap's own rate is not known
/// here).
/// Target speed: v_target = min(v_max, v_raceline). The paper (sec. ARS1) prints
/// max(v_max, v_raceline), which never asks for less than the race-control cap v_max (no braking
/// for corners slower than it) and exceeds the cap wherever the raceline is faster; for a cap
/// only min makes sense, so we read max as a typo.
#include <algorithm>
#include <cmath>

#include "ars/core/range_check.hpp"
#include "ars/model/params.hpp"

namespace ars::control {

struct PidGains {
  double kp = 0.0, ki = 0.0, kd = 0.0;
  double i_limit = 1.0;  ///< |integral contribution| cap, in output units
};

struct LongitudinalSettings {
  PidGains throttle{0.12, 0.05, 0.0, 0.3};     ///< output: pedal [0, 1] per (m/s)
  PidGains brake{6.0e5, 1.0e5, 0.0, 2.0e6};    ///< output: pressure [Pa] per (m/s)
  double deadband = 0.02;                      ///< kappa_db [-]
  double v_max = 1e9;                          ///< race-control speed cap [m/s]
  bool feed_forward = true;
  /// Brake PID on both signs of e_v wherever the profile decelerates (see the file comment);
  /// false is the paper's selection by e_v alone.
  bool brake_on_profile = true;
  /// With brake_on_profile: the same under a speed cap the car is above while the profile
  /// decelerates (see step()). Off by default: it removed the head-to-head sweep's two spins
  /// behind an ACC cap and changed its 200-run total no more than seed-to-seed noise.
  bool brake_above_cap = false;
  /// A cap hands over to the profile's braking this long before the profile falls below it
  /// [s] (0 .. 1; 0: at the crossing, as before). Under a cap the law holds the cap's speed
  /// with no feed-forward of the profile, and the brakes take the actuation delay and their
  /// build-up to bite once the profile's braking curve crosses it: the car joins that curve
  /// above it, and at the tyres' braking limit cannot get back down to it before the turn-in
  /// (head-to-head sweep seed 61: under an ACC cap at 157 km/h, the curve crossed at 10.5
  /// m/s^2, full pressure 0.06 s later, the car 1.4 km/h above the curve into the turn-in and
  /// spinning there, where the car approaching free runs 2 km/h below it). With a lead, the
  /// profile's branch, its feed-forward and brake PID take over once v_raceline + a_raceline
  /// lead < v_max, so the car reaches the curve already braking at its rate.
  double cap_handover = 0.0;

  /// The range table, into rc (names prefixed by `prefix` where a larger struct holds this one).
  /// Nothing was checked before; the bounds are assumed, wide of every tuning in use: gains
  /// >= 0 up to 100 pedal per (m/s) (per m, per m/s^2) for the throttle and 1e8 Pa per (m/s)
  /// for the brake, the integral caps up to the whole pedal and 5e7 Pa (the vehicle table's
  /// largest line pressure), a deadband of 0 .. 1 of the target, and a cap of 0 .. inf m/s
  /// (1e9, the default, and inf both mean none).
  void check(RangeCheck& rc, const std::string& prefix = {}) const {
    const auto n = [&](const char* f) { return prefix + f; };
    rc(n("throttle.kp").c_str(), throttle.kp, 0.0, 100.0, "1/(m/s)")(n("throttle.ki").c_str(), throttle.ki, 0.0, 100.0, "1/m")(
        n("throttle.kd").c_str(), throttle.kd, 0.0, 100.0, "s/m")(n("throttle.i_limit").c_str(), throttle.i_limit, 0.0, 1.0)(
        n("brake.kp").c_str(), brake.kp, 0.0, 1e8, "Pa/(m/s)")(n("brake.ki").c_str(), brake.ki, 0.0, 1e8, "Pa/m")(
        n("brake.kd").c_str(), brake.kd, 0.0, 1e8, "Pa s/m")(n("brake.i_limit").c_str(), brake.i_limit, 0.0, 5e7, "Pa")(
        n("deadband").c_str(), deadband, 0.0, 1.0)(n("v_max").c_str(), v_max, 0.0, INFINITY, "m/s")(
        n("cap_handover").c_str(), cap_handover, 0.0, 1.0, "s");
  }
  /// Throws std::invalid_argument naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    rc.throw_if_any("LongitudinalSettings");
  }
};

struct LongitudinalCommand {
  double throttle = 0.0;  ///< [0, 1]
  double brake = 0.0;     ///< [Pa]
  enum class Mode { Throttle, Coast, Brake } mode = Mode::Coast;
};

class LongitudinalController {
 public:
  LongitudinalController(const model::VehicleParams& p, const LongitudinalSettings& s = {}) : p_(p), s_(s) {
    s_.validate();
  }

  void set_speed_cap(double v_max) { s_.v_max = v_max; }
  void reset() { i_thr_ = i_brk_ = 0.0; }

  /// v_raceline, a_raceline: the profile's speed [m/s] and acceleration [m/s^2] here; v: speed;
  /// rpm and overall_ratio: engine speed [rpm] and gear*final drive for the throttle feed-forward.
  [[nodiscard]] LongitudinalCommand step(double v_raceline, double a_raceline, double v, double rpm,
                                         double overall_ratio, double dt) {
    // min, not the paper's printed max(v_max, v_raceline): an evident typo (see the file comment).
    const double v_target = std::min(v_raceline, s_.v_max);
    const double e = v_target - v;
    // cap_handover: a profile braking down through the cap within the lead counts as binding.
    const bool capped = v_raceline > s_.v_max && !(a_raceline < 0.0 && v_raceline + a_raceline * s_.cap_handover < s_.v_max);
    const double a_ff = capped ? 0.0 : a_raceline;
    // Force the tyres must deliver for acceleration a against drag and rolling resistance [N].
    const auto force = [&](double a) {
      return p_.mass * a + 0.5 * p_.rho_air * p_.cd_a * v * v +
             p_.c_rr * (p_.mass * kGravity + 0.5 * p_.rho_air * (p_.cl_a_front + p_.cl_a_rear) * v * v);
    };
    const double F_ff = force(a_ff);
    LongitudinalCommand c;
    // brake_above_cap: under a cap with the car above it, where the profile decelerates, the brake PID too,
    // without the deadband. The cap will hand over to the profile's braking shortly, and
    // coasting in the deadband until then starts that braking late, above the profile, so that
    // it runs on harder into the corner (the head-to-head sweep's spins, behind an ACC cap a few
    // tenths of a m/s under the car).
    const bool profile_brakes = s_.brake_on_profile && s_.feed_forward &&
                                (capped ? s_.brake_above_cap && v > s_.v_max && force(a_raceline) < 0.0 : F_ff < 0.0);
    if (e > 0.0 && !profile_brakes) {
      c.mode = LongitudinalCommand::Mode::Throttle;
      i_brk_ = 0.0;
      double ff = 0.0;
      if (s_.feed_forward && overall_ratio > 0.0 && F_ff > 0.0) {
        const double T_max = p_.powertrain.torque_map(rpm);
        ff = F_ff * p_.wheel_radius / (overall_ratio * p_.powertrain.efficiency * std::max(T_max, 1.0));
      }
      const double pre = ff + s_.throttle.kp * e + i_thr_;
      // Conditional integration: only while the output is not pushing further into saturation.
      if (!((pre >= 1.0 && e > 0) || (pre <= 0.0 && e < 0))) {
        i_thr_ = std::clamp(i_thr_ + s_.throttle.ki * e * dt, -s_.throttle.i_limit, s_.throttle.i_limit);
      }
      c.throttle = std::clamp(ff + s_.throttle.kp * e + i_thr_, 0.0, 1.0);
    } else if (profile_brakes || e < -s_.deadband * v_target) {
      c.mode = LongitudinalCommand::Mode::Brake;
      i_thr_ = 0.0;
      double ff = 0.0;
      if (s_.feed_forward && F_ff < 0.0) ff = -F_ff * p_.wheel_radius / p_.brakes.torque_per_pa;
      const double pre = ff - s_.brake.kp * e + i_brk_;
      if (!((pre >= p_.brakes.pressure_max && e < 0) || (pre <= 0.0 && e > 0))) {
        i_brk_ = std::clamp(i_brk_ - s_.brake.ki * e * dt, 0.0, s_.brake.i_limit);
      }
      c.brake = std::clamp(ff - s_.brake.kp * e + i_brk_, 0.0, p_.brakes.pressure_max);
    } else {
      c.mode = LongitudinalCommand::Mode::Coast;
    }
    return c;
  }

 private:
  model::VehicleParams p_;
  LongitudinalSettings s_;
  double i_thr_ = 0.0;
  double i_brk_ = 0.0;
};

struct GearSettings {
  double upshift_rpm = 7000.0;    ///< [rpm]
  double downshift_rpm = 4200.0;  ///< shift down when the lower gear would sit below upshift - margin [rpm]
  double min_shift_interval = 0.4;  ///< [s]
  /// Downshift protections, from the paper's LVRC spin (sec. Experiments: a downshift while the
  /// car was cornering at high slip angles raised the rear slip ratio and started the spin): no
  /// downshift while any of these is exceeded.
  double max_slip_angle = 0.06;   ///< |alpha_f| or |alpha_r| [rad]
  double max_lat_acc = 12.0;      ///< |a_y| [m/s^2]
  double max_rear_slip = 0.05;    ///< |rear slip ratio| [-]

  /// The range table, into rc (names prefixed by `prefix` where a larger struct holds this one).
  /// Nothing was checked before; the bounds are assumed: shift points within the vehicle
  /// table's engine speeds (0 .. 3e4 rpm), the downshift point below the upshift one (else a
  /// shift down would call for the next shift up), an interval up to 10 s, and guards up to a
  /// slip angle of 1.5 rad, 100 m/s^2 and a slip ratio of 1.
  void check(RangeCheck& rc, const std::string& prefix = {}) const {
    const auto n = [&](const char* f) { return prefix + f; };
    rc(n("upshift_rpm").c_str(), upshift_rpm, 500.0, 3e4, "rpm")(n("downshift_rpm").c_str(), downshift_rpm, 0.0, 3e4, "rpm")(
        n("min_shift_interval").c_str(), min_shift_interval, 0.0, 10.0, "s")(
        n("max_slip_angle").c_str(), max_slip_angle, 0.0, 1.5, "rad")(
        n("max_lat_acc").c_str(), max_lat_acc, 0.0, 100.0, "m/s^2")(
        n("max_rear_slip").c_str(), max_rear_slip, 0.0, 1.0);
    if (!(downshift_rpm < upshift_rpm))
      rc.fail(n("downshift_rpm") + " = " + std::to_string(downshift_rpm) + " must be below " + n("upshift_rpm") + " = " +
              std::to_string(upshift_rpm));
  }
  /// Throws std::invalid_argument naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    rc.throw_if_any("GearSettings");
  }
};

/// What the downshift protections look at (the simulator's outputs or the estimator's).
struct GearGuardInput {
  double alpha_f = 0.0;     ///< [rad]
  double alpha_r = 0.0;     ///< [rad]
  double ay = 0.0;          ///< [m/s^2]
  double rear_slip = 0.0;   ///< slip ratio of the driven axle [-]
};

/// Sequential gear selection on engine RPM with hysteresis (paper, ARS1: "gear shifting is
/// regulated based on engine RPM").
class GearSelector {
 public:
  explicit GearSelector(const model::VehicleParams& p, const GearSettings& s = {}) : p_(p), s_(s) { s_.validate(); }

  /// omega_rear: rear wheel speed [rad/s]. Returns the gear to use from now on.
  [[nodiscard]] int step(int gear, double omega_rear, double dt) {
    since_shift_ += dt;
    if (gear < 1) gear = 1;
    if (since_shift_ < s_.min_shift_interval) return gear;
    const double rpm = rpm_in(gear, omega_rear);
    if (rpm > s_.upshift_rpm && gear < model::Powertrain::kNumGears) {
      since_shift_ = 0.0;
      return gear + 1;
    }
    if (gear > 1 && rpm < s_.downshift_rpm && rpm_in(gear - 1, omega_rear) < s_.upshift_rpm - 500.0) {
      since_shift_ = 0.0;
      return gear - 1;
    }
    return gear;
  }

  /// As above, but a downshift waits while the car is at high slip angle, lateral acceleration
  /// or rear slip (each counted in blocked_downshifts()). Upshifts are never blocked: they lower
  /// the drive torque.
  [[nodiscard]] int step(int gear, double omega_rear, double dt, const GearGuardInput& g) {
    const bool risky = !(std::abs(g.alpha_f) <= s_.max_slip_angle && std::abs(g.alpha_r) <= s_.max_slip_angle &&
                         std::abs(g.ay) <= s_.max_lat_acc && std::abs(g.rear_slip) <= s_.max_rear_slip);
    const double since = since_shift_;
    const int next = step(gear, omega_rear, dt);
    if (next < std::max(gear, 1) && risky) {
      since_shift_ = since + dt;  // the shift did not happen
      ++blocked_;
      return std::max(gear, 1);
    }
    return next;
  }
  [[nodiscard]] long blocked_downshifts() const { return blocked_; }

  /// The highest gear keeping the engine below the upshift point at this wheel speed.
  [[nodiscard]] int best_gear(double omega_rear) const {
    for (int g = 1; g < model::Powertrain::kNumGears; ++g)
      if (rpm_in(g, omega_rear) < s_.upshift_rpm && rpm_in(g + 1, omega_rear) < s_.downshift_rpm) return g;
    return model::Powertrain::kNumGears;
  }

 private:
  double rpm_in(int gear, double omega_rear) const {
    return omega_rear * p_.powertrain.gear_ratios[gear - 1] * p_.powertrain.final_drive * 60.0 / (2.0 * kPi);
  }
  model::VehicleParams p_;
  GearSettings s_;
  double since_shift_ = 1e9;
  long blocked_ = 0;
};

}  // namespace ars::control
