// ESKF: propagation against analytic motion, F and H against finite differences, the paper's
// IMQ-weighted information form, Joseph form with a partial (tilt-frozen) gain, late fixes,
// rejection reasons, no allocation per cycle.
#include <catch2/catch.hpp>

#include <Eigen/Eigenvalues>
#include <cmath>
#include <limits>

#include "alloc_counter.hpp"
#include "ars/core/rng.hpp"
#include "ars/core/scalar.hpp"
#include "ars/estimation/eskf.hpp"

using namespace ars::estimation;
using ars::kGravity;

namespace {

constexpr int N = Eskf<double>::kN;
using Vec18 = Eigen::Matrix<double, N, 1>;

/// x (+) dx with the global angular error (Sola 2017, sec. 7): written here independently of
/// the filter's inject() as the reference definition of the error state.
template <typename T>
NominalState<T> plus(NominalState<T> x, const Eigen::Matrix<T, N, 1>& dx) {
  x.p += dx.template segment<3>(0);
  x.v += dx.template segment<3>(3);
  x.q = (quat_exp<T>(Vec3<T>(dx.template segment<3>(6))) * x.q).normalized();
  x.ba += dx.template segment<3>(9);
  x.bg += dx.template segment<3>(12);
  x.b_gnss += dx.template segment<3>(15);
  return x;
}

/// x1 (-) x0, the inverse of plus.
Vec18 minus(const NominalState<double>& x1, const NominalState<double>& x0) {
  Vec18 d;
  d << x1.p - x0.p, x1.v - x0.v, quat_log<double>(x1.q * x0.q.inverse()), x1.ba - x0.ba, x1.bg - x0.bg,
      x1.b_gnss - x0.b_gnss;
  return d;
}

/// The specific force a perfect IMU at the CoG measures: R^T (a - g), g = (0, 0, -9.80665).
template <typename T>
Vec3<T> specific_force(const Mat3<T>& R_map_body, const Vec3<T>& a_map) {
  return R_map_body.transpose() * (a_map + Vec3<T>(T(0), T(0), T(kGravity)));
}

NominalState<double> random_state(ars::Rng& rng) {
  NominalState<double> x;
  x.p = Eigen::Vector3d(rng.normal(0, 100), rng.normal(0, 100), rng.normal(0, 1));
  x.v = Eigen::Vector3d(rng.normal(40, 10), rng.normal(0, 5), rng.normal(0, 0.5));
  x.q = Eigen::Quaterniond(rotation_zyx<double>(rng.normal(0, 0.2), rng.normal(0, 0.2), rng.uniform(-3, 3)));
  x.ba = Eigen::Vector3d(rng.normal(0, 0.05), rng.normal(0, 0.05), rng.normal(0, 0.05));
  x.bg = Eigen::Vector3d(rng.normal(0, 1e-3), rng.normal(0, 1e-3), rng.normal(0, 1e-3));
  x.b_gnss = Eigen::Vector3d(rng.normal(0, 0.01), rng.normal(0, 0.01), rng.normal(0, 0.01));
  return x;
}

Eskf<double>::Cov random_spd(ars::Rng& rng, double scale) {
  Eigen::Matrix<double, N, N> A;
  for (int i = 0; i < N; ++i)
    for (int j = 0; j < N; ++j) A(i, j) = rng.normal(0, 1);
  return scale * (A * A.transpose() / N + Eskf<double>::Cov::Identity());
}

}  // namespace

TEMPLATE_TEST_CASE("Propagation: constant acceleration is integrated exactly", "[eskf]", float, double) {
  using T = TestType;
  Eskf<T> f;
  NominalState<T> x;
  x.p = Vec3<T>(T(10), T(20), T(1));
  x.v = Vec3<T>(T(30), T(5), T(0));
  x.q = Eigen::Quaternion<T>(rotation_zyx<T>(T(0.1), T(-0.05), T(1.0)));
  f.init(0.0, x, Eskf<T>::Cov::Identity() * T(0.01));
  const Vec3<T> a(T(1.5), T(-0.7), T(0.2));
  ImuSample<T> s;
  s.accel = specific_force<T>(x.q.toRotationMatrix(), a);
  for (int k = 1; k <= 400; ++k) {
    s.t = 0.005 * k;
    REQUIRE(f.propagate(s).fused());
  }
  const T t = T(2);
  const Vec3<T> p_exact = x.p + x.v * t + T(0.5) * a * t * t;
  const Vec3<T> v_exact = x.v + a * t;
  // p += v dt + a dt^2 / 2 is exact for constant a; what is left is rounding over 400 steps
  // (double: ~1e-13 m; float: a few ulps of 100 m, ~1e-5 m, times sqrt(400)).
  const double tol = std::is_same_v<T, float> ? 2e-3 : 1e-9;
  CHECK((f.state().p - p_exact).norm() < tol);
  CHECK((f.state().v - v_exact).norm() < tol);
  // Attitude untouched without rotation; the covariance stays symmetric positive definite.
  CHECK(std::abs(double(f.yaw()) - 1.0) < tol);
  CHECK(f.covariance().ldlt().isPositive());
}

TEST_CASE("Propagation: a constant-rate turn follows the circle, second order in dt", "[eskf]") {
  // Flat circle: speed V along body x, yaw rate w; body acceleration (0, V w, 0).
  const double V = 50.0, w = 0.5, psi0 = 0.3, T_end = 4.0;
  const Eigen::Vector3d p0(5, -3, 0);
  auto run = [&](double dt) {
    Eskf<double> f;
    NominalState<double> x;
    x.p = p0;
    x.q = Eigen::Quaterniond(Eigen::AngleAxisd(psi0, Eigen::Vector3d::UnitZ()));
    x.v = x.q * Eigen::Vector3d(V, 0, 0);
    f.init(0.0, x, Eskf<double>::Cov::Identity() * 0.01);
    ImuSample<double> s;
    s.gyro = Eigen::Vector3d(0, 0, w);
    s.accel = Eigen::Vector3d(0, V * w, kGravity);
    const int n = static_cast<int>(std::lround(T_end / dt));
    for (int k = 1; k <= n; ++k) {
      s.t = dt * k;
      (void)f.propagate(s);
    }
    const double psi = psi0 + w * T_end;
    const Eigen::Vector3d p_exact = p0 + (V / w) * Eigen::Vector3d(std::sin(psi) - std::sin(psi0),
                                                                   -(std::cos(psi) - std::cos(psi0)), 0.0);
    CHECK(std::abs(ars::wrap_angle(f.yaw() - psi)) < 1e-9);  // constant rate: the attitude is exact
    return (f.state().p - p_exact).norm();
  };
  const double e1 = run(0.005), e2 = run(0.0025);
  INFO("errors " << e1 << " " << e2);
  // 200 m of arc in 4 s: the mid-step attitude keeps the error at millimetres, and halving dt
  // divides it by ~4 (second order); a start-of-step attitude would be first order and ~1 m off.
  CHECK(e1 < 0.01);
  CHECK(e1 / e2 > 3.5);
  CHECK(e1 / e2 < 4.5);
}

TEST_CASE("Propagation: F matches finite differences of the nominal propagation", "[eskf]") {
  ars::Rng rng(3);
  for (int trial = 0; trial < 5; ++trial) {
    const NominalState<double> x = random_state(rng);
    ImuSample<double> s;
    s.t = 0.005;
    s.gyro = Eigen::Vector3d(rng.normal(0, 0.3), rng.normal(0, 0.3), rng.normal(0, 0.8));
    s.accel = Eigen::Vector3d(rng.normal(0, 10), rng.normal(0, 10), rng.normal(9.8, 1));
    const double dt = 0.005;
    auto propagated = [&](const NominalState<double>& x0) {
      Eskf<double> f;
      f.init(0.0, x0, Eskf<double>::Cov::Identity());
      (void)f.propagate(s);
      return f.state();
    };
    Eskf<double> f0;
    f0.init(0.0, x, Eskf<double>::Cov::Identity());
    const Eskf<double>::Cov F = f0.transition_matrix(s.gyro, s.accel, dt);
    const NominalState<double> x1 = propagated(x);
    Eskf<double>::Cov Fnum;
    const double eps = 1e-6;
    for (int j = 0; j < N; ++j) {
      const Vec18 e = Vec18::Unit(j) * eps;
      Fnum.col(j) = (minus(propagated(plus(x, e)), x1) - minus(propagated(plus(x, Vec18(-e))), x1)) / (2 * eps);
    }
    // F drops the dt^2 terms of Sola's discretisation (dp/dtheta = -[R a]x dt^2/2 with |a| up to
    // ~25 m/s^2 here: 3e-4; dp/dba = R dt^2/2: 1.3e-5; dv/dbg through the mid-step attitude,
    // R [a]x dt^2/2: 3e-4) and the O(|w| dt) right-Jacobian factor in dtheta/dbg (~4e-3
    // relative of a 5e-3 entry); everything else must agree to the finite-difference error.
    Eskf<double>::Cov diff = Fnum - F;
    CHECK(diff.block<3, 3>(0, 6).cwiseAbs().maxCoeff() < 4e-4);
    CHECK(diff.block<3, 3>(0, 9).cwiseAbs().maxCoeff() < 2e-5);
    CHECK(diff.block<3, 3>(3, 12).cwiseAbs().maxCoeff() < 4e-4);
    CHECK(diff.block<3, 3>(6, 12).cwiseAbs().maxCoeff() < 5e-5);
    diff.block<3, 3>(0, 6).setZero();
    diff.block<3, 3>(0, 9).setZero();
    diff.block<3, 3>(3, 12).setZero();
    diff.block<3, 3>(6, 12).setZero();
    diff.block<3, 3>(0, 12).setZero();  // dp/dbg: dt^3 |a| / 4, ~1e-6
    CHECK(diff.cwiseAbs().maxCoeff() < 1e-6);
    // ...and the dv/dtheta block is far from zero (the check is not vacuous).
    CHECK(F.block<3, 3>(3, 6).cwiseAbs().maxCoeff() > 1e-3);
  }
}

TEST_CASE("Propagation: the block-sparse covariance step equals F P F^T + Q", "[eskf]") {
  ars::Rng rng(5);
  const NominalState<double> x = random_state(rng);
  const Eskf<double>::Cov P = random_spd(rng, 0.01);
  Eskf<double> f;
  f.init(0.0, x, P);
  ImuSample<double> s;
  s.t = 0.008;
  s.gyro = Eigen::Vector3d(0.1, -0.2, 0.7);
  s.accel = Eigen::Vector3d(3, 12, 9.5);
  const Eskf<double>::Cov F = f.transition_matrix(s.gyro, s.accel, 0.008);
  Eskf<double>::Cov expected = F * P * F.transpose();
  expected.diagonal() += f.process_noise_diagonal(0.008);
  (void)f.propagate(s);
  CHECK((f.covariance() - expected).cwiseAbs().maxCoeff() < 1e-14);
}

TEST_CASE("Measurement Jacobians match finite differences", "[eskf]") {
  ars::Rng rng(11);
  for (int trial = 0; trial < 5; ++trial) {
    const NominalState<double> x = random_state(rng);
    const Eigen::Vector3d l(rng.normal(0, 1), rng.normal(0, 1), rng.normal(0, 1));
    const Eigen::Vector3d gyro(rng.normal(0, 0.5), rng.normal(0, 0.5), rng.normal(0, 1));
    Eigen::Matrix<double, 3, N> Hp, Hv, Hw, Np, Nv, Nw;
    Eigen::Matrix<double, 1, N> Hh, Nh;
    (void)Eskf<double>::h_position(x, l, &Hp);
    (void)Eskf<double>::h_velocity(x, gyro, l, &Hv);
    (void)Eskf<double>::h_heading(x, &Hh);
    (void)Eskf<double>::h_planar_velocity(x, &Hw);
    const double eps = 1e-6;
    for (int j = 0; j < N; ++j) {
      const Vec18 e = Vec18::Unit(j) * eps;
      const auto xp = plus(x, e), xm = plus(x, Vec18(-e));
      Np.col(j) = (Eskf<double>::h_position(xp, l) - Eskf<double>::h_position(xm, l)) / (2 * eps);
      Nv.col(j) = (Eskf<double>::h_velocity(xp, gyro, l) - Eskf<double>::h_velocity(xm, gyro, l)) / (2 * eps);
      Nh(j) = ars::wrap_angle(Eskf<double>::h_heading(xp) - Eskf<double>::h_heading(xm)) / (2 * eps);
      Nw.col(j) = (Eskf<double>::h_planar_velocity(xp) - Eskf<double>::h_planar_velocity(xm)) / (2 * eps);
    }
    // Central differences: O(eps^2) truncation times O(1..50) curvature plus ~1e-10/eps rounding.
    CHECK((Hp - Np).cwiseAbs().maxCoeff() < 1e-6);
    CHECK((Hv - Nv).cwiseAbs().maxCoeff() < 1e-6);
    CHECK((Hh - Nh).cwiseAbs().maxCoeff() < 1e-6);
    CHECK((Hw - Nw).cwiseAbs().maxCoeff() < 1e-5);
    CHECK(std::abs(Hh(8)) > 0.5);  // yaw is observed (not a vacuous comparison)
  }
}

TEST_CASE("IMQ update equals the paper's information form: P+^-1 = P^-1 + w^2 H^T R^-1 H, K = w^2 P+ H^T R^-1",
          "[eskf][imq]") {
  ars::Rng rng(17);
  Eskf<double>::Cov P = random_spd(rng, 0.04);
  // Keep the attitude uncorrelated with the measured states so the update moves no angle and
  // the reset Jacobian is exactly I: the comparison is then exact up to rounding.
  P.middleRows<3>(6).setZero();
  P.middleCols<3>(6).setZero();
  P.block<3, 3>(6, 6) = Eigen::Matrix3d::Identity() * 1e-4;
  Eskf<double> f;
  f.init(0.0, random_state(rng), P);
  Eigen::Matrix<double, 3, N> H = Eigen::Matrix<double, 3, N>::Zero();
  H.block<3, 3>(0, 0).setIdentity();
  H.block<3, 3>(0, 15).setIdentity();
  // Noise comparable to the prior, so the weight visibly changes the gain.
  const Eigen::Matrix3d R = Eigen::Vector3d(0.2, 0.3, 0.5).asDiagonal();
  const Eigen::Vector3d r(0.5, -0.3, 0.2);
  const ImqSettings<double> imq{ImqNorm::Euclidean, 0.75, false};
  const auto res = f.weighted_update<3>(r, H, R, imq, 0.75, false);
  REQUIRE(res.fused());
  const double w = 1.0 / std::sqrt(1.0 + r.squaredNorm() / (0.75 * 0.75));
  CHECK(res.weight == Approx(w).epsilon(1e-12));
  const Eskf<double>::Cov info = P.inverse() + w * w * H.transpose() * R.inverse() * H;
  const Eskf<double>::Cov P_post = info.inverse();
  CHECK((f.covariance() - P_post).cwiseAbs().maxCoeff() < 1e-10);
  const Vec18 dx = w * w * P_post * H.transpose() * R.inverse() * r;
  CHECK((f.last_correction() - dx).cwiseAbs().maxCoeff() < 1e-10);
  // With w == 1 the same residual moves the state more (the weight does something).
  Eskf<double> g;
  g.init(0.0, random_state(rng), P);
  (void)g.weighted_update<3>(r, H, R, ImqSettings<double>{ImqNorm::Off, 1.0, false}, 1.0, false);
  CHECK(g.last_correction().head<3>().norm() > 1.2 * f.last_correction().head<3>().norm());
}

TEST_CASE("Joseph form with the tilt-frozen heading gain: the exact covariance, symmetric PSD", "[eskf]") {
  ars::Rng rng(23);
  const Eskf<double>::Cov P = random_spd(rng, 0.01);
  Eskf<double> f;
  const NominalState<double> x = random_state(rng);
  f.init(0.0, x, P);
  Eigen::Matrix<double, 1, N> H;
  (void)Eskf<double>::h_heading(x, &H);
  Eigen::Matrix<double, 1, 1> R, r;
  R(0) = 1e-4;
  r(0) = 1e-9;  // a tiny residual: the reset Jacobian I + [dtheta/2]x is I to 1e-9
  const auto res = f.weighted_update<1>(r, H, R, ImqSettings<double>{ImqNorm::Off, 1.0, false}, 1.0, true);
  REQUIRE(res.fused());
  // Reference: K = P H^T S^-1 with the roll/pitch rows zeroed, then the Joseph form.
  const double S = (H * P * H.transpose())(0) + R(0);
  Eigen::Matrix<double, N, 1> K = P * H.transpose() / S;
  K.segment<2>(6).setZero();
  const Eskf<double>::Cov IKH = Eskf<double>::Cov::Identity() - K * H;
  const Eskf<double>::Cov joseph = IKH * P * IKH.transpose() + K * R * K.transpose();
  CHECK((f.covariance() - joseph).cwiseAbs().maxCoeff() < 1e-10);
  // The short form (I - KH) P is wrong for this gain, by far more than the tolerance above.
  CHECK((IKH * P - joseph).cwiseAbs().maxCoeff() > 1e-7);
  CHECK((f.covariance() - f.covariance().transpose()).cwiseAbs().maxCoeff() == 0.0);  // symmetrised
  Eigen::SelfAdjointEigenSolver<Eskf<double>::Cov> es(f.covariance());
  CHECK(es.eigenvalues().minCoeff() > 0.0);
  // Roll and pitch are left alone by the heading update (ARS2).
  CHECK(f.last_correction()(6) == 0.0);
  CHECK(f.last_correction()(7) == 0.0);
  // ...up to the reset Jacobian of the ~1e-9 rad yaw correction.
  CHECK(f.covariance().block<2, 2>(6, 6).isApprox(P.block<2, 2>(6, 6), 1e-8));
}

namespace {
/// A filter at 60 m/s along x with a 10 cm position prior and vel_var_scale x (1 cm/s)^2 on
/// the velocity (the late-measurement tests run it twice, on time and late).
Eskf<double> moving_filter(double vel_var_scale) {
  Eskf<double> f;
  NominalState<double> x;
  x.v = Eigen::Vector3d(60, 0, 0);
  Eskf<double>::Cov P = Eskf<double>::Cov::Identity() * 1e-4;
  P.block<3, 3>(0, 0) *= 100;
  P.block<3, 3>(3, 3) *= vel_var_scale;
  f.init(0.0, x, P);
  return f;
}
}  // namespace

TEST_CASE("A late GNSS fix is fused against the state of its time stamp", "[eskf]") {
  // Same motion twice: fix fused on time, or 40 ms later (receiver latency). The late one uses
  // the stored state; the two results agree up to the error's transition over the latency.
  auto make = [] { return moving_filter(1.0); };
  ImuSample<double> s;
  s.accel = Eigen::Vector3d(2.0, 0.0, kGravity);
  Eskf<double> a = make(), b = make();
  PositionMeasurement<double> m;
  m.t = 0.1;
  m.p_map = Eigen::Vector3d(60 * 0.1 + 0.01 + 0.15, 0.1, 0.0);  // true position + 15 cm / 10 cm
  m.stddev = Eigen::Vector3d::Constant(0.02);
  for (int k = 1; k <= 28; ++k) {  // 5 ms steps to 0.14 s
    s.t = 0.005 * k;
    (void)a.propagate(s);
    (void)b.propagate(s);
    if (k == 20) REQUIRE(a.update_position(m).fused());
  }
  REQUIRE(b.update_position(m).fused());
  // Without the stored state the late fix would see 60 m/s * 40 ms = 2.4 m of motion as error.
  const double d = (a.state().p - b.state().p).norm();
  INFO("difference " << d);
  CHECK(d < 0.01);
  CHECK((a.state().p - Eigen::Vector3d(60 * 0.14 + 0.0196, 0, 0)).norm() > 0.05);  // it did correct
}

TEST_CASE("A late GNSS epoch (position, then velocity, same stamp) equals the on-time fusion", "[eskf]") {
  // A receiver's epoch arrives 40 ms late as three updates with one time stamp. The second must
  // see the first's correction in the stored state of that time; if it did not, the velocity
  // would be corrected once by the position update's cross-covariance and again by its own
  // residual against the uncorrected past (2.3x too far in the reviewer's reproduction).
  auto make = [] { return moving_filter(25.0); };  // 5 cm/s velocity prior
  ImuSample<double> s;
  s.accel = Eigen::Vector3d(2.0, 0.0, kGravity);
  Eskf<double> a = make(), b = make();
  PositionMeasurement<double> mp;
  mp.t = 0.1;
  mp.p_map = Eigen::Vector3d(60 * 0.1 + 0.01 + 0.12, -0.08, 0.0);
  mp.stddev = Eigen::Vector3d::Constant(0.02);
  VelocityMeasurement<double> mv;
  mv.t = 0.1;
  mv.v_map = Eigen::Vector3d(60.2 + 0.05, 0.03, 0.0);
  mv.stddev = Eigen::Vector3d::Constant(0.02);
  for (int k = 1; k <= 28; ++k) {  // 5 ms steps to 0.14 s; P_pv builds up over the first 0.1 s
    s.t = 0.005 * k;
    (void)a.propagate(s);
    (void)b.propagate(s);
    if (k == 20) {
      REQUIRE(a.update_position(mp).fused());
      REQUIRE(a.update_velocity(mv).fused());
    }
  }
  REQUIRE(b.update_position(mp).fused());
  REQUIRE(b.update_velocity(mv).fused());
  const double dv_on_time = (a.state().v - Eigen::Vector3d(60.28, 0, 0)).norm();
  const double dv = (a.state().v - b.state().v).norm(), dp = (a.state().p - b.state().p).norm();
  INFO("velocity correction " << dv_on_time << " m/s, late minus on-time: v " << dv << " m/s, p " << dp << " m");
  REQUIRE(dv_on_time > 0.02);  // a correction worth comparing
  // What remains is the neglected transition of the error over the 40 ms (dv * dt in position,
  // the covariance used now instead of then): well under 5 % of the correction.
  CHECK(dv < 0.05 * dv_on_time);
  CHECK(dp < 0.005);
}

TEST_CASE("Rejections: each bad sample is counted with its reason and leaves the state alone", "[eskf]") {
  Eskf<double> f;
  ImuSample<double> s;
  s.t = 0.01;
  CHECK(f.propagate(s).reason == Reject::NotInitialised);
  NominalState<double> x;
  x.v = Eigen::Vector3d(10, 0, 0);
  f.init(0.0, x, Eskf<double>::Cov::Identity() * 0.01);
  s.accel = Eigen::Vector3d(0, 0, kGravity);
  for (int k = 1; k <= 100; ++k) {
    s.t = 0.005 * k;
    REQUIRE(f.propagate(s).fused());
  }
  const NominalState<double> before = f.state();
  const Eskf<double>::Cov P_before = f.covariance();
  PositionMeasurement<double> m;
  m.p_map = before.p;
  m.t = 0.45;
  REQUIRE(f.update_position(m).fused());
  const NominalState<double> after_good = f.state();
  const Eskf<double>::Cov P_good = f.covariance();

  ImuSample<double> bad = s;
  bad.t = 0.4;
  CHECK(f.propagate(bad).reason == Reject::TimeBackwards);
  bad.t = 0.5;
  CHECK(f.propagate(bad).reason == Reject::Duplicate);
  bad.t = 0.505;
  bad.gyro.x() = std::numeric_limits<double>::quiet_NaN();
  CHECK(f.propagate(bad).reason == Reject::NonFinite);

  auto pos = [&](double t, double value, double sd) {
    PositionMeasurement<double> q;
    q.t = t;
    q.p_map = before.p + Eigen::Vector3d::Constant(value);
    q.stddev = Eigen::Vector3d::Constant(sd);
    return f.update_position(q).reason;
  };
  CHECK(pos(0.45, 0.0, 0.02) == Reject::Duplicate);
  CHECK(pos(0.44, 0.0, 0.02) == Reject::OutOfOrder);
  CHECK(pos(0.46, std::numeric_limits<double>::quiet_NaN(), 0.02) == Reject::NonFinite);
  CHECK(pos(0.46, 0.0, 0.0) == Reject::BadCovariance);
  CHECK(pos(0.6, 0.0, 0.02) == Reject::Future);
  // Finite but absurd: a 1e200 m jump (the IMQ weight underflows: R / w^2 would be inf and the
  // Joseph form NaN) and a 1e160 m "no fix" std dev sentinel (its square overflows).
  CHECK(pos(0.46, 1e200, 0.02) == Reject::Outlier);
  CHECK(pos(0.46, 0.0, 1e160) == Reject::BadCovariance);
  // A forward jump of the IMU clock beyond max_imu_gap (a glitched stamp) is not integrated.
  bad = s;
  bad.t = 0.5 + 1e9;
  CHECK(f.propagate(bad).reason == Reject::Gap);
  HeadingMeasurement<double> h;
  h.t = -0.2;  // before the stored history (and older than the history window)
  CHECK(f.update_heading(h).reason == Reject::Stale);
  CHECK(f.rejected(Channel::Imu, Reject::TimeBackwards) == 1);
  CHECK(f.rejected(Channel::Imu, Reject::Duplicate) == 1);
  CHECK(f.rejected(Channel::Imu, Reject::NonFinite) == 1);
  CHECK(f.rejected(Channel::Imu, Reject::NotInitialised) == 1);
  CHECK(f.rejected(Channel::Position, Reject::Duplicate) == 1);
  CHECK(f.rejected(Channel::Position, Reject::OutOfOrder) == 1);
  CHECK(f.rejected(Channel::Position, Reject::NonFinite) == 1);
  CHECK(f.rejected(Channel::Position, Reject::BadCovariance) == 2);
  CHECK(f.rejected(Channel::Position, Reject::Outlier) == 1);
  CHECK(f.rejected(Channel::Imu, Reject::Gap) == 1);
  CHECK(f.state().p.allFinite());
  CHECK(f.covariance().allFinite());
  CHECK(f.rejected(Channel::Position, Reject::Future) == 1);
  CHECK(f.rejected(Channel::Heading, Reject::Stale) == 1);
  // Nothing rejected touched the state or the covariance.
  CHECK(f.state().p == after_good.p);
  CHECK(f.state().q.coeffs() == after_good.q.coeffs());
  CHECK(f.covariance() == P_good);
  CHECK(P_good != P_before);
  CHECK(f.time() == 0.5);
}

TEST_CASE("No allocation in propagation and updates", "[eskf][alloc]") {
  Eskf<double> f;
  NominalState<double> x;
  x.v = Eigen::Vector3d(50, 0, 0);
  f.init(0.0, x, Eskf<double>::Cov::Identity() * 0.01);
  ImuSample<double> s;
  s.accel = Eigen::Vector3d(0, 1, kGravity);
  s.gyro = Eigen::Vector3d(0, 0, 0.02);
  PositionMeasurement<double> p;
  VelocityMeasurement<double> v;
  HeadingMeasurement<double> h;
  BodyVelocityMeasurement<double> w;
  const long long before = ars::test::allocation_count();
  int fused = 0;
  for (int k = 1; k <= 200; ++k) {
    s.t = 0.005 * k;
    fused += f.propagate(s).fused();
    if (k % 10 == 0) {
      p.t = v.t = h.t = w.t = s.t;
      p.p_map = f.state().p;
      v.v_map = f.state().v;
      h.yaw = f.yaw();
      w.v_body = Eigen::Vector3d(50, 0, 0);
      fused += f.update_position(p).fused() + f.update_velocity(v).fused() + f.update_heading(h).fused() +
               f.update_planar_velocity(w).fused();
    }
  }
  CHECK(ars::test::allocation_count() - before == 0);
  CHECK(fused == 200 + 4 * 20);
}
