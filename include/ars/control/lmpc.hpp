#pragma once
/// @file lmpc.hpp
/// Lateral linear MPC of ARS2 (paper, sec. ARS2 "lateral control": a linear MPC on the lateral
/// single-track dynamic model of Rajamani with the road's banking).
///
/// Error model (Rajamani, "Vehicle Dynamics and Control", 2nd ed. 2011, sec. 2.5, in axle
/// stiffnesses Cf, Cr = Rajamani's 2 C_alpha), with the bank's in-plane gravity g sin(bank) in
/// this library's ISO 8855 sign (model::Road: a counter-clockwise oval has bank < 0 and pulls left):
/// state x = [e_y, de_y/dt, e_psi, de_psi/dt, delta], input u = delta_cmd,
///
///   e_y''   = -(Cf+Cr)/(m v) e_y' + (Cf+Cr)/m e_psi + (Cr lr - Cf lf)/(m v) e_psi' + Cf/m delta
///             + ((Cr lr - Cf lf)/m - v^2) kappa - g sin(bank) + (Ff0 + Fr0)/m
///   e_psi'' = (Cr lr - Cf lf)/(Iz v) e_y' + (Cf lf - Cr lr)/Iz e_psi - (Cf lf^2 + Cr lr^2)/(Iz v) e_psi'
///             + Cf lf/Iz delta - (Cf lf^2 + Cr lr^2)/Iz kappa - v^2 dkappa/ds + (lf Ff0 - lr Fr0)/Iz
///   delta'  = (u - delta) / tau                       (the steering actuator's first-order lag)
///
/// Rajamani's model has the tyres linear through the origin. Near the grip limit that
/// overestimates the force a slip angle buys, and the MPC then under-steers with a steady offset.
/// Here each axle's Magic Formula is linearised at the slip angle alpha0 the path itself needs at
/// that step (speed, curvature, bank): Fy ~ Fy0 + C (alpha - alpha0), C the tangent stiffness.
/// Ff0, Fr0 above are the offsets Fy0 - C alpha0; on a straight they vanish and the model is
/// Rajamani's exactly. This is the "linearised along the raceline" of the issue: every horizon
/// step has its own (v, kappa, bank) and therefore its own A_k, B_k, c_k.
///
/// Discretisation: exact zero-order hold by a 4th-order Taylor series of exp(A h) on h/2, squared
/// once (error ~ |A h / 2|^5 / 120 ~ 1e-4 at the fastest mode, the actuator lag, for h = 40 ms).
/// Dead time: the commands already sent but not yet applied (transport latency + actuator dead
/// time) are replayed through the model first, so the QP starts at the state its first input
/// will meet (Smith-predictor style delay compensation).
///
/// QP (condensed, inputs only): U = [u_0 .. u_{N-1}],
///   min  sum_k |x_k - x_ref,k|_Q^2 + r_u (u_k - delta_ss,k)^2 + r_du (u_k - u_{k-1})^2
///   s.t. |u_k| <= delta_max, |u_k - u_{k-1}| <= rate_max dt, optionally |e_y,k| <= ey_limit,
/// x_ref,k = [0, 0, e_psi_ss,k, 0, delta_ss,k] the steady-state cornering values (a car on a
/// curve sits at the side-slip angle, so heading error is not driven to zero). Solved with the
/// Goldfarb-Idnani solver (ars/optim/qp.hpp), warm-started from the last active set. The Hessian
/// depends on the speeds along the horizon, so it is re-factorised each step (O(N^3), N = 40:
/// ~20k flops).
///
/// Real time: all work space is allocated in the constructor; step() does not allocate.
/// double only: the QP solver is.
#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include "ars/core/error.hpp"
#include "ars/core/range_check.hpp"
#include "ars/core/scalar.hpp"
#include "ars/model/params.hpp"
#include "ars/model/tyre.hpp"
#include "ars/optim/qp.hpp"

namespace ars::control {

/// A path the LMPC can linearise along: curvature and bank at arc length s (wrapping).
template <typename P>
concept LmpcPath = requires(const P& p, double s) {
  { p.curvature(s) } -> std::convertible_to<double>;
  { p.bank(s) } -> std::convertible_to<double>;
};

struct LmpcSettings {
  int horizon = 40;             ///< N [-]
  double dt = 0.04;             ///< prediction step [s]
  double control_dt = 0.01;     ///< period at which step() is called [s]
  double delay = 0.04;          ///< steering transport delay to compensate (latency + dead time) [s]
  double q_ey = 1.0;            ///< weight on e_y [1/m^2]
  double q_ey_dot = 0.02;       ///< weight on de_y/dt [s^2/m^2]
  double q_epsi = 40.0;         ///< weight on e_psi - e_psi_ss [1/rad^2]
  double q_epsi_dot = 0.5;      ///< weight on de_psi/dt [s^2/rad^2]
  double terminal_scale = 5.0;  ///< the last step's state weights times this [-]
  double r_u = 2.0;             ///< weight on u - delta_ss [1/rad^2]
  double r_du = 200.0;          ///< weight on u_k - u_{k-1} [1/rad^2]
  double delta_max = 0.279;     ///< road-wheel angle bound [rad]
  double rate_max = 0.6;        ///< road-wheel angle rate bound [rad/s]
  double steer_tau = 0.04;      ///< actuator lag in the prediction [s]
  double ey_limit = 0.0;        ///< hard |e_y| bound on the prediction [m]; 0 = none
  double v_min = 5.0;           ///< linearisation speed floor [m/s]
  double a_long_max = 12.0;     ///< |dv/dt| when the speed reference is followed [m/s^2]
  double mu_scale = 1.0;        ///< friction scale the tyre linearisation assumes [-]
  /// Cap on the lateral grip share the tangent stiffness is taken at; beyond it the stiffness
  /// stays at its value there (the model cannot tell how far past the peak the car is).
  double grip_use_max = 0.95;   ///< [-]
  /// false: Rajamani's linear tyres through the origin (C = B C D at every step, no offsets),
  /// the plain model of the paper's ARS2 LMPC, kept to reproduce its LVRC behaviour.
  bool tyre_linearisation = true;
  optim::QpSettings qp{};

  /// The range table, into rc (names prefixed by `prefix` where a larger struct holds this one).
  /// The signs and grip_use_max in (0, 1) were checked before; the bounds beyond them are
  /// assumed, wide of every tuning in use: horizon 2 .. 200 steps of 1 ms .. 1 s; a delay up to
  /// 2 s (the simulator's latency, up to 1 s, plus the steering dead time, up to 0.5 s);
  /// weights up to 1e6 (r_du 1e8; the scenario knobs reach 1e4, 1e5 and 1e6); the steering
  /// bounds up to 10 rad and 1e4 rad/s (the tests stand for "unbounded" with 5 rad and 1e3
  /// rad/s) and the lag within the vehicle table's 1e-4 .. 1 s; a corridor up to 100 m, a
  /// speed floor of 0.1 .. 50 m/s, |dv/dt| up to 100 m/s^2, a friction scale of 0.05 .. 2.
  void check(RangeCheck& rc, const std::string& prefix = {}) const {
    const auto n = [&](const char* f) { return prefix + f; };
    rc(n("horizon").c_str(), horizon, 2, 200)(n("dt").c_str(), dt, 1e-3, 1.0, "s")(
        n("control_dt").c_str(), control_dt, 1e-4, 1.0, "s")(n("delay").c_str(), delay, 0.0, 2.0, "s")(
        n("q_ey").c_str(), q_ey, 0.0, 1e6, "1/m^2")(n("q_ey_dot").c_str(), q_ey_dot, 0.0, 1e6, "s^2/m^2")(
        n("q_epsi").c_str(), q_epsi, 0.0, 1e6, "1/rad^2")(n("q_epsi_dot").c_str(), q_epsi_dot, 0.0, 1e6, "s^2/rad^2")(
        n("terminal_scale").c_str(), terminal_scale, 0.0, 1e4)(n("r_u").c_str(), r_u, 1e-6, 1e6, "1/rad^2")(
        n("r_du").c_str(), r_du, 0.0, 1e8, "1/rad^2")(n("delta_max").c_str(), delta_max, 1e-3, 10.0, "rad")(
        n("rate_max").c_str(), rate_max, 1e-3, 1e4, "rad/s")(n("steer_tau").c_str(), steer_tau, 1e-4, 1.0, "s")(
        n("ey_limit").c_str(), ey_limit, 0.0, 100.0, "m")(n("v_min").c_str(), v_min, 0.1, 50.0, "m/s")(
        n("a_long_max").c_str(), a_long_max, 0.0, 100.0, "m/s^2")(n("mu_scale").c_str(), mu_scale, 0.05, 2.0)(
        n("grip_use_max").c_str(), grip_use_max, 1e-3, 0.999);
    qp.check(rc, n("qp."));
  }
  /// Throws InputError naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    if (!rc.ok()) throw InputError("LmpcSettings: " + rc.errors());
  }
};

/// The error state the LMPC starts from (the caller's projection onto the path).
struct LmpcObservation {
  double s = 0.0;      ///< arc length of the CoG's foot point [m]
  double e_y = 0.0;    ///< lateral offset of the CoG, left positive [m]
  double e_psi = 0.0;  ///< heading error psi - heading(s) [rad]
  double vx = 0.0;     ///< body longitudinal velocity [m/s]
  double vy = 0.0;     ///< body lateral velocity [m/s]
  double r = 0.0;      ///< yaw rate [rad/s]
  double delta = 0.0;  ///< measured road-wheel angle [rad]
};

enum class LmpcStatus : std::uint8_t {
  Optimal,        ///< the QP was solved; delta is its first input
  Infeasible,     ///< the constraints (e_y limit with the rate bounds) cannot all hold
  SolverFailure,  ///< iteration cap, numerical failure or a non-convex Hessian
  InvalidInput,   ///< a non-finite observation or reference
};

[[nodiscard]] constexpr const char* to_string(LmpcStatus s) noexcept {
  switch (s) {
    case LmpcStatus::Optimal: return "optimal";
    case LmpcStatus::Infeasible: return "infeasible";
    case LmpcStatus::SolverFailure: return "solver_failure";
    case LmpcStatus::InvalidInput: return "invalid_input";
  }
  return "?";
}

struct LmpcResult {
  /// Road-wheel command [rad], always finite and within +-delta_max. Not Optimal: the last
  /// command held (the caller decides what to do; see ControlManager).
  double delta = 0.0;
  LmpcStatus status = LmpcStatus::InvalidInput;
  optim::QpStatus qp_status = optim::QpStatus::InvalidInput;
  int iterations = 0;  ///< QP active-set changes
  double cost = 0.0;   ///< QP objective (without the constant term)
};

/// Linear continuous-time error model at one operating point, x' = A x + B u + c.
struct LateralErrorModel {
  using Mat = Eigen::Matrix<double, 5, 5>;
  using Vec = Eigen::Matrix<double, 5, 1>;
  Mat A = Mat::Zero();
  Vec B = Vec::Zero();
  Vec c = Vec::Zero();
  double e_psi_ss = 0.0;  ///< steady-state heading error (side slip) on this path point [rad]
  double delta_ss = 0.0;  ///< steady-state steering [rad]
  double Cf = 0.0, Cr = 0.0;  ///< tangent axle cornering stiffnesses [N/rad]
};

class LateralMpc {
 public:
  static constexpr int kNx = 5;
  using Mat = LateralErrorModel::Mat;
  using Vec = LateralErrorModel::Vec;

  explicit LateralMpc(const model::VehicleParams& p, const LmpcSettings& s = {}) : p_(p), s_(s) {
    p_.validate();
    s_.validate();
    const auto N = static_cast<Eigen::Index>(s_.horizon);
    n_delay_ = static_cast<int>(std::lround(s_.delay / s_.control_dt));
    history_.assign(static_cast<std::size_t>(std::max(n_delay_, 1)), 0.0);
    m_in_ = 2 * (N - 1) + (s_.ey_limit > 0 ? 2 * N : 0);
    qp_.settings() = s_.qp;
    qp_.resize(N, 0, m_in_);
    W_.setZero(4 * N, N);
    wres_.setZero(4 * N);
    Ey_.setZero(N, N);
    fey_.setZero(N);
    H_.setZero(N, N);
    a_.setZero(N);
    lo_.setConstant(N, -s_.delta_max);
    hi_.setConstant(N, s_.delta_max);
    Aeq_.resize(0, N);
    beq_.resize(0);
    Ain_.setZero(m_in_, N);
    bin_.setConstant(m_in_, -s_.rate_max * s_.dt);
    // Rate rows: u_k - u_{k-1} >= -rate dt and u_{k-1} - u_k >= -rate dt (constant).
    for (Eigen::Index k = 1; k < N; ++k) {
      Ain_(2 * (k - 1), k) = 1.0;
      Ain_(2 * (k - 1), k - 1) = -1.0;
      Ain_(2 * (k - 1) + 1, k) = -1.0;
      Ain_(2 * (k - 1) + 1, k - 1) = 1.0;
    }
    dss_.setZero(N);
    epss_.setZero(N);
    Psi_.setZero(kNx, N);
    Ptmp_.setZero(kNx, N);
    X_.setZero(kNx, N);
    build_tyre_table(p_.tyre_lat_front, front_);
    build_tyre_table(p_.tyre_lat_rear, rear_);
  }

  [[nodiscard]] const LmpcSettings& settings() const { return s_; }
  [[nodiscard]] int horizon() const { return s_.horizon; }

  /// Forget the warm start and the command history (e.g. after a manual takeover).
  void reset(double delta_now = 0.0) {
    std::fill(history_.begin(), history_.end(), clamp_delta(delta_now));
    u_prev_ = clamp_delta(delta_now);
    warm_ok_ = false;
  }

  /// Tell the LMPC which command was actually sent this cycle when it was not its own (the
  /// manager's backup or blend): the delay compensation replays what the actuator will get.
  void override_last_command(double delta_sent) {
    if (!std::isfinite(delta_sent)) return;
    const double d = clamp_delta(delta_sent);
    if (!history_.empty()) history_[(head_ + history_.size() - 1) % history_.size()] = d;
    u_prev_ = d;
  }

  /// The linear model at speed v on curvature kappa [1/m] with dkappa/ds [1/m^2] and bank [rad].
  [[nodiscard]] LateralErrorModel linearise(double v, double kappa, double dkappa_ds, double bank) const {
    LateralErrorModel m;
    linearise_into(v, kappa, dkappa_ds, bank, m);
    return m;
  }

  /// Zero-order-hold discretisation of x' = A x + B u + c over h: x+ = Ad x + Bd u + cd.
  static void discretise(const LateralErrorModel& m, double h, Mat& Ad, Vec& Bd, Vec& cd) {
    // exp(A h) by Taylor on h/2, then squared; Gd = int_0^h exp(A t) dt by the matching series.
    const double hh = 0.5 * h;
    const Mat Ah = m.A * hh;
    const Mat Ah2 = Ah * Ah;
    const Mat Ah3 = Ah2 * Ah;
    const Mat Ah4 = Ah3 * Ah;
    const Mat I = Mat::Identity();
    const Mat E = I + Ah + Ah2 / 2.0 + Ah3 / 6.0 + Ah4 / 24.0;
    const Mat G = hh * (I + Ah / 2.0 + Ah2 / 6.0 + Ah3 / 24.0 + Ah4 / 120.0);
    Ad.noalias() = E * E;
    Mat Gf = G;
    Gf.noalias() += E * G;
    Bd.noalias() = Gf * m.B;
    cd.noalias() = Gf * m.c;
  }

  /// One control step. v_ref(s) gives the planned speed at arc length s [m/s] (the horizon's
  /// speeds move toward it at most a_long_max); path supplies curvature and bank.
  template <LmpcPath Path, typename SpeedRef>
  [[nodiscard]] const LmpcResult& step(const Path& path, const LmpcObservation& o, SpeedRef&& v_ref) {
    res_ = LmpcResult{};
    res_.delta = u_prev_;
    if (!(std::isfinite(o.s) && std::isfinite(o.e_y) && std::isfinite(o.e_psi) && std::isfinite(o.vx) &&
          std::isfinite(o.vy) && std::isfinite(o.r) && std::isfinite(o.delta))) {
      return fail(LmpcStatus::InvalidInput, optim::QpStatus::InvalidInput);
    }
    const auto N = static_cast<Eigen::Index>(s_.horizon);
    const double v0 = std::max(o.vx, s_.v_min);
    // Error state (Rajamani eq. 2.38 without the small-angle step: de_y/dt is the velocity's
    // component normal to the path; de_psi/dt = r - v kappa).
    const double k0 = path.curvature(o.s);
    Vec x;
    x << o.e_y, o.vx * std::sin(o.e_psi) + o.vy * std::cos(o.e_psi), o.e_psi, o.r - v0 * k0, o.delta;

    // Delay compensation: replay the sent-but-not-applied commands through the model at s.
    double s_cur = o.s;
    if (n_delay_ > 0) {
      linearise_into(v0, k0, dkds(path, o.s, v0), path.bank(o.s), lin_);
      discretise(lin_, s_.control_dt, Ad_, Bd_, cd_);
      const std::size_t n = history_.size();
      for (std::size_t i = 0; i < n; ++i) {
        const double u = history_[(head_ + i) % n];  // oldest first
        x = Ad_ * x + Bd_ * u + cd_;
      }
      s_cur += v0 * s_.delay;
    }

    // Condense: Psi = d x_k / d U (5 x N), f = free response; W = sqrt(Q) rows of (x_k - x_ref,k).
    Psi_.setZero();
    Vec f = x;
    double v = v0, s = s_cur;
    const double sq[4] = {std::sqrt(s_.q_ey), std::sqrt(s_.q_ey_dot), std::sqrt(s_.q_epsi), std::sqrt(s_.q_epsi_dot)};
    for (Eigen::Index k = 0; k < N; ++k) {
      const double kap = path.curvature(s);
      linearise_into(v, kap, dkds(path, s, v), path.bank(s), lin_);
      dss_(k) = lin_.delta_ss;
      discretise(lin_, s_.dt, Ad_, Bd_, cd_);
      // x_{k+1} = Ad x_k + Bd u_k + cd: only columns 0..k are nonzero.
      Ptmp_.leftCols(k + 1).noalias() = Ad_ * Psi_.leftCols(k + 1);  // column k is still zero here
      Psi_.leftCols(k + 1) = Ptmp_.leftCols(k + 1);
      Psi_.col(k) += Bd_;
      f = Ad_ * f + cd_;
      // The reference of the next state is that of the next path point; the current one is close
      // enough at 40 ms (the side slip changes slowly along a corner).
      const double wk = (k == N - 1) ? std::sqrt(s_.terminal_scale) : 1.0;
      const double ref[4] = {0.0, 0.0, lin_.e_psi_ss, 0.0};
      for (int i = 0; i < 4; ++i) {
        W_.row(4 * k + i).leftCols(k + 1) = (wk * sq[i]) * Psi_.row(i).leftCols(k + 1);
        wres_(4 * k + i) = wk * sq[i] * (f(i) - ref[i]);
      }
      Ey_.row(k).leftCols(k + 1) = Psi_.row(0).leftCols(k + 1);
      fey_(k) = f(0);
      X_.col(k) = f;
      epss_(k) = lin_.e_psi_ss;
      // Speed along the horizon: toward the reference, within the acceleration bound.
      s += v * s_.dt;
      const double vr = v_ref(s);
      const double dv = s_.a_long_max * s_.dt;
      if (std::isfinite(vr)) v = std::max(s_.v_min, std::clamp(vr, v - dv, v + dv));
    }

    // G = W^T W + r_u I + r_du D^T D (lower triangle by the rank update, then mirrored).
    H_.setZero();
    H_.selfadjointView<Eigen::Lower>().rankUpdate(W_.transpose());
    a_.noalias() = W_.transpose() * wres_;
    for (Eigen::Index k = 0; k < N; ++k) {
      H_(k, k) += s_.r_u + s_.r_du * (k + 1 < N ? 2.0 : 1.0);
      if (k > 0) H_(k, k - 1) -= s_.r_du;
      a_(k) -= s_.r_u * dss_(k);
    }
    a_(0) -= s_.r_du * u_prev_;
    for (Eigen::Index j = 0; j < N; ++j)
      for (Eigen::Index i = j + 1; i < N; ++i) H_(j, i) = H_(i, j);

    // Bounds: the angle box, and the first input's rate relative to the last command.
    lo_.setConstant(-s_.delta_max);
    hi_.setConstant(s_.delta_max);
    lo_(0) = std::max(-s_.delta_max, u_prev_ - s_.rate_max * s_.dt);
    hi_(0) = std::min(s_.delta_max, u_prev_ + s_.rate_max * s_.dt);
    if (s_.ey_limit > 0) {
      const Eigen::Index r0 = 2 * (N - 1);
      // e_y,k = Ey_k U + f_k in [-lim, lim].
      Ain_.middleRows(r0, N) = Ey_;
      Ain_.middleRows(r0 + N, N) = -Ey_;
      bin_.segment(r0, N) = -fey_.array() - s_.ey_limit;
      bin_.segment(r0 + N, N) = fey_.array() - s_.ey_limit;
    }
    if (!H_.allFinite() || !a_.allFinite() || !bin_.allFinite())
      return fail(LmpcStatus::InvalidInput, optim::QpStatus::InvalidInput);
    if (!qp_.set_hessian(H_)) return fail(LmpcStatus::SolverFailure, qp_.hessian_status());
    const optim::QpResult& r =
        warm_ok_ ? qp_.solve(a_, Aeq_, beq_, Ain_, bin_, lo_, hi_, qp_.result().active_set)
                 : qp_.solve(a_, Aeq_, beq_, Ain_, bin_, lo_, hi_);
    res_.qp_status = r.status;
    res_.iterations = r.iterations;
    if (r.status != optim::QpStatus::Optimal || !std::isfinite(r.x(0))) {
      warm_ok_ = false;
      return fail(r.status == optim::QpStatus::Infeasible ? LmpcStatus::Infeasible : LmpcStatus::SolverFailure,
                  r.status);
    }
    warm_ok_ = true;
    res_.status = LmpcStatus::Optimal;
    res_.cost = r.objective;
    res_.delta = clamp_delta(r.x(0));
    push(res_.delta);
    return res_;
  }

  /// Step with a constant speed reference (the current speed).
  template <LmpcPath Path>
  [[nodiscard]] const LmpcResult& step(const Path& path, const LmpcObservation& o) {
    return step(path, o, [v = o.vx](double) { return v; });
  }

  [[nodiscard]] const LmpcResult& result() const { return res_; }
  /// Last solve's input sequence (valid when it was Optimal).
  [[nodiscard]] const Eigen::VectorXd& inputs() const { return qp_.result().x; }
  /// The QP of the last step, for tests: G, a, and the constraint data in the solver's form.
  [[nodiscard]] const Eigen::MatrixXd& qp_hessian() const { return H_; }
  [[nodiscard]] const Eigen::VectorXd& qp_gradient() const { return a_; }
  [[nodiscard]] const Eigen::MatrixXd& qp_ain() const { return Ain_; }
  [[nodiscard]] const Eigen::VectorXd& qp_bin() const { return bin_; }
  [[nodiscard]] const Eigen::VectorXd& qp_lo() const { return lo_; }
  [[nodiscard]] const Eigen::VectorXd& qp_hi() const { return hi_; }
  [[nodiscard]] const optim::QpResult& qp_result() const { return qp_.result(); }
  /// Last step's free response (states 1..N with U = 0), one column per step.
  [[nodiscard]] const Eigen::MatrixXd& free_response() const { return X_; }
  /// Last step's per-step steady-state references (delta_ss, e_psi_ss).
  [[nodiscard]] const Eigen::VectorXd& delta_ss() const { return dss_; }
  [[nodiscard]] const Eigen::VectorXd& e_psi_ss() const { return epss_; }
  /// Number of commands the delay compensation replays.
  [[nodiscard]] int delay_steps() const { return n_delay_; }

 private:
  // Inverse Magic Formula tables: grip share u = |Fy| / D -> slip angle and tangent ratio
  // dFy/dalpha / (B C D), on kTable points up to grip_use_max.
  static constexpr int kTable = 48;
  struct TyreTable {
    double B = 0, C = 0, mu = 0;  // mu = D0 / Fz0
    std::array<double, kTable> alpha{}, ratio{};
  };

  void build_tyre_table(const model::MagicFormula& mf, TyreTable& t) const {
    t.B = mf.B;
    t.C = mf.C;
    t.mu = mf.D0 / mf.Fz0;
    auto shape = [&](double a) {
      const double bx = mf.B * a;
      return std::sin(mf.C * std::atan(bx - mf.E * (bx - std::atan(bx))));
    };
    const double a_peak = model::magic_formula_peak_slip(mf);
    for (int i = 0; i < kTable; ++i) {
      const double u = s_.grip_use_max * i / (kTable - 1);
      double lo = 0.0, hi = a_peak;
      for (int it = 0; it < 60; ++it) {
        const double mid = 0.5 * (lo + hi);
        if (shape(mid) < u) lo = mid; else hi = mid;
      }
      const double a = 0.5 * (lo + hi);
      const double h = 1e-6;
      const double slope = (shape(a + h) - shape(std::max(a - h, 0.0))) / (a + h - std::max(a - h, 0.0));
      t.alpha[static_cast<std::size_t>(i)] = a;
      t.ratio[static_cast<std::size_t>(i)] = std::max(slope / (mf.B * mf.C), 0.02);
    }
  }

  // Force Fy needed on an axle with normal load Fz: tangent stiffness and Fy0 - C alpha0.
  void axle(const TyreTable& t, double Fy, double Fz, double& C, double& alpha0, double& offset) const {
    const double D = s_.mu_scale * t.mu * Fz;
    if (!s_.tyre_linearisation) {
      C = t.B * t.C * D;
      alpha0 = Fy / C;
      offset = 0.0;
      return;
    }
    const double u = std::min(std::abs(Fy) / std::max(D, 1.0), s_.grip_use_max);
    const double x = u / s_.grip_use_max * (kTable - 1);
    const auto i = std::min(static_cast<int>(x), kTable - 2);
    const double w = x - i;
    const auto iu = static_cast<std::size_t>(i);
    const double a = (1 - w) * t.alpha[iu] + w * t.alpha[iu + 1];
    const double ratio = (1 - w) * t.ratio[iu] + w * t.ratio[iu + 1];
    C = t.B * t.C * D * ratio;
    alpha0 = Fy < 0 ? -a : a;
    offset = Fy - C * alpha0;  // exact at alpha0 whether or not the need exceeds the cap
  }

  void linearise_into(double v_in, double kappa, double dkappa_ds, double bank, LateralErrorModel& m) const {
    const double v = std::max(v_in, s_.v_min);
    const double mass = p_.mass, lf = p_.lf, lr = p_.lr, L = p_.wheelbase(), Iz = p_.Iz;
    // Normal loads as the dynamic model has them (without the longitudinal transfer): gravity
    // normal to the road, the banked turn's extra normal acceleration, downforce.
    const double a_n = kGravity * std::cos(bank) - v * v * kappa * std::tan(bank);
    const double q = 0.5 * p_.rho_air * v * v;
    const double Fzf = std::max(mass * a_n * lr / L + q * p_.cl_a_front, 100.0);
    const double Fzr = std::max(mass * a_n * lf / L + q * p_.cl_a_rear, 100.0);
    // Steady cornering on the path: lateral force balance with the bank's pull and the yaw
    // moment balance split the need between the axles.
    const double F = mass * (v * v * kappa + kGravity * std::sin(bank));
    double Cf = 0, Cr = 0, af0 = 0, ar0 = 0, Ff0 = 0, Fr0 = 0;
    axle(front_, F * lr / L, Fzf, Cf, af0, Ff0);
    axle(rear_, F * lf / L, Fzr, Cr, ar0, Fr0);
    m.Cf = Cf;
    m.Cr = Cr;
    m.A.setZero();
    m.A(0, 1) = 1.0;
    m.A(1, 1) = -(Cf + Cr) / (mass * v);
    m.A(1, 2) = (Cf + Cr) / mass;
    m.A(1, 3) = (Cr * lr - Cf * lf) / (mass * v);
    m.A(1, 4) = Cf / mass;
    m.A(2, 3) = 1.0;
    m.A(3, 1) = (Cr * lr - Cf * lf) / (Iz * v);
    m.A(3, 2) = (Cf * lf - Cr * lr) / Iz;
    m.A(3, 3) = -(Cf * lf * lf + Cr * lr * lr) / (Iz * v);
    m.A(3, 4) = Cf * lf / Iz;
    m.A(4, 4) = -1.0 / s_.steer_tau;
    m.B.setZero();
    m.B(4) = 1.0 / s_.steer_tau;
    m.c.setZero();
    m.c(1) = ((Cr * lr - Cf * lf) / mass - v * v) * kappa - kGravity * std::sin(bank) + (Ff0 + Fr0) / mass;
    m.c(3) = -(Cf * lf * lf + Cr * lr * lr) / Iz * kappa - v * v * dkappa_ds + (lf * Ff0 - lr * Fr0) / Iz;
    // Steady state on the path (e_y = 0, rates zero, r = v kappa): the rear slip angle fixes the
    // side slip, alpha_r = e_psi + lr kappa, and the front one the steering,
    // alpha_f = delta - lf kappa + e_psi.
    m.e_psi_ss = ar0 - lr * kappa;
    m.delta_ss = af0 + lf * kappa - m.e_psi_ss;
  }

  template <typename Path>
  static double dkds(const Path& path, double s, double v) {
    // Central difference over ~one prediction step of travel (curvature is piecewise smooth).
    const double h = std::max(1.0, 0.02 * v);
    return (path.curvature(s + h) - path.curvature(s - h)) / (2.0 * h);
  }

  [[nodiscard]] double clamp_delta(double d) const {
    return std::isfinite(d) ? std::clamp(d, -s_.delta_max, s_.delta_max) : 0.0;
  }

  void push(double u) {
    if (n_delay_ > 0) {
      history_[head_] = u;
      head_ = (head_ + 1) % history_.size();
    }
    u_prev_ = u;
  }

  const LmpcResult& fail(LmpcStatus st, optim::QpStatus qs) {
    res_.status = st;
    res_.qp_status = qs;
    res_.delta = clamp_delta(u_prev_);
    push(res_.delta);  // the held command is what goes out unless the caller overrides it
    return res_;
  }

  model::VehicleParams p_;
  LmpcSettings s_;
  int n_delay_ = 0;
  Eigen::Index m_in_ = 0;
  std::vector<double> history_;
  std::size_t head_ = 0;  // the oldest command sits at head_
  double u_prev_ = 0.0;
  bool warm_ok_ = false;
  optim::QpSolver qp_;
  Eigen::MatrixXd W_, Ey_, H_, Ain_, Aeq_, Psi_, Ptmp_, X_;
  Eigen::VectorXd wres_, fey_, a_, lo_, hi_, beq_, bin_, dss_, epss_;
  LateralErrorModel lin_;
  Mat Ad_;
  Vec Bd_, cd_;
  TyreTable front_, rear_;
  LmpcResult res_;
};

}  // namespace ars::control
