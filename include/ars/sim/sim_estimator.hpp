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
  double outlier_prob = 0.0;        ///< multipath jumps on both receivers [-]
  double denial_s = -1.0;           ///< GNSS denial (both receivers) starts at this arc length [m]; < 0: none
  double denial_after = 5.0;        ///< ... at the first pass after this time [s]
  double denial_duration = 6.0;     ///< [s]
  double top_outage_start = -1.0;   ///< Top receiver silent from this time [s]; < 0: never
  double top_outage_duration = 4.0; ///< [s]
  double warmup = 3.0;              ///< metrics start after this [s]
  bool smooth_output = true;        ///< rate-limit corrections in the controller's view
  bool wheel_scale = true;          ///< calibrate the wheel-speed scale online while GNSS is good
  bool wheel_slip_model = true;     ///< front spin-up slip correction and braking std dev
  estimation::EskfSettings<double> eskf = sim_eskf_settings();
  estimation::FailoverSettings failover{};
  estimation::OutputSmootherSettings smoother{};
  WheelSpeedSpec wheels{};
  estimation::WheelScaleSettings wheel_scale_settings{};
};

/// What a run scored (after the warm-up).
struct SimEstimatorMetrics {
  estimation::ErrorStats pos;              ///< horizontal position error of the controller's view [m]
  estimation::ErrorStats yaw;              ///< [rad]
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

class SimEstimator {
 public:
  static constexpr int kImus = 3;

  /// Adds the sensor tasks to `sim` (which must outlive this object, as must `track`).
  SimEstimator(Simulator& sim, const track::Track& track, const model::DynamicSingleTrack& model,
               const SimEstimatorConfig& cfg, std::uint64_t seed)
      : cfg_(cfg), track_(track), params_(model.params()), front_tyre_(model.front_tyre()), rear_tyre_(model.rear_tyre()),
        eskf_(tuned(cfg)), fusion_(mounts()), failover_(cfg.failover), smoother_(cfg.smoother),
        top_(gnss_top(), detail::sensor_seed(seed, 11)),
        side_(gnss_side(), detail::sensor_seed(seed, 12)),
        wheels_(cfg.wheels, model.params(), detail::sensor_seed(seed, 21)), scale_(cfg.wheel_scale_settings),
        imus_{ImuModel(novatel_imu("novatel_top", Eigen::Vector3d(-0.2, 0.0, 0.3)), detail::sensor_seed(seed, 31)),
              ImuModel(novatel_imu("novatel_side", Eigen::Vector3d(0.3, 0.2, 0.1)), detail::sensor_seed(seed, 32)),
              ImuModel(vectornav_imu(Eigen::Vector3d(0.1, -0.1, 0.05)), detail::sensor_seed(seed, 33))} {
    if (!(cfg.denial_duration >= 0) || !(cfg.top_outage_duration >= 0) || cfg.outlier_prob < 0 || cfg.outlier_prob > 1 ||
        !(cfg.imq_sigma > 0))
      throw InputError("SimEstimatorConfig: durations >= 0, outlier_prob in [0, 1], imq_sigma > 0");
    const double control_dt = 1.0 / sim.settings().control_rate_hz;  // filter() runs once per control tick
    m_.jerk = m_.raw_jerk = m_.truth_jerk = estimation::JerkMeter(control_dt);
    for (auto* rx : {&top_, &side_}) {
      rx->spec().outlier_prob = cfg.outlier_prob;
      rx->spec().outages.reserve(4);
    }
    if (cfg.top_outage_start >= 0)
      top_.spec().outages.emplace_back(cfg.top_outage_start, cfg.top_outage_start + cfg.top_outage_duration);
    for (int i = 0; i < kImus; ++i)
      sim.add_task(imus_[static_cast<std::size_t>(i)].spec().rate_hz, [this, i](const Simulator& s) { on_imu(i, s); });
    sim.add_task(top_.spec().rate_hz, [this](const Simulator& s) { on_gnss_epoch(s); });
    sim.add_task(cfg.wheels.rate_hz, [this](const Simulator& s) { on_wheels(s); });
  }
  SimEstimator(const SimEstimator&) = delete;
  SimEstimator& operator=(const SimEstimator&) = delete;

  /// Replaces the truth in the driver's observation by the estimate and scores the estimate.
  void filter(EgoObservation& o) {
    using model::DynState;
    if (!eskf_.initialised()) {
      ++m_.uninitialised_ticks;  // on the grid before the first fix: the known start pose
      return;
    }
    if (last_filter_t_ >= 0 && cfg_.smooth_output) smoother_.step(o.t - last_filter_t_);
    last_filter_t_ = o.t;
    const estimation::NominalState<double>& x = eskf_.state();
    const double yaw = eskf_.yaw();
    const Eigen::Vector2d p_out = x.p.head<2>() + smoother_.position_offset();
    const double yaw_out = wrap_angle(yaw + smoother_.yaw_offset());
    const double c = std::cos(yaw), s = std::sin(yaw);
    const double vx = c * x.v.x() + s * x.v.y(), vy = -s * x.v.x() + c * x.v.y();

    // Score against the truth still in the observation.
    const Eigen::Vector2d p_true(o.x[DynState::X], o.x[DynState::Y]);
    if (o.t >= cfg_.warmup) {
      const Eigen::Vector2d err = p_out - p_true;
      m_.pos.add(err.norm());
      m_.yaw.add(wrap_angle(yaw_out - o.x[DynState::psi]));
      const Eigen::Vector2d raw_err = x.p.head<2>() - p_true;
      if (have_prev_err_) {
        const double step = (err - prev_err_).norm(), raw_step = (raw_err - prev_raw_err_).norm();
        m_.max_step_10ms = std::max(m_.max_step_10ms, step);
        m_.max_raw_step_10ms = std::max(m_.max_raw_step_10ms, raw_step);
        if (failover_.num_events() > 0 && o.t - failover_.event(failover_.num_events() - 1).t <= 3.0)
          m_.failover_raw_step = std::max(m_.failover_raw_step, raw_step);
        if (failover_.num_events() > 0 && o.t - failover_.event(failover_.num_events() - 1).t <= 3.0)
          m_.failover_step = std::max(m_.failover_step, step);
      }
      prev_err_ = err;
      prev_raw_err_ = raw_err;
      have_prev_err_ = true;
      const Eigen::Vector3d e3 = x.p - Eigen::Vector3d(p_true.x(), p_true.y(), 0.0);
      m_.nees.add(estimation::nees<3>(e3, eskf_.covariance().block<3, 3>(0, 0)));
      m_.jerk.add(p_out, yaw_out);
      m_.raw_jerk.add(x.p.head<2>(), yaw);
      m_.truth_jerk.add(p_true, o.x[DynState::psi]);
    }

    o.x[DynState::X] = p_out.x();
    o.x[DynState::Y] = p_out.y();
    o.x[DynState::psi] = yaw_out;
    o.x[DynState::vx] = vx;
    o.x[DynState::vy] = vy;
    o.x[DynState::r] = yaw_rate();
    if (have_wheels_) {
      const double R = params_.wheel_radius;
      o.x[DynState::omega_f] = 0.5 * (wheel_.speed[0] + wheel_.speed[1]) / R;
      o.x[DynState::omega_r] = 0.5 * (wheel_.speed[2] + wheel_.speed[3]) / R;
      o.x[DynState::delta] = wheel_.steer;
    }
    o.frenet = track_.project(p_out, yaw_out, s_hint_ >= 0 ? std::optional<double>(s_hint_) : std::nullopt);
    s_hint_ = o.frenet.s;
  }

  [[nodiscard]] const SimEstimatorMetrics& metrics() const { return m_; }
  [[nodiscard]] const estimation::Eskf<double>& eskf() const { return eskf_; }
  [[nodiscard]] const estimation::GnssFailover& failover() const { return failover_; }
  [[nodiscard]] const SimEstimatorConfig& config() const { return cfg_; }
  [[nodiscard]] double denial_start() const { return denial_t0_; }
  [[nodiscard]] long long gnss_outliers_sent() const { return outliers_sent_; }
  [[nodiscard]] const estimation::WheelScaleEstimator& wheel_scale() const { return scale_; }
  /// Fused IMU samples at the filter's present time (several units at one instant).
  [[nodiscard]] long long imu_samples_merged() const { return imu_merged_; }

  /// Rejected samples per reason, over every channel and the IMU fusion.
  [[nodiscard]] std::map<std::string, long long> rejected_counts() const {
    std::map<std::string, long long> out;
    out["not_initialised"] = not_initialised_drops_;  // wheel samples and fixes before the first fix
    for (int r = 0; r < static_cast<int>(estimation::Reject::Count); ++r) {
      long long n = fusion_.rejected(static_cast<estimation::Reject>(r));
      for (int ch = 0; ch < static_cast<int>(estimation::Channel::Count); ++ch)
        n += eskf_.rejected(static_cast<estimation::Channel>(ch), static_cast<estimation::Reject>(r));
      out[estimation::to_string(static_cast<estimation::Reject>(r))] += n;
    }
    return out;
  }

 private:
  static estimation::EskfSettings<double> tuned(const SimEstimatorConfig& cfg) {
    estimation::EskfSettings<double> s = cfg.eskf;
    if (!cfg.imq) {
      for (auto* m : {&s.imq_position, &s.imq_velocity, &s.imq_heading, &s.imq_wheel}) m->norm = estimation::ImqNorm::Off;
    } else if (cfg.gnss_position_norm == estimation::ImqNorm::Mahalanobis) {
      s.imq_position = {estimation::ImqNorm::Mahalanobis, cfg.imq_sigma, false};
    } else {
      s.imq_position = {cfg.gnss_position_norm, s.imq_position.c, true};
    }
    return s;
  }

  static std::array<estimation::ImuMount<double>, kImus> mounts() {
    // The filter knows each unit's mount (calibrated); weights are inverse accelerometer variances.
    const ImuSpec a = novatel_imu("novatel_top", Eigen::Vector3d(-0.2, 0.0, 0.3));
    const ImuSpec b = novatel_imu("novatel_side", Eigen::Vector3d(0.3, 0.2, 0.1));
    const ImuSpec v = vectornav_imu(Eigen::Vector3d(0.1, -0.1, 0.05));
    std::array<estimation::ImuMount<double>, kImus> m;
    std::size_t i = 0;
    for (const auto* s : {&a, &b, &v}) m[i++] = {s->R_body_imu, s->lever_arm, 1.0 / (s->accel_noise * s->accel_noise * s->rate_hz)};
    return m;
  }

  const TruthKinematics& truth(const Simulator& s) {
    if (truth_t_ != s.time()) {
      truth_ = truth_kinematics(s);
      truth_t_ = s.time();
    }
    return truth_;
  }

  void on_imu(int i, const Simulator& s) {
    const ImuReading r = imus_[static_cast<std::size_t>(i)].sample(truth(s));
    const auto fused = fusion_.add(i, r.t, r.gyro, r.accel);
    if (fused) {
      last_fused_accel_ = fused->accel;
      have_fused_accel_ = true;
      // Units that sample at the same instant give one fused sample each; the filter is already
      // at that time after the first, and the later units' data stays in the fusion for the next
      // interval (counted, not lost). Everything else goes to the filter, which counts what it
      // refuses (not initialised yet, ...); after an IMU gap it re-initialises from a Top fix.
      if (eskf_.initialised() && fused->t == eskf_.time()) {
        ++imu_merged_;
      } else if (eskf_.propagate(*fused).reason == estimation::Reject::Gap) {
        eskf_.reset();
      }
    }
    drain(s.time());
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

  void on_wheels(const Simulator& s) {
    wheel_ = wheels_.sample(s);
    have_wheels_ = true;
    if (!cfg_.wheel_odometry) return;
    if (!eskf_.initialised()) {
      ++not_initialised_drops_;
      return;
    }
    estimation::WheelOdometrySettings<double> ws;
    ws.lf = params_.lf;
    ws.lr = params_.lr;
    ws.mass = params_.mass;
    // Axle loads from what the IMU feels: its normal specific force carries the banking's extra
    // load (+35 % in LVMS's 20 degree turns), its longitudinal one the load transfer; plus the
    // downforce at the present speed (the model's own load equations, Rajamani eq. 4.22-4.23).
    const double v = eskf_.state().v.norm(), q = 0.5 * params_.rho_air * v * v;
    const Eigen::Vector3d& f = eskf_.specific_force_body();
    const double L = params_.wheelbase(), transfer = params_.mass * f.x() * params_.h_cog / L;
    const double Fz_r = std::max(0.0, params_.mass * f.z() * params_.lf / L + transfer + q * params_.cl_a_rear);
    const double Fz_f = std::max(0.0, params_.mass * f.z() * params_.lr / L - transfer + q * params_.cl_a_front);
    ws.rear_cornering_stiffness = rear_secant_stiffness(params_.mass * f.y() * params_.lf / L, Fz_r);
    constexpr double kappa_small = 1e-3;  // [-], inside the linear range
    ws.front_slip_stiffness = std::max(1e3, front_tyre_.forces(kappa_small, 0.0, Fz_f).Fx / kappa_small);
    ws.front_spin_inertia = params_.Iw_front;
    ws.wheel_radius = params_.wheel_radius;
    if (!cfg_.wheel_slip_model) {
      ws.front_slip_stiffness = 0.0;
      ws.std_vx_brake = 0.0;
    }
    const double v_fwd = estimation::Eskf<double>::h_planar_velocity(eskf_.state()).x();
    // The planar model's yaw rate is the heading's rate, not the body z rate (6 % apart at 20
    // degrees of bank): psi_dot = (sin(roll) w_y + cos(roll) w_z) / cos(pitch).
    const estimation::OdometryInputs<double> in{yaw_rate(), eskf_.specific_force_body().y(),
                                                eskf_.specific_force_body().x(), v_fwd};
    // Learn the speed scale only while GNSS holds the filter's velocity (a fix fused lately).
    if (cfg_.wheel_scale && last_wheel_t_ >= 0 && wheel_.t - last_gnss_fused_t_ <= 0.25) {
      const auto raw = estimation::wheel_odometry<double>(ws, wheel_.t, wheel_.speed, wheel_.steer, in);
      (void)scale_.learn(wheel_.t - last_wheel_t_, v_fwd, raw.v_body.x(), in.a_x);
    }
    last_wheel_t_ = wheel_.t;
    std::array<double, 4> speeds = wheel_.speed;
    for (double& w : speeds) w *= scale_.scale();
    const auto m = estimation::wheel_odometry<double>(ws, wheel_.t, speeds, wheel_.steer, in);
    absorb(eskf_.update_planar_velocity(m));
  }

  /// The rear axle's secant cornering stiffness Fy / alpha at the slip angle its tyre curve
  /// needs for the steady-state force Fy_r at load Fz_r [N/rad]: the odometry's linear relation
  /// alpha = Fy / C then holds on the curve, not only in its linear range (12 % lateral
  /// velocity error at a_y = 7 m/s^2 with the small-angle stiffness). Bisection on the rising
  /// branch; beyond the peak the peak's angle.
  [[nodiscard]] double rear_secant_stiffness(double Fy_r, double Fz_r) const {
    constexpr double a_lin = 0.01;  // [rad], inside the linear range
    const double c_lin = std::max(1e3, rear_tyre_.forces(0.0, a_lin, Fz_r).Fy / a_lin);
    const double target = std::abs(Fy_r);
    if (!(target > 0.05 * c_lin * a_lin) || !std::isfinite(target)) return c_lin;  // linear range
    // 20 halvings: 0.2 rad / 2^20 = 2e-7 rad, far below the odometry's 30 % slip std dev; the
    // loop runs at the wheel rate, so no more magic-formula calls than that.
    double lo = 0.0, hi = 0.2;  // [rad]; the peak is well inside 0.2 for racing slicks
    for (int i = 0; i < 20; ++i) {
      const double mid = 0.5 * (lo + hi);
      if (rear_tyre_.forces(0.0, mid, Fz_r).Fy < target) lo = mid;
      else hi = mid;
    }
    return std::max(1e3, target / hi);
  }

  /// Heading rate from the bias-corrected body rates and the estimated roll and pitch [rad/s].
  [[nodiscard]] double yaw_rate() const {
    const Eigen::Vector3d e = eskf_.euler();
    const Eigen::Vector3d& w = eskf_.omega_body();
    return (std::sin(e.x()) * w.y() + std::cos(e.x()) * w.z()) / std::cos(e.y());
  }

  void absorb(const estimation::UpdateResult<double>& u) {
    if (!u.fused() || !cfg_.smooth_output) return;
    const auto& dx = eskf_.last_correction();
    smoother_.absorb(dx.segment<2>(estimation::Eskf<double>::kP), dx(estimation::Eskf<double>::kTh + 2));
  }

  void drain(double t_now) {
    GnssFix f;
    for (int rxi = 0; rxi < 2; ++rxi) {
      GnssReceiver& rx = rxi == 0 ? top_ : side_;
      const estimation::GnssSource src = rxi == 0 ? estimation::GnssSource::Top : estimation::GnssSource::Side;
      while (rx.poll(t_now, f)) {
        // Priority needs carrier-phase accuracy: a single-point Top (1 m class) must not keep
        // the primary role over an RTK Side; whatever is active is still fused at its own std dev.
        const bool valid = (f.solution == GnssSolution::Fixed || f.solution == GnssSolution::Float) &&
                           f.p_map.allFinite() && f.v_map.allFinite();
        failover_.report(src, f.t, valid);
        outliers_sent_ += f.outlier ? 1 : 0;
        if (!eskf_.initialised()) {
          if (src == estimation::GnssSource::Top && valid && have_fused_accel_) init_from(f, rx.spec().lever_arm);
          else ++not_initialised_drops_;
          continue;
        }
        const double k = failover_.std_scale(src, f.t);
        if (k <= 0.0) continue;
        const Eigen::Vector3d l = rx.spec().lever_arm;
        const auto up = eskf_.update_position({f.t, f.p_map, l, k * f.p_std});
        if (up.fused() && up.weight > 0.5) last_gnss_fused_t_ = std::max(last_gnss_fused_t_, f.t);
        absorb(up);
        absorb(eskf_.update_velocity({f.t, f.v_map, l, k * f.v_std}));
        absorb(eskf_.update_heading({f.t, f.heading, k * f.heading_std}));
      }
    }
    failover_.tick(t_now);
    if (failover_.num_events() != seen_events_) {
      seen_events_ = failover_.num_events();
      if (eskf_.initialised()) eskf_.reset_gnss_error();
    }
  }

  void init_from(const GnssFix& f, const Eigen::Vector3d& lever) {
    estimation::NominalState<double> x0;
    // Roll and pitch levelled from the fused accelerometer (exact when not accelerating; the
    // prior below covers 0.5 g of horizontal acceleration), yaw from the dual-antenna heading.
    const Eigen::Vector3d& a = last_fused_accel_;
    const double roll = std::atan2(a.y(), a.z()), pitch = std::atan2(-a.x(), std::hypot(a.y(), a.z()));
    x0.q = Eigen::Quaterniond(Eigen::AngleAxisd(f.heading, Eigen::Vector3d::UnitZ()) *
                              Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
                              Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()));
    const Eigen::Matrix3d R = x0.q.toRotationMatrix();
    x0.p = f.p_map - R * lever;
    x0.v = f.v_map;  // the antenna's; its omega x l part (< 0.1 m/s) is inside the prior
    estimation::Eskf<double>::Cov P0 = estimation::Eskf<double>::Cov::Zero();
    Eigen::Matrix<double, estimation::Eskf<double>::kN, 1> d;
    d << f.p_std.array().square().matrix() * 4.0, Eigen::Vector3d::Constant(0.1 * 0.1),
        Eigen::Vector3d(0.1 * 0.1, 0.1 * 0.1, 4.0 * f.heading_std * f.heading_std),
        Eigen::Vector3d::Constant(0.05 * 0.05), Eigen::Vector3d::Constant(1e-3 * 1e-3),
        eskf_.settings().gnss_bias_sigma.array().square().matrix();
    P0.diagonal() = d;
    eskf_.init(f.t, x0, P0);
  }

  SimEstimatorConfig cfg_;
  const track::Track& track_;
  model::VehicleParams params_;
  model::AxleTyre front_tyre_, rear_tyre_;
  estimation::Eskf<double> eskf_;
  estimation::ImuFusion<double, kImus> fusion_;
  estimation::GnssFailover failover_;
  estimation::OutputSmoother smoother_;
  GnssReceiver top_, side_;
  WheelSpeedSensor wheels_;
  estimation::WheelScaleEstimator scale_;
  std::array<ImuModel, kImus> imus_;
  TruthKinematics truth_{};
  double truth_t_ = -1.0;
  WheelSpeedReading wheel_{};
  double last_wheel_t_ = -1.0, last_gnss_fused_t_ = -1e300;
  bool have_wheels_ = false;
  double last_filter_t_ = -1.0;
  double s_hint_ = -1.0;
  double denial_t0_ = -1.0;
  long long outliers_sent_ = 0;
  long long not_initialised_drops_ = 0;
  long long imu_merged_ = 0;
  Eigen::Vector3d last_fused_accel_ = Eigen::Vector3d::Zero();
  bool have_fused_accel_ = false;
  std::size_t seen_events_ = 0;
  Eigen::Vector2d prev_err_ = Eigen::Vector2d::Zero(), prev_raw_err_ = Eigen::Vector2d::Zero();
  bool have_prev_err_ = false;
  SimEstimatorMetrics m_{};
};

}  // namespace ars::sim
