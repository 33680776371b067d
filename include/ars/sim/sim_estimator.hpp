#pragma once
/// @file sim_estimator.hpp
/// The ESKF in the simulator's loop: the sensor models of ars/sim/sensors.hpp run as simulator
/// tasks (three IMUs, Top and Side GNSS, wheel speeds), the IMUs are fused and propagate the
/// filter, GNSS fixes go through the failover state machine, wheel odometry through the
/// single-track model; `filter` then replaces the ground truth in the driver's observation by
/// the (output-smoothed) estimate and scores it against the truth. It lives in ars/sim because
/// it binds the simulator to the estimator: ars/estimation itself knows nothing of the simulator.
#include <Eigen/Core>
#include <array>
#include <cmath>
#include <map>
#include <memory>
#include <string>

#include "ars/core/error.hpp"
#include "ars/estimation/eskf.hpp"
#include "ars/estimation/failover.hpp"
#include "ars/estimation/imu_fusion.hpp"
#include "ars/estimation/localizer.hpp"
#include "ars/estimation/metrics.hpp"
#include "ars/estimation/output_smoother.hpp"
#include "ars/estimation/wheel_odometry.hpp"
#include "ars/sim/sensors.hpp"
#include "ars/sim/simulator.hpp"
#include "ars/track/track.hpp"

namespace ars::sim {

/// The ESKF tuned for the simulated sensor set by the NEES of each error block (the chi-square
/// test of Bar-Shalom et al. 2001, sec. 5.4). The IMUs' white noise is 1.0-1.5e-3 m/s^2/sqrt(Hz)
/// and 0.5-1e-4 rad/s/sqrt(Hz), but the filter propagates on a zero-order-hold average of
/// three units sampled asynchronously at 125, 125 and 200 Hz, whose few-ms lag during load
/// changes (jerk of 10 m/s^3 and more) is acceleration and rate error the densities must
/// cover. At the IMU figures the per-axis velocity NEES was 1.5-4.8 and the yaw NEES 1.7-4.4
/// (overconfident); at the values below they are 0.2-1.3 and 0.3-1.5 over seeds 1-7 on LVMS.
[[nodiscard]] inline estimation::EskfSettings<double> sim_eskf_settings() {
  estimation::EskfSettings<double> s;
  s.accel_noise = 1e-2;  // [m/s^2/sqrt(Hz)]
  s.gyro_noise = 3e-4;   // [rad/s/sqrt(Hz)]
  return s;
}

struct SimEstimatorConfig {
  bool wheel_odometry = true;       ///< fuse single-track wheel odometry (ARS2) or not (ARS1)
  bool imq = true;                  ///< false: w == 1 on every update (plain Kalman)
  /// How GNSS position residuals are weighed: the paper's Euclidean norm with its speed-based
  /// threshold, or the Mahalanobis norm with c = imq_sigma std devs.
  estimation::ImqNorm gnss_position_norm = estimation::ImqNorm::Mahalanobis;
  double imq_sigma = 3.0;           ///< [std devs] threshold for Mahalanobis weighting
  /// [std devs] > 0: the dual-antenna heading is weighed by its Mahalanobis distance with this
  /// threshold instead of the paper's speed-based Euclidean one (0). A heading that jumps against
  /// a yaw held by the IMU and a LiDAR map then loses its weight.
  double imq_heading_sigma = 0.0;
  double outlier_prob = 0.0;        ///< multipath jumps on both receivers [-]
  double denial_s = -1.0;           ///< GNSS denial (both receivers) starts at this arc length [m]; < 0: none
  double denial_after = 5.0;        ///< ... at the first pass after this time [s]
  double denial_duration = 6.0;     ///< [s]
  /// GNSS denial (both receivers) from this time instead [s]; < 0: by arc length (denial_s) or none
  double denial_start_t = -1.0;
  double top_outage_start = -1.0;   ///< Top receiver silent from this time [s]; < 0: never
  /// Heading jumps on both receivers (GnssSpec::heading_jumps): yaw_jumps of yaw_jump_size [rad],
  /// each lasting yaw_jump_duration [s], the first at yaw_jump_start [s] and then every
  /// yaw_jump_period [s], alternating in sign.
  int yaw_jumps = 0;
  double yaw_jump_size = 2.0 * kPi / 180.0;
  double yaw_jump_start = 8.0, yaw_jump_period = 12.0, yaw_jump_duration = 3.0;
  double top_outage_duration = 4.0; ///< [s]
  double warmup = 3.0;              ///< metrics start after this [s]
  bool smooth_output = true;        ///< rate-limit corrections in the controller's view
  /// The race loops coast (throttle and brake off, steering centred) until the filter's first
  /// fix, as the car does before its first odometry and the DDS SIL's bridge does before the
  /// control node's first command; otherwise the driver runs on the truth until then.
  bool coast_until_fix = false;
  bool wheel_scale = true;          ///< calibrate the wheel-speed scale online while GNSS is good
  bool wheel_slip_model = true;     ///< front spin-up slip correction and braking std dev
  estimation::EskfSettings<double> eskf = sim_eskf_settings();
  estimation::FailoverSettings failover{};
  estimation::OutputSmootherSettings smoother{};
  WheelSpeedSpec wheels{};
  estimation::WheelScaleSettings wheel_scale_settings{};
  estimation::PoseFusionSettings pose{};  ///< how LiDAR map poses are fused (sim/lidar_localization.hpp)
};

/// What a run scored (after the warm-up).
struct SimEstimatorMetrics {
  estimation::ErrorStats pos;              ///< horizontal position error of the controller's view [m]
  estimation::ErrorStats yaw;              ///< [rad]
  /// The controller's view's position error along and across the track at the true position
  /// (the ground truth's centreline heading) [m]: on a walled straight a LiDAR pins the second
  /// and not the first.
  estimation::ErrorStats lon, lat;
  double max_step_10ms = 0.0;  ///< largest change of the position error between control ticks [m]
  double failover_step = 0.0;  ///< the same within 3 s after a receiver switch [m]
  /// The same two of the filter's own estimate, before output smoothing: what the IMQ weights
  /// and the failover's std-dev inflation achieve by themselves [m].
  double max_raw_step_10ms = 0.0, failover_raw_step = 0.0;
  estimation::NeesStats nees{estimation::chi2_band_95(3)};  ///< filter position NEES (3 dof)
  /// Sampled at the control rate (SimEstimator sets the period from the simulator's settings).
  estimation::JerkMeter jerk{0.01};        ///< of the controller's view
  estimation::JerkMeter raw_jerk{0.01};    ///< of the filter's own estimate (no output smoothing)
  estimation::JerkMeter truth_jerk{0.01};  ///< of the ground truth, for reference
  long long uninitialised_ticks = 0;
};

/// The IMU mounts the filter knows (calibrated), in unit order: Top, Side, VectorNav; weights
/// are inverse accelerometer variances.
[[nodiscard]] inline std::array<estimation::ImuMount<double>, 3> sim_imu_mounts() {
  const ImuSpec a = novatel_imu("novatel_top", Eigen::Vector3d(-0.2, 0.0, 0.3));
  const ImuSpec b = novatel_imu("novatel_side", Eigen::Vector3d(0.3, 0.2, 0.1));
  const ImuSpec v = vectornav_imu(Eigen::Vector3d(0.1, -0.1, 0.05));
  std::array<estimation::ImuMount<double>, 3> m;
  std::size_t i = 0;
  for (const auto* s : {&a, &b, &v}) m[i++] = {s->R_body_imu, s->lever_arm, 1.0 / (s->accel_noise * s->accel_noise * s->rate_hz)};
  return m;
}

/// The localizer settings a SimEstimatorConfig stands for, with the simulated sensors' mounts.
[[nodiscard]] inline estimation::LocalizerSettings<3> localizer_settings(const SimEstimatorConfig& cfg) {
  estimation::LocalizerSettings<3> s;
  s.eskf = cfg.eskf;
  if (!cfg.imq) {
    for (auto* m : {&s.eskf.imq_position, &s.eskf.imq_velocity, &s.eskf.imq_heading, &s.eskf.imq_wheel})
      m->norm = estimation::ImqNorm::Off;
  } else {
    if (cfg.gnss_position_norm == estimation::ImqNorm::Mahalanobis)
      s.eskf.imq_position = {estimation::ImqNorm::Mahalanobis, cfg.imq_sigma, false};
    else
      s.eskf.imq_position = {cfg.gnss_position_norm, s.eskf.imq_position.c, true};
    if (cfg.imq_heading_sigma > 0) s.eskf.imq_heading = {estimation::ImqNorm::Mahalanobis, cfg.imq_heading_sigma, false};
  }
  s.failover = cfg.failover;
  s.smoother = cfg.smoother;
  s.wheel_scale_settings = cfg.wheel_scale_settings;
  s.pose = cfg.pose;
  s.imu_mounts = sim_imu_mounts();
  s.gnss_lever_arms = {gnss_top().lever_arm, gnss_side().lever_arm};
  s.wheel_odometry = cfg.wheel_odometry;
  s.smooth_output = cfg.smooth_output;
  s.wheel_scale = cfg.wheel_scale;
  s.wheel_slip_model = cfg.wheel_slip_model;
  return s;
}

/// A GNSS fix of the simulated receivers as the localizer takes it.
[[nodiscard]] inline estimation::GnssMeasurement to_measurement(const GnssFix& f, estimation::GnssSource src) {
  estimation::GnssMeasurement m;
  m.t = f.t;
  m.source = src;
  m.valid = f.solution == GnssSolution::Fixed || f.solution == GnssSolution::Float;
  m.p_map = f.p_map;
  m.p_std = f.p_std;
  m.v_map = f.v_map;
  m.v_std = f.v_std;
  m.heading = f.heading;
  m.heading_std = f.heading_std;
  return m;
}

/// A SensorSuite sink that feeds a localizer, as the car's computer would: the in-process
/// estimator's, and the DDS bridge's reference beside the node it drives.
template <int NumImus>
struct LocalizerSink {
  estimation::Localizer<NumImus>& loc;
  void imu(int i, const ImuReading& r) { loc.imu(i, r.t, r.gyro, r.accel); }
  void gnss(estimation::GnssSource src, const GnssFix& f) { loc.gnss(to_measurement(f, src)); }
  void tick(double t) { loc.tick(t); }
  void wheels(const WheelSpeedReading& w) { loc.wheels({w.t, w.speed, w.steer}); }
};

/// The localisation sensors of the car as simulator tasks: three IMUs (NovAtel Top and Side at
/// 125 Hz, VectorNav at 200 Hz), the Top and Side GNSS receivers and the wheel speeds, with the
/// scenario's GNSS denial, outage and outlier injections. Each sample goes to `Sink`, in the
/// order the car's computer would see it: an IMU sample, then the fixes that arrived by then,
/// then `tick`. The in-process estimator and the DDS simulator bridge are both sinks, so the
/// two see the same sample streams for the same seed.
///
/// Sink needs: imu(int unit, const ImuReading&), gnss(estimation::GnssSource, const GnssFix&),
/// tick(double t), wheels(const WheelSpeedReading&).
template <typename Sink>
class SensorSuite {
 public:
  static constexpr int kImus = 3;

  /// Adds the sensor tasks to `sim` (which must outlive this object, as must `track` and `sink`).
  SensorSuite(Simulator& sim, const track::Track& track, const model::DynamicSingleTrack& model,
              const SimEstimatorConfig& cfg, std::uint64_t seed, Sink& sink)
      : cfg_(cfg), track_(track), sink_(sink), top_(gnss_top(), detail::sensor_seed(seed, 11)),
        side_(gnss_side(), detail::sensor_seed(seed, 12)),
        wheels_(cfg.wheels, model.params(), detail::sensor_seed(seed, 21)),
        imus_{ImuModel(novatel_imu("novatel_top", Eigen::Vector3d(-0.2, 0.0, 0.3)), detail::sensor_seed(seed, 31)),
              ImuModel(novatel_imu("novatel_side", Eigen::Vector3d(0.3, 0.2, 0.1)), detail::sensor_seed(seed, 32)),
              ImuModel(vectornav_imu(Eigen::Vector3d(0.1, -0.1, 0.05)), detail::sensor_seed(seed, 33))} {
    if (!(cfg.denial_duration >= 0) || !(cfg.top_outage_duration >= 0) || cfg.outlier_prob < 0 || cfg.outlier_prob > 1 ||
        !(cfg.imq_sigma > 0))
      throw InputError("SimEstimatorConfig: durations >= 0, outlier_prob in [0, 1], imq_sigma > 0");
    for (auto* rx : {&top_, &side_}) {
      rx->spec().outlier_prob = cfg.outlier_prob;
      rx->spec().outages.reserve(4);
    }
    if (cfg.top_outage_start >= 0)
      top_.spec().outages.emplace_back(cfg.top_outage_start, cfg.top_outage_start + cfg.top_outage_duration);
    if (cfg.yaw_jumps < 0 || cfg.yaw_jumps > 1000 || !(cfg.yaw_jump_duration >= 0) || !(cfg.yaw_jump_period >= 0) ||
        !std::isfinite(cfg.yaw_jump_size) || !std::isfinite(cfg.yaw_jump_start))
      throw InputError("SimEstimatorConfig: yaw_jumps in [0, 1000], yaw_jump_duration and _period >= 0, finite size and start");
    for (int i = 0; i < cfg.yaw_jumps; ++i) {
      const double t0 = cfg.yaw_jump_start + i * cfg.yaw_jump_period;
      const double sign = i % 2 == 0 ? 1.0 : -1.0;
      for (auto* rx : {&top_, &side_}) rx->spec().heading_jumps.push_back({t0, t0 + cfg.yaw_jump_duration, sign * cfg.yaw_jump_size});
    }
    if (cfg.denial_start_t >= 0) {
      denial_t0_ = cfg.denial_start_t;
      for (auto* rx : {&top_, &side_}) rx->spec().outages.emplace_back(denial_t0_, denial_t0_ + cfg.denial_duration);
    }
    for (int i = 0; i < kImus; ++i)
      sim.add_task(imus_[static_cast<std::size_t>(i)].spec().rate_hz, [this, i](const Simulator& s) { on_imu(i, s); });
    sim.add_task(top_.spec().rate_hz, [this](const Simulator& s) { on_gnss_epoch(s); });
    sim.add_task(cfg.wheels.rate_hz, [this](const Simulator& s) { sink_.wheels(wheels_.sample(s)); });
  }
  SensorSuite(const SensorSuite&) = delete;
  SensorSuite& operator=(const SensorSuite&) = delete;

  [[nodiscard]] double denial_start() const { return denial_t0_; }
  [[nodiscard]] long long gnss_outliers_sent() const { return outliers_sent_; }
  [[nodiscard]] const ImuSpec& imu_spec(int i) const { return imus_[static_cast<std::size_t>(i)].spec(); }
  [[nodiscard]] const GnssSpec& gnss_spec(estimation::GnssSource src) const {
    return src == estimation::GnssSource::Top ? top_.spec() : side_.spec();
  }

 private:
  const TruthKinematics& truth(const Simulator& s) {
    if (truth_t_ != s.time()) {
      truth_ = truth_kinematics(s);
      truth_t_ = s.time();
    }
    return truth_;
  }

  void on_imu(int i, const Simulator& s) {
    sink_.imu(i, imus_[static_cast<std::size_t>(i)].sample(truth(s)));
    GnssFix f;
    for (int rxi = 0; rxi < 2; ++rxi) {
      GnssReceiver& rx = rxi == 0 ? top_ : side_;
      const estimation::GnssSource src = rxi == 0 ? estimation::GnssSource::Top : estimation::GnssSource::Side;
      while (rx.poll(s.time(), f)) {
        outliers_sent_ += f.outlier ? 1 : 0;
        sink_.gnss(src, f);
      }
    }
    sink_.tick(s.time());
  }

  void on_gnss_epoch(const Simulator& s) {
    const TruthKinematics& k = truth(s);
    if (cfg_.denial_s >= 0 && denial_t0_ < 0 && k.t >= cfg_.denial_after) {
      const double ds = track_.wrap_s(s.frenet().s - cfg_.denial_s);
      if (ds < 30.0) {  // the first epoch past the trigger point (one epoch covers < 5 m at 90 m/s)
        denial_t0_ = k.t;
        for (auto* rx : {&top_, &side_}) rx->spec().outages.emplace_back(k.t, k.t + cfg_.denial_duration);
      }
    }
    top_.sample(k);
    side_.sample(k);
  }

  SimEstimatorConfig cfg_;
  const track::Track& track_;
  Sink& sink_;
  GnssReceiver top_, side_;
  WheelSpeedSensor wheels_;
  std::array<ImuModel, kImus> imus_;
  TruthKinematics truth_{};
  double truth_t_ = -1.0;
  double denial_t0_ = -1.0;
  long long outliers_sent_ = 0;
};

class SimEstimator {
 public:
  static constexpr int kImus = 3;

  /// Adds the sensor tasks to `sim` (which must outlive this object, as must `track`).
  SimEstimator(Simulator& sim, const track::Track& track, const model::DynamicSingleTrack& model,
               const SimEstimatorConfig& cfg, std::uint64_t seed)
      : cfg_(cfg), track_(track), params_(model.params()),
        loc_(localizer_settings(cfg), model.params(), model.front_tyre(), model.rear_tyre()),
        sink_{loc_}, sensors_(sim, track, model, cfg, seed, sink_) {
    const double control_dt = 1.0 / sim.settings().control_rate_hz;  // filter() runs once per control tick
    m_.jerk = m_.raw_jerk = m_.truth_jerk = estimation::JerkMeter(control_dt);
  }
  SimEstimator(const SimEstimator&) = delete;
  SimEstimator& operator=(const SimEstimator&) = delete;

  /// Replaces the truth in the driver's observation by the estimate and scores the estimate.
  void filter(EgoObservation& o) {
    if (!loc_.initialised()) {
      ++m_.uninitialised_ticks;  // on the grid before the first fix: the known start pose
      return;
    }
    const estimation::LocalizerOutput e = loc_.output(o.t);
    score(o, e);
    apply_estimate(o, e);
  }

  /// Writes the estimate into an observation: pose, velocities and, once a wheel report came,
  /// the wheel spins and road-wheel angle; the Frenet projection follows the estimated pose.
  /// The DDS control node builds its observation the same way.
  static void apply_estimate(EgoObservation& o, const estimation::LocalizerOutput& e, const estimation::WheelMeasurement* w,
                             const model::VehicleParams& p, const track::Track& track, double& s_hint) {
    using model::DynState;
    o.x[DynState::X] = e.p_map.x();
    o.x[DynState::Y] = e.p_map.y();
    o.x[DynState::psi] = e.yaw;
    o.x[DynState::vx] = e.v_body.x();
    o.x[DynState::vy] = e.v_body.y();
    o.x[DynState::r] = e.yaw_rate;
    if (w) {
      o.x[DynState::omega_f] = 0.5 * (w->speed[0] + w->speed[1]) / p.wheel_radius;
      o.x[DynState::omega_r] = 0.5 * (w->speed[2] + w->speed[3]) / p.wheel_radius;
      o.x[DynState::delta] = w->steer;
    }
    o.frenet = track.project(e.p_map, e.yaw, s_hint >= 0 ? std::optional<double>(s_hint) : std::nullopt);
    s_hint = o.frenet.s;
  }

  [[nodiscard]] const SimEstimatorMetrics& metrics() const { return m_; }
  /// A pose registered against a prior map (LiDAR), into the localizer (Localizer::map_pose).
  estimation::UpdateResult<double> fuse_map_pose(const estimation::RegisteredPose<double>& m) {
    return loc_.map_pose(m);
  }
  [[nodiscard]] const estimation::PoseFusionSettings& pose_fusion() const { return cfg_.pose; }
  [[nodiscard]] const estimation::Eskf<double>& eskf() const { return loc_.eskf(); }
  [[nodiscard]] const estimation::GnssFailover& failover() const { return loc_.failover(); }
  [[nodiscard]] const estimation::Localizer<kImus>& localizer() const { return loc_; }
  [[nodiscard]] const SimEstimatorConfig& config() const { return cfg_; }
  [[nodiscard]] double denial_start() const { return sensors_.denial_start(); }
  [[nodiscard]] long long gnss_outliers_sent() const { return sensors_.gnss_outliers_sent(); }
  [[nodiscard]] const estimation::WheelScaleEstimator& wheel_scale() const { return loc_.wheel_scale(); }
  /// Fused IMU samples at the filter's present time (several units at one instant).
  [[nodiscard]] long long imu_samples_merged() const { return loc_.imu_samples_merged(); }
  /// Rejected samples per reason, over every channel and the IMU fusion.
  [[nodiscard]] std::map<std::string, long long> rejected_counts() const { return loc_.rejected_counts(); }

 private:
  void apply_estimate(EgoObservation& o, const estimation::LocalizerOutput& e) {
    apply_estimate(o, e, loc_.have_wheels() ? &loc_.last_wheels() : nullptr, params_, track_, s_hint_);
  }

  void score(const EgoObservation& o, const estimation::LocalizerOutput& e) {
    using model::DynState;
    const Eigen::Vector2d p_true(o.x[DynState::X], o.x[DynState::Y]);
    if (o.t < cfg_.warmup) return;
    const Eigen::Vector2d err = e.p_map - p_true;
    m_.pos.add(err.norm());
    const double th = track_.heading(o.frenet.s);  // o.frenet is still the truth's here
    m_.lon.add(err.x() * std::cos(th) + err.y() * std::sin(th));
    m_.lat.add(-err.x() * std::sin(th) + err.y() * std::cos(th));
    m_.yaw.add(wrap_angle(e.yaw - o.x[DynState::psi]));
    const Eigen::Vector2d raw_err = e.p_raw.head<2>() - p_true;
    if (have_prev_err_) {
      const double step = (err - prev_err_).norm(), raw_step = (raw_err - prev_raw_err_).norm();
      m_.max_step_10ms = std::max(m_.max_step_10ms, step);
      m_.max_raw_step_10ms = std::max(m_.max_raw_step_10ms, raw_step);
      const auto& fo = loc_.failover();
      if (fo.num_events() > 0 && o.t - fo.event(fo.num_events() - 1).t <= 3.0) {
        m_.failover_raw_step = std::max(m_.failover_raw_step, raw_step);
        m_.failover_step = std::max(m_.failover_step, step);
      }
    }
    prev_err_ = err;
    prev_raw_err_ = raw_err;
    have_prev_err_ = true;
    const Eigen::Vector3d e3 = e.p_raw - Eigen::Vector3d(p_true.x(), p_true.y(), 0.0);
    m_.nees.add(estimation::nees<3>(e3, e.P_position));
    m_.jerk.add(e.p_map, e.yaw);
    m_.raw_jerk.add(e.p_raw.head<2>(), e.yaw_raw);
    m_.truth_jerk.add(p_true, o.x[DynState::psi]);
  }

  SimEstimatorConfig cfg_;
  const track::Track& track_;
  model::VehicleParams params_;
  estimation::Localizer<kImus> loc_;
  LocalizerSink<kImus> sink_;
  SensorSuite<LocalizerSink<kImus>> sensors_;
  double s_hint_ = -1.0;
  Eigen::Vector2d prev_err_ = Eigen::Vector2d::Zero(), prev_raw_err_ = Eigen::Vector2d::Zero();
  bool have_prev_err_ = false;
  SimEstimatorMetrics m_{};
};

}  // namespace ars::sim
