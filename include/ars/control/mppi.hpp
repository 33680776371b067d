#pragma once
/// @file mppi.hpp
/// Model predictive path integral control (MPPI) in its information-theoretic form: G. Williams,
/// N. Wagener, B. Goldfain, P. Drews, J. Rehg, B. Boots, E. Theodorou, "Information theoretic MPC
/// for model-based reinforcement learning", ICRA 2017, Algorithm 2 (the paper's ARS3 controller,
/// paper ref. williams2017model). One iteration, with U = (u_0 .. u_{T-1}) the nominal sequence:
///
///   1. K rollouts from the current state x_0 with perturbed inputs v_t^k = g(u_t + eps_t^k),
///      eps_t^k ~ N(0, Sigma), Sigma = diag(sigma_i^2), g the input bounds; the sample actually
///      applied is eps_t^k := v_t^k - u_t (so the update below stays within the bounds);
///   2. the cost of each, S_k = phi(x_T) + sum_{t=1..T} [ q(x_t) + gamma u_{t-1}^T Sigma^-1 eps_{t-1}^k ]
///      (Algorithm 2's cost line, the control-cost term of the importance-sampling derivation;
///      gamma = lambda in the 2017 paper, here gamma = control_cost_scale * lambda);
///   3. beta = min_k S_k, eta = sum_k exp(-(S_k - beta) / lambda), w_k = exp(-(S_k - beta) / lambda) / eta;
///   4. u_t <- u_t + sum_k w_k eps_t^k;
///   5. U <- SavitzkyGolay(U) (Savitzky & Golay 1964, least-squares polynomial smoothing);
///   6. send u_0; shift U by one control period for the warm start of the next step.
///
/// Policies: `Dynamics` (state, inputs, bounds and a one-step propagation on lanes; see
/// KinematicMppiModel and DynamicMppiModel in mppi_kernels.hpp, which evaluate ars::model's models)
/// and `Cost` (a stage cost on lanes, a terminal cost and per-lane state; see RaceCost below).
/// `Real` is the lane type of the rollouts (float: fast; double: the reference).
///
/// Layout and speed: the rollouts run W at a time in the lanes of simd::Pack<Real, W> (structure
/// of arrays across rollouts), in fixed chunks of 64 rollouts handed to the controller's own
/// thread pool. Each chunk reduces its samples to (min cost, sum of weights, weighted samples)
/// relative to its own minimum; the caller's thread combines the chunks in chunk order. The
/// samples come from a counter-based generator keyed by (seed, iteration) and counted by
/// (rollout, step, input), so a seed gives bit-identical results for any thread count.
///
/// Real time: all memory is allocated in the constructor; step() does not allocate.
#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "ars/control/mppi_kernels.hpp"
#include "ars/core/counter_rng.hpp"
#include "ars/core/error.hpp"
#include "ars/core/range_check.hpp"
#include "ars/core/thread_pool.hpp"

namespace ars::control {

inline constexpr int kMppiMaxInputs = 4;

struct MppiSettings {
  int rollouts = 2048;          ///< K [-]
  int horizon = 50;             ///< T [-]
  double dt = 0.02;             ///< prediction step [s]
  double control_dt = 0.02;     ///< period of step() calls; the warm start shifts by control_dt / dt steps [s]
  double lambda = 1.0;          ///< temperature lambda [cost units]
  /// gamma / lambda of the control-cost term gamma u^T Sigma^-1 eps (1: Williams et al. 2017;
  /// 0: no control-cost term) [-].
  double control_cost_scale = 1.0;
  /// Noise standard deviation per input, in the dynamics' input units (kinematic: rad, m/s^2;
  /// dynamic: rad, pedal [-], Pa); entries past the input count are ignored.
  std::array<double, kMppiMaxInputs> sigma{0.02, 1.0, 1.0, 1.0};
  int iterations = 1;           ///< MPPI iterations per step [-]
  int sg_half_window = 3;       ///< Savitzky-Golay half window m (window 2m + 1 steps); 0 = no smoothing
  int sg_order = 2;             ///< Savitzky-Golay polynomial order (< 2m + 1) [-]
  int threads = 1;              ///< threads of the controller's pool, the caller's included [-]
  std::uint64_t seed = 0;       ///< generator seed
  double deadline = 0.0;        ///< wall-time budget of one step() [s]; 0 = none
  /// Keep every applied sample eps_t^k of the last iteration (K T nu values, allocated at
  /// construction) for diagnostics and tests.
  bool record_samples = false;

  /// The range table, into rc; sigma is checked for the first n_inputs entries (the rest are
  /// ignored by a model with fewer inputs). The ranges are the controller's own since it had
  /// them; control_dt was bounded by dt (horizon - 1) only, and is now also at most 1 s (assumed:
  /// a control period, not a prediction length).
  void check(RangeCheck& rc, int n_inputs = kMppiMaxInputs, const std::string& prefix = {}) const {
    const auto n = [&](const std::string& f) { return prefix + f; };
    rc(n("rollouts").c_str(), rollouts, 1, 1 << 20)(n("horizon").c_str(), horizon, 2, 1000)(
        n("dt").c_str(), dt, 1e-4, 1.0, "s")(n("control_dt").c_str(), control_dt, 1e-4, 1.0, "s")(
        n("lambda").c_str(), lambda, 1e-12, 1e12)(n("control_cost_scale").c_str(), control_cost_scale, 0.0, 1.0)(
        n("iterations").c_str(), iterations, 1, 100)(n("sg_half_window").c_str(), sg_half_window, 0, 50)(
        n("sg_order").c_str(), sg_order, 0, 10)(n("threads").c_str(), threads, 1, 64)(
        n("deadline").c_str(), deadline, 0.0, 10.0, "s");
    for (int i = 0; i < std::min(n_inputs, kMppiMaxInputs); ++i)
      rc(n("sigma." + std::to_string(i)).c_str(), sigma[static_cast<std::size_t>(i)], 1e-12, 1e12);
    if (!(control_dt <= dt * (horizon - 1)))
      rc.fail(prefix + "control_dt = " + std::to_string(control_dt) + " s must be at most dt * (horizon - 1) = " +
              std::to_string(dt * (horizon - 1)) + " s (the warm start's shift)");
    if (sg_half_window > 0 && sg_order >= 2 * sg_half_window + 1)
      rc.fail(prefix + "sg_order = " + std::to_string(sg_order) + " must be < the window 2 sg_half_window + 1 = " +
              std::to_string(2 * sg_half_window + 1));
  }
  /// Throws std::invalid_argument naming every field outside its range.
  void validate(int n_inputs = kMppiMaxInputs) const {
    RangeCheck rc;
    check(rc, n_inputs);
    rc.throw_if_any("MppiSettings");
  }
};

enum class MppiStatus : std::uint8_t {
  Ok,                     ///< the command comes from this step's optimisation
  NonFiniteState,         ///< the initial state had a NaN or inf: nothing was run, the last command held
  AllRolloutsInfeasible,  ///< every rollout broke a hard limit or diverged (command: best effort, see below)
  DeadlineOverrun,        ///< the step took longer than settings.deadline (the command is still the result)
};

[[nodiscard]] constexpr const char* to_string(MppiStatus s) noexcept {
  switch (s) {
    case MppiStatus::Ok: return "ok";
    case MppiStatus::NonFiniteState: return "non_finite_state";
    case MppiStatus::AllRolloutsInfeasible: return "all_rollouts_infeasible";
    case MppiStatus::DeadlineOverrun: return "deadline_overrun";
  }
  return "?";
}

template <int Nu>
struct MppiResult {
  /// First input of the optimised sequence: always finite and within the input bounds. With
  /// NonFiniteState, the last command; with AllRolloutsInfeasible, the update of the rollouts
  /// that stayed finite (or the unchanged warm start when none did).
  Eigen::Matrix<double, Nu, 1> command = Eigen::Matrix<double, Nu, 1>::Zero();
  MppiStatus status = MppiStatus::NonFiniteState;
  int iterations = 0;             ///< MPPI iterations run this step
  double cost = 0.0;              ///< lowest rollout cost of the last iteration (beta) [cost units]
  double effective_samples = 0.0; ///< 1 / sum_k w_k^2 of the last iteration [-]
  int feasible = 0;               ///< rollouts of the last iteration within every hard limit [-]
  double solve_time = 0.0;        ///< wall time of the step [s]
};

/// Savitzky-Golay smoothing as a T x T matrix: row t holds the weights of the least-squares
/// polynomial of the given order over the window of 2m + 1 samples around t, shifted inward at
/// the ends (so the first and last m rows are the end-point fits, not a padding).
[[nodiscard]] inline Eigen::MatrixXd savitzky_golay_matrix(int T, int half_window, int order) {
  Eigen::MatrixXd M = Eigen::MatrixXd::Identity(T, T);
  if (half_window <= 0) return M;
  const int n = std::min(2 * half_window + 1, T);
  const int p = std::min(order, n - 1);
  Eigen::MatrixXd V(n, p + 1);
  for (int t = 0; t < T; ++t) {
    const int start = std::clamp(t - half_window, 0, T - n);
    for (int i = 0; i < n; ++i) {
      const double tau = static_cast<double>(start + i - t);
      double pw = 1.0;
      for (int j = 0; j <= p; ++j, pw *= tau) V(i, j) = pw;
    }
    // The fitted polynomial's value at tau = 0: e_0^T (V^T V)^-1 V^T.
    const Eigen::MatrixXd P = (V.transpose() * V).ldlt().solve(V.transpose());
    M.row(t).setZero();
    M.block(t, start, 1, n) = P.row(0);
  }
  return M;
}


/// Settings of the race cost. Costs are in "cost units" per prediction step; each weight's unit
/// makes its term dimensionless.
struct RaceCostSettings {
  double w_cte = 1.0;             ///< squared distance to the raceline [1/m^2]
  double w_speed = 0.5;           ///< squared speed error against the profile [s^2/m^2]
  double w_bound = 50.0;          ///< soft barrier: squared depth into the zone inside the hard limit [1/m^2]
  double bound_margin = 1.0;      ///< width of that soft zone [m]
  double car_half_width = 0.965;  ///< the hard limit is each track edge moved in by this [m] (AV-24 width / 2)
  double hard_penalty = 1.0e4;    ///< added for each step outside the hard limit or in contact [cost]
  /// Squared input rate (u_t - u_{t-1}) / dt per input [1 / (input unit / s)^2]: steering
  /// [s^2/rad^2]; input 1 is the acceleration [s^2 / (m/s^3)^2] (kinematic) or the pedal [s^2]
  /// (dynamic); input 2 the brake pressure [s^2/Pa^2] (dynamic).
  std::array<double, kMppiMaxInputs> w_rate{0.1, 1e-3, 1e-15, 0.0};
  double w_slip_angle = 1.0e3;    ///< squared axle slip angle beyond slip_angle_max [1/rad^2]
  double slip_angle_max = 0.12;   ///< [rad]
  double w_slip_ratio = 1.0e3;    ///< squared longitudinal slip beyond slip_ratio_max [-]
  double slip_ratio_max = 0.12;   ///< [-]
  double w_opponent = 200.0;      ///< (1 - d^2 / r_safe^2) inside an opponent's safety radius [-]
  double opponent_safe_radius = 10.0;      ///< [m]
  double opponent_collision_radius = 5.0;  ///< centre distance counted as contact (hard) [m]
  double terminal_scale = 5.0;    ///< the last state's raceline and speed terms weigh this many steps [-]
  int max_points = 1024;          ///< capacity of the raceline window [-]
  int max_horizon = 200;          ///< capacity of the opponents' predictions, steps [-]

  /// The range table (RaceCost's own ranges since it had them), into rc (names prefixed by
  /// `prefix` where a larger struct holds this one).
  void check(RangeCheck& rc, const std::string& prefix = {}) const {
    const auto n = [&](const std::string& f) { return prefix + f; };
    rc(n("w_cte").c_str(), w_cte, 0.0, 1e9, "1/m^2")(n("w_speed").c_str(), w_speed, 0.0, 1e9, "s^2/m^2")(
        n("w_bound").c_str(), w_bound, 0.0, 1e9, "1/m^2")(n("bound_margin").c_str(), bound_margin, 0.0, 50.0, "m")(
        n("car_half_width").c_str(), car_half_width, 0.0, 5.0, "m")(n("hard_penalty").c_str(), hard_penalty, 0.0, 1e12)(
        n("w_slip_angle").c_str(), w_slip_angle, 0.0, 1e12, "1/rad^2")(n("slip_angle_max").c_str(), slip_angle_max, 0.0, 1.5, "rad")(
        n("w_slip_ratio").c_str(), w_slip_ratio, 0.0, 1e12)(n("slip_ratio_max").c_str(), slip_ratio_max, 0.0, 1.0)(
        n("w_opponent").c_str(), w_opponent, 0.0, 1e12)(n("opponent_safe_radius").c_str(), opponent_safe_radius, 0.0, 1e3, "m")(
        n("opponent_collision_radius").c_str(), opponent_collision_radius, 0.0, 1e3, "m")(
        n("terminal_scale").c_str(), terminal_scale, 0.0, 1e6)(n("max_points").c_str(), max_points, 2, 1 << 20)(
        n("max_horizon").c_str(), max_horizon, 1, 100000);
    for (std::size_t i = 0; i < w_rate.size(); ++i) rc(n("w_rate." + std::to_string(i)).c_str(), w_rate[i], 0.0, 1e12);
  }
  /// Throws std::invalid_argument naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    rc.throw_if_any("RaceCostSettings");
  }
};

/// The race cost policy: distance to the raceline, speed against its profile, track bounds (soft
/// barrier plus a hard penalty outside), input rates, slip angle and slip ratio limits, and
/// optional opponents given as predicted positions over the horizon.
///
/// The raceline is a window of the global line (map frame) sampled every ds metres: positions,
/// heading, speed profile and the track half-widths to either side. Each rollout keeps its own
/// station index and projects onto the polyline's segment with two fixed Gauss-Newton passes per
/// step (the rollouts move less than a station per step at ds >= v dt). Needs the position at
/// state indices 0 and 1, as both ars::model single-track models have it.
class RaceCost {
 public:
  static constexpr int kMaxOpponents = 4;
  /// One raceline station, in the lane type: position, unit tangent, and the speed and half-width
  /// with their increments to the next station (one record per gather, no conversion per lane).
  template <typename T>
  struct Station {
    T x, y, c, s, v, dv, wl, dwl, wr, dwr;
    T nx, ny, nc, ns;  ///< the next station's x, y, c, s (the last station's own)
  };
  template <typename P>
  struct Lanes {
    P sigma;  ///< continuous station index
    P d;      ///< last lateral offset [m]
    P ev;     ///< last speed error [m/s]
    /// The station of the last projection's second pass, per lane: its index (-1: none yet) and
    /// its record's position and tangent. The next step's first pass starts from the station of
    /// that pass's foot point, which is the same one unless the foot point left its segment.
    int idx[P::size];
    P sx, sy, c, sn;
  };

  explicit RaceCost(const RaceCostSettings& s = {}) : s_(s) {
    s.validate();
    const auto n = static_cast<std::size_t>(s.max_points);
    for (auto* v : {&px_, &py_, &cx_, &sy_, &v_, &wl_, &wr_}) v->assign(n, 0.0);
    st_f_.assign(n, Station<float>{});
    st_d_.assign(n, Station<double>{});
    opp_.assign(static_cast<std::size_t>(kMaxOpponents) * s.max_horizon * 2, 0.0);
  }
  [[nodiscard]] const RaceCostSettings& settings() const { return s_; }

  /// The raceline window: n stations every ds metres (n <= max_points; throws InputError
  /// otherwise or on a non-finite value). Copies; does not allocate.
  void set_path(int n, double ds, const double* x, const double* y, const double* heading, const double* speed,
                const double* half_width_left, const double* half_width_right) {
    if (n < 2 || n > s_.max_points) throw InputError("RaceCost::set_path: n must be in 2..max_points");
    if (!(ds > 0) || !std::isfinite(ds)) throw InputError("RaceCost::set_path: ds must be > 0");
    for (int i = 0; i < n; ++i) {
      const auto k = static_cast<std::size_t>(i);
      if (!(std::isfinite(x[i]) && std::isfinite(y[i]) && std::isfinite(heading[i]) && std::isfinite(speed[i]) &&
            std::isfinite(half_width_left[i]) && std::isfinite(half_width_right[i])))
        throw InputError("RaceCost::set_path: non-finite value at station " + std::to_string(i));
      px_[k] = x[i];
      py_[k] = y[i];
      cx_[k] = std::cos(heading[i]);
      sy_[k] = std::sin(heading[i]);
      v_[k] = speed[i];
      wl_[k] = half_width_left[i];
      wr_[k] = half_width_right[i];
    }
    n_ = n;
    ds_ = ds;
    for (int i = 0; i < n; ++i) {
      const auto k = static_cast<std::size_t>(i);
      const auto k1 = static_cast<std::size_t>(std::min(i + 1, n - 1));
      st_d_[k] = {px_[k], py_[k], cx_[k], sy_[k], v_[k], v_[k1] - v_[k], wl_[k], wl_[k1] - wl_[k], wr_[k], wr_[k1] - wr_[k],
                  px_[k1], py_[k1], cx_[k1], sy_[k1]};
      const Station<double>& d = st_d_[k];
      st_f_[k] = {static_cast<float>(d.x),  static_cast<float>(d.y),  static_cast<float>(d.c),   static_cast<float>(d.s),
                  static_cast<float>(d.v),  static_cast<float>(d.dv), static_cast<float>(d.wl),  static_cast<float>(d.dwl),
                  static_cast<float>(d.wr), static_cast<float>(d.dwr), static_cast<float>(d.nx), static_cast<float>(d.ny),
                  static_cast<float>(d.nc), static_cast<float>(d.ns)};
    }
  }
  /// Opponents' predicted centres: xy[(o * horizon + t) * 2 + {0, 1}] for o < n, t < horizon (the
  /// controller's T; positions at the end of each prediction step). n = 0 removes them. Not
  /// inlined (once per step, cold): inlined into a caller with a small array, GCC 12 at -O3
  /// warned (-Warray-bounds) about the copy on the argument paths that throw before it.
  ARS_MPPI_NOINLINE void set_opponents(int n, int horizon, const double* xy) {
    if (n < 0 || n > kMaxOpponents || (n > 0 && (horizon < 1 || horizon > s_.max_horizon)))
      throw InputError("RaceCost::set_opponents: n must be in 0..4 and horizon in 1..max_horizon");
    for (int k = 0; k < n * horizon * 2; ++k) opp_[static_cast<std::size_t>(k)] = xy[k];
    n_opp_ = n;
    opp_horizon_ = horizon;
  }
  [[nodiscard]] int path_size() const { return n_; }

  /// Per step: the car's station (nearest sample), the step and the horizon.
  void begin(const double* x0, double dt, int horizon) {
    if (n_ < 2) throw InputError("RaceCost: set_path before the first step");
    double best = std::numeric_limits<double>::infinity();
    int ib = 0;
    for (int i = 0; i < n_; ++i) {
      const auto k = static_cast<std::size_t>(i);
      const double d2 = (x0[0] - px_[k]) * (x0[0] - px_[k]) + (x0[1] - py_[k]) * (x0[1] - py_[k]);
      if (d2 < best) {
        best = d2;
        ib = i;
      }
    }
    sigma0_ = ib;
    inv_dt2_ = 1.0 / (dt * dt);
    horizon_ = horizon;
  }

  template <typename P>
  void init(Lanes<P>& ls) const {
    ls.sigma = P(sigma0_);
    ls.d = ls.ev = P(0.0);
    for (int& i : ls.idx) i = -1;
    ls.sx = ls.sy = ls.c = ls.sn = P(0.0);
  }

  template <typename P, std::size_t Nu, typename Out>
  [[nodiscard]] P stage(int t, const P* /*x*/, const P (&u)[Nu], const P (&u_prev)[Nu], const Out& o, Lanes<P>& ls,
                        P& hard) const {
    using T = typename P::value_type;
    P d, vref, wl, wr;
    project(o.X, o.Y, ls, d, vref, wl, wr);
    const P ev = o.v - vref;
    ls.d = d;
    ls.ev = ev;
    P c = P(s_.w_cte) * d * d + P(s_.w_speed) * ev * ev;
    // Track bounds: the hard limit is each edge minus the car's half width.
    const P lim_l = wl - P(s_.car_half_width), lim_r = wr - P(s_.car_half_width);
    const P zero(T(0));
    const P ex = simd::vmax(zero, d - (lim_l - P(s_.bound_margin))) + simd::vmax(zero, -d - (lim_r - P(s_.bound_margin)));
    c += P(s_.w_bound) * ex * ex;
    const P outside = simd::vmax(simd::less(lim_l, d), simd::less(lim_r, -d));
    c += P(s_.hard_penalty) * outside;
    hard = simd::vmax(hard, outside);
    for (std::size_t i = 0; i < Nu && i < s_.w_rate.size(); ++i) {
      if (s_.w_rate[i] == 0.0) continue;
      const P du = u[i] - u_prev[i];
      c += P(s_.w_rate[i] * inv_dt2_) * du * du;
    }
    const P amax(s_.slip_angle_max), kmax(s_.slip_ratio_max);
    const P ea = simd::vmax(zero, abs_s(o.alpha_f) - amax) + simd::vmax(zero, abs_s(o.alpha_r) - amax);
    const P ek = simd::vmax(zero, abs_s(o.kappa_f) - kmax) + simd::vmax(zero, abs_s(o.kappa_r) - kmax);
    c += P(s_.w_slip_angle) * ea * ea + P(s_.w_slip_ratio) * ek * ek;
    if (n_opp_ > 0) {
      const int tt = std::min(t, opp_horizon_ - 1);
      const P inv_rs2(1.0 / std::max(1e-9, s_.opponent_safe_radius * s_.opponent_safe_radius));
      const P rc2(s_.opponent_collision_radius * s_.opponent_collision_radius);
      for (int k = 0; k < n_opp_; ++k) {
        const std::size_t j = (static_cast<std::size_t>(k) * opp_horizon_ + tt) * 2;
        const P dx = o.X - P(opp_[j]), dy = o.Y - P(opp_[j + 1]);
        const P d2 = dx * dx + dy * dy;
        c += P(s_.w_opponent) * simd::vmax(zero, P(T(1)) - d2 * inv_rs2);
        const P contact = simd::less(d2, rc2);
        c += P(s_.hard_penalty) * contact;
        hard = simd::vmax(hard, contact);
      }
    }
    return c;
  }

  template <typename P, typename Out>
  [[nodiscard]] P terminal(const P* /*x*/, const Out& /*o*/, Lanes<P>& ls, P& /*hard*/) const {
    return P(s_.terminal_scale) * (P(s_.w_cte) * ls.d * ls.d + P(s_.w_speed) * ls.ev * ls.ev);
  }


 private:
  // The lanes' station indices are computed as vectors, then each lane's record is loaded
  // (independent loads, not a per-lane dependency chain), then the geometry is vector arithmetic.
  template <typename P>
  void station_index(const P& sigma, int (&idx)[P::size]) const {
    using T = typename P::value_type;
    // NaN -> 0 (vmax keeps the second operand when the comparison fails), then <= n - 2.
    const P sc = simd::vmin(simd::vmax(sigma, P(T(0))), P(static_cast<T>(n_ - 2)));
    simd::to_int(sc, idx);
  }
  /// The lanes' stations' position and tangent (x, y, c, s), or with kNext the next station's.
  template <bool kNext = false, typename P>
  void gather(const int (&idx)[P::size], P& sx, P& sy, P& c, P& sn) const {
    using T = typename P::value_type;
    constexpr int W = P::size;
    const Station<T>* st = nullptr;
    if constexpr (std::is_same_v<T, float>) st = st_f_.data(); else st = st_d_.data();
    if constexpr (std::is_same_v<T, float>) {
      static_assert(offsetof(Station<float>, y) == offsetof(Station<float>, x) + sizeof(float) &&
                    offsetof(Station<float>, s) == offsetof(Station<float>, x) + 3 * sizeof(float) &&
                    offsetof(Station<float>, ns) == offsetof(Station<float>, nx) + 3 * sizeof(float));
      P f4[4];
      simd::gather_fields<4>(st, (kNext ? offsetof(Station<float>, nx) : offsetof(Station<float>, x)) / sizeof(float), idx, f4);
      sx = f4[0];
      sy = f4[1];
      c = f4[2];
      sn = f4[3];
    } else {
      T a[W], b[W], e[W], f[W];
      for (int l = 0; l < W; ++l) {
        const Station<T>& q = st[idx[l]];
        a[l] = kNext ? q.nx : q.x;
        b[l] = kNext ? q.ny : q.y;
        e[l] = kNext ? q.nc : q.c;
        f[l] = kNext ? q.ns : q.s;
      }
      sx = P::load(a);
      sy = P::load(b);
      c = P::load(e);
      sn = P::load(f);
    }
  }

  template <typename P>
  void project(const P& X, const P& Y, Lanes<P>& ls, P& d, P& vref, P& wl, P& wr) const {
    using T = typename P::value_type;
    constexpr int W = P::size;
    const Station<T>* st = nullptr;
    if constexpr (std::is_same_v<T, float>) st = st_f_.data(); else st = st_d_.data();
    const P inv_ds(static_cast<T>(1.0 / ds_));
    int idx[W];
    P sx, sy, c, sn, dx, dy;
    P& sigma = ls.sigma;
    for (int pass = 0; pass < 2; ++pass) {
      station_index(sigma, idx);
      // The first pass reuses the last second pass's records where every lane is on the same
      // station again (the values are the ones a gather would load: the same bits).
      if (pass == 0 && simd::same_ints<W>(idx, ls.idx)) {
        sx = ls.sx;
        sy = ls.sy;
        c = ls.c;
        sn = ls.sn;
      } else {
        gather(idx, sx, sy, c, sn);
      }
      dx = X - sx;
      dy = Y - sy;
      sigma = simd::from_int<T, W>(idx) + (dx * c + dy * sn) * inv_ds;
    }
    for (int l = 0; l < W; ++l) ls.idx[l] = idx[l];
    ls.sx = sx;
    ls.sy = sy;
    ls.c = c;
    ls.sn = sn;
    // The second pass's station is the foot point's segment (rollouts move < 1 station/step).
    // The lateral offset is interpolated between those from the segment's two stations (each
    // along its own normal): continuous where a rollout passes to the next segment, where the
    // one station's offset alone jumps by about ds^2 / (2 R) (13 cm in a 15 m hairpin at ds = 2
    // m), a step in the cost that float and double rollouts take at different steps.
    const P f = simd::vmin(simd::vmax(sigma - simd::from_int<T, W>(idx), P(T(0))), P(T(1)));
    P nx, ny, nc, ns;
    gather<true>(idx, nx, ny, nc, ns);
    const P d0 = dy * c - dx * sn;
    d = d0 + f * (((Y - ny) * nc - (X - nx) * ns) - d0);
    if constexpr (std::is_same_v<T, float>) {
      static_assert(offsetof(Station<float>, dwl) == offsetof(Station<float>, v) + 3 * sizeof(float) &&
                    offsetof(Station<float>, dwr) == offsetof(Station<float>, wr) + sizeof(float));
      P a[4], b[2];
      simd::gather_fields<4>(st, offsetof(Station<float>, v) / sizeof(float), idx, a);
      simd::gather_fields<2>(st, offsetof(Station<float>, wr) / sizeof(float), idx, b);
      vref = a[0] + a[1] * f;
      wl = a[2] + a[3] * f;
      wr = b[0] + b[1] * f;
    } else {
      T v0[W], dv[W], l0[W], dl[W], r0[W], dr[W];
      for (int l = 0; l < W; ++l) {
        const Station<T>& q = st[idx[l]];
        v0[l] = q.v;
        dv[l] = q.dv;
        l0[l] = q.wl;
        dl[l] = q.dwl;
        r0[l] = q.wr;
        dr[l] = q.dwr;
      }
      vref = P::load(v0) + P::load(dv) * f;
      wl = P::load(l0) + P::load(dl) * f;
      wr = P::load(r0) + P::load(dr) * f;
    }
  }

  RaceCostSettings s_;
  std::vector<double> px_, py_, cx_, sy_, v_, wl_, wr_, opp_;
  std::vector<Station<float>> st_f_;
  std::vector<Station<double>> st_d_;
  int n_ = 0, n_opp_ = 0, opp_horizon_ = 0, horizon_ = 0;
  double ds_ = 1.0, sigma0_ = 0.0, inv_dt2_ = 1.0;
};

template <typename Dynamics, typename Cost, typename Real = float>
class Mppi {
 public:
  static constexpr int kNx = Dynamics::kNx;
  static constexpr int kNu = Dynamics::kNu;
  static constexpr int W = simd::kLanes<Real>;
  static constexpr int kChunk = 64;  ///< rollouts per work item (fixed: the reduction order)
  static_assert(kNu >= 1 && kNu <= kMppiMaxInputs, "MPPI supports 1..4 inputs");
  static_assert(kChunk % W == 0, "the chunk must be whole packs");
  using P = simd::Pack<Real, W>;
  using State = Eigen::Matrix<double, kNx, 1>;
  using Input = Eigen::Matrix<double, kNu, 1>;
  using Result = MppiResult<kNu>;

  Mppi(Dynamics dynamics, Cost cost, const MppiSettings& s = {})
      : dyn_(std::move(dynamics)), cost_(std::move(cost)), s_(s) {
    validate();
    T_ = s_.horizon;
    K_ = s_.rollouts;
    n_chunks_ = (K_ + kChunk - 1) / kChunk;
    dyn_.input_bounds(lo_.data(), hi_.data());
    for (int i = 0; i < kNu; ++i) {
      if (!(lo_[i] <= hi_[i])) throw InputError("Mppi: the dynamics' input bounds are empty for input " + std::to_string(i));
    }
    const auto Tn = static_cast<std::size_t>(T_) * kNu;
    nominal_.assign(Tn, 0.0);
    for (int t = 0; t < T_; ++t)
      for (int i = 0; i < kNu; ++i) nominal_[idx(t, i)] = std::clamp(0.0, lo_[i], hi_[i]);
    shifted_.assign(Tn, 0.0);
    delta_.assign(Tn, 0.0);
    sg_ = savitzky_golay_matrix(T_, s_.sg_half_window, s_.sg_order);
    sg_buf_.setZero(T_);
    sg_out_.setZero(T_);
    costs_.assign(static_cast<std::size_t>(K_), Real(0));
    chunks_.resize(static_cast<std::size_t>(n_chunks_));
    for (auto& c : chunks_) c.A.assign(Tn, 0.0);
    scratch_.resize(static_cast<std::size_t>(s_.threads));
    for (auto& sc : scratch_) sc.eps.resize(static_cast<std::size_t>(kChunk / W) * Tn);
    if (s_.record_samples) samples_.assign(static_cast<std::size_t>(K_) * Tn, Real(0));
    pool_ = std::make_unique<ThreadPool>(s_.threads);
    u_last_.setZero();
    for (int i = 0; i < kNu; ++i) u_last_[i] = std::clamp(0.0, lo_[i], hi_[i]);
    res_.command = u_last_;
  }

  [[nodiscard]] const MppiSettings& settings() const { return s_; }
  [[nodiscard]] Dynamics& dynamics() { return dyn_; }
  [[nodiscard]] const Dynamics& dynamics() const { return dyn_; }
  [[nodiscard]] Cost& cost() { return cost_; }
  [[nodiscard]] const Cost& cost() const { return cost_; }

  /// The nominal sequence after the last step (the one whose u_0 was sent), u_t in row t.
  [[nodiscard]] double nominal(int t, int i) const { return nominal_[idx(t, i)]; }
  /// Each rollout's cost S_k in the last iteration (+inf: diverged).
  [[nodiscard]] const std::vector<Real>& rollout_costs() const { return costs_; }
  /// The applied sample eps_t^k of rollout k in the last iteration (needs record_samples).
  [[nodiscard]] Real sample(int k, int t, int i) const {
    return samples_.at((static_cast<std::size_t>(k) * T_ + t) * kNu + i);
  }
  [[nodiscard]] const Result& result() const { return res_; }

  /// Change the noise standard deviation of input i from the next step on (a schedule, e.g. the
  /// steering noise falling with speed); throws InputError outside the settings' range.
  void set_sigma(int i, double sigma) {
    if (i < 0 || i >= kNu) throw InputError("Mppi::set_sigma: input " + std::to_string(i) + " is not an input of the dynamics");
    if (!(sigma >= 1e-12 && sigma <= 1e12))
      throw InputError("Mppi::set_sigma: sigma." + std::to_string(i) + " = " + std::to_string(sigma) + " is outside [1e-12, 1e12]");
    s_.sigma[static_cast<std::size_t>(i)] = sigma;
  }

  /// Restart from a constant sequence u (clamped to the bounds), e.g. after a takeover.
  void reset(const Input& u) {
    for (int t = 0; t < T_; ++t)
      for (int i = 0; i < kNu; ++i) nominal_[idx(t, i)] = std::clamp(u[i], lo_[i], hi_[i]);
    for (int i = 0; i < kNu; ++i) u_last_[i] = std::clamp(u[i], lo_[i], hi_[i]);
    shift_pending_ = false;
  }

  /// Replace the nominal sequence (u_t,i = u[t * nu + i], clamped to the bounds), e.g. with
  /// another planner's; the next step starts from it without the warm-start shift.
  void set_nominal(const double* u) {
    for (int t = 0; t < T_; ++t)
      for (int i = 0; i < kNu; ++i) nominal_[idx(t, i)] = std::clamp(u[idx(t, i)], lo_[i], hi_[i]);
    shift_pending_ = false;
  }

  /// One control step from state x0 (the cost's references set beforehand).
  [[nodiscard]] const Result& step(const State& x0) {
    const auto t_start = std::chrono::steady_clock::now();
    res_.command = u_last_;
    res_.iterations = 0;
    res_.feasible = 0;
    res_.cost = std::numeric_limits<double>::infinity();
    res_.effective_samples = 0.0;
    if (!x0.allFinite()) {
      res_.status = MppiStatus::NonFiniteState;
      res_.solve_time = seconds_since(t_start);
      return res_;
    }
    if (shift_pending_) shift();
    shift_pending_ = true;
    for (int i = 0; i < kNx; ++i) x0_[i] = static_cast<Real>(x0[i]);
    cost_.begin(x0.data(), s_.dt, T_);
    bool any_finite = false;
    for (int it = 0; it < s_.iterations; ++it) {
      any_finite = iterate();
      ++res_.iterations;
      if (s_.deadline > 0 && seconds_since(t_start) > s_.deadline) break;
    }
    for (int i = 0; i < kNu; ++i) res_.command[i] = std::clamp(nominal_[idx(0, i)], lo_[i], hi_[i]);
    u_last_ = res_.command;
    res_.solve_time = seconds_since(t_start);
    if (!any_finite || res_.feasible == 0) {
      res_.status = MppiStatus::AllRolloutsInfeasible;
    } else if (s_.deadline > 0 && res_.solve_time > s_.deadline) {
      res_.status = MppiStatus::DeadlineOverrun;
    } else {
      res_.status = MppiStatus::Ok;
    }
    return res_;
  }

 private:
  struct Chunk {
    double m = 0.0;     ///< lowest finite cost in the chunk (inf: none)
    double eta = 0.0;   ///< sum exp(-(S - m)/lambda)
    double eta2 = 0.0;  ///< sum exp(-2(S - m)/lambda)
    int feasible = 0;
    std::vector<double> A;  ///< sum exp(-(S - m)/lambda) eps_t (T x nu)
  };
  struct Scratch {
    std::vector<P> eps;  ///< [block][t][i]
  };

  [[nodiscard]] static double seconds_since(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  [[nodiscard]] std::size_t idx(int t, int i) const { return static_cast<std::size_t>(t) * kNu + i; }

  /// The settings' table (sigma for this model's inputs) and what this controller and its
  /// dynamics add: the generator's counter space and the dynamics' stability limit on dt.
  void validate() const {
    RangeCheck rc;
    s_.check(rc, kNu);
    const double draws = static_cast<double>(s_.rollouts + kChunk) * s_.horizon * ((kNu + 1) / 2);
    if (draws >= 4294967296.0) rc.fail("rollouts x horizon is over the generator's 2^32 counters");
    dyn_.check(s_.dt, rc);
    rc.throw_if_any("MppiSettings");
  }

  /// u_t <- u(t + control_dt / dt), linear interpolation, the last input held past the end.
  void shift() {
    const double c = s_.control_dt / s_.dt;
    for (int t = 0; t < T_; ++t) {
      const double q = std::min(t + c, static_cast<double>(T_ - 1));
      const int a = std::min(static_cast<int>(q), T_ - 1);
      const int b = std::min(a + 1, T_ - 1);
      const double f = q - a;
      for (int i = 0; i < kNu; ++i) shifted_[idx(t, i)] = (1.0 - f) * nominal_[idx(a, i)] + f * nominal_[idx(b, i)];
    }
    nominal_.swap(shifted_);
  }

  /// One MPPI iteration; false when no rollout stayed finite (the sequence is kept).
  bool iterate() {
    rng_ = CounterRng(s_.seed, iteration_++);
    auto job = [this](int chunk, int worker) { rollout_chunk(chunk, worker); };
    pool_->run(n_chunks_, job);
    // Combine the chunks in chunk order (eq. of step 3 with beta = min over chunks).
    double beta = std::numeric_limits<double>::infinity();
    int feasible = 0;
    for (const Chunk& c : chunks_) {
      beta = std::min(beta, c.m);
      feasible += c.feasible;
    }
    res_.feasible = feasible;
    res_.cost = beta;
    if (!std::isfinite(beta)) return false;
    double eta = 0.0, eta2 = 0.0;
    std::fill(delta_.begin(), delta_.end(), 0.0);
    for (const Chunk& c : chunks_) {
      if (!std::isfinite(c.m)) continue;
      const double f = std::exp(-(c.m - beta) / s_.lambda);
      eta += f * c.eta;
      eta2 += f * f * c.eta2;
      for (std::size_t j = 0; j < delta_.size(); ++j) delta_[j] += f * c.A[j];
    }
    res_.effective_samples = eta * eta / eta2;
    // Step 4, then the bounds (the update is a convex combination of feasible inputs: this only
    // removes rounding), step 5, and the bounds again (a smoothed corner can overshoot them).
    for (int t = 0; t < T_; ++t)
      for (int i = 0; i < kNu; ++i)
        nominal_[idx(t, i)] = std::clamp(nominal_[idx(t, i)] + delta_[idx(t, i)] / eta, lo_[i], hi_[i]);
    if (s_.sg_half_window > 0) {
      for (int i = 0; i < kNu; ++i) {
        for (int t = 0; t < T_; ++t) sg_buf_[t] = nominal_[idx(t, i)];
        sg_out_.noalias() = sg_ * sg_buf_;
        for (int t = 0; t < T_; ++t) nominal_[idx(t, i)] = std::clamp(sg_out_[t], lo_[i], hi_[i]);
      }
    }
    return true;
  }

  /// The standard normal draws of one block: draw n = t kNu + i of lane l (into eps[n], replaced
  /// by the applied samples in the rollout loop) is half of the Box-Muller pair n / 2 of its
  /// rollout k, counter k pairs_total() + n / 2, pairs_total() = ceil(T kNu / 2). With an odd kNu
  /// (throttle and brake as two inputs) a pair spans two steps, so no draw is thrown away; with
  /// an even kNu the counters are those of one pair set per step.
  [[nodiscard]] std::uint32_t pairs_total() const { return (static_cast<std::uint32_t>(T_) * kNu + 1u) / 2u; }
  template <bool kSecond = true>
  void draw_pair(int k0, std::uint32_t pair, P& z0, P& z1) const {
    const std::uint32_t total = pairs_total();
    std::uint32_t bits[W];
    for (int l = 0; l < W; ++l) bits[l] = rng_.bits(static_cast<std::uint32_t>(k0 + l) * total + pair);
    simd::normal_pair<Real, W, kSecond>(bits, z0, z1);
  }
  /// Step t's draws alone (the pairs it touches; one that spans two steps is drawn in each, the
  /// same bits both times).
  void draw_step(int k0, int t, P* eps) const {
    const int n0 = t * kNu, n1 = n0 + kNu;
    for (int pr = n0 / 2; 2 * pr < n1; ++pr) {
      P z[2];
      draw_pair(k0, static_cast<std::uint32_t>(pr), z[0], z[1]);
      for (int h = 0; h < 2; ++h)
        if (2 * pr + h >= n0 && 2 * pr + h < n1) eps[2 * pr + h] = z[h];
    }
  }
  /// All the steps' draws of one block, before its rollouts: a loop without a dependency from one
  /// step to the next, so that the generator and Box-Muller pipeline freely instead of waiting
  /// behind each step's dynamics (kept out of the rollout loop's code, not inlined).
  ARS_MPPI_NOINLINE ARS_MPPI_FLATTEN void draw_normals(int k0, P* eps) const {
    const int n = T_ * kNu;
    for (int pr = 0; 2 * pr + 1 < n; ++pr) draw_pair(k0, static_cast<std::uint32_t>(pr), eps[2 * pr], eps[2 * pr + 1]);
    if (n % 2 != 0) {  // the last pair's second draw is not used
      P unused;
      draw_pair<false>(k0, static_cast<std::uint32_t>(n / 2), eps[n - 1], unused);
    }
  }
  /// Where the draws are made (the same counters, so the same bits either way): before the block's
  /// rollouts with 32-byte vectors and more (AVX2 and AVX-512 packs, where the rollout step is
  /// bound by the vector units' throughput: 1.75 -> 1.63 ms for the dynamic benchmark row, 0.87 ->
  /// 0.79 ms for the kinematic), inside the step loop with 16-byte vectors (the x86-64 baseline,
  /// where the step is bound more by its chain of dependent operations and the independent
  /// draws fill it: 5.56 -> 5.20 ms, 2.53 -> 2.29 ms the other way round).
  static constexpr bool kDrawFirst = simd::kVectorBytes >= 32;

  ARS_MPPI_FLATTEN void rollout_chunk(int chunk, int worker) {
    Scratch& sc = scratch_[static_cast<std::size_t>(worker)];
    Chunk& out = chunks_[static_cast<std::size_t>(chunk)];
    const int k_begin = chunk * kChunk;
    const int n_in_chunk = std::min(kChunk, K_ - k_begin);
    const int n_blocks = (n_in_chunk + W - 1) / W;
    const double gamma = s_.control_cost_scale * s_.lambda;
    std::array<P, kNu> gain, sig, lo, hi;
    for (int i = 0; i < kNu; ++i) {
      const double sg = s_.sigma[static_cast<std::size_t>(i)];
      sig[i] = P(sg);
      gain[i] = P(gamma / (sg * sg));
      lo[i] = P(lo_[i]);
      hi[i] = P(hi_[i]);
    }
    Real block_cost[kChunk];
    Real block_ok[kChunk];
    for (int b = 0; b < n_blocks; ++b) {
      const int k0 = k_begin + b * W;
      P x[kNx];
      for (int i = 0; i < kNx; ++i) x[i] = P(x0_[i]);
      P u_prev[kNu];
      for (int i = 0; i < kNu; ++i) u_prev[i] = P(u_last_[i]);
      typename Cost::template Lanes<P> cl;
      cost_.init(cl);
      typename Dynamics::template Outputs<P> o;
      P S(Real(0)), hard(Real(0));
      P* eps = sc.eps.data() + static_cast<std::size_t>(b) * T_ * kNu;
      if constexpr (kDrawFirst) draw_normals(k0, eps);
      for (int t = 0; t < T_; ++t) {
        if constexpr (!kDrawFirst) draw_step(k0, t, eps);
        P v[kNu];
        for (int i = 0; i < kNu; ++i) {
          const P un(nominal_[idx(t, i)]);
          v[i] = clamp_s(un + sig[i] * eps[t * kNu + i], lo[i], hi[i]);
          const P e = v[i] - un;
          eps[t * kNu + i] = e;
          S += gain[i] * un * e;  // gamma u^T Sigma^-1 eps (step 2)
        }
        dyn_.step(x, v, s_.dt, o);
        S += cost_.stage(t, x, v, u_prev, o, cl, hard);
        for (int i = 0; i < kNu; ++i) u_prev[i] = v[i];
      }
      S += cost_.terminal(x, o, cl, hard);
      P ok = simd::finite_mask(S);
      for (int i = 0; i < kNx; ++i) ok = ok * simd::finite_mask(x[i]);
      for (int l = 0; l < W; ++l) {
        const int k = k0 + l;
        const bool valid = k < K_ && ok[l] != Real(0);
        const Real s = valid ? S[l] : std::numeric_limits<Real>::infinity();
        block_cost[b * W + l] = s;
        block_ok[b * W + l] = valid && hard[l] == Real(0) ? Real(1) : Real(0);
        if (k < K_) costs_[static_cast<std::size_t>(k)] = s;
      }
      if (!samples_.empty()) {
        for (int l = 0; l < W && k0 + l < K_; ++l)
          for (int t = 0; t < T_; ++t)
            for (int i = 0; i < kNu; ++i)
              samples_[(static_cast<std::size_t>(k0 + l) * T_ + t) * kNu + i] = eps[t * kNu + i][l];
      }
    }
    // The chunk's reduction relative to its own minimum (steps 3-4 before normalisation).
    Real m = std::numeric_limits<Real>::infinity();
    int feasible = 0;
    for (int j = 0; j < n_blocks * W; ++j) {
      m = std::min(m, block_cost[j]);
      feasible += block_ok[j] != Real(0) ? 1 : 0;
    }
    out.feasible = feasible;
    out.m = static_cast<double>(m);
    std::fill(out.A.begin(), out.A.end(), 0.0);
    out.eta = out.eta2 = 0.0;
    if (!(m < std::numeric_limits<Real>::infinity())) return;
    const P mp(m), inv_lambda(Real(1.0 / s_.lambda));
    P w_blocks[kChunk / W];
    for (int b = 0; b < n_blocks; ++b) {
      const P Sb = P::load(block_cost + b * W);
      // exp(-inf) = 0: diverged and padding lanes carry no weight.
      w_blocks[b] = exp(-(Sb - mp) * inv_lambda);
      for (int l = 0; l < W; ++l) {
        const double w = static_cast<double>(w_blocks[b][l]);
        out.eta += w;
        out.eta2 += w * w;
      }
    }
    // sum_k w_k eps_k per (t, i), j = t kNu + i = idx(t, i): each lane sum in double, lane by lane
    // in order (that order is the result's bits). kGroup of them at once: the sums are independent
    // chains of additions, so interleaved they overlap instead of each waiting on its own latency.
    constexpr int kGroup = 8;
    const int n_j = T_ * kNu;
    const std::size_t block_stride = static_cast<std::size_t>(T_) * kNu;
    for (int j0 = 0; j0 < n_j; j0 += kGroup) {
      const int n_g = std::min(kGroup, n_j - j0);
      P acc[kGroup];
      for (int g = 0; g < kGroup; ++g) {
        acc[g] = P(Real(0));
        if (g >= n_g) continue;
        for (int b = 0; b < n_blocks; ++b) acc[g] += w_blocks[b] * sc.eps[static_cast<std::size_t>(b) * block_stride + j0 + g];
      }
      double sum[kGroup] = {};
      for (int l = 0; l < W; ++l)
        for (int g = 0; g < kGroup; ++g) sum[g] += static_cast<double>(acc[g][l]);
      for (int g = 0; g < n_g; ++g) out.A[static_cast<std::size_t>(j0 + g)] = sum[g];
    }
  }

  Dynamics dyn_;
  Cost cost_;
  MppiSettings s_;
  int T_ = 0, K_ = 0, n_chunks_ = 0;
  std::array<double, kNu> lo_{}, hi_{};
  std::array<Real, kNx> x0_{};
  Input u_last_;
  std::vector<double> nominal_, shifted_, delta_;
  Eigen::MatrixXd sg_;
  Eigen::VectorXd sg_buf_, sg_out_;
  std::vector<Real> costs_;
  std::vector<Real> samples_;
  std::vector<Chunk> chunks_;
  std::vector<Scratch> scratch_;
  std::unique_ptr<ThreadPool> pool_;
  CounterRng rng_{};
  std::uint64_t iteration_ = 0;
  bool shift_pending_ = false;
  Result res_{};
};

}  // namespace ars::control

namespace ars::control {
/// The two variants of the issue: the kinematic model with inputs [steering, acceleration] and
/// the dynamic model with [steering, throttle, brake], both on the race cost.
using KinematicMppi = Mppi<KinematicMppiModel, RaceCost>;
using DynamicMppi = Mppi<DynamicMppiModel, RaceCost>;
}  // namespace ars::control
