// UKF: exact on linear models, consistent (NEES) on range-bearing, safe on bad input.
#include <catch2/catch.hpp>

#include <Eigen/Dense>
#include <cmath>
#include <limits>
#include <vector>

#include "alloc_counter.hpp"
#include "ars/core/error.hpp"
#include "ars/core/rng.hpp"
#include "ars/core/scalar.hpp"
#include "ars/estimation/ukf.hpp"

using namespace ars::estimation;

namespace {

// Textbook linear Kalman filter, written independently of the UKF.
template <int N, int M>
struct LinearKf {
  Eigen::Matrix<double, N, 1> x;
  Eigen::Matrix<double, N, N> P;
  void predict(const Eigen::Matrix<double, N, N>& F, const Eigen::Matrix<double, N, N>& Q) {
    x = F * x;
    P = F * P * F.transpose() + Q;
  }
  double update(const Eigen::Matrix<double, M, N>& H, const Eigen::Matrix<double, M, M>& R,
                const Eigen::Matrix<double, M, 1>& z) {
    const Eigen::Matrix<double, M, M> S = H * P * H.transpose() + R;
    const Eigen::Matrix<double, N, M> K = P * H.transpose() * S.inverse();
    const Eigen::Matrix<double, M, 1> nu = z - H * x;
    x += K * nu;
    P = (Eigen::Matrix<double, N, N>::Identity() - K * H) * P;
    P = 0.5 * (P + P.transpose());
    return nu.dot(S.inverse() * nu);
  }
};

Eigen::Matrix4d cv_F(double dt) {
  Eigen::Matrix4d F = Eigen::Matrix4d::Identity();
  F(0, 2) = F(1, 3) = dt;
  return F;
}

template <class A, class B>
double rel_err(const A& a, const B& b) {
  return (a - b).cwiseAbs().maxCoeff() / std::max(1.0, b.cwiseAbs().maxCoeff());
}

template <int N>
Eigen::Matrix<double, N, 1> gaussian(ars::Rng& rng, const Eigen::Matrix<double, N, N>& cov) {
  Eigen::Matrix<double, N, 1> w;
  for (int i = 0; i < N; ++i) w[i] = rng.normal();
  return Eigen::Matrix<double, N, N>(cov.llt().matrixL()) * w;
}

// Range and bearing from a sensor at the origin: nonlinear, with an angle component.
struct RangeBearing {
  static constexpr int kNz = 2;
  Eigen::Matrix2d cov = Eigen::Vector2d(0.3 * 0.3, 0.005 * 0.005).asDiagonal();
  template <class D>
  Eigen::Vector2d h(const Eigen::MatrixBase<D>& x) const {
    return {std::hypot(x[0], x[1]), std::atan2(x[1], x[0])};
  }
  const Eigen::Matrix2d& R() const { return cov; }
  Eigen::Vector2d residual(const Eigen::Vector2d& a, const Eigen::Vector2d& b) const {
    return {a[0] - b[0], ars::wrap_angle(a[1] - b[1])};
  }
  template <int Ns>
  Eigen::Vector2d mean(const Eigen::Matrix<double, 2, Ns>& z, const Eigen::Matrix<double, Ns, 1>& w) const {
    double s = 0.0, c = 0.0;
    for (int i = 0; i < Ns; ++i) {
      s += w[i] * std::sin(z(1, i));
      c += w[i] * std::cos(z(1, i));
    }
    return {z.row(0).dot(w.transpose()), std::atan2(s, c)};
  }
};

// 95% two-sided band of chi2_k / runs, by the Wilson-Hilferty cube-root approximation (for
// k = 800 it agrees with tabulated quantiles 723.51 / 880.28 to about 0.05).
std::pair<double, double> chi2_band(int k, int runs) {
  const double z = 1.959963984540054;  // standard normal 97.5% quantile
  const double a = 2.0 / (9.0 * k);
  const auto q = [&](double zz) { return k * std::pow(1.0 - a + zz * std::sqrt(a), 3.0); };
  return {q(-z) / runs, q(z) / runs};
}

}  // namespace

TEST_CASE("UKF on a linear model equals the linear Kalman filter", "[estimation][ukf]") {
  ars::Rng rng(1);
  const ConstantVelocity cv(0.8);
  const PlanarPositionMeasurement pos(0.5, 0.7);
  Ukf<ConstantVelocity, PlanarPositionMeasurement> ukf(cv, pos);
  LinearKf<4, 2> kf;
  kf.x << 120.0, -35.0, 42.0, 3.0;
  kf.P = Eigen::Vector4d(4.0, 9.0, 2.0, 1.0).asDiagonal();
  kf.P(0, 2) = kf.P(2, 0) = 0.5;
  ukf.init(kf.x, kf.P);
  Eigen::Matrix<double, 2, 4> H = Eigen::Matrix<double, 2, 4>::Zero();
  H(0, 0) = H(1, 1) = 1.0;
  double worst = 0.0;
  for (int k = 0; k < 200; ++k) {
    const double dt = rng.uniform(0.01, 0.3);
    REQUIRE(ukf.predict(dt) == UkfStatus::Ok);
    kf.predict(cv_F(dt), cv.Q(dt));
    worst = std::max({worst, rel_err(ukf.x(), kf.x), rel_err(ukf.P(), kf.P)});
    const Eigen::Vector2d z = kf.x.head<2>() + Eigen::Vector2d(rng.normal(0, 1.0), rng.normal(0, 1.0));
    const auto r = ukf.update(z);
    REQUIRE(r.status == UkfStatus::Ok);
    const Eigen::Vector2d nu = z - kf.x.head<2>();
    const Eigen::Matrix2d S = H * kf.P * H.transpose() + pos.R();
    const double nis = kf.update(H, pos.R(), z);
    worst = std::max({worst, rel_err(ukf.x(), kf.x), rel_err(ukf.P(), kf.P), rel_err(r.innovation, nu),
                      rel_err(r.S, S), std::abs(r.nis - nis) / std::max(1.0, nis)});
    CHECK(ukf.P() == ukf.P().transpose());  // kept exactly symmetric
  }
  CHECK(worst < 1e-9);
}

TEST_CASE("UKF on constant acceleration with position+velocity equals the linear KF", "[estimation][ukf]") {
  ars::Rng rng(2);
  const ConstantAcceleration ca(2.0);
  Ukf<ConstantAcceleration, PlanarPositionVelocityMeasurement> ukf(ca, PlanarPositionVelocityMeasurement(0.4, 0.2));
  LinearKf<6, 4> kf;
  kf.x << 10.0, 5.0, 30.0, -2.0, 1.0, 0.5;
  kf.P = Eigen::Matrix<double, 6, 6>::Identity();
  ukf.init(kf.x, kf.P);
  Eigen::Matrix<double, 4, 6> H = Eigen::Matrix<double, 4, 6>::Zero();
  for (int i = 0; i < 4; ++i) H(i, i) = 1.0;
  double worst = 0.0;
  for (int k = 0; k < 100; ++k) {
    const double dt = 0.05;
    Eigen::Matrix<double, 6, 6> F = Eigen::Matrix<double, 6, 6>::Identity();
    for (int a = 0; a < 2; ++a) {
      F(a, a + 2) = F(a + 2, a + 4) = dt;
      F(a, a + 4) = 0.5 * dt * dt;
    }
    REQUIRE(ukf.predict(dt) == UkfStatus::Ok);
    kf.predict(F, ca.Q(dt));
    Eigen::Vector4d z = kf.x.head<4>();
    for (int i = 0; i < 4; ++i) z[i] += rng.normal(0, 0.5);
    REQUIRE(ukf.update(z).ok());
    kf.update(H, ukf.measurement().R(), z);
    worst = std::max({worst, rel_err(ukf.x(), kf.x), rel_err(ukf.P(), kf.P)});
  }
  CHECK(worst < 1e-9);
}

TEST_CASE("UKF accepts a second sensor model on the same state", "[estimation][ukf]") {
  const ConstantVelocity cv(0.5);
  Ukf<ConstantVelocity, PlanarPositionMeasurement> ukf(cv, PlanarPositionMeasurement(0.5, 0.5));
  LinearKf<4, 4> kf;
  kf.x << 1.0, 2.0, 3.0, 4.0;
  kf.P = Eigen::Matrix4d::Identity() * 2.0;
  ukf.init(kf.x, kf.P);
  const PlanarPositionVelocityMeasurement pv(0.3, 0.1);
  const Eigen::Vector4d z(1.5, 1.8, 3.3, 3.9);
  const auto r = ukf.update(pv, z, pv.R());
  REQUIRE(r.ok());
  kf.update(Eigen::Matrix4d::Identity(), pv.R(), z);
  CHECK(rel_err(ukf.x(), kf.x) < 1e-12);
  CHECK(rel_err(ukf.P(), kf.P) < 1e-12);
}

TEST_CASE("UKF range-bearing tracking is consistent: NEES inside the 95% chi2 band", "[estimation][ukf]") {
  // 200 Monte Carlo runs, 60 steps of 0.1 s, truth drawn from the filter's own CV model; the
  // average NEES over runs at each step times 200 is chi2 with 200 * 4 = 800 dof if the filter
  // is consistent (Bar-Shalom et al. 2001, Sec. 5.4.2): band [723.5, 880.3] / 200.
  constexpr int kRuns = 200, kSteps = 60;
  const double dt = 0.1;
  const ConstantVelocity cv(0.5);
  const Eigen::Matrix4d Q = cv.Q(dt);
  const Eigen::Matrix4d P0 = Eigen::Vector4d(4.0, 4.0, 1.0, 1.0).asDiagonal();
  std::vector<double> anees(kSteps, 0.0);
  ars::Rng rng(2024);
  for (int run = 0; run < kRuns; ++run) {
    Eigen::Vector4d truth(60.0, -25.0, -3.0, 9.0);
    Ukf<ConstantVelocity, RangeBearing> ukf(cv, RangeBearing{});
    ukf.init(truth + gaussian<4>(rng, P0), P0);
    for (int k = 0; k < kSteps; ++k) {
      truth = cv_F(dt) * truth + gaussian<4>(rng, Q);
      REQUIRE(ukf.predict(dt) == UkfStatus::Ok);
      Eigen::Vector2d z = RangeBearing{}.h(truth);
      z[0] += 0.3 * rng.normal();
      z[1] += 0.005 * rng.normal();
      REQUIRE(ukf.update(z).ok());
      const Eigen::Vector4d e = truth - ukf.x();
      anees[static_cast<std::size_t>(k)] += e.dot(ukf.P().llt().solve(e)) / kRuns;
    }
  }
  const auto [lo, hi] = chi2_band(4 * kRuns, kRuns);
  CHECK(lo == Approx(723.51 / kRuns).margin(0.002));
  CHECK(hi == Approx(880.28 / kRuns).margin(0.002));
  int inside = 0;
  double mean = 0.0;
  for (double a : anees) {
    inside += (a >= lo && a <= hi) ? 1 : 0;
    mean += a / kSteps;
  }
  INFO("mean ANEES " << mean << ", " << inside << "/" << kSteps << " steps inside [" << lo << ", " << hi << "]");
  // 95% per step by construction; the steps are correlated, so allow a few more outside.
  CHECK(inside >= static_cast<int>(0.9 * kSteps));
  CHECK(mean > lo);
  CHECK(mean < hi);
}

TEST_CASE("UKF bearing residuals wrap across +-pi", "[estimation][ukf]") {
  // Target straight behind the sensor: the sigma points' bearings straddle +-pi. Without the
  // residual/mean hooks the predicted bearing would average to ~0 and the update would explode.
  Ukf<ConstantVelocity, RangeBearing> ukf(ConstantVelocity(0.1), RangeBearing{});
  const Eigen::Vector4d x0(-50.0, 0.0, 0.0, 0.0);
  ukf.init(x0, Eigen::Vector4d(1.0, 1.0, 0.1, 0.1).asDiagonal());
  const Eigen::Vector2d z(50.0, -ars::kPi + 0.002);  // 0.1 m below the x-axis
  const auto r = ukf.update(z);
  REQUIRE(r.ok());
  CHECK(std::abs(r.innovation[1]) < 0.01);
  CHECK(r.nis < 1.0);
  CHECK((ukf.x().head<2>() - x0.head<2>()).norm() < 0.2);
  CHECK(ukf.x()[1] < 0.0);
}

TEST_CASE("UKF prediction through a 2 s gap follows the analytic CV covariance", "[estimation][ukf]") {
  const double q = 1.5;
  const ConstantVelocity cv(q);
  Eigen::Matrix4d P0;
  P0 << 0.5, 0.1, 0.2, 0.0,  //
      0.1, 0.8, 0.0, -0.1,   //
      0.2, 0.0, 0.3, 0.05,   //
      0.0, -0.1, 0.05, 0.4;
  const Eigen::Vector4d x0(10.0, 20.0, 30.0, -5.0);
  Ukf<ConstantVelocity, PlanarPositionMeasurement> ukf(cv, PlanarPositionMeasurement(1.0, 1.0));
  ukf.init(x0, P0);
  double prev_var = P0(0, 0);
  for (int k = 1; k <= 20; ++k) {
    REQUIRE(ukf.predict(0.1) == UkfStatus::Ok);
    const double t = 0.1 * k;
    // Continuous white-noise acceleration: P(t) = F(t) P0 F(t)' + Q(t) however t is split.
    const Eigen::Matrix4d P_exact = cv_F(t) * P0 * cv_F(t).transpose() + cv.Q(t);
    CHECK(rel_err(ukf.P(), P_exact) < 1e-9);
    const double var_x = P0(0, 0) + 2.0 * t * P0(0, 2) + t * t * P0(2, 2) + q * t * t * t / 3.0;
    CHECK(ukf.P()(0, 0) == Approx(var_x).epsilon(1e-12));
    CHECK(ukf.P()(0, 0) > prev_var);
    prev_var = ukf.P()(0, 0);
  }
  CHECK(rel_err(ukf.x(), cv_F(2.0) * x0) < 1e-12);
  // One 2 s step gives the same covariance.
  Ukf<ConstantVelocity, PlanarPositionMeasurement> one(cv, PlanarPositionMeasurement(1.0, 1.0));
  one.init(x0, P0);
  REQUIRE(one.predict(2.0) == UkfStatus::Ok);
  CHECK(rel_err(one.P(), ukf.P()) < 1e-9);
  // And the spread of simulated truths matches it (5000 samples: ~2% standard error on a variance).
  ars::Rng rng(8);
  double sx = 0.0, sy = 0.0;
  const int kSamples = 5000;
  for (int i = 0; i < kSamples; ++i) {
    Eigen::Vector4d x = x0 + gaussian<4>(rng, P0);
    for (int k = 0; k < 20; ++k) x = cv_F(0.1) * x + gaussian<4>(rng, cv.Q(0.1));
    const Eigen::Vector4d e = x - ukf.x();
    sx += e[0] * e[0] / kSamples;
    sy += e[1] * e[1] / kSamples;
  }
  CHECK(sx / ukf.P()(0, 0) == Approx(1.0).margin(0.08));
  CHECK(sy / ukf.P()(1, 1) == Approx(1.0).margin(0.08));
}

TEST_CASE("UKF rejects NaN input and leaves the estimate untouched", "[estimation][ukf]") {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  Ukf<ConstantVelocity, PlanarPositionMeasurement> ukf(ConstantVelocity(1.0), PlanarPositionMeasurement(0.5, 0.5));
  CHECK(ukf.predict(0.1) == UkfStatus::InvalidInput);  // not initialised
  ukf.init(Eigen::Vector4d(1, 2, 3, 4), Eigen::Matrix4d::Identity());
  const Eigen::Vector4d x = ukf.x();
  const Eigen::Matrix4d P = ukf.P();
  CHECK(ukf.predict(nan) == UkfStatus::InvalidInput);
  CHECK(ukf.predict(-0.1) == UkfStatus::InvalidInput);
  CHECK(ukf.predict(std::numeric_limits<double>::infinity()) == UkfStatus::InvalidInput);
  auto r = ukf.update(Eigen::Vector2d(nan, 1.0));
  CHECK(r.status == UkfStatus::InvalidInput);
  CHECK(r.innovation.allFinite());
  CHECK(r.nis == -1.0);
  Eigen::Matrix2d Rbad = Eigen::Matrix2d::Identity();
  Rbad(1, 0) = nan;
  CHECK(ukf.update(Eigen::Vector2d(1.0, 2.0), Rbad).status == UkfStatus::InvalidInput);
  CHECK(ukf.x() == x);
  CHECK(ukf.P() == P);
  CHECK(ukf.predict(0.0) == UkfStatus::Ok);  // dt = 0 is a no-op, not an error
  CHECK(rel_err(ukf.x(), x) < 1e-15);

  Eigen::Matrix4d Pnan = Eigen::Matrix4d::Identity();
  Pnan(2, 2) = nan;
  CHECK_THROWS_AS(ukf.init(Eigen::Vector4d(nan, 0, 0, 0), Eigen::Matrix4d::Identity()), ars::InputError);
  CHECK_THROWS_AS(ukf.init(Eigen::Vector4d::Zero(), Pnan), ars::InputError);
  CHECK_THROWS_AS(ukf.init(Eigen::Vector4d::Zero(), -Eigen::Matrix4d::Identity()), ars::InputError);
  Eigen::Matrix4d Pasym = Eigen::Matrix4d::Identity();
  Pasym(0, 1) = 0.5;
  CHECK_THROWS_AS(ukf.init(Eigen::Vector4d::Zero(), Pasym), ars::InputError);
  CHECK(ukf.x() == x);
}

namespace {
struct ExplodingModel {  // a process model that returns NaN beyond 1 s
  static constexpr int kNx = 2;
  using State = Eigen::Vector2d;
  State predict(const State& x, double dt) const { return dt > 1.0 ? State::Constant(std::nan("")) : x; }
  Eigen::Matrix2d Q(double dt) const { return dt * Eigen::Matrix2d::Identity(); }
};
struct Identity2 {
  static constexpr int kNz = 2;
  template <class D>
  Eigen::Vector2d h(const Eigen::MatrixBase<D>& x) const { return x; }
  Eigen::Matrix2d R() const { return Eigen::Matrix2d::Identity(); }
};
static_assert(ProcessModel<ExplodingModel>);
static_assert(MeasurementModel<Identity2, 2>);
static_assert(!ProcessModel<Identity2>);
}  // namespace

TEST_CASE("UKF reports failures as statuses, never NaN", "[estimation][ukf]") {
  Ukf<ExplodingModel, Identity2> ukf;
  ukf.init(Eigen::Vector2d(1, 2), Eigen::Matrix2d::Identity());
  CHECK(ukf.predict(2.0) == UkfStatus::InvalidInput);
  CHECK(ukf.x() == Eigen::Vector2d(1, 2));
  // A negative definite R makes S indefinite: the Cholesky failure is reported.
  const auto r = ukf.update(Eigen::Vector2d(1, 2), -10.0 * Eigen::Matrix2d::Identity());
  CHECK(r.status == UkfStatus::NotPositiveDefinite);
  CHECK(r.nis == -1.0);
  CHECK(r.S.allFinite());
  CHECK(ukf.P() == Eigen::Matrix2d::Identity());
  // A barely-indefinite R can pass the S factorisation yet break P: still refused, not applied.
  const auto r2 = ukf.update(Eigen::Vector2d(1, 2), -0.999 * Eigen::Matrix2d::Identity());
  CHECK(r2.status == UkfStatus::NotPositiveDefinite);
  CHECK(ukf.P().allFinite());
  CHECK(ukf.x() == Eigen::Vector2d(1, 2));
}

TEST_CASE("UKF chi2 gate rejects outliers without applying them", "[estimation][ukf]") {
  UkfSettings s;
  s.gate_nis = 9.2103;  // chi2_2(0.99)
  Ukf<ConstantVelocity, PlanarPositionMeasurement> ukf(ConstantVelocity(1.0), PlanarPositionMeasurement(0.5, 0.5), s);
  ukf.init(Eigen::Vector4d(0, 0, 10, 0), Eigen::Matrix4d::Identity());
  REQUIRE(ukf.predict(0.1) == UkfStatus::Ok);
  const Eigen::Vector4d x = ukf.x();
  const auto bad = ukf.update(Eigen::Vector2d(8.0, -6.0));
  CHECK(bad.status == UkfStatus::Rejected);
  CHECK(bad.nis > s.gate_nis);
  CHECK(ukf.x() == x);
  const auto good = ukf.update(Eigen::Vector2d(1.2, 0.3));
  CHECK(good.status == UkfStatus::Ok);
  CHECK(good.nis < s.gate_nis);
}

TEST_CASE("UKF settings and model parameters are validated", "[estimation][ukf]") {
  using Filter = Ukf<ConstantVelocity, PlanarPositionMeasurement>;
  const auto with = [](auto mutate) {
    UkfSettings s;
    mutate(s);
    return s;
  };
  CHECK_THROWS_AS(Filter({}, {}, with([](UkfSettings& s) { s.alpha = 0.0; })), ars::InputError);
  CHECK_THROWS_AS(Filter({}, {}, with([](UkfSettings& s) { s.beta = std::nan(""); })), ars::InputError);
  CHECK_THROWS_AS(Filter({}, {}, with([](UkfSettings& s) { s.kappa = -4.0; })), ars::InputError);
  CHECK_THROWS_AS(Filter({}, {}, with([](UkfSettings& s) { s.gate_nis = std::nan(""); })), ars::InputError);
  CHECK_THROWS_AS(ConstantVelocity(-1.0), ars::InputError);
  CHECK_THROWS_AS(ConstantAcceleration(std::nan("")), ars::InputError);
  CHECK_THROWS_AS(PlanarPositionMeasurement(0.0, 1.0), ars::InputError);
  CHECK_THROWS_AS(PlanarPositionVelocityMeasurement(1.0, -1.0), ars::InputError);
  // Default weights: alpha = 1, beta = 2, kappa = 0 -> W0m = 0, W0c = 2, Wi = 1/(2n).
  const Filter f;
  CHECK(f.mean_weights()[0] == 0.0);
  CHECK(f.covariance_weights()[0] == 2.0);
  CHECK(f.mean_weights()[1] == 0.125);
  CHECK(f.mean_weights().sum() == Approx(1.0));
}

TEST_CASE("UKF process noise matrices are the exact discretisations", "[estimation][ukf]") {
  // Q = int_0^dt F(s) G q G' F(s)' ds, integrated numerically (midpoint, 20000 slices).
  const double dt = 0.7, q = 2.0;
  const ConstantAcceleration ca(q);
  Eigen::Matrix<double, 6, 6> Qn = Eigen::Matrix<double, 6, 6>::Zero();
  const int kSlices = 20000;
  for (int i = 0; i < kSlices; ++i) {
    const double s = (i + 0.5) * dt / kSlices;
    Eigen::Matrix<double, 6, 2> g = Eigen::Matrix<double, 6, 2>::Zero();  // F(s) G, G = jerk input
    for (int a = 0; a < 2; ++a) {
      g(a, a) = 0.5 * s * s;
      g(a + 2, a) = s;
      g(a + 4, a) = 1.0;
    }
    Qn += q * g * g.transpose() * (dt / kSlices);
  }
  CHECK(rel_err(ca.Q(dt), Qn) < 1e-8);
  const ConstantVelocity cv(q);
  Eigen::Matrix4d Qv = Eigen::Matrix4d::Zero();
  for (int i = 0; i < kSlices; ++i) {
    const double s = (i + 0.5) * dt / kSlices;
    Eigen::Matrix<double, 4, 2> g = Eigen::Matrix<double, 4, 2>::Zero();
    for (int a = 0; a < 2; ++a) {
      g(a, a) = s;
      g(a + 2, a) = 1.0;
    }
    Qv += q * g * g.transpose() * (dt / kSlices);
  }
  CHECK(rel_err(cv.Q(dt), Qv) < 1e-8);
}

TEST_CASE("UKF predict and update do not allocate", "[estimation][ukf][alloc]") {
  Ukf<ConstantAcceleration, PlanarPositionMeasurement> ukf(ConstantAcceleration(1.0), PlanarPositionMeasurement(0.5, 0.5));
  ukf.init(Eigen::Matrix<double, 6, 1>::Zero(), Eigen::Matrix<double, 6, 6>::Identity());
  Ukf<ConstantVelocity, RangeBearing> rb(ConstantVelocity(1.0), RangeBearing{});
  rb.init(Eigen::Vector4d(50, 5, 1, 0), Eigen::Matrix4d::Identity());
  const long long before = ars::test::allocation_count();
  int ok = 0;
  for (int k = 0; k < 100; ++k) {
    ok += ukf.predict(0.05) == UkfStatus::Ok;
    ok += ukf.update(Eigen::Vector2d(0.1 * k, 0.0)).ok();
    ok += rb.predict(0.05) == UkfStatus::Ok;
    ok += rb.update(Eigen::Vector2d(50.0, 0.1)).ok();
  }
  const long long after = ars::test::allocation_count();
  CHECK(after - before == 0);
  CHECK(ok == 400);
}

namespace {
/// The Singer model without its transition() hook: the Ukf falls back to the sigma points.
struct SingerNoHook {
  static constexpr int kNx = 6;
  using State = Eigen::Matrix<double, 6, 1>;
  SingerAcceleration m;
  [[nodiscard]] State predict(const State& x, double dt) const { return m.predict(x, dt); }
  [[nodiscard]] Eigen::Matrix<double, 6, 6> Q(double dt) const { return m.Q(dt); }
};
}  // namespace

TEST_CASE("UKF linear time update equals the unscented one on the Singer model", "[estimation][ukf]") {
  // The unscented transform is exact for a linear map, so x' = F x, P' = F P F' + Q must agree
  // with the sigma-point update to rounding (1e-9 relative on O(10) entries), through many
  // predict/update cycles and both Taylor branches of the model (dt / tau below and above 1e-2).
  const SingerAcceleration model(10.0, 2.0);
  Ukf<SingerAcceleration, PlanarPositionMeasurement> fast(model, PlanarPositionMeasurement(0.3, 0.3));
  Ukf<SingerNoHook, PlanarPositionMeasurement> ref(SingerNoHook{model}, PlanarPositionMeasurement(0.3, 0.3));
  Eigen::Matrix<double, 6, 1> x0;
  x0 << 10.0, -3.0, 40.0, 2.0, -5.0, 1.0;
  Eigen::Matrix<double, 6, 6> P0 = Eigen::Matrix<double, 6, 6>::Identity();
  P0(0, 2) = P0(2, 0) = 0.3;
  fast.init(x0, P0);
  ref.init(x0, P0);
  ars::Rng rng(5);
  for (int k = 0; k < 50; ++k) {
    const double dt = k % 2 == 0 ? 0.01 : 0.05;
    REQUIRE(fast.predict(dt) == UkfStatus::Ok);
    REQUIRE(ref.predict(dt) == UkfStatus::Ok);
    CHECK((fast.x() - ref.x()).cwiseAbs().maxCoeff() <= 1e-9 * (1.0 + ref.x().cwiseAbs().maxCoeff()));
    CHECK((fast.P() - ref.P()).cwiseAbs().maxCoeff() <= 1e-9 * (1.0 + ref.P().cwiseAbs().maxCoeff()));
    const Eigen::Vector2d z(10.0 + 40.0 * 0.03 * k + rng.normal(0.0, 0.3), -3.0 + rng.normal(0.0, 0.3));
    REQUIRE(fast.update(z).ok());
    REQUIRE(ref.update(z).ok());
  }
  // And F is the matrix of predict().
  const auto F = model.transition(0.05);
  CHECK((F * x0 - model.predict(x0, 0.05)).cwiseAbs().maxCoeff() < 1e-12);
}
