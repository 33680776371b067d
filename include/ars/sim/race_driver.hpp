#pragma once
/// @file race_driver.hpp
/// The race driver used by the demo and the scenarios: lateral control by Pure Pursuit (ARS1) or
/// by the LMPC with Pure Pursuit as backup under the control manager (ARS2 plus the failover),
/// the throttle/brake PID pair on a speed profile, and RPM-based gear selection (with the
/// downshift protections by default), wired to the simulator's observation.
///
/// The path it follows is whatever it is given: the raceline (planning/race_line.hpp) in the
/// demo and the race scenarios, a parallel line, or the centreline. Every cycle the driver cuts
/// the ARS1 online segment out of that path (control/path_segment.hpp): the foot point, the
/// cross-track and heading errors the LMPC regulates, and the pure-pursuit arc lengths all come
/// from it, never from the simulator's centreline Frenet pose. segment() exposes it.
///
/// Braking: with abs = true (the default) the brake pressure goes through the ABS of
/// ars/control/abs.hpp, which holds the wheels at the slip peak when a profile planned at the
/// tyre limit asks for more than they give; abs = false brakes through the simpler slip guard
/// (brake_slip). The throttle is always limited by traction control (tc_peak_share).
#include <chrono>
#include <algorithm>
#include <memory>
#include <utility>
#include <vector>

#include "ars/control/abs.hpp"
#include "ars/control/control_manager.hpp"
#include "ars/control/lmpc.hpp"
#include "ars/control/longitudinal.hpp"
#include "ars/control/mppi_kinematic_tracker.hpp"
#include "ars/control/mppi_tracker.hpp"
#include "ars/control/path_segment.hpp"
#include "ars/control/pure_pursuit.hpp"
#include "ars/core/range_check.hpp"
#include "ars/estimation/grip.hpp"
#include "ars/planning/speed_profile.hpp"
#include "ars/sim/simulator.hpp"

namespace ars::sim {

struct RaceDriverSettings {
  control::PurePursuitSettings pure_pursuit{};
  control::LongitudinalSettings longitudinal{};
  control::GearSettings gears{};
  double control_dt = 0.01;  ///< [s]
  /// The speed target is the profile this far ahead (the actuation delay; the profile's
  /// deceleration is fed forward, so braking points are met without looking further) [s].
  double preview = 0.05;
  /// Traction control on the rear slip ratio kappa_r. The model's combined slip (model/tyre.hpp)
  /// gives the most drive force without losing side force while the normalised slip
  /// rho = |(kappa / kappa_peak, alpha / alpha_peak)| stays at or below 1, so the slip allowed is
  ///     kappa_lim = tc_peak_share kappa_peak sqrt(1 - (alpha_r / alpha_peak)^2)
  /// (the nominal tyre's peaks): full throttle below it, scaled down linearly to zero at
  /// (1 + tc_band) kappa_lim. On a straight that is near the peak, where a profile planned at
  /// the tyre limit needs it; at a corner exit it falls with the slip angle, where a fixed slip
  /// limit would either waste the straight or spin the car.
  double tc_peak_share = 0.75;  ///< [-] (0 .. 1.2); pure pursuit spins road-course exits at 0.9
  double tc_band = 0.5;        ///< [-] (> 0)
  /// > 0: instead, the earlier fixed-threshold law: full throttle up to this rear slip ratio,
  /// zero at twice it (0.03 was its value; the radar scenarios' figures were set with it).
  double tc_fixed_slip = 0.0;  ///< [-] (0 .. 0.2)
  /// Brake slip guard, the same law on the brake pressure with the larger of the two axles'
  /// slip ratios lambda: it keeps the wheels from locking (a full ABS is a separate controller).
  double brake_slip = 0.08;  ///< [-]
  /// Lateral control: false = pure pursuit alone; true = LMPC primary, pure pursuit backup.
  bool lmpc = false;
  control::LmpcSettings lmpc_settings{};
  control::ControlManagerSettings manager{};
  /// Steering, throttle and brake by the dynamic MPPI (ARS3, control/mppi_tracker.hpp) on the
  /// driver's line and speed profile. Everything above still runs every cycle as its backup (the
  /// LMPC with pure pursuit under `manager`, or pure pursuit; the PID pair with traction control
  /// and ABS), and a second manager, `mppi_manager`, hands over to it when the MPPI fails (no
  /// feasible rollout, a non-finite state, its deadline, a steering jump) and back once it has
  /// been healthy for mppi_manager.healthy_time. Its throttle and brake go out as computed
  /// (the rollouts hold the slip limits of its cost); while the backup drives, the backup's do.
  bool mppi = false;
  control::MppiTrackerSettings mppi_settings{};
  control::ControlManagerSettings mppi_manager{};
  /// With mppi: the kinematic MPPI (control/mppi_kinematic_tracker.hpp; the paper's first ARS3
  /// controller) in place of the dynamic one. It plans steering and acceleration; the driver's
  /// PID pair turns the plan into throttle and brake (the plan's speed mppi_kinematic_settings.
  /// speed_preview ahead as the target, its acceleration as the feed-forward), through the same
  /// traction control and ABS as the backup. The same `mppi_manager` hands over to the backup
  /// and back; during a blend, the speed target and feed-forward blend with the weight.
  bool mppi_kinematic = false;
  control::KinematicMppiTrackerSettings mppi_kinematic_settings{};
  /// Measure the LMPC's solve time with the steady clock for the manager's deadline check;
  /// false passes 0 (deterministic runs).
  bool measure_solve_time = true;
  /// Backup pure pursuit in LMPC mode: add the tyres' slip steering at the path's curvature
  /// (the LMPC linearisation's delta_ss - L kappa, i.e. the understeer term), which the
  /// geometric law leaves out; without it the handover would settle on a wider line.
  bool backup_slip_feedforward = true;
  /// No downshift at high slip angle, lateral acceleration or rear slip (GearSettings limits).
  bool gear_protection = true;
  /// Brake through the ABS (ars/control/abs.hpp) instead of the slip guard above.
  bool abs = true;
  control::AbsSettings abs_settings{};
  double slip_feedforward_preview = 0.3;  ///< curvature taken this far ahead [s]
  /// Grip adaptation: estimate the road's friction relative to the tyre model online
  /// (estimation/grip.hpp) and drive the highest of the speed profiles given with
  /// set_grip_profiles() whose scale the estimate reaches (grip_plan_index). Without a cautious
  /// start (grip_start_scale 1) switches go one way only, to the more cautious; with one, up at
  /// once and down with grip_tolerance of hysteresis, so the lap never oscillates between plans.
  bool grip_adaptation = false;
  estimation::GripEstimatorSettings grip{};
  double grip_tolerance = 0.03;  ///< a profile stays until the estimate is this far below its scale [-]
  double grip_urgent = 0.06;     ///< this far below, the switch does not wait for a straight [-]
  long grip_min_samples = 50;    ///< excited samples before the first switch (1 .. 1e6)
  /// < 1: start on the profile of this grip scale (the most cautious one at or above it) and
  /// move up once the estimate shows more grip: the first corners come before any evidence.
  double grip_start_scale = 1.0;

  /// The range table, into rc: every part's table under its field name ("pure_pursuit.",
  /// "lmpc_settings.", ...; the LMPC's whether or not lmpc is on), then the driver's own. The
  /// ranges the driver checked before stay (tc_*, preview, grip_*); assumed, nothing having
  /// checked them: control_dt 1 ms .. 1 s (the simulator's control rates), brake_slip 1e-3 ..
  /// 1, slip_feedforward_preview 0 .. 2 s (its scenario knob's), grip_start_scale 0 .. 1 (1:
  /// the main profile).
  void check(RangeCheck& rc) const {
    pure_pursuit.check(rc, "pure_pursuit.");
    longitudinal.check(rc, "longitudinal.");
    gears.check(rc, "gears.");
    lmpc_settings.check(rc, "lmpc_settings.");
    manager.check(rc, "manager.");
    mppi_settings.check(rc, "mppi_settings.");
    mppi_kinematic_settings.check(rc, "mppi_kinematic_settings.");
    mppi_manager.check(rc, "mppi_manager.");
    abs_settings.check(rc, "abs_settings.");
    grip.check(rc, "grip.");
    rc("control_dt", control_dt, 1e-3, 1.0, "s")("preview", preview, 0.0, 2.0, "s")(
        "tc_peak_share", tc_peak_share, 1e-3, 1.2)("tc_band", tc_band, 1e-3, 10.0)("tc_fixed_slip", tc_fixed_slip, 0.0, 0.2)(
        "brake_slip", brake_slip, 1e-3, 1.0)("slip_feedforward_preview", slip_feedforward_preview, 0.0, 2.0, "s")(
        "grip_tolerance", grip_tolerance, 0.0, 0.5)("grip_urgent", grip_urgent, 0.0, 1.0)(
        "grip_min_samples", static_cast<double>(grip_min_samples), 1.0, 1e6)("grip_start_scale", grip_start_scale, 0.0, 1.0);
    if (!(grip_urgent >= grip_tolerance))
      rc.fail("grip_urgent = " + std::to_string(grip_urgent) + " is below grip_tolerance = " + std::to_string(grip_tolerance));
  }
  /// Throws InputError naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    if (!rc.ok()) throw InputError("RaceDriverSettings: " + rc.errors());
  }
};

/// The driver's longitudinal law before it raced at the limit: a 0.5 s speed-target preview
/// window, traction control at a fixed 3 % rear slip, the slip guard instead of the ABS and the
/// paper's deadband brake selection. The radar and estimation closed loops were tuned with it:
/// their figures hang on how the ego moves relative to the opponents and the sensor windows.
[[nodiscard]] inline RaceDriverSettings with_cautious_longitudinal(RaceDriverSettings s) {
  s.preview = 0.5;
  s.tc_fixed_slip = 0.03;
  s.abs = false;
  s.longitudinal.brake_on_profile = false;
  return s;
}

/// The highest plan the grip estimate `est` reaches: -1 for the main profile (scale 1) once the
/// estimate is 1, else the index in `plans` (sorted by falling scale) of the largest scale at or
/// below it, or the last (most cautious) plan when none is. Never above the estimate: below the
/// tyres' peak the estimate mixes the peak with the cornering stiffness (estimation/grip.hpp),
/// so a plant whose stiffness fell less than its peak reads a few per cent high until its tyres
/// near the limit. The rule before it planned up to the estimate plus grip_tolerance and
/// overdrove those plants by the tolerance on top (the 50-run mismatch sweep: 12 runs off the
/// track, 9 with this rule).
template <typename Plans>
[[nodiscard]] long grip_plan_index(const Plans& plans, double est) {
  if (est >= 1.0 - 1e-9 || plans.empty()) return -1;
  for (std::size_t k = 0; k < plans.size(); ++k)
    if (plans[k].first <= est + 1e-9) return static_cast<long>(k);
  return static_cast<long>(plans.size()) - 1;
}

template <control::FollowablePath Path>
class RaceDriver {
 public:
  RaceDriver(const Path& path, const planning::SpeedProfile& profile, const model::VehicleParams& p,
             RaceDriverSettings s = {})
      : path_(path), profile_(profile), p_(p), s_(validated(fill(s, p))), pp_(s_.pure_pursuit),
        lon_(p, s_.longitudinal), gears_(p, s_.gears), manager_(s_.manager),
        abs_(p, s_.abs_settings), segmenter_(control::PathSegmentSettings{kSegmentStep, 0.0}), grip_(p, s_.grip) {
    if (s_.lmpc) lmpc_ = std::make_unique<control::LateralMpc>(p, s_.lmpc_settings);
    if (s_.mppi) {
      if (s_.mppi_kinematic)
        kmppi_ = std::make_unique<control::KinematicMppiTracker>(p, s_.mppi_kinematic_settings);
      else
        mppi_ = std::make_unique<control::MppiTracker>(p, s_.mppi_settings);
      mppi_manager_ = std::make_unique<control::ControlManager>(s_.mppi_manager);
    }
  }

  /// Samples of the online segment (kSegmentStep apart: 128 m, over 1.5 s at 300 km/h).
  static constexpr int kSegmentSamples = 64;
  static constexpr double kSegmentStep = 2.0;  ///< [m]

  // It points into itself (the active profile): not copyable, not movable.
  RaceDriver(const RaceDriver&) = delete;
  RaceDriver& operator=(const RaceDriver&) = delete;

  /// Speed profiles for lower grip, each with the grip scale it was planned for (relative to the
  /// main profile's, in (0, 1), any order). Setup only: it allocates.
  void set_grip_profiles(std::vector<std::pair<double, planning::SpeedProfile>> profiles) {
    for (const auto& [scale, prof] : profiles)
      if (!(scale > 0 && scale < 1) || prof.s.empty())
        throw InputError("RaceDriver::set_grip_profiles: scales must be in (0, 1) and profiles non-empty");
    std::sort(profiles.begin(), profiles.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
    grip_profiles_ = std::move(profiles);
    active_ = &profile_;
    active_scale_ = 1.0;
    for (const auto& [scale, prof] : grip_profiles_)
      if (scale >= s_.grip_start_scale - 1e-9) {
        active_ = &prof;
        active_scale_ = scale;
      }
  }
  /// The grip estimate and the scale of the profile being driven.
  [[nodiscard]] double grip_estimate() const { return grip_.grip_scale(); }
  [[nodiscard]] double profile_scale() const { return active_scale_; }

  Command operator()(const EgoObservation& o_in) {
    using model::DynState;
    if (s_.grip_adaptation) adapt_grip(o_in);
    const planning::SpeedProfile& plan = *active_;  // the profile driven this cycle
    const double psi = o_in.x[DynState::psi];
    const Eigen::Vector2d p_cog(o_in.x[DynState::X], o_in.x[DynState::Y]);
    // The Frenet pose on the driver's own line, from the online segment; the observation's
    // frenet (on the track's centreline) is replaced for everything below.
    segmenter_.update(path_, p_cog, psi, segment_);
    EgoObservation o = o_in;
    o.frenet = {segment_.s_foot, segment_.cross_track, segment_.heading_error};
    const Eigen::Vector2d p_rear = p_cog - p_.lr * Eigen::Vector2d(std::cos(psi), std::sin(psi));
    const double v = std::hypot(o.x[DynState::vx], o.x[DynState::vy]);
    const double s_rear = o.frenet.s - p_.lr;
    const control::PurePursuitResult pp = pp_.step(path_, p_rear, psi, v, s_rear);
    Command c;
    c.delta = pp.delta;
    if (lmpc_) {
      double backup = pp.delta;
      if (s_.backup_slip_feedforward) {
        // Aim the rear axle's velocity, not its heading, at the target: with side slip the two
        // differ by the rear slip angle, and pure pursuit would settle that angle times L_fw
        // off the line (~1 m at 240 km/h on LVMS).
        const double beta_r = std::atan2(o.x[DynState::vy] - p_.lr * o.x[DynState::r], std::max(o.x[DynState::vx], 1.0));
        backup = pp_.step(path_, p_rear, psi + beta_r, v, s_rear).delta;
        const double s_ff = o.frenet.s + v * s_.slip_feedforward_preview;
        const double kap = path_.curvature(s_ff);
        const control::LateralErrorModel m = lmpc_->linearise(v, kap, 0.0, path_.bank(s_ff));
        backup = std::clamp(backup + m.delta_ss - p_.wheelbase() * kap, -p_.steering.delta_max, p_.steering.delta_max);
      }
      c.delta = lateral_lmpc(o, backup);
    }
    if (gear_ == 0) gear_ = gears_.best_gear(o.x[DynState::omega_r]);
    if (s_.gear_protection) {
      const control::GearGuardInput gg{o.out.alpha_f, o.out.alpha_r, o.out.ay, o.out.slip_ratio_r()};
      c.gear = gear_ = gears_.step(gear_, o.x[DynState::omega_r], s_.control_dt, gg);
    } else {
      c.gear = gear_ = gears_.step(gear_, o.x[DynState::omega_r], s_.control_dt);
    }
    const double L = path_.length();
    // The speed target is the profile's minimum over the next `preview` seconds: the actuators
    // lag, and a braking point seen late cannot be made up.
    const double s_ahead = o.frenet.s + v * s_.preview;
    double v_target = plan.speed_at(s_ahead, L);
    for (int i = 0; i < 4; ++i)
      v_target = std::min(v_target, plan.speed_at(o.frenet.s + v * s_.preview * i / 4.0, L));
    double a_target = plan.accel_at(s_ahead, L);
    // The kinematic MPPI as primary: its steering through the manager, its plan as the PID's
    // target and feed-forward (blended with the profile's by the manager's weight).
    if (kmppi_) drive_kinematic_mppi(o, c.delta, v_target, a_target);
    const double ratio = p_.powertrain.gear_ratios[c.gear - 1] * p_.powertrain.final_drive;
    const control::LongitudinalCommand lc =
        lon_.step(v_target, a_target, v, o.out.engine_rpm, ratio, s_.control_dt);
    const double kr = o.out.kappa_r;
    const double an = std::min(std::abs(o.out.alpha_r) / alpha_peak_r_, 1.0);
    const double k_lim = std::max(s_.tc_peak_share * kappa_peak_r_ * std::sqrt(1.0 - an * an), 1e-3);
    const double tc = s_.tc_fixed_slip > 0 ? std::clamp(2.0 - kr / s_.tc_fixed_slip, 0.0, 1.0)
                                           : std::clamp(1.0 - (kr - k_lim) / (s_.tc_band * k_lim), 0.0, 1.0);
    c.throttle = lc.throttle * tc;
    const double lambda = std::max(o.out.slip_ratio_f(), o.out.slip_ratio_r());
    if (s_.abs) {
      const control::AbsInput ai{o.x[DynState::vx], o.x[DynState::omega_f], o.x[DynState::omega_r], lc.brake, o.out.ax};
      c.brake = abs_.step(ai, s_.control_dt).brake;
    } else {
      c.brake = lc.brake * std::clamp(2.0 - lambda / s_.brake_slip, 0.0, 1.0);
    }
    if (mppi_) c = drive_mppi(o, c);
    last_pp_ = pp;
    last_s_ = o.frenet.s;
    last_cmd_ = c;
    return c;
  }

  void set_speed_cap(double v_max) { lon_.set_speed_cap(v_max); }
  [[nodiscard]] const control::PurePursuitResult& last_pure_pursuit() const { return last_pp_; }
  /// The online segment of the last cycle: the stretch of the line ahead, in the vehicle frame.
  [[nodiscard]] const control::PathSegment<kSegmentSamples>& segment() const { return segment_; }
  [[nodiscard]] const Path& path() const { return path_; }
  /// Makes the primary (the MPPI where it runs, else the LMPC) report a failed solve for t in
  /// [t_from, t_to) (failover experiments).
  void inject_primary_failure(double t_from, double t_to) {
    fail_from_ = t_from;
    fail_to_ = t_to;
  }
  [[nodiscard]] const control::ControlManager& manager() const { return manager_; }
  [[nodiscard]] const control::LateralMpc* lmpc() const { return lmpc_.get(); }
  /// LMPC steps that did not return Optimal (whatever the manager made of them).
  [[nodiscard]] long lmpc_failures() const { return lmpc_failures_; }
  /// The dynamic MPPI (null unless it drives).
  [[nodiscard]] const control::MppiTracker* mppi() const { return mppi_.get(); }
  /// The kinematic MPPI (null unless it drives).
  [[nodiscard]] const control::KinematicMppiTracker* mppi_kinematic() const { return kmppi_.get(); }
  /// The manager between the MPPI and its backup (null without the MPPI).
  [[nodiscard]] const control::ControlManager* mppi_manager() const { return mppi_manager_.get(); }
  /// MPPI steps that did not return Ok, by status (index: MppiStatus).
  [[nodiscard]] long mppi_failures(control::MppiStatus st) const { return mppi_failures_[static_cast<std::size_t>(st)]; }
  /// Wall time of the MPPI steps: the mean and the largest [s].
  [[nodiscard]] double mppi_mean_solve_time() const { return mppi_steps_ > 0 ? mppi_time_sum_ / static_cast<double>(mppi_steps_) : 0.0; }
  [[nodiscard]] double mppi_max_solve_time() const { return mppi_time_max_; }

 private:
  /// s, once its whole table is checked: before any part is built, so every failure is named.
  static RaceDriverSettings validated(RaceDriverSettings s) {
    s.validate();
    return s;
  }
  static RaceDriverSettings fill(RaceDriverSettings s, const model::VehicleParams& p) {
    s.pure_pursuit.wheelbase = p.wheelbase();
    s.pure_pursuit.delta_max = p.steering.delta_max;
    s.lmpc_settings.delta_max = p.steering.delta_max;
    s.lmpc_settings.rate_max = p.steering.rate_max;
    s.lmpc_settings.steer_tau = p.steering.tau;
    s.lmpc_settings.control_dt = s.control_dt;
    s.mppi_settings.mppi.control_dt = s.control_dt;
    s.mppi_kinematic_settings.mppi.control_dt = s.control_dt;
    return s;
  }

  void adapt_grip(const EgoObservation& o) {
    using model::DynState;
    // Slips from the (estimated) state, accelerations as an IMU gives them.
    const double vx = std::max(o.x[DynState::vx], 1.0), vy = o.x[DynState::vy], r = o.x[DynState::r];
    estimation::GripSample g;
    g.vx = o.x[DynState::vx];
    g.ax = o.out.ax;
    g.ay = o.out.ay;
    g.yaw_rate = r;
    g.alpha_f = o.x[DynState::delta] - std::atan2(vy + p_.lf * r, vx);
    g.alpha_r = -std::atan2(vy - p_.lr * r, vx);
    g.kappa_r = (o.x[DynState::omega_r] * p_.wheel_radius - vx) / vx;
    g.bank = path_.bank(last_s_);
    g.delta = o.x[DynState::delta];
    g.throttle = last_cmd_.throttle > 0.05 && last_cmd_.brake <= 0.0;
    grip_.update(g, s_.control_dt);
    if (grip_.samples() < s_.grip_min_samples) return;  // evidence first (50: 0.5 s at 100 Hz)
    const double est = grip_.grip_scale();
    // Up, at once, to the highest plan the estimate reaches (only when started cautious: the main
    // plan is scale 1). Down, once the estimate is grip_tolerance below the plan (the hysteresis
    // against the way up), to the same: the highest plan the estimate reaches.
    const long target = grip_plan_index(grip_profiles_, est);
    const double target_scale = target < 0 ? 1.0 : grip_profiles_[static_cast<std::size_t>(target)].first;
    if (s_.grip_start_scale < 1.0 && target_scale > active_scale_ + 1e-9) {
      active_scale_ = target_scale;
      active_ = target < 0 ? &profile_ : &grip_profiles_[static_cast<std::size_t>(target)].second;
      pending_ = -1;
    }
    // The way down takes over on a straight (radius over 1 km for the next second), not in the
    // middle of a corner, where a sudden lower target would brake the car at full lateral load
    // -- unless the estimate is grip_urgent below. A later, lower target replaces a pending one.
    if (est < active_scale_ - s_.grip_tolerance && target >= 0 && target > pending_) pending_ = target;
    if (pending_ >= 0) {
      const double v = std::max(o.x[DynState::vx], 1.0);
      bool straight = true;
      for (int i = 0; i <= 4 && straight; ++i) straight = std::abs(path_.curvature(last_s_ + v * 0.25 * i)) < 1e-3;
      // Far below the plan, waiting for a straight is the greater risk.
      if (straight || est < active_scale_ - s_.grip_urgent) {
        const auto& [scale, prof] = grip_profiles_[static_cast<std::size_t>(pending_)];
        active_ = &prof;
        active_scale_ = scale;
        pending_ = -1;
      }
    }
  }

  double lateral_lmpc(const EgoObservation& o, double delta_pp) {
    using model::DynState;
    control::LmpcObservation lo;
    lo.s = o.frenet.s;
    lo.e_y = o.frenet.d;
    lo.e_psi = o.frenet.heading_error;
    lo.vx = o.x[DynState::vx];
    lo.vy = o.x[DynState::vy];
    lo.r = o.x[DynState::r];
    lo.delta = o.x[DynState::delta];
    const double L = path_.length();
    const auto t0 = std::chrono::steady_clock::now();
    const planning::SpeedProfile& prof = *active_;
    const control::LmpcResult& r = lmpc_->step(path_, lo, [&](double s) { return prof.speed_at(s, L); });
    const double dt_solve =
        s_.measure_solve_time ? std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() : 0.0;
    control::PrimaryReport rep;
    rep.delta = r.delta;
    rep.solved = r.status == control::LmpcStatus::Optimal;
    rep.infeasible = r.status == control::LmpcStatus::Infeasible;
    rep.solve_time = dt_solve;
    if (!mppi_ && !kmppi_ && o.t >= fail_from_ && o.t < fail_to_) {
      rep.solved = false;  // injected failure
      rep.infeasible = true;
    }
    if (!rep.solved) ++lmpc_failures_;
    const control::ManagerOutput m = manager_.step(o.t, rep, delta_pp);
    lmpc_->override_last_command(m.delta);
    return m.delta;
  }
  /// The kinematic MPPI as primary: delta (the backup's steering on entry), v_target and
  /// a_target (the profile's speed target and acceleration on entry) become the manager's
  /// blend of the MPPI's and the backup's.
  void drive_kinematic_mppi(const EgoObservation& o, double& delta, double& v_target, double& a_target) {
    const double L = path_.length();
    const planning::SpeedProfile& prof = *active_;
    control::KinematicMppiTrackerInput in;
    in.x = o.x;
    in.s = o.frenet.s;
    const control::KinematicMppiTracker::Result& r = kmppi_->step(path_, [&](double s) { return prof.speed_at(s, L); }, in);
    const control::ManagerOutput m = mppi_manager_->step(o.t, primary_report(o, r), delta);
    const double w = m.primary_weight;
    delta = m.delta;
    v_target = w * kmppi_->speed_target() + (1.0 - w) * v_target;
    a_target = w * r.command[1] + (1.0 - w) * a_target;
    kmppi_->set_applied(delta, a_target);
    if (lmpc_) lmpc_->override_last_command(delta);
  }
  /// The manager's view of an MPPI step (either variant), with its statistics counted.
  template <typename Result>
  control::PrimaryReport primary_report(const EgoObservation& o, const Result& r) {
    mppi_time_sum_ += r.solve_time;
    mppi_time_max_ = std::max(mppi_time_max_, r.solve_time);
    ++mppi_steps_;
    control::PrimaryReport rep;
    rep.delta = r.command[0];
    rep.solved = r.status == control::MppiStatus::Ok || r.status == control::MppiStatus::DeadlineOverrun;
    rep.infeasible = r.status == control::MppiStatus::AllRolloutsInfeasible;
    // The deadline is the manager's check, on the measured time only where asked for.
    rep.solve_time = s_.measure_solve_time ? r.solve_time : 0.0;
    if (o.t >= fail_from_ && o.t < fail_to_) {
      rep.solved = false;  // injected failure
      rep.infeasible = true;
    }
    if (r.status != control::MppiStatus::Ok) ++mppi_failures_[static_cast<std::size_t>(r.status)];
    return rep;
  }
  /// The MPPI as primary over `backup` (the command of the driver's other controllers): the
  /// manager picks, the steering blends at switches, throttle and brake follow the weight.
  Command drive_mppi(const EgoObservation& o, const Command& backup) {
    const double L = path_.length();
    const planning::SpeedProfile& prof = *active_;
    control::MppiTrackerInput in;
    in.x = o.x;
    in.s = o.frenet.s;
    in.gear = backup.gear;
    in.road = model::Road{path_.bank(o.frenet.s), 0.0, active_scale_, path_.heading(o.frenet.s)};
    const control::MppiTracker::Result& r = mppi_->step(path_, [&](double s) { return prof.speed_at(s, L); }, in);
    const control::ManagerOutput m = mppi_manager_->step(o.t, primary_report(o, r), backup.delta);
    Command c = backup;
    c.delta = m.delta;
    const double w = m.primary_weight;
    const Eigen::Vector3d u = mppi_->command();
    c.throttle = w * u[1] + (1.0 - w) * backup.throttle;
    c.brake = w * u[2] + (1.0 - w) * backup.brake;
    // While the backup drives, the MPPI goes on optimising from the measured state each cycle
    // with its own warm start (restarting it from the backup's constant command made every
    // return a fresh start from a straight-ahead plan: steering jumps, more switches, a spin).
    mppi_->set_applied(c.delta, c.throttle, c.brake);
    if (lmpc_) lmpc_->override_last_command(c.delta);
    return c;
  }

  const Path& path_;
  planning::SpeedProfile profile_;
  model::VehicleParams p_;
  RaceDriverSettings s_;
  control::PurePursuit pp_;
  control::LongitudinalController lon_;
  control::GearSelector gears_;
  int gear_ = 0;
  control::PurePursuitResult last_pp_{};
  control::ControlManager manager_;
  control::AbsController abs_;
  std::unique_ptr<control::LateralMpc> lmpc_;
  std::unique_ptr<control::MppiTracker> mppi_;
  std::unique_ptr<control::KinematicMppiTracker> kmppi_;
  std::unique_ptr<control::ControlManager> mppi_manager_;
  std::array<long, 4> mppi_failures_{};
  long mppi_steps_ = 0;
  double mppi_time_sum_ = 0.0, mppi_time_max_ = 0.0;
  const double kappa_peak_r_ = model::magic_formula_peak_slip(p_.tyre_lon_rear);
  const double alpha_peak_r_ = model::magic_formula_peak_slip(p_.tyre_lat_rear);
  control::PathSegmenter segmenter_;
  estimation::GripEstimator grip_;
  control::PathSegment<kSegmentSamples> segment_{};
  const planning::SpeedProfile* active_ = &profile_;  // profile_ or one of grip_profiles_
  double active_scale_ = 1.0;
  std::vector<std::pair<double, planning::SpeedProfile>> grip_profiles_;
  long pending_ = -1;  // index of the profile waiting for a straight
  double last_s_ = 0.0;
  Command last_cmd_{};
  double fail_from_ = 1e300, fail_to_ = -1e300;
  long lmpc_failures_ = 0;
};

/// Speed profile along a track's centreline for a vehicle: curvature and banking sampled every
/// `step` metres [0.5, 10], downforce and drag from the vehicle parameters.
template <typename TrackT>
[[nodiscard]] planning::SpeedProfile centreline_speed_profile(const TrackT& track, const model::VehicleParams& p,
                                                              planning::SpeedProfileSettings st, double step = 2.0) {
  st.downforce_per_mass = 0.5 * p.rho_air * (p.cl_a_front + p.cl_a_rear) / p.mass;
  st.drag_per_mass = 0.5 * p.rho_air * p.cd_a / p.mass;
  return planning::line_speed_profile(track, planning::to_ggv(st), step);
}

}  // namespace ars::sim
