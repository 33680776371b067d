// IMQ weight and thresholds (paper, sec. "State Estimation"), the GNSS failover state machine,
// IMU fusion of rigidly mounted units, single-track wheel odometry against the dynamic model.
#include <catch2/catch.hpp>

#include <cmath>
#include <limits>

#include "ars/core/scalar.hpp"
#include "ars/estimation/failover.hpp"
#include "ars/estimation/imq.hpp"
#include "ars/estimation/imu_fusion.hpp"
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
  auto m = wheel_odometry<double>(s, 0.0, {50.0, 50.0, 50.5, 50.5}, 0.0, 0.0, 0.0);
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
  m = wheel_odometry<double>(s, 0.0, {uf, uf, ur, ur}, x[DynState::delta], x[DynState::r], out.ay);
  INFO("vy model " << x[DynState::vy] << " odometry " << m.v_body.y() << " std " << m.stddev.y());
  CHECK(std::abs(x[DynState::vy]) > 0.05);  // a real slip to measure
  CHECK(std::abs(m.v_body.y() - x[DynState::vy]) < m.stddev.y());
  CHECK(std::abs(m.v_body.x() - x[DynState::vx]) < m.stddev.x());
}
