#pragma once
/// @file ukf.hpp
/// Unscented Kalman filter with the scaled sigma-point set of Wan & van der Merwe 2000, "The
/// unscented Kalman filter for nonlinear estimation" (IEEE AS-SPCC), Sec. 3, eq. (15), run in
/// the additive-noise form the paper notes for noise that enters linearly: process noise Q(dt)
/// is added to the predicted covariance, R to the innovation covariance, so the sigma points
/// span only the state (2 n + 1 of them).
///
/// Every size is fixed at compile time: predict() and update() never touch the heap.
/// Real-time paths return statuses (no exceptions); init() and the constructors are setup-time
/// and throw ars::InputError.
///
/// Models are policies checked by concepts, not virtual bases:
///   Process model M:  static constexpr int kNx; using State = Eigen::Matrix<double, kNx, 1>;
///                     State predict(const State&, double dt) const;
///                     Eigen::Matrix<double, kNx, kNx> Q(double dt) const;
///   Measurement Z:    static constexpr int kNz; Eigen::Matrix<double, kNz, 1> h(const State&) const;
///                     Eigen::Matrix<double, kNz, kNz> R() const;
/// and, optionally, on either: residual(a, b) (a "minus" b, e.g. wrapping angles), mean(points,
/// weights) (e.g. a circular mean for an angle), and on the process model add(x, dx) (x "plus"
/// dx) and, for a linear model, transition(dt) (F with predict(x, dt) == F x): the time update
/// is then x' = F x, P' = F P F' + Q, which the unscented transform reproduces exactly for a
/// linear map (the sigma points' weighted mean is F x and their weighted spread F P F') at a
/// fraction of the cost (no Cholesky, no 2 n + 1 propagations). Absent hooks default to plain vector arithmetic; StateSpace<M> / MeasurementSpace<Z>
/// can also be specialised without touching the model types.
#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <concepts>
#include <limits>
#include <string>
#include <utility>

#include "ars/core/error.hpp"
#include "ars/core/range_check.hpp"

namespace ars::estimation {

template <class M>
concept ProcessModel = requires(const M& m, const typename M::State& x, double dt) {
  requires M::kNx > 0;
  requires std::same_as<typename M::State, Eigen::Matrix<double, M::kNx, 1>>;
  { m.predict(x, dt) } -> std::convertible_to<typename M::State>;
  { m.Q(dt) } -> std::convertible_to<Eigen::Matrix<double, M::kNx, M::kNx>>;
};

template <class Z, int Nx>
concept MeasurementModel = requires(const Z& z, const Eigen::Matrix<double, Nx, 1>& x) {
  requires Z::kNz > 0;
  { z.h(x) } -> std::convertible_to<Eigen::Matrix<double, Z::kNz, 1>>;
  { z.R() } -> std::convertible_to<Eigen::Matrix<double, Z::kNz, Z::kNz>>;
};

namespace detail {
/// Vector-space operations of a model with N-vectors, taken from its optional hooks.
template <class T, int N>
struct SpaceOps {
  using Vec = Eigen::Matrix<double, N, 1>;
  static Vec residual(const T& t, const Vec& a, const Vec& b) {
    if constexpr (requires { { t.residual(a, b) } -> std::convertible_to<Vec>; }) return t.residual(a, b);
    else return a - b;
  }
  template <int Ns>
  static Vec mean(const T& t, const Eigen::Matrix<double, N, Ns>& pts,
                  const Eigen::Matrix<double, Ns, 1>& w) {
    if constexpr (requires { { t.mean(pts, w) } -> std::convertible_to<Vec>; }) return t.mean(pts, w);
    else return pts * w;
  }
  static Vec add(const T& t, const Vec& x, const Vec& dx) {
    if constexpr (requires { { t.add(x, dx) } -> std::convertible_to<Vec>; }) return t.add(x, dx);
    else return x + dx;
  }
};
}  // namespace detail

/// State-space operations of process model M (specialise to override the member hooks).
template <class M>
struct StateSpace : detail::SpaceOps<M, M::kNx> {};
/// Measurement-space operations of measurement model Z (residual and mean; add is unused).
template <class Z>
struct MeasurementSpace : detail::SpaceOps<Z, Z::kNz> {};

/// Sigma-point scaling (Wan & van der Merwe 2000, eq. (15)): lambda = alpha^2 (n + kappa) - n.
/// alpha = 1 (not the paper's example 1e-3): with kappa = 0 it gives lambda = 0, W0_m = 0,
/// W0_c = 2 and all other weights 1/(2n), so no large weights cancel. alpha = 1e-3 makes
/// W0_m = 1 - 1/alpha^2 ~ -1e6 and the weighted sums lose ~6 digits: on the linear CV test
/// (positions ~100 m) it strays 6e-7 from the exact Kalman filter against 1e-12 for alpha = 1,
/// with nothing gained on the mildly nonlinear models used here. The points sit at +-sqrt(n)
/// sigma. beta = 2 is optimal for a Gaussian prior (ibid.); kappa = 0.
struct UkfSettings {
  double alpha = 1.0;
  double beta = 2.0;
  double kappa = 0.0;
  /// Chi-square gate on the NIS: an update with NIS above this is Rejected and not applied.
  /// +inf disables it. E.g. 9.2103 = chi2_2(0.99) for a 2D position, 13.2767 = chi2_4(0.99).
  double gate_nis = std::numeric_limits<double>::infinity();

  /// The range table, into rc (names prefixed by `prefix` where a larger struct holds this one);
  /// n_state > 0 adds the filter's condition alpha^2 (n + kappa) > 0 for that state size. Only
  /// finiteness, alpha > 0 and gate_nis > 0 were checked; the bounds are assumed: alpha in
  /// 1e-4 .. 10 (Wan & van der Merwe's 1e-4 .. 1, and spread beyond sqrt(n)), beta and kappa
  /// within +-100 (2 and 0 are the usual), a gate from 1e-6 to +inf (none).
  void check(RangeCheck& rc, int n_state = 0, const std::string& prefix = {}) const {
    const auto n = [&](const char* f) { return prefix + f; };
    rc(n("alpha").c_str(), alpha, 1e-4, 10.0)(n("beta").c_str(), beta, -100.0, 100.0)(n("kappa").c_str(), kappa, -100.0, 100.0)(
        n("gate_nis").c_str(), gate_nis, 1e-6, std::numeric_limits<double>::infinity());
    if (n_state > 0 && !(alpha * alpha * (n_state + kappa) > 0.0))
      rc.fail(n("alpha") + "^2 (n + " + n("kappa") + ") = " + std::to_string(alpha * alpha * (n_state + kappa)) +
              " must be > 0 for n = " + std::to_string(n_state));
  }
  /// Throws InputError naming every field outside its range (n_state as in check()).
  void validate(int n_state = 0) const {
    RangeCheck rc;
    check(rc, n_state);
    if (!rc.ok()) throw InputError("UkfSettings: " + rc.errors());
  }
};

enum class UkfStatus {
  Ok,
  NotPositiveDefinite,  ///< a Cholesky factorisation failed (P, S or the updated P); not applied
  Rejected,             ///< NIS above the gate; not applied
  InvalidInput,         ///< NaN/inf in z, R or dt, dt < 0, not initialised, or the model
                        ///< produced NaN/inf; not applied
};

template <int Nz>
struct UkfUpdateResult {
  UkfStatus status = UkfStatus::InvalidInput;
  /// z - z_hat (through the residual hook)
  Eigen::Matrix<double, Nz, 1> innovation = Eigen::Matrix<double, Nz, 1>::Zero();
  /// innovation covariance
  Eigen::Matrix<double, Nz, Nz> S = Eigen::Matrix<double, Nz, Nz>::Zero();
  /// innovation' S^-1 innovation (Ok and Rejected); -1 where it could not be computed, so that
  /// no NaN ever leaves the filter.
  double nis = -1.0;
  [[nodiscard]] bool ok() const { return status == UkfStatus::Ok; }
};

template <ProcessModel Model, MeasurementModel<Model::kNx> Measurement>
class Ukf {
 public:
  static constexpr int kNx = Model::kNx;
  static constexpr int kNz = Measurement::kNz;
  static constexpr int kNs = 2 * kNx + 1;
  using State = typename Model::State;
  using Cov = Eigen::Matrix<double, kNx, kNx>;
  using MeasVec = Eigen::Matrix<double, kNz, 1>;
  using MeasCov = Eigen::Matrix<double, kNz, kNz>;
  using Result = UkfUpdateResult<kNz>;
  using Weights = Eigen::Matrix<double, kNs, 1>;

  explicit Ukf(Model model = {}, Measurement meas = {}, const UkfSettings& s = {})
      : model_(std::move(model)), meas_(std::move(meas)), s_(s) {
    s.validate(kNx);
    constexpr double n = kNx;
    const double lambda = s.alpha * s.alpha * (n + s.kappa) - n;
    gamma_ = std::sqrt(n + lambda);
    wm_.setConstant(1.0 / (2.0 * (n + lambda)));
    wc_ = wm_;
    wm_[0] = lambda / (n + lambda);
    wc_[0] = lambda / (n + lambda) + (1.0 - s.alpha * s.alpha + s.beta);
  }

  /// Sets the estimate; throws InputError unless x is finite and P finite, symmetric (to 1e-9
  /// relative) and positive definite.
  void init(const State& x, const Cov& P) {
    if (!x.allFinite()) throw InputError("Ukf::init: state has NaN/inf");
    if (!P.allFinite()) throw InputError("Ukf::init: covariance has NaN/inf");
    if ((P - P.transpose()).cwiseAbs().maxCoeff() > 1e-9 * std::max(1.0, P.cwiseAbs().maxCoeff()))
      throw InputError("Ukf::init: covariance is not symmetric");
    const Cov Ps = 0.5 * (P + P.transpose());
    if (Eigen::LLT<Cov>(Ps).info() != Eigen::Success)
      throw InputError("Ukf::init: covariance is not positive definite");
    x_ = x;
    P_ = Ps;
    initialised_ = true;
  }

  /// Time update over dt >= 0 [s] (Wan & van der Merwe 2000, Sec. 3, time-update equations,
  /// additive Q). On any failure the estimate is left unchanged.
  UkfStatus predict(double dt) {
    if (!initialised_ || !std::isfinite(dt) || dt < 0.0) return UkfStatus::InvalidInput;
    if constexpr (requires { { model_.transition(dt) } -> std::convertible_to<Cov>; }) {
      const Cov F = model_.transition(dt);
      Cov P = model_.Q(dt);
      if (!F.allFinite() || !P.allFinite()) return UkfStatus::InvalidInput;
      P.noalias() += F * P_ * F.transpose();
      return commit(F * x_, P) ? UkfStatus::Ok : UkfStatus::NotPositiveDefinite;
    }
    SigmaPoints X;
    if (!sigma_points(X)) return UkfStatus::NotPositiveDefinite;
    SigmaPoints Y;
    for (int i = 0; i < kNs; ++i) Y.col(i) = model_.predict(State(X.col(i)), dt);
    if (!Y.allFinite()) return UkfStatus::InvalidInput;
    const State xm = Ops::mean(model_, Y, wm_);
    Cov P = model_.Q(dt);
    if (!xm.allFinite() || !P.allFinite()) return UkfStatus::InvalidInput;
    for (int i = 0; i < kNs; ++i) {
      const State d = Ops::residual(model_, State(Y.col(i)), xm);
      P.noalias() += wc_[i] * d * d.transpose();
    }
    return commit(xm, P) ? UkfStatus::Ok : UkfStatus::NotPositiveDefinite;
  }

  /// Measurement update with the model's own R().
  Result update(const MeasVec& z) { return update(meas_, z, meas_.R()); }
  /// Measurement update with an explicit R (e.g. a per-detection covariance).
  Result update(const MeasVec& z, const MeasCov& R) { return update(meas_, z, R); }

  /// Update with any other measurement model on the same state (a second sensor).
  template <MeasurementModel<kNx> Z>
  UkfUpdateResult<Z::kNz> update(const Z& meas, const Eigen::Matrix<double, Z::kNz, 1>& z,
                                 const Eigen::Matrix<double, Z::kNz, Z::kNz>& R) {
    constexpr int Nz = Z::kNz;
    using ZVec = Eigen::Matrix<double, Nz, 1>;
    using ZOps = MeasurementSpace<Z>;
    UkfUpdateResult<Nz> r;
    if (!initialised_ || !z.allFinite() || !R.allFinite()) return r;  // InvalidInput
    // Sigma points redrawn from the predicted (x, P): with additive noise the propagated points
    // would miss Q's spread in z_hat and S; redrawing also allows several updates per predict.
    SigmaPoints X;
    if (!sigma_points(X)) {
      r.status = UkfStatus::NotPositiveDefinite;
      return r;
    }
    Eigen::Matrix<double, Nz, kNs> Zs;
    for (int i = 0; i < kNs; ++i) Zs.col(i) = meas.h(State(X.col(i)));
    if (!Zs.allFinite()) return r;
    const ZVec zhat = ZOps::mean(meas, Zs, wm_);
    const ZVec nu = ZOps::residual(meas, z, zhat);
    if (!zhat.allFinite() || !nu.allFinite()) return r;
    // Innovation covariance and cross covariance (ibid., measurement-update equations).
    Eigen::Matrix<double, Nz, Nz> S = 0.5 * (R + R.transpose());
    Eigen::Matrix<double, kNx, Nz> Pxz = Eigen::Matrix<double, kNx, Nz>::Zero();
    for (int i = 0; i < kNs; ++i) {
      const ZVec dz = ZOps::residual(meas, ZVec(Zs.col(i)), zhat);
      const State dx = Ops::residual(model_, State(X.col(i)), x_);
      S.noalias() += wc_[i] * dz * dz.transpose();
      Pxz.noalias() += wc_[i] * dx * dz.transpose();
    }
    S = 0.5 * (S + S.transpose());
    r.innovation = nu;
    r.S = S;
    const Eigen::LLT<Eigen::Matrix<double, Nz, Nz>> llt(S);
    if (llt.info() != Eigen::Success) {
      r.status = UkfStatus::NotPositiveDefinite;
      return r;
    }
    const double nis = r.innovation.dot(llt.solve(r.innovation));
    if (!std::isfinite(nis)) {
      r.status = UkfStatus::NotPositiveDefinite;
      return r;
    }
    r.nis = nis;
    if (r.nis > s_.gate_nis) {
      r.status = UkfStatus::Rejected;
      return r;
    }
    // K = Pxz S^-1, via the factor: K' = S^-1 Pxz' (S symmetric).
    const Eigen::Matrix<double, kNx, Nz> K = llt.solve(Pxz.transpose()).transpose();
    const State x = Ops::add(model_, x_, K * r.innovation);
    const Cov P = P_ - K * S * K.transpose();
    r.status = commit(x, P) ? UkfStatus::Ok : UkfStatus::NotPositiveDefinite;
    return r;
  }

  [[nodiscard]] const State& x() const { return x_; }
  [[nodiscard]] const Cov& P() const { return P_; }
  [[nodiscard]] bool initialised() const { return initialised_; }
  [[nodiscard]] const Model& model() const { return model_; }
  [[nodiscard]] Model& model() { return model_; }
  [[nodiscard]] const Measurement& measurement() const { return meas_; }
  [[nodiscard]] Measurement& measurement() { return meas_; }
  [[nodiscard]] const UkfSettings& settings() const { return s_; }
  [[nodiscard]] const Weights& mean_weights() const { return wm_; }
  [[nodiscard]] const Weights& covariance_weights() const { return wc_; }

 private:
  using SigmaPoints = Eigen::Matrix<double, kNx, kNs>;
  using Ops = StateSpace<Model>;

  // eq. (15): chi_0 = x, chi_i = x + gamma L_i, chi_{n+i} = x - gamma L_i with P = L L'.
  bool sigma_points(SigmaPoints& X) const {
    const Eigen::LLT<Cov> llt(P_);
    if (llt.info() != Eigen::Success) return false;
    const Cov A = gamma_ * Cov(llt.matrixL());
    X.col(0) = x_;
    for (int i = 0; i < kNx; ++i) {
      X.col(1 + i) = Ops::add(model_, x_, State(A.col(i)));
      X.col(1 + kNx + i) = Ops::add(model_, x_, State(-A.col(i)));
    }
    return X.allFinite();
  }

  // Symmetrises and accepts the new estimate only if it is finite and P stays positive definite.
  bool commit(const State& x, const Cov& P) {
    const Cov Ps = 0.5 * (P + P.transpose());
    if (!x.allFinite() || !Ps.allFinite()) return false;
    if (Eigen::LLT<Cov>(Ps).info() != Eigen::Success) return false;
    x_ = x;
    P_ = Ps;
    return true;
  }

  Model model_;
  Measurement meas_;
  UkfSettings s_;
  double gamma_ = 1.0;
  Weights wm_, wc_;
  State x_ = State::Zero();
  Cov P_ = Cov::Identity();
  bool initialised_ = false;
};

// ---------------------------------------------------------------------------------------------
// Point-mass models for opponent tracking in the map frame.

namespace detail {
inline double checked_psd(double q, const char* who) {
  if (!(std::isfinite(q) && q >= 0.0))
    throw InputError(std::string(who) + ": noise spectral density must be finite and >= 0, got " +
                     std::to_string(q));
  return q;
}
}  // namespace detail

/// Constant velocity, state (x, y, vx, vy). Continuous white-noise acceleration of power
/// spectral density q [m^2/s^3] per axis, discretised exactly (Bar-Shalom, Li & Kirubarajan 2001,
/// "Estimation with Applications to Tracking and Navigation", Sec. 6.2.2), per axis:
///   Q = q [dt^3/3  dt^2/2; dt^2/2  dt].
struct ConstantVelocity {
  static constexpr int kNx = 4;
  using State = Eigen::Matrix<double, 4, 1>;
  double q = 1.0;

  ConstantVelocity() = default;
  explicit ConstantVelocity(double accel_psd) : q(detail::checked_psd(accel_psd, "ConstantVelocity")) {}

  [[nodiscard]] State predict(const State& x, double dt) const {
    State y = x;
    y.head<2>() += dt * x.segment<2>(2);
    return y;
  }
  [[nodiscard]] Eigen::Matrix4d Q(double dt) const {
    const double d2 = dt * dt, d3 = d2 * dt;
    Eigen::Matrix4d Qm = Eigen::Matrix4d::Zero();
    for (int a = 0; a < 2; ++a) {
      Qm(a, a) = q * d3 / 3.0;
      Qm(a, a + 2) = Qm(a + 2, a) = q * d2 / 2.0;
      Qm(a + 2, a + 2) = q * dt;
    }
    return Qm;
  }
};

/// Constant acceleration, state (x, y, vx, vy, ax, ay). Continuous white-noise jerk of power
/// spectral density q [m^2/s^5] per axis, discretised exactly (ibid., Sec. 6.2.3), per axis on
/// (p, v, a):
///   Q = q [dt^5/20 dt^4/8 dt^3/6; dt^4/8 dt^3/3 dt^2/2; dt^3/6 dt^2/2 dt].
struct ConstantAcceleration {
  static constexpr int kNx = 6;
  using State = Eigen::Matrix<double, 6, 1>;
  double q = 1.0;

  ConstantAcceleration() = default;
  explicit ConstantAcceleration(double jerk_psd) : q(detail::checked_psd(jerk_psd, "ConstantAcceleration")) {}

  [[nodiscard]] State predict(const State& x, double dt) const {
    State y = x;
    y.head<2>() += dt * x.segment<2>(2) + 0.5 * dt * dt * x.segment<2>(4);
    y.segment<2>(2) += dt * x.segment<2>(4);
    return y;
  }
  [[nodiscard]] Eigen::Matrix<double, 6, 6> Q(double dt) const {
    const double d2 = dt * dt, d3 = d2 * dt, d4 = d3 * dt, d5 = d4 * dt;
    const double blk[3][3] = {{d5 / 20.0, d4 / 8.0, d3 / 6.0}, {d4 / 8.0, d3 / 3.0, d2 / 2.0},
                              {d3 / 6.0, d2 / 2.0, dt}};
    Eigen::Matrix<double, 6, 6> Qm = Eigen::Matrix<double, 6, 6>::Zero();
    for (int a = 0; a < 2; ++a)
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) Qm(2 * i + a, 2 * j + a) = q * blk[i][j];
    return Qm;
  }
};

/// Singer acceleration model, state (x, y, vx, vy, ax, ay): the acceleration decays as a
/// first-order Markov process with time constant tau (Singer 1970, "Estimating optimal tracking
/// filter performance for manned maneuvering targets", IEEE TAES 6(4), eq. (3)), so a coasting
/// track's acceleration fades instead of integrating into the position for seconds. The mean
/// propagates exactly: a' = e a, v' = v + tau (1 - e) a, p' = p + dt v + tau (dt - tau (1 - e)) a
/// with e = exp(-dt / tau). Q is the constant-acceleration model's white-jerk Q (jerk_psd): at a
/// 20 Hz radar cycle dt / tau < 0.03 and Singer's exact Q differs from it at O(dt / tau).
struct SingerAcceleration {
  static constexpr int kNx = 6;
  using State = Eigen::Matrix<double, 6, 1>;
  ConstantAcceleration ca{1.0};
  double tau = 2.0;  ///< [s]

  SingerAcceleration() = default;
  SingerAcceleration(double jerk_psd, double tau_s) : ca(jerk_psd), tau(tau_s) {
    if (!(std::isfinite(tau_s) && tau_s > 0.0))
      throw InputError("SingerAcceleration: tau must be finite and > 0, got " + std::to_string(tau_s));
  }

  [[nodiscard]] State predict(const State& x, double dt) const {
    const double r = dt / tau;
    const double e = std::exp(-r);
    const double g = -tau * std::expm1(-r);  // tau (1 - e) without cancellation
    // dt - g = tau (r + expm1(-r)) cancels for small r: its Taylor series there (next term
    // r^7 / 5040, relative 4e-14 at r = 1e-2).
    const double h = r < 1e-2 ? r * r * (0.5 - r * (1.0 / 6 - r * (1.0 / 24 - r * (1.0 / 120 - r / 720))))
                              : r + std::expm1(-r);
    State y = x;
    y.head<2>() += dt * x.segment<2>(2) + tau * tau * h * x.segment<2>(4);
    y.segment<2>(2) += g * x.segment<2>(4);
    y.segment<2>(4) *= e;
    return y;
  }
  [[nodiscard]] Eigen::Matrix<double, 6, 6> Q(double dt) const { return ca.Q(dt); }
  /// predict() is linear: its matrix, per axis on (p, v, a) [1 dt tau^2 h; 0 1 g; 0 0 e].
  [[nodiscard]] Eigen::Matrix<double, 6, 6> transition(double dt) const {
    const double r = dt / tau, e = std::exp(-r), g = -tau * std::expm1(-r);
    const double h = r < 1e-2 ? r * r * (0.5 - r * (1.0 / 6 - r * (1.0 / 24 - r * (1.0 / 120 - r / 720))))
                              : r + std::expm1(-r);
    Eigen::Matrix<double, 6, 6> F = Eigen::Matrix<double, 6, 6>::Identity();
    for (int a = 0; a < 2; ++a) {
      F(a, 2 + a) = dt;
      F(a, 4 + a) = tau * tau * h;
      F(2 + a, 4 + a) = g;
      F(4 + a, 4 + a) = e;
    }
    return F;
  }
};

namespace detail {
template <int N>
Eigen::Matrix<double, N, N> checked_cov(const Eigen::Matrix<double, N, 1>& sigma, const char* who) {
  for (int i = 0; i < N; ++i)
    if (!(std::isfinite(sigma[i]) && sigma[i] > 0.0))
      throw InputError(std::string(who) + ": standard deviations must be finite and > 0");
  return sigma.cwiseProduct(sigma).asDiagonal();
}
}  // namespace detail

/// Position (x, y) of any state whose first two entries are the map-frame position.
struct PlanarPositionMeasurement {
  static constexpr int kNz = 2;

  PlanarPositionMeasurement() = default;
  PlanarPositionMeasurement(double sigma_x, double sigma_y)
      : cov_(detail::checked_cov<2>(Eigen::Vector2d(sigma_x, sigma_y), "PlanarPositionMeasurement")) {}

  template <class Derived>
  [[nodiscard]] Eigen::Vector2d h(const Eigen::MatrixBase<Derived>& x) const {
    static_assert(Derived::RowsAtCompileTime >= 2, "PlanarPositionMeasurement needs (x, y, ...)");
    return x.template head<2>();
  }
  [[nodiscard]] const Eigen::Matrix2d& R() const { return cov_; }

 private:
  Eigen::Matrix2d cov_ = Eigen::Matrix2d::Identity();
};

/// Position and velocity (x, y, vx, vy) of any state laid out as (x, y, vx, vy, ...).
struct PlanarPositionVelocityMeasurement {
  static constexpr int kNz = 4;

  PlanarPositionVelocityMeasurement() = default;
  PlanarPositionVelocityMeasurement(double sigma_pos, double sigma_vel)
      : cov_(detail::checked_cov<4>(Eigen::Vector4d(sigma_pos, sigma_pos, sigma_vel, sigma_vel),
                                  "PlanarPositionVelocityMeasurement")) {}

  template <class Derived>
  [[nodiscard]] Eigen::Vector4d h(const Eigen::MatrixBase<Derived>& x) const {
    static_assert(Derived::RowsAtCompileTime >= 4, "PlanarPositionVelocityMeasurement needs (x, y, vx, vy, ...)");
    return x.template head<4>();
  }
  [[nodiscard]] const Eigen::Matrix4d& R() const { return cov_; }

 private:
  Eigen::Matrix4d cov_ = Eigen::Matrix4d::Identity();
};

using CvPositionUkf = Ukf<ConstantVelocity, PlanarPositionMeasurement>;
using CaPositionUkf = Ukf<ConstantAcceleration, PlanarPositionMeasurement>;

}  // namespace ars::estimation
