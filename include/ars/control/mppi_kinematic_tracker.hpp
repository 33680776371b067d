#pragma once
/// @file mppi_kinematic_tracker.hpp
/// The kinematic MPPI (ars/control/mppi.hpp on KinematicMppiModel, inputs [road-wheel angle,
/// longitudinal acceleration]) as a line-following race controller: the variant the paper's
/// ARS3 drove first on track (72 km/h at LVMS), with a PID turning its acceleration command into
/// throttle and brake (paper, sec. ARS3). The MPPI update is Williams et al., "Information theoretic MPC for
/// model-based reinforcement learning", ICRA 2017, Algorithm 2 (see mppi.hpp).
///
/// Each cycle it cuts the same line window as the dynamic tracker (MppiLineWindow,
/// ars/control/mppi_tracker.hpp), maps the measured single-track state onto the kinematic one and
/// runs one MPPI step. The command is the steering angle and the acceleration, plus the speed
/// the optimised plan reaches `speed_preview` seconds ahead: the speed target that the race
/// driver hands its throttle/brake PID pair (control::LongitudinalController) with the
/// acceleration as the PID's feed-forward (sim::RaceDriver, mppi_kinematic).
///
/// The state mapping (DynState -> KinState): position and body yaw as measured, the speed at the
/// CoG v = |(vx, vy)|. The body yaw, not the course: the plant crabs on a banked track (on LVMS
/// at 72 km/h its course runs 6 mrad off its yaw on the 9 deg straights and 12 mrad in the
/// 20 deg turns, the tyres pushing up the bank), but handing the kinematic model the measured
/// course angle psi + atan2(vy, vx) instead, with or without the kinematic side slip of the
/// line's curvature subtracted (-atan(lr kappa)), made the closed loop unstable: the steering
/// swung to its 0.279 rad bound within 1-2 s and the car left the track after 18-40 s. With
/// the body yaw it lapped within 0.13 m of the centreline at 72 km/h (0.09 m with the delay
/// compensation below, which also took it to the profile's 260 km/h).
///
/// What the kinematic model leaves out and the tracker does not correct: the steering lag and
/// dead time, drag (the PID's feed-forward adds it), the bank's force and the tyres' slip.
///
/// Real time: the window and the controller are allocated at construction; step() does not
/// allocate.
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "ars/control/mppi.hpp"
#include "ars/control/mppi_tracker.hpp"
#include "ars/control/pure_pursuit.hpp"
#include "ars/core/range_check.hpp"
#include "ars/model/dynamic_single_track.hpp"
#include "ars/model/kinematic_single_track.hpp"
#include "ars/model/params.hpp"

namespace ars::control {

struct KinematicMppiTrackerSettings {
  /// The controller (inputs: road-wheel angle [rad], acceleration [m/s^2]). 1024 rollouts over
  /// 1 s (50 steps of 20 ms), steering noise 0.01 rad (raised at low speed by the schedule
  /// below) and acceleration noise 1.5 m/s^2; the control-cost term off as in the dynamic
  /// tracker (MppiTrackerSettings). control_dt is set to the caller's control period by the
  /// race driver.
  MppiSettings mppi = detail::race_mppi_settings(1.5);
  /// The race cost: the dynamic tracker's line weight and hard limit (edge - half width -
  /// 0.2 m) and soft zone; no slip terms (the kinematic model has no slip, the lanes carry 0).
  /// The acceleration-rate weight is per (m/s^3)^2: RaceCost's 1e-3 (set for the pedal, [s^2])
  /// costs 2.5 per (m/s^2)^2 of step-to-step change at dt = 20 ms, so by calculation the rate
  /// of the sampling noise itself (about 250 per rollout at sigma 1 m/s^2, +-50 between
  /// rollouts) would outweigh every tracking term at lambda 10 and choose the rollouts by the
  /// smoothness of their noise; 1e-5 keeps it a tie-breaker (not tuned further).
  RaceCostSettings cost = [] {
    RaceCostSettings c = detail::race_cost_settings();
    c.w_speed = 0.5;
    c.w_slip_angle = 0.0;
    c.w_slip_ratio = 0.0;
    c.w_rate = {0.1, 1e-5, 0.0, 0.0};
    return c;
  }();
  double accel_min = -10.0;  ///< acceleration bound of the plan [m/s^2]
  double accel_max = 6.0;    ///< [m/s^2]
  /// > 0: the steering noise schedule of the dynamic tracker, sigma_delta = clamp(
  /// steer_noise_lat_acc L / v^2, mppi.sigma[0], steer_noise_max) [m/s^2]; 0: the fixed noise.
  double steer_noise_lat_acc = 2.6;
  double steer_noise_max = 0.04;  ///< the schedule's cap [rad]
  /// > 0: the cost's speed reference rises from the car's speed no faster than this,
  /// v_ref(s) = min(profile(s), sqrt(v^2 + 2 a (s - s_car))) [m/s^2]; 0: the profile itself.
  /// Against the bare profile, a speed error that the horizon cannot close (72 -> 130 km/h on
  /// LVMS's straight) spread the rollouts' speed costs so far that the weights fell on a few
  /// rollouts picked by their acceleration noise, and the steering, averaged over those, walked
  /// with its noise: the car spun at 103 km/h, 2 s in.
  double speed_ramp_accel = 3.0;
  /// The PID's speed target: the plan's speed this far ahead (its last acceleration held past
  /// the horizon) [s].
  double speed_preview = 0.1;
  /// > 0: delay compensation. The MPPI starts from the measured state moved on by this much
  /// with the kinematic model, under the commands of the last `delay` seconds (the ones still
  /// in flight): the kinematic model's steering acts at once, the plant's after the actuation
  /// latency, the steering dead time and its lag (the race driver sets latency + dead time +
  /// lag). Without it the steering oscillated at ~1 Hz at 130 km/h on LVMS, growing until the
  /// car spun [s].
  double delay = 0.0;
  double window_ds = 2.0;        ///< station spacing of the line window [m]
  double window_back = 10.0;     ///< the window starts this far behind the car's station [m]
  double window_length = 200.0;  ///< window length: above the horizon's reach at top speed [m]

  /// The range table, into rc (names prefixed by `prefix`). The acceleration bounds take
  /// KinematicMppiModelSettings's ranges; the noise schedule and window the dynamic tracker's;
  /// speed_preview the driver's own preview range (0 .. 2 s, RaceDriverSettings::preview).
  void check(RangeCheck& rc, const std::string& prefix = {}) const {
    mppi.check(rc, KinematicMppiModel::kNu, prefix + "mppi.");
    cost.check(rc, prefix + "cost.");
    const auto n = [&](const char* f) { return prefix + f; };
    rc(n("accel_min").c_str(), accel_min, -100.0, 0.0, "m/s^2")(n("accel_max").c_str(), accel_max, 0.0, 100.0, "m/s^2")(
        n("steer_noise_lat_acc").c_str(), steer_noise_lat_acc, 0.0, 100.0, "m/s^2")(
        n("steer_noise_max").c_str(), steer_noise_max, 1e-5, 1.0, "rad")(
        n("speed_preview").c_str(), speed_preview, 0.0, 2.0, "s")(n("speed_ramp_accel").c_str(), speed_ramp_accel, 0.0, 100.0, "m/s^2")(n("delay").c_str(), delay, 0.0, 1.0, "s");
    check_mppi_window(rc, prefix, window_ds, window_back, window_length, cost.max_points);
  }
  void validate() const {
    RangeCheck rc;
    check(rc);
    rc.throw_if_any("KinematicMppiTrackerSettings");
  }
  /// Stations in the window.
  [[nodiscard]] int stations() const { return mppi_window_stations(window_length, window_ds); }
};

/// One cycle's inputs besides the path.
struct KinematicMppiTrackerInput {
  Eigen::Matrix<double, model::DynState::size, 1> x;  ///< measured state (DynState order)
  double s = 0.0;                                     ///< the car's station on the path [m]
};

class KinematicMppiTracker {
 public:
  using Controller = Mppi<KinematicMppiModel, RaceCost, float>;
  using Result = Controller::Result;
  static constexpr double kNoBound = MppiLineWindow::kNoBound;

  explicit KinematicMppiTracker(const model::VehicleParams& p, const KinematicMppiTrackerSettings& s = {})
      : s_(validated(s)), wheelbase_(p.wheelbase()), window_(s_.stations(), s_.window_ds, s_.window_back),
        mppi_(KinematicMppiModel(model_settings(p, s_)), RaceCost(s_.cost), s_.mppi), kin_(p.lf, p.lr),
        in_flight_(static_cast<int>(std::lround(s_.delay / s_.mppi.control_dt))) {}

  [[nodiscard]] const KinematicMppiTrackerSettings& settings() const { return s_; }
  [[nodiscard]] Controller& controller() { return mppi_; }
  [[nodiscard]] const Controller& controller() const { return mppi_; }
  [[nodiscard]] const std::vector<double>& window_x() const { return window_.x(); }
  [[nodiscard]] const std::vector<double>& window_y() const { return window_.y(); }
  /// The kinematic state the last step started from (X, Y, psi, v; moved on by the delay).
  [[nodiscard]] const Controller::State& kinematic_state() const { return xk_; }

  /// The kinematic state of a measured single-track state (the file comment).
  [[nodiscard]] static Controller::State kinematic_state(const Eigen::Matrix<double, model::DynState::size, 1>& x) {
    using model::DynState;
    Controller::State k;
    k[model::KinState::X] = x[DynState::X];
    k[model::KinState::Y] = x[DynState::Y];
    k[model::KinState::psi] = x[DynState::psi];
    k[model::KinState::v] = std::hypot(x[DynState::vx], x[DynState::vy]);
    return k;
  }

  /// One control step. `speed_at(s)` is the speed profile along the path [m/s]. A non-finite
  /// state or station gives MppiStatus::NonFiniteState with the last command held.
  template <FollowablePath Path, typename SpeedAt>
  [[nodiscard]] const Result& step(const Path& path, const SpeedAt& speed_at, const KinematicMppiTrackerInput& in) {
    xk_ = kinematic_state(in.x);
    if (!std::isfinite(in.s)) xk_[0] = std::numeric_limits<double>::quiet_NaN();  // the last command held
    if (!xk_.allFinite()) return mppi_.step(xk_);
    if (!in_flight_.primed())  // nothing in flight yet: the wheels' angle, no acceleration
      in_flight_.prime(Eigen::Vector2d(in.x[model::DynState::delta], 0.0));
    predict_delay();
    const double v0 = xk_[model::KinState::v], a_ramp = s_.speed_ramp_accel;
    const auto reference = [&](double s) {
      const double vp = speed_at(s);
      return a_ramp > 0 ? std::min(vp, std::sqrt(v0 * v0 + 2.0 * a_ramp * std::max(s - in.s, 0.0))) : vp;
    };
    window_.cut(path, reference, in.s);
    window_.apply(mppi_.cost());
    if (s_.steer_noise_lat_acc > 0)
      mppi_.set_sigma(0, mppi_steer_noise(s_.steer_noise_lat_acc, wheelbase_, xk_[model::KinState::v], s_.mppi.sigma[0],
                                          s_.steer_noise_max));
    const Result& r = mppi_.step(xk_);
    in_flight_.push(r.command);
    return r;
  }
  /// The command actually sent after the last step where it was not the MPPI's (a manager's
  /// blend or the backup): it replaces the MPPI's in the delay compensation.
  void set_applied(double delta, double accel) { in_flight_.replace_newest(Eigen::Vector2d(delta, accel)); }

  /// The command of the last step: road-wheel angle [rad] and acceleration [m/s^2].
  [[nodiscard]] Eigen::Vector2d command() const { return mppi_.result().command; }
  /// The speed the optimised plan reaches t_ahead seconds after the last step's state (the
  /// nominal accelerations integrated, the last one held past the horizon) [m/s].
  [[nodiscard]] double planned_speed(double t_ahead) const {
    const double dt = s_.mppi.dt;
    const int T = s_.mppi.horizon;
    double v = xk_[model::KinState::v], t = 0.0;
    for (int k = 0; t < t_ahead; ++k) {
      const double h = std::min(dt, t_ahead - t);
      v += h * mppi_.nominal(std::min(k, T - 1), model::KinInput::accel);
      t += h;
    }
    return std::max(v, 0.0);
  }
  /// The PID's speed target: planned_speed(speed_preview) [m/s].
  [[nodiscard]] double speed_target() const { return planned_speed(s_.speed_preview); }
  /// Restart the nominal sequence from a constant command (after a handover).
  void reset(double delta, double accel) { mppi_.reset(Eigen::Vector2d(delta, accel)); }

 private:
  /// xk_ moved on by the delay under the in-flight commands, oldest first (Euler, <= 5 ms steps).
  void predict_delay() {
    const double h_max = 0.005, dt = s_.mppi.control_dt;
    const int sub = std::max(1, static_cast<int>(std::ceil(dt / h_max)));
    const double h = dt / sub;
    for (int i = 0; i < in_flight_.size(); ++i) {
      const Eigen::Vector2d& u = in_flight_[i];
      for (int j = 0; j < sub; ++j) xk_ += h * kin_.derivative(xk_, u);
    }
  }
  static KinematicMppiTrackerSettings validated(const KinematicMppiTrackerSettings& s) {
    s.validate();
    return s;
  }
  static KinematicMppiModelSettings model_settings(const model::VehicleParams& p, const KinematicMppiTrackerSettings& s) {
    KinematicMppiModelSettings m;
    m.lf = p.lf;
    m.lr = p.lr;
    m.delta_max = p.steering.delta_max;
    m.accel_min = s.accel_min;
    m.accel_max = s.accel_max;
    return m;
  }
  KinematicMppiTrackerSettings s_;
  double wheelbase_;  ///< [m]
  MppiLineWindow window_;
  Controller mppi_;
  model::KinematicSingleTrack kin_;
  MppiInFlight<2> in_flight_;  ///< the commands of the last `delay` seconds
  Controller::State xk_ = Controller::State::Zero();
};

}  // namespace ars::control
