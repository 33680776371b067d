#pragma once
/// @file mppi_tracker.hpp
/// The dynamic MPPI (ars/control/mppi.hpp) as a line-following race controller: each cycle it
/// cuts a window of the line ahead of the car (positions, headings, the speed profile and the
/// half-widths to the track edges), holds the current gear and the road under the car over the
/// horizon, and runs one MPPI step from the measured state. Its command is the dynamic variant's
/// of the paper's ARS3 (steering, throttle and brake directly).
///
/// The path is any control::FollowablePath (a track::Track, a raceline, a planning::OffsetPath).
/// Where the path has heading(s), width_left(s) and width_right(s) they are used; a path without
/// widths gets no track-bound terms (half-widths of kNoBound), one without headings the direction
/// of its chord between stations.
///
/// The window (MppiLineWindow), its range checks and the steering-noise schedule are shared with
/// the kinematic variant's tracker (ars/control/mppi_kinematic_tracker.hpp).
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
#include "ars/control/pure_pursuit.hpp"
#include "ars/core/range_check.hpp"
#include "ars/model/params.hpp"
#include "ars/model/tyre.hpp"

namespace ars::control {

/// Stations in a line window of `length` metres sampled every `ds` metres.
[[nodiscard]] inline int mppi_window_stations(double length, double ds) {
  return static_cast<int>(std::ceil(length / ds)) + 1;
}

/// The window's range rows and its consistency checks, shared by the MPPI trackers: the window
/// must fit the cost's capacity (max_points) and reach past its own start.
inline void check_mppi_window(RangeCheck& rc, const std::string& prefix, double ds, double back, double length,
                              int max_points) {
  const auto n = [&](const char* f) { return prefix + f; };
  rc(n("window_ds").c_str(), ds, 0.1, 20.0, "m")(n("window_back").c_str(), back, 0.0, 500.0, "m")(
      n("window_length").c_str(), length, 1.0, 1e4, "m");
  const int st = ds > 0 ? mppi_window_stations(length, ds) : 0;
  if (ds > 0 && length > back + ds && st > max_points)
    rc.fail(prefix + "window_length / window_ds + 1 = " + std::to_string(st) +
            " stations exceed cost.max_points = " + std::to_string(max_points));
  if (!(length > back + ds))
    rc.fail(prefix + "window_length = " + std::to_string(length) + " m must exceed window_back + window_ds");
}

/// The steering noise schedule of both trackers: sigma_delta = clamp(lat_acc L / v^2, lo, hi)
/// (the kinematic a_y = v^2 delta / L; v floored at 1 m/s) [rad].
[[nodiscard]] inline double mppi_steer_noise(double lat_acc, double wheelbase, double v, double lo, double hi) {
  return std::clamp(lat_acc * wheelbase / std::max(v * v, 1.0), lo, std::max(hi, lo));
}

namespace detail {
/// The race trackers' common controller defaults: 1024 rollouts over 1 s (50 steps of 20 ms),
/// lambda 10, no control-cost term, 0.01 rad of steering noise and `sigma_u1` on the second
/// input; control_dt is set to the caller's control period by the race driver.
inline MppiSettings race_mppi_settings(double sigma_u1) {
  MppiSettings s;
  s.rollouts = 1024;
  s.horizon = 50;
  s.dt = 0.02;
  s.control_dt = 0.01;
  s.lambda = 10.0;
  s.control_cost_scale = 0.0;
  s.sigma = {0.01, sigma_u1, 0.0, 0.0};
  return s;
}
/// The race trackers' common cost defaults against RaceCost's own: 20x the weight on the line,
/// the hard limit 0.2 m inside the car's edge and a soft bound zone of 0.25 m (the reasons are at
/// MppiTrackerSettings::cost).
inline RaceCostSettings race_cost_settings() {
  RaceCostSettings c;
  c.w_cte = 20.0;
  c.car_half_width = 0.965 + 0.2;
  c.bound_margin = 0.25;
  return c;
}
}  // namespace detail

/// The line window an MPPI tracker hands the race cost each cycle: `n` stations every `ds`
/// metres from `back` metres behind the car's station, with positions, headings, the speed
/// profile and the half-widths to the track edges (RaceCost::set_path). Storage is allocated at
/// construction; cut() and apply() do not allocate.
///
/// Where the path has heading(s), width_left(s) and width_right(s) they are used; a path without
/// widths gets half-widths of kNoBound (no bound term can act), one without headings the
/// direction of its chord between stations.
class MppiLineWindow {
 public:
  /// The half-width given to paths without widths [m].
  static constexpr double kNoBound = 1.0e3;

  MppiLineWindow(int n, double ds, double back) : n_(n), ds_(ds), back_(back) {
    for (auto* v : {&x_, &y_, &h_, &v_, &wl_, &wr_}) v->assign(static_cast<std::size_t>(n_), 0.0);
  }
  [[nodiscard]] int size() const { return n_; }
  [[nodiscard]] double ds() const { return ds_; }
  [[nodiscard]] const std::vector<double>& x() const { return x_; }
  [[nodiscard]] const std::vector<double>& y() const { return y_; }
  [[nodiscard]] const std::vector<double>& heading() const { return h_; }
  [[nodiscard]] const std::vector<double>& speed() const { return v_; }

  /// Samples the path around station s_car; `speed_at(s)` is the speed profile [m/s].
  template <FollowablePath Path, typename SpeedAt>
  void cut(const Path& path, const SpeedAt& speed_at, double s_car) {
    const double s0 = s_car - back_;
    for (int i = 0; i < n_; ++i) {
      const auto k = static_cast<std::size_t>(i);
      const double s = s0 + ds_ * i;
      const Eigen::Vector2d q = path.position(s);
      x_[k] = q.x();
      y_[k] = q.y();
      if constexpr (requires { path.heading(s); }) {
        h_[k] = path.heading(s);
      } else {
        const Eigen::Vector2d q1 = path.position(s + 0.5 * ds_), q0 = path.position(s - 0.5 * ds_);
        h_[k] = std::atan2(q1.y() - q0.y(), q1.x() - q0.x());
      }
      if constexpr (requires { path.width_left(s); path.width_right(s); }) {
        wl_[k] = path.width_left(s);
        wr_[k] = path.width_right(s);
      } else {
        wl_[k] = wr_[k] = kNoBound;
      }
      v_[k] = speed_at(s);
    }
  }
  /// Hands the last window to the cost (copies; no allocation).
  void apply(RaceCost& cost) const {
    cost.set_path(n_, ds_, x_.data(), y_.data(), h_.data(), v_.data(), wl_.data(), wr_.data());
  }

 private:
  int n_;
  double ds_, back_;
  std::vector<double> x_, y_, h_, v_, wl_, wr_;
};

/// The commands still in flight between a tracker and the wheels: the last n control periods'
/// commands, a ring read oldest first, for the trackers' delay compensation. The plant applies a
/// command only after the actuation latency (and the steering's dead time), so the state a new
/// command will act on is the measured one moved on under these. Storage is allocated at
/// construction; nothing after it allocates.
template <int Nu>
class MppiInFlight {
 public:
  using Command = Eigen::Matrix<double, Nu, 1>;
  /// n: control periods in flight (0: no delay compensation).
  explicit MppiInFlight(int n) : n_(std::max(n, 0)), ring_(static_cast<std::size_t>(std::max(n, 1)), Command::Zero()) {}
  [[nodiscard]] int size() const { return n_; }
  [[nodiscard]] bool primed() const { return primed_; }
  /// Fills the ring with one command (before the first step: what the wheels hold).
  void prime(const Command& u) {
    for (Command& c : ring_) c = u;
    primed_ = true;
  }
  /// The i-th oldest command in flight, i in [0, size()).
  [[nodiscard]] const Command& operator[](int i) const { return ring_[static_cast<std::size_t>((head_ + i) % n_)]; }
  /// The command just sent: the oldest makes way for it.
  void push(const Command& u) {
    if (n_ == 0) return;
    ring_[static_cast<std::size_t>(head_)] = u;
    newest_ = head_;
    head_ = (head_ + 1) % n_;
  }
  /// The command actually sent after the last push, where it was not the tracker's own (a
  /// manager's blend, or the backup's).
  void replace_newest(const Command& u) {
    if (n_ > 0 && primed_) ring_[static_cast<std::size_t>(newest_)] = u;
  }

 private:
  int n_;
  std::vector<Command> ring_;
  int head_ = 0, newest_ = 0;
  bool primed_ = false;
};

struct MppiTrackerSettings {
  /// The controller (inputs: steering [rad] and the signed pedal of DynamicPedalMppiModel).
  /// Racing defaults: 1024 rollouts over 1 s (50 steps of 20 ms), noise of 0.01 rad on the
  /// steering and 0.2 on the pedal; control_dt is set to the caller's control period by the race
  /// driver.
  ///
  /// The control-cost term is off (control_cost_scale 0): at its paper value it is the input
  /// weight R = lambda / (2 sigma^2) per step, 250 per unit of pedal at sigma 0.2, which held the
  /// throttle at 0.27 at 170 km/h on the road course's main straight against a 200 km/h profile.
  MppiSettings mppi = detail::race_mppi_settings(0.2);
  /// The race cost. Against RaceCost's own defaults: 20x the weight on the line (at 1 it drifted
  /// metres wide in the road course's braking zones, at 10 it touched the edge at two apexes),
  /// the hard limit 0.2 m inside the car's edge (car_half_width 0.965 + 0.2: the prediction
  /// ignores the actuation delay, and a plan grazing the limit crossed it), the soft bound zone
  /// narrowed to 0.25 m (the raceline runs 0.5 m inside the edge limit, so a 1 m zone pushed
  /// the car off its apexes), and slip penalties 100x stiffer, their limits set from the tyres
  /// (slip_peak_share).
  ///
  /// The steering-rate weight is 10x RaceCost's (1 s^2/rad^2, not 0.1). The model's steering
  /// follows the command through a 0.04 s lag and a 0.6 rad/s rate limit, so any command more
  /// than about 0.024 rad from the wheels' angle saturates the rate: the part of a command beyond
  /// that is invisible to the cost except through this term, and at 0.1 it was nearly free. The
  /// plan then steered bang-bang on the rate limit, and the 0.04 s of actuation latency and
  /// steering dead time the rollouts do not see closed a relay-with-delay loop: on the road
  /// course's exit from the hairpin (s = 2320-2370 m, 80-110 km/h, seeds 0, 6 and 9) the command
  /// swung +-0.15-0.2 rad at about 2.5 Hz with the yaw rate +-0.5 rad/s until the car left; at
  /// the next corner exit (s = 2570 m, seed 1) the rear at its peak slip (-0.07 rad, with drive
  /// slip) made the same swing a spin. At 1 s^2/rad^2 a swing of 0.1 rad in one 20 ms step costs
  /// 25, 2.5 lambda, which a chattering sample no longer repays, while the hairpin's 0.6 rad/s
  /// still costs 0.36 per step. mppi_road, seeds 0-9: clean on 9 with the double-accurate tyre
  /// code and 10 with the float tyre kernel, against 4 and 2 at 0.1 (docs/mppi.md).
  RaceCostSettings cost = [] {
    RaceCostSettings c = detail::race_cost_settings();
    c.w_slip_angle = 1e5;
    c.w_slip_ratio = 1e5;
    c.w_rate[0] = 1.0;
    return c;
  }();
  /// > 0: cost.slip_angle_max and cost.slip_ratio_max are this share of the vehicle's peak slips
  /// (the lower axle's; AV-24: rear 0.069 rad, 0.10), replacing the values above. The cost's
  /// generic 0.12 rad let the MPPI hold the rear at 0.11 rad, beyond its peak, through the road
  /// course's hairpin exit, where it oversteered off [-].
  double slip_peak_share = 0.9;
  DynamicMppiModelSettings model{};
  /// > 0: the steering noise rises at low speed as this lateral-acceleration noise,
  /// sigma_delta = clamp(steer_noise_lat_acc L / v^2, mppi.sigma[0], steer_noise_max) (the
  /// kinematic a_y = v^2 delta / L). The noise that holds the car on the line at 250 km/h
  /// (0.01 rad) explores too little to find a hairpin's 0.2 rad at 30 km/h in time, and a noise
  /// large enough for the hairpin shakes the car at speed. 0: the fixed mppi.sigma[0] [m/s^2].
  double steer_noise_lat_acc = 2.6;
  double steer_noise_max = 0.04;  ///< the schedule's cap [rad]
  /// > 0: delay compensation. The rollouts start from the measured state moved on by this much
  /// with the rollouts' own model, under the commands of the last `delay` seconds (the ones
  /// still in flight). The model has the steering's lag and rate limit but not the actuation
  /// latency or the steering's dead time, which this is for (the race driver sets their sum,
  /// as the LMPC's delay) [s].
  double delay = 0.0;
  double window_ds = 2.0;        ///< station spacing of the line window [m]
  double window_back = 10.0;     ///< the window starts this far behind the car's station [m]
  double window_length = 200.0;  ///< window length: above the horizon's reach at top speed [m]

  /// The range table, into rc (names prefixed by `prefix`). The window must fit the cost's
  /// capacity (max_points) and start behind the car.
  void check(RangeCheck& rc, const std::string& prefix = {}) const {
    mppi.check(rc, DynamicPedalMppiModel::kNu, prefix + "mppi.");
    cost.check(rc, prefix + "cost.");
    model.check(rc, prefix + "model.");
    const auto n = [&](const char* f) { return prefix + f; };
    rc(n("slip_peak_share").c_str(), slip_peak_share, 0.0, 2.0)(n("steer_noise_lat_acc").c_str(), steer_noise_lat_acc, 0.0, 100.0, "m/s^2")(
        n("steer_noise_max").c_str(), steer_noise_max, 1e-5, 1.0, "rad")(n("delay").c_str(), delay, 0.0, 1.0, "s");
    check_mppi_window(rc, prefix, window_ds, window_back, window_length, cost.max_points);
  }
  void validate() const {
    RangeCheck rc;
    check(rc);
    rc.throw_if_any("MppiTrackerSettings");
  }
  /// Stations in the window.
  [[nodiscard]] int stations() const { return mppi_window_stations(window_length, window_ds); }
};

/// One cycle's inputs besides the path: where the car is on it, and what it holds over the horizon.
struct MppiTrackerInput {
  Eigen::Matrix<double, model::DynState::size, 1> x;  ///< measured state (DynState order)
  double s = 0.0;                                     ///< the car's station on the path [m]
  int gear = 1;                                       ///< gear held over the horizon (1-based)
  model::Road road{};                                 ///< road held over the horizon (bank, grade, mu)
};

class MppiTracker {
 public:
  using Controller = Mppi<DynamicPedalMppiModel, RaceCost, float>;
  using Result = Controller::Result;
  /// The half-width given to paths without widths: no bound term can act [m].
  static constexpr double kNoBound = MppiLineWindow::kNoBound;

  explicit MppiTracker(const model::VehicleParams& p, const MppiTrackerSettings& s = {})
      : s_(validated(with_slip_limits(s, p))), wheelbase_(p.wheelbase()),
        window_(s_.stations(), s_.window_ds, s_.window_back),
        mppi_(DynamicPedalMppiModel(p, s_.model), RaceCost(s_.cost), s_.mppi),
        in_flight_(static_cast<int>(std::lround(s_.delay / s_.mppi.control_dt))) {}

  [[nodiscard]] const MppiTrackerSettings& settings() const { return s_; }
  [[nodiscard]] Controller& controller() { return mppi_; }
  [[nodiscard]] const Controller& controller() const { return mppi_; }
  /// Line window of the last step (map frame): station i is at window_x()[i], window_y()[i].
  [[nodiscard]] const std::vector<double>& window_x() const { return window_.x(); }
  [[nodiscard]] const std::vector<double>& window_y() const { return window_.y(); }

  /// The state the last step's rollouts started from (the measured one, moved on by the delay).
  [[nodiscard]] const Controller::State& start_state() const { return x0_; }

  /// One control step. `speed_at(s)` is the speed profile along the path [m/s]. A non-finite
  /// state or station gives MppiStatus::NonFiniteState with the last command held.
  template <FollowablePath Path, typename SpeedAt>
  [[nodiscard]] const Result& step(const Path& path, const SpeedAt& speed_at, const MppiTrackerInput& in) {
    x0_ = in.x;
    if (!std::isfinite(in.s) || !in.x.allFinite()) {
      // The controller's own non-finite path: nothing is run and the last command is held.
      x0_[0] = std::numeric_limits<double>::quiet_NaN();
      return mppi_.step(x0_);
    }
    window_.cut(path, speed_at, in.s);
    window_.apply(mppi_.cost());
    mppi_.dynamics().set_conditions(in.gear, in.road);
    if (!in_flight_.primed())  // nothing in flight yet: the wheels' angle, no pedal
      in_flight_.prime(Eigen::Vector2d(in.x[model::DynState::delta], 0.0));
    predict_delay();
    if (s_.steer_noise_lat_acc > 0)
      mppi_.set_sigma(0, mppi_steer_noise(s_.steer_noise_lat_acc, wheelbase_, x0_[model::DynState::vx], s_.mppi.sigma[0],
                                          s_.steer_noise_max));
    const Result& r = mppi_.step(x0_);
    in_flight_.push(r.command);
    return r;
  }
  /// The command actually sent after the last step where it was not the MPPI's (a manager's
  /// blend or the backup): steering [rad], throttle [0, 1], brake pressure [Pa]. It replaces the
  /// MPPI's in the delay compensation.
  void set_applied(double delta, double throttle, double brake) {
    in_flight_.replace_newest(Eigen::Vector2d(delta, pedal_of(throttle, brake)));
  }

  /// The command of the last step: steering [rad], throttle [0, 1], brake pressure [Pa].
  [[nodiscard]] Eigen::Vector3d command() const {
    const Eigen::Vector2d u = mppi_.result().command;
    const auto [thr, brk] = mppi_.dynamics().pedals(u[1]);
    return {u[0], thr, brk};
  }
  /// Restart the nominal sequence from a constant command: steering [rad], throttle [0, 1],
  /// brake pressure [Pa] (after a handover from another controller).
  void reset(double delta, double throttle, double brake) {
    mppi_.reset(Eigen::Vector2d(delta, pedal_of(throttle, brake)));
  }

 private:
  /// The signed pedal of a throttle [0, 1] and brake pressure [Pa] (DynamicPedalMppiModel).
  [[nodiscard]] double pedal_of(double throttle, double brake) const {
    const double bmax = s_.model.brake_max, tmax = s_.model.throttle_max;
    return brake > 0 && bmax > 0 ? -brake / bmax : tmax > 0 ? throttle / tmax : 0.0;
  }
  /// x0_ moved on by the delay under the in-flight commands, oldest first, with the rollouts'
  /// model in double (its linearly implicit Euler, <= 5 ms steps).
  void predict_delay() {
    if (in_flight_.size() == 0) return;
    const double h_max = 0.005, dt = s_.mppi.control_dt;
    const int sub = std::max(1, static_cast<int>(std::ceil(dt / h_max)));
    const double h = dt / sub;
    DynamicPedalMppiModel::Outputs<double> out;
    for (int i = 0; i < in_flight_.size(); ++i) {
      const Eigen::Vector2d& u = in_flight_[i];
      for (int j = 0; j < sub; ++j) mppi_.dynamics().step(x0_.data(), u.data(), h, out);
    }
  }
  static MppiTrackerSettings with_slip_limits(MppiTrackerSettings s, const model::VehicleParams& p) {
    if (s.slip_peak_share > 0) {
      using model::magic_formula_peak_slip;
      s.cost.slip_angle_max =
          s.slip_peak_share * std::min(magic_formula_peak_slip(p.tyre_lat_front), magic_formula_peak_slip(p.tyre_lat_rear));
      s.cost.slip_ratio_max =
          s.slip_peak_share * std::min(magic_formula_peak_slip(p.tyre_lon_front), magic_formula_peak_slip(p.tyre_lon_rear));
    }
    return s;
  }
  static MppiTrackerSettings validated(const MppiTrackerSettings& s) {
    s.validate();
    return s;
  }
  MppiTrackerSettings s_;
  double wheelbase_;  ///< [m]
  MppiLineWindow window_;
  Controller mppi_;
  MppiInFlight<2> in_flight_;  ///< the commands of the last `delay` seconds
  Controller::State x0_ = Controller::State::Zero();
};

}  // namespace ars::control
