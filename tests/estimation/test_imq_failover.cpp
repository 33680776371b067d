// IMQ weight and thresholds (paper, sec. "State Estimation"), the GNSS failover state machine,
// IMU fusion of rigidly mounted units, single-track wheel odometry against the dynamic model.
#include <catch2/catch.hpp>

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "ars/core/scalar.hpp"
#include "ars/estimation/failover.hpp"
#include "ars/estimation/imq.hpp"
#include "ars/estimation/imu_fusion.hpp"
#include "ars/estimation/output_smoother.hpp"
#include "ars/estimation/wheel_odometry.hpp"
#include "ars/model/dynamic_single_track.hpp"
#include "ars/model/integrators.hpp"

using namespace ars::estimation;
using ars::kPi;

TEMPLATE_TEST_CASE("IMQ weight: 1 at zero, 1/sqrt(2) at c, decreasing, w^2 r^2 < c^2", "[imq]", float, double) {
  using T = TestType;
  const T c = T(0.75);
  CHECK(imq_weight<T>(T(0), c) == T(1));
  // At |r| = c the definition gives (1 + 1)^(-1/2) exactly.
  CHECK(imq_weight<T>(c * c, c) == Approx(1.0 / std::sqrt(2.0)).epsilon(1e-6));
  T prev = T(2);
  for (int i = 0; i <= 200; ++i) {
    const T r = T(0.1) * T(i);
    const T w = imq_weight<T>(r * r, c);
    CHECK(w > T(0));
    CHECK(w <= T(1));
    CHECK(w < prev);  // strictly decreasing in |r|
    prev = w;
    // The weighted residual w |r| is bounded by c (its supremum as |r| -> inf): an outlier's
    // pull on the state is bounded, unlike the plain Kalman update's.
    CHECK(w * w * r * r < c * c);
  }
  // Far out, w ~ c / |r| (relative error ~ c^2 / (2 r^2) = 5e-5 at r = 100 c).
  const T r = T(75);
  CHECK(imq_weight<T>(r * r, c) == Approx(double(c / r)).epsilon(1e-4));
}

TEST_CASE("IMQ soft thresholds clamp to the paper's ranges", "[imq]") {
  // Position: max(0.75, min(3, v dt)).
  CHECK(imq_threshold_position(0.0, 0.05) == 0.75);
  CHECK(imq_threshold_position(30.0, 0.05) == Approx(1.5));
  CHECK(imq_threshold_position(80.0, 0.05) == 3.0);
  // Orientation: max(pi/36, min(pi/18, omega dt)).
  CHECK(imq_threshold_orientation(0.0, 0.05) == Approx(kPi / 36));
  CHECK(imq_threshold_orientation(2.5, 0.05) == Approx(0.125));
  CHECK(imq_threshold_orientation(10.0, 0.05) == Approx(kPi / 18));
}

TEST_CASE("Failover: Side after 0.5 s without Top, Top back after its hold, smoothed std devs", "[failover]") {
  FailoverSettings s;  // 0.5 s takeover (paper), 1 s hold, 1.5 s blend, x10 inflation
  GnssFailover f(s);
  double t_side = -1, t_top = -1;
  for (int k = 0; k <= 600; ++k) {  // 20 Hz fixes for 30 s
    const double t = 0.05 * k;
    const bool top_valid = t < 10.0 || t >= 15.0;
    if (top_valid) f.report(GnssSource::Top, t, true);
    f.report(GnssSource::Side, t, true);
    f.tick(t);
    if (t_side < 0 && f.active() == GnssSource::Side) t_side = t;
    if (t_side > 0 && t_top < 0 && f.active() == GnssSource::Top) t_top = t;
  }
  // The last Top fix is at 9.95 s: it is lost once 0.5 s passed, i.e. at the first tick > 10.45.
  CHECK(t_side == Approx(10.5));
  // Valid again from 15.0 s; back after the 1 s hold.
  CHECK(t_top == Approx(16.0));
  REQUIRE(f.num_events() == 2);
  CHECK(f.event(0).from == GnssSource::Top);
  CHECK(f.event(0).to == GnssSource::Side);
  CHECK(std::string(f.event(0).reason) == "top_lost");
  CHECK(f.event(1).to == GnssSource::Top);
  CHECK(std::string(f.event(1).reason) == "top_back");
  // After the last switch (16.0 s) Top's std devs start at x10 and ramp linearly to 1 over 1.5 s.
  CHECK(f.std_scale(GnssSource::Top, 16.0) == Approx(10.0));
  CHECK(f.std_scale(GnssSource::Top, 16.75) == Approx(5.5));
  CHECK(f.std_scale(GnssSource::Top, 18.0) == Approx(1.0));
  CHECK(f.std_scale(GnssSource::Side, 18.0) == 0.0);  // the standby receiver is never fused
}

TEST_CASE("Failover: both receivers lost gives None, the first one back takes over", "[failover]") {
  GnssFailover f;
  for (int k = 0; k <= 100; ++k) {
    const double t = 0.05 * k;
    if (t < 2.0) {
      f.report(GnssSource::Top, t, true);
      f.report(GnssSource::Side, t, true);
    } else if (t >= 4.0) {
      f.report(GnssSource::Side, t, true);
    }
    f.tick(t);
  }
  REQUIRE(f.num_events() == 2);
  CHECK(f.event(0).to == GnssSource::None);
  CHECK(f.event(1).to == GnssSource::Side);
  CHECK(f.event(1).t == Approx(4.0));
  CHECK_THROWS_AS(GnssFailover(FailoverSettings{0.0, 1.0, 1.0, 10.0}), ars::InputError);
}

TEST_CASE("IMU fusion: rigidly mounted units give the CoG motion back", "[imu]") {
  // A rigid body spinning at constant omega with CoG specific force f0: a unit at lever arm l
  // measures R_imu_body (f0 + omega x (omega x l)) (omega_dot = 0) and R_imu_body omega.
  const Eigen::Vector3d w(0.1, -0.2, 0.8), f0(1.0, 3.0, 9.5);
  std::array<ImuMount<double>, 2> m;
  m[0].lever_arm = Eigen::Vector3d(0.5, 0.2, -0.1);
  m[1].R_body_imu = Eigen::AngleAxisd(2.0, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  m[1].lever_arm = Eigen::Vector3d(-0.3, 0.4, 0.2);
  m[1].weight = 3.0;
  ImuFusion<double, 2> fus(m);
  std::optional<ImuSample<double>> out;
  for (int k = 0; k < 10; ++k) {
    for (int i = 0; i < 2; ++i) {
      const auto& mi = m[static_cast<std::size_t>(i)];
      const Eigen::Matrix3d Ri = mi.R_body_imu.transpose();
      out = fus.add(i, 0.005 * k + 0.001 * i, Ri * w, Ri * (f0 + w.cross(w.cross(mi.lever_arm))));
    }
  }
  REQUIRE(out);
  // Exact up to rounding: rotation and the centripetal term are removed analytically.
  CHECK((out->gyro - w).norm() < 1e-12);
  CHECK((out->accel - f0).norm() < 1e-12);
  // Bad samples are counted and left out.
  CHECK_FALSE(fus.add(0, 1.0, Eigen::Vector3d(NAN, 0, 0), f0));
  CHECK_FALSE(fus.add(0, 0.0, w, f0));  // older than that unit's last sample
  CHECK_FALSE(fus.add(1, 0.046, w, f0));  // the same time stamp again
  CHECK(fus.rejected(Reject::NonFinite) == 1);
  CHECK(fus.rejected(Reject::TimeBackwards) == 1);
  CHECK(fus.rejected(Reject::Duplicate) == 1);
}

TEST_CASE("Wheel odometry: straight exact, steady turn within its stated std dev of the dynamic model", "[wheel]") {
  WheelOdometrySettings<double> s;
  // Straight, no steering: vx is the mean front wheel speed, vy = 0.
  auto m = wheel_odometry<double>(s, 0.0, {50.0, 50.0, 50.5, 50.5}, 0.0, {});
  CHECK(m.v_body.x() == Approx(50.0));
  CHECK(m.v_body.y() == Approx(0.0).margin(1e-12));

  // Steady cornering of the dynamic single-track model at ~40 m/s: the odometry's lateral
  // velocity from the rear slip angle must agree within the std dev it reports.
  using ars::model::DynamicSingleTrack;
  using ars::model::DynState;
  const DynamicSingleTrack model;
  const auto& p = model.params();
  auto x = model.rolling_state(0, 0, 0, 40.0);
  DynamicSingleTrack::Input<double> u(0.02, 0.25, 0.0);
  for (int k = 0; k < 8000; ++k) x = ars::model::Rk4::step(model, x, u, 1e-3, 4, ars::model::Road{});
  ars::model::DynOutputs<double> out;
  (void)model.derivative(x, u, 4, ars::model::Road{}, nullptr, nullptr, &out);
  s.lf = p.lf;
  s.lr = p.lr;
  s.mass = p.mass;
  const double v = x[DynState::vx];
  const double Fz_r = p.static_load_rear() + 0.5 * p.rho_air * v * v * p.cl_a_rear;
  s.rear_cornering_stiffness = model.rear_tyre().forces(0.0, 0.01, Fz_r).Fy / 0.01;
  const double uf = x[DynState::omega_f] * p.wheel_radius, ur = x[DynState::omega_r] * p.wheel_radius;
  m = wheel_odometry<double>(s, 0.0, {uf, uf, ur, ur}, x[DynState::delta], {x[DynState::r], out.ay, 0.0, 0.0});
  INFO("vy model " << x[DynState::vy] << " odometry " << m.v_body.y() << " std " << m.stddev.y());
  CHECK(std::abs(x[DynState::vy]) > 0.05);  // a real slip to measure
  CHECK(std::abs(m.v_body.y() - x[DynState::vy]) < m.stddev.y());
  CHECK(std::abs(m.v_body.x() - x[DynState::vx]) < m.stddev.x());
}

namespace {
/// The dynamic single-track model driven straight from 50 m/s with pedal and brake held for
/// `seconds`, and the odometry settings the simulator's estimator derives from its parameters.
struct LongitudinalRun {
  ars::model::DynamicSingleTrack::State<double> x;
  double ax;  ///< body longitudinal acceleration = specific force on the flat [m/s^2]
  WheelOdometrySettings<double> s;
};
LongitudinalRun run_longitudinal(double throttle, double brake_pa, double seconds) {
  using ars::model::DynamicSingleTrack;
  using ars::model::DynState;
  const DynamicSingleTrack model;
  const auto& p = model.params();
  auto x = model.rolling_state(0, 0, 0, 50.0);
  const DynamicSingleTrack::Input<double> u(0.0, throttle, brake_pa);
  const int n = static_cast<int>(seconds / 1e-3);
  for (int k = 0; k < n; ++k) x = ars::model::Rk4::step(model, x, u, 1e-3, 5, ars::model::Road{});
  ars::model::DynOutputs<double> out;
  (void)model.derivative(x, u, 5, ars::model::Road{}, nullptr, nullptr, &out);
  WheelOdometrySettings<double> s;
  s.lf = p.lf;
  s.lr = p.lr;
  s.mass = p.mass;
  const double v = x[DynState::vx];
  const double Fz_f = p.static_load_front() + 0.5 * p.rho_air * v * v * p.cl_a_front;
  s.front_slip_stiffness = model.front_tyre().forces(1e-3, 0.0, Fz_f).Fx / 1e-3;
  s.front_spin_inertia = p.Iw_front;
  s.wheel_radius = p.wheel_radius;
  return {x, out.ax, s};
}
}  // namespace

TEST_CASE("Wheel odometry: front spin-up slip removed, braking slip inside the stated std dev", "[wheel]") {
  using ars::model::DynState;
  const double R = ars::model::VehicleParams{}.wheel_radius;
  SECTION("full throttle: the front wheels read slow by I_w a_x / (R^2 C_kappa)") {
    const auto r = run_longitudinal(1.0, 0.0, 1.5);
    REQUIRE(r.ax > 2.0);  // really accelerating
    const double uf = r.x[DynState::omega_f] * R;
    const auto fixed = wheel_odometry<double>(r.s, 0.0, {uf, uf, uf, uf}, 0.0, {0.0, 0.0, r.ax, 0.0});
    auto plain_s = r.s;
    plain_s.front_slip_stiffness = 0.0;
    const auto plain = wheel_odometry<double>(plain_s, 0.0, {uf, uf, uf, uf}, 0.0, {0.0, 0.0, r.ax, 0.0});
    const double e_fixed = std::abs(fixed.v_body.x() - r.x[DynState::vx]);
    const double e_plain = std::abs(plain.v_body.x() - r.x[DynState::vx]);
    INFO("vx " << r.x[DynState::vx] << " plain err " << e_plain << " corrected err " << e_fixed);
    // The uncorrected bias is the few-cm/s drift source (0.3 m over a 6 s GNSS gap); the linear
    // slip model must remove most of it (the tyre is in its linear range at kappa ~ 1e-3).
    CHECK(e_plain > 0.01);
    CHECK(e_fixed < 0.25 * e_plain);
  }
  SECTION("hard braking: the slip is large, and the reported std dev grows to cover it") {
    const double p_max = ars::model::VehicleParams{}.brakes.pressure_max;
    // Short of lock (no ABS in this open-loop run: 4 % slip), then locked (the wheel reads 0).
    for (const double share : {0.25, 0.6}) {
      const auto r = run_longitudinal(0.0, share * p_max, 0.5);
      REQUIRE(r.ax < -5.0);
      const double uf = r.x[DynState::omega_f] * R;
      const double v_ref = r.x[DynState::vx];  // the filter's speed, from the IMU and GNSS
      const auto m = wheel_odometry<double>(r.s, 0.0, {uf, uf, uf, uf}, 0.0, {0.0, 0.0, r.ax, v_ref});
      auto flat_s = r.s;
      flat_s.std_vx_brake = 0.0;
      const auto flat = wheel_odometry<double>(flat_s, 0.0, {uf, uf, uf, uf}, 0.0, {0.0, 0.0, r.ax, v_ref});
      const double e = std::abs(m.v_body.x() - r.x[DynState::vx]);
      INFO("pressure share " << share << ": vx " << r.x[DynState::vx] << " ax " << r.ax << " err " << e << " std "
                             << m.stddev.x() << " without the braking term " << flat.stddev.x());
      CHECK(e > 3.0 * flat.stddev.x());  // the speed-only std dev would report this slip as a fact
      if (share < 0.5) {
        CHECK(e < m.stddev.x());  // rolling with slip: inside one std dev
      } else {
        // Locked: no std dev covers it, but it is > 10 sigma off, and the ESKF's default IMQ
        // weight for wheel odometry (Euclidean, c = 0.5 m/s) leaves under 1e-3 of its
        // information (R / w^2).
        CHECK(e > 10.0 * m.stddev.x());
        const auto imq = EskfSettings<double>{}.imq_wheel;
        REQUIRE(imq.norm == ImqNorm::Euclidean);
        const double w = imq_weight<double>(e * e, imq.c);
        CHECK(w * w < 1e-3);
      }
    }
  }
}

TEST_CASE("Wheel-speed scale: learns a radius error in steady driving, ignores slip phases", "[wheel]") {
  WheelScaleEstimator est;
  const double true_scale = 1.004;  // a 0.4 % larger rolling radius than nominal (tyre growth)
  // Braking, slow and non-finite samples teach nothing.
  CHECK_FALSE(est.learn(0.01, 60.0, 60.0 / 1.05, -8.0));  // braking: slip, not radius
  CHECK_FALSE(est.learn(0.01, 5.0, 5.0 / true_scale, 0.0));
  CHECK_FALSE(est.learn(0.01, NAN, 60.0, 0.0));
  CHECK_FALSE(est.learn(0.0, 60.0, 60.0, 0.0));
  CHECK(est.scale() == 1.0);
  // 60 s of steady driving at 100 Hz: first-order convergence, error e^(-60/3) ~ 2e-9 of 0.4 %.
  for (int k = 0; k < 6000; ++k) REQUIRE(est.learn(0.01, 60.0, 60.0 / true_scale, 0.3));
  CHECK(est.scale() == Approx(true_scale).epsilon(1e-5));
  // A nonsense ratio (a locked wheel) is clamped to the stated bound, never taken at face value.
  WheelScaleEstimator e2(WheelScaleSettings{1.0, 15.0, 0.03, 1.0});
  for (int k = 0; k < 2000; ++k) (void)e2.learn(0.01, 60.0, 20.0, 0.0);
  CHECK(e2.scale() == Approx(1.03).epsilon(1e-6));
  CHECK_THROWS_AS(WheelScaleEstimator(WheelScaleSettings{0.0, 15.0, 0.03, 1.0}), ars::InputError);
}

TEST_CASE("Output smoother: a correction step reaches the consumer rate-limited, then decays exponentially",
          "[smoother]") {
  OutputSmootherSettings st;  // tau 0.3 s, 2 m/s, 0.2 rad/s
  OutputSmoother sm(st);
  // The filter jumps 0.5 m and 0.05 rad at once (GNSS back after a denial).
  sm.absorb(Eigen::Vector2d(0.3, -0.4), 0.05);
  CHECK(sm.position_offset().norm() == Approx(0.5));  // the consumer's pose has not moved yet
  const double dt = 0.01;
  double prev = sm.position_offset().norm(), prev_yaw = sm.yaw_offset();
  double t = 0.0;
  while (sm.position_offset().norm() > 1e-3 && t < 10.0) {
    sm.step(dt);
    t += dt;
    const double now = sm.position_offset().norm();
    // Per tick the consumer's pose moves by at most the rate limit (plus rounding)...
    REQUIRE(prev - now <= st.max_rate_pos * dt + 1e-12);
    REQUIRE(std::abs(prev_yaw - sm.yaw_offset()) <= st.max_rate_yaw * dt + 1e-12);
    REQUIRE(now <= prev);  // ...and only ever towards the filter
    prev = now;
    prev_yaw = sm.yaw_offset();
  }
  // Analytic duration: rate-limited while k * |off| > rate * dt, i.e. down to
  // |off| = 0.02 / (1 - e^(-1/30)) = 0.61 m, so here from the start exponential with tau: 0.5 m
  // to 1 mm takes tau * ln(500) = 1.86 s (within one tick per ~factor of discretisation).
  const double expected = st.tau * std::log(0.5 / 1e-3);
  INFO("decay time " << t << " s, continuous-time " << expected << " s");
  CHECK(t == Approx(expected).margin(0.1));
  CHECK(std::abs(sm.yaw_offset()) < 1e-3 * 0.05 / 0.5 * 5.0);  // the yaw offset decays alike
  // A large step is rate-limited: 5 m at 2 m/s leaves at least 5 - 2 * 0.5 = 4 m after 0.5 s.
  OutputSmoother big(st);
  big.absorb(Eigen::Vector2d(5.0, 0.0), 0.0);
  for (int k = 0; k < 50; ++k) big.step(dt);
  CHECK(big.position_offset().norm() >= 4.0 - 1e-9);
  CHECK_THROWS_AS(OutputSmoother(OutputSmootherSettings{0.0, 2.0, 0.2}), ars::InputError);
}

TEST_CASE("Failover: switches keep counting past the stored events, the newest are kept", "[failover]") {
  // Top valid 1.5 s, silent 1 s, over and over; Side always valid. Each 2.5 s cycle is one
  // top_lost (0.5 s into the silence) and one top_back (after the 1 s return hold).
  GnssFailover f;
  const double dt = 0.05;
  for (int k = 0; k <= static_cast<int>(40 * 2.5 / dt); ++k) {
    const double t = k * dt, phase = std::fmod(t, 2.5);
    f.report(GnssSource::Top, t, phase < 1.5);
    f.report(GnssSource::Side, t, true);
    f.tick(t);
  }
  INFO("switches " << f.num_events());
  CHECK(f.num_events() >= 78);  // 2 per cycle over 40 cycles, the first cycle's loss included
  CHECK(f.num_events() > GnssFailover::kMaxEvents);
  const std::size_t last = f.num_events() - 1;
  CHECK(f.event(last).to == (std::string(f.event(last).reason) == "top_back" ? GnssSource::Top : GnssSource::Side));
  CHECK_NOTHROW(f.event(last + 1 - GnssFailover::kMaxEvents));
  CHECK_THROWS_AS(f.event(0), std::out_of_range);
  CHECK_THROWS_AS(f.event(last + 1), std::out_of_range);
}
