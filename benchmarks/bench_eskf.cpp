// ESKF per-cycle costs (issue 4 targets: IMU propagation <= 2 us, GNSS update <= 5 us on one
// core): one 18-state propagation with a fused IMU sample, one GNSS position / velocity /
// heading update, one wheel-odometry update, and the IMU fusion of three units.
#include <benchmark/benchmark.h>

#include <cmath>

#include "ars/core/scalar.hpp"
#include "ars/estimation/eskf.hpp"
#include "ars/estimation/imu_fusion.hpp"

namespace {
using ars::estimation::Eskf;
using ars::estimation::NominalState;

template <typename T>
Eskf<T> make_filter() {
  Eskf<T> f;
  NominalState<T> x;
  x.v = ars::estimation::Vec3<T>(T(60), T(1), T(0));
  f.init(0.0, x, Eskf<T>::Cov::Identity() * T(0.01));
  return f;
}

template <typename T>
void BM_Propagate(benchmark::State& st) {
  Eskf<T> f = make_filter<T>();
  ars::estimation::ImuSample<T> s;
  s.gyro = ars::estimation::Vec3<T>(T(0.01), T(-0.02), T(0.3));
  s.accel = ars::estimation::Vec3<T>(T(1.0), T(20.0), T(9.9));
  double t = 0.0;
  for (auto _ : st) {
    t += 0.005;
    s.t = t;
    benchmark::DoNotOptimize(f.propagate(s));
  }
}
BENCHMARK_TEMPLATE(BM_Propagate, double);
BENCHMARK_TEMPLATE(BM_Propagate, float);

/// A GNSS position update, fused 40 ms late (history lookup included), between propagations.
template <typename T>
void BM_GnssPosition(benchmark::State& st) {
  Eskf<T> f = make_filter<T>();
  ars::estimation::ImuSample<T> s;
  s.accel = ars::estimation::Vec3<T>(T(0), T(0), T(9.80665));
  ars::estimation::PositionMeasurement<T> m;
  m.lever_arm = ars::estimation::Vec3<T>(T(-0.3), T(0), T(0.9));
  double t = 0.0;
  for (auto _ : st) {
    st.PauseTiming();
    t += 0.05;
    s.t = t;
    (void)f.propagate(s);
    m.t = t - 0.04 < 0 ? t : t - 0.04;
    m.p_map = f.state().p + ars::estimation::Vec3<T>(T(0.01), T(-0.01), T(0.3));
    st.ResumeTiming();
    benchmark::DoNotOptimize(f.update_position(m));
  }
}
BENCHMARK_TEMPLATE(BM_GnssPosition, double);
BENCHMARK_TEMPLATE(BM_GnssPosition, float);

/// The whole 20 Hz GNSS epoch: position, velocity and heading.
void BM_GnssEpoch(benchmark::State& st) {
  Eskf<double> f = make_filter<double>();
  ars::estimation::ImuSample<double> s;
  s.accel = Eigen::Vector3d(0, 0, 9.80665);
  ars::estimation::PositionMeasurement<double> p;
  ars::estimation::VelocityMeasurement<double> v;
  ars::estimation::HeadingMeasurement<double> h;
  double t = 0.0;
  for (auto _ : st) {
    st.PauseTiming();
    t += 0.05;
    s.t = t;
    (void)f.propagate(s);
    p.t = v.t = h.t = t;
    p.p_map = f.state().p + Eigen::Vector3d(0.01, 0, 0);
    v.v_map = f.state().v;
    h.yaw = f.yaw() + 0.001;
    st.ResumeTiming();
    benchmark::DoNotOptimize(f.update_position(p));
    benchmark::DoNotOptimize(f.update_velocity(v));
    benchmark::DoNotOptimize(f.update_heading(h));
  }
}
BENCHMARK(BM_GnssEpoch);

void BM_WheelOdometryUpdate(benchmark::State& st) {
  Eskf<double> f = make_filter<double>();
  ars::estimation::ImuSample<double> s;
  s.accel = Eigen::Vector3d(0, 0, 9.80665);
  ars::estimation::BodyVelocityMeasurement<double> w;
  w.v_body = Eigen::Vector3d(60.1, 0.9, 0);
  double t = 0.0;
  for (auto _ : st) {
    st.PauseTiming();
    t += 0.01;
    s.t = w.t = t;
    (void)f.propagate(s);
    st.ResumeTiming();
    benchmark::DoNotOptimize(f.update_planar_velocity(w));
  }
}
BENCHMARK(BM_WheelOdometryUpdate);

void BM_ImuFusion3(benchmark::State& st) {
  std::array<ars::estimation::ImuMount<double>, 3> m;
  m[1].lever_arm = Eigen::Vector3d(0.3, 0.2, 0.1);
  m[2].R_body_imu = Eigen::AngleAxisd(ars::kPi, Eigen::Vector3d::UnitX()).toRotationMatrix();
  ars::estimation::ImuFusion<double, 3> fus(m);
  double t = 0.0;
  int i = 0;
  for (auto _ : st) {
    t += 0.001;
    benchmark::DoNotOptimize(fus.add(i, t, Eigen::Vector3d(0.01, 0.02, 0.3), Eigen::Vector3d(1, 20, 9.8)));
    i = (i + 1) % 3;
  }
}
BENCHMARK(BM_ImuFusion3);

}  // namespace
