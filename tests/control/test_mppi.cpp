// MPPI (ars/control/mppi.hpp): the weighted update against a brute-force softmax over the same
// samples and costs, the lambda -> 0 limit, convergence to the finite-horizon LQR solution on a
// double integrator, bit-identical results for 1, 2 and 3 threads, float against double rollouts
// of the dynamic model, settings validation, no allocation per step, and the typed statuses;
// then the float lanes' approximations (tyre atan and sin, tyre forces, Box-Muller, fast paths)
// against the standard library with their stated error bounds.
#include "optim/eigen_malloc_guard.hpp"  // first: the Eigen allocation hook (see that file)

#include <catch2/catch.hpp>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <vector>

#include "alloc_counter.hpp"
#include "ars/control/mppi.hpp"
#include "ars/model/dynamic_single_track.hpp"

using namespace ars;
using control::MppiSettings;
using control::MppiStatus;

namespace {

// x = [p, v], u = a; exact discretisation of p'' = a with the input held over the step.
struct DoubleIntegrator {
  static constexpr int kNx = 2;
  static constexpr int kNu = 1;
  template <typename P> struct Outputs {};
  void input_bounds(double* lo, double* hi) const {
    lo[0] = -1e6;  // unbounded for the LQ comparison
    hi[0] = 1e6;
  }
  void check(double, RangeCheck&) const {}
  template <typename P>
  void step(P* x, const P* u, double h, Outputs<P>&) const {
    x[0] += P(h) * x[1] + P(0.5 * h * h) * u[0];
    x[1] += P(h) * u[0];
  }
};

// q(x) = q0 p^2 + q1 v^2 on every predicted state; no terminal cost, no explicit input cost (the
// information-theoretic control-cost term supplies it, see the LQR test).
struct Quadratic {
  double q0 = 1.0, q1 = 0.1;
  template <typename P> struct Lanes {};
  void begin(const double*, double, int) {}
  template <typename P> void init(Lanes<P>&) const {}
  template <typename P, std::size_t Nu, typename Out>
  P stage(int, const P* x, const P (&)[Nu], const P (&)[Nu], const Out&, Lanes<P>&, P&) const {
    return P(q0) * x[0] * x[0] + P(q1) * x[1] * x[1];
  }
  template <typename P, typename Out>
  P terminal(const P*, const Out&, Lanes<P>&, P&) const {
    return P(0.0);
  }
};

using LqMppi = control::Mppi<DoubleIntegrator, Quadratic>;

MppiSettings lq_settings() {
  MppiSettings s;
  s.rollouts = 256;
  s.horizon = 20;
  s.dt = 0.1;
  s.control_dt = 0.1;
  s.lambda = 10.0;
  s.sigma = {1.0, 1.0, 1.0, 1.0};
  s.sg_half_window = 0;  // the update itself, unsmoothed
  s.seed = 7;
  return s;
}

// A circle of radius Rc (left turn, counter-clockwise) sampled every ds from the car's position.
struct Circle {
  static constexpr int kN = 100;
  static constexpr double Rc = 200.0, ds = 2.0;
  std::vector<double> x, y, h, v, wl, wr;
  explicit Circle(double speed, double half_width = 6.0) {
    for (int i = 0; i < kN; ++i) {
      const double a = -0.1 + ds * i / Rc;  // starts a little behind the car at angle 0
      x.push_back(Rc * std::sin(a));
      y.push_back(Rc * (1.0 - std::cos(a)));
      h.push_back(a);
      v.push_back(speed);
      wl.push_back(half_width);
      wr.push_back(half_width);
    }
  }
  void apply(control::RaceCost& c) const {
    c.set_path(kN, ds, x.data(), y.data(), h.data(), v.data(), wl.data(), wr.data());
  }
};

MppiSettings dynamic_settings(int threads) {
  MppiSettings s;
  s.rollouts = 200;  // 4 chunks, the last one partial, and padding lanes
  s.horizon = 12;
  s.dt = 0.02;
  s.control_dt = 0.02;
  s.lambda = 5.0;
  s.sigma = {0.01, 0.1, 2e5, 0.0};
  s.threads = threads;
  s.seed = 42;
  return s;
}

template <typename Real>
control::Mppi<control::DynamicMppiModel, control::RaceCost, Real> make_dynamic(int threads, const Circle& c) {
  control::Mppi<control::DynamicMppiModel, control::RaceCost, Real> m(control::DynamicMppiModel(model::av24()),
                                                                       control::RaceCost(), dynamic_settings(threads));
  c.apply(m.cost());
  m.reset(Eigen::Vector3d(0.0, 0.3, 0.0));
  return m;
}

Eigen::Matrix<double, 10, 1> dynamic_x0(double v) {
  return model::DynamicSingleTrack(model::av24()).rolling_state(0.0, 0.3, 0.0, v);
}

}  // namespace

TEST_CASE("MPPI weight update equals the brute-force softmax over its samples", "[control][mppi]") {
  MppiSettings s = lq_settings();
  s.record_samples = true;
  LqMppi mppi(DoubleIntegrator{}, Quadratic{}, s);
  mppi.reset(Eigen::Matrix<double, 1, 1>(-0.4));  // a non-zero u, so the control-cost term counts
  const Eigen::Vector2d x0(2.0, 0.5);
  std::vector<double> before(static_cast<std::size_t>(s.horizon));
  for (int t = 0; t < s.horizon; ++t) before[static_cast<std::size_t>(t)] = mppi.nominal(t, 0);
  const auto& r = mppi.step(x0);
  REQUIRE(r.status == MppiStatus::Ok);
  // Brute force in double: w_k = exp(-S_k / lambda) / sum, computed with the log-sum-exp shift.
  const auto& S = mppi.rollout_costs();
  const double smin = *std::min_element(S.begin(), S.end());
  std::vector<double> w(S.size());
  double eta = 0.0;
  for (std::size_t k = 0; k < S.size(); ++k) eta += (w[k] = std::exp(-(static_cast<double>(S[k]) - smin) / s.lambda));
  double max_err = 0.0, max_delta = 0.0;
  for (int t = 0; t < s.horizon; ++t) {
    double delta = 0.0;
    for (int k = 0; k < s.rollouts; ++k) delta += w[static_cast<std::size_t>(k)] / eta * mppi.sample(k, t, 0);
    max_delta = std::max(max_delta, std::abs(delta));
    max_err = std::max(max_err, std::abs((mppi.nominal(t, 0) - before[static_cast<std::size_t>(t)]) - delta));
  }
  // The controller weighs in float: exp to ~1 ulp and (S - beta) / lambda rounded relative to
  // 6e-8 x (S - beta) / lambda (<= ~20 where a weight still matters) make each weight good to
  // ~1e-6 relative; the float sums over a 64-rollout chunk add ~64 x 6e-8 = 4e-6 at worst. The
  // update is O(sigma = 1): 1e-5 bounds both (measured: 3e-8), 1e4 x below the update's size.
  CHECK(max_delta > 0.05);
  CHECK(max_err < 1e-5);
  // The effective sample size is the brute force's too.
  double w2 = 0.0;
  for (double wk : w) w2 += (wk / eta) * (wk / eta);
  CHECK(r.effective_samples == Approx(1.0 / w2).epsilon(1e-4));
}

TEST_CASE("MPPI with lambda -> 0 moves the nominal onto the best rollout", "[control][mppi]") {
  MppiSettings s = lq_settings();
  s.record_samples = true;
  s.lambda = 1e-9;  // any cost gap in float (>= 1 ulp of S ~ 1e-6) is >= 1e3 lambda: exp underflows to 0
  s.control_cost_scale = 0.0;  // gamma = lambda -> 0 as well; the best rollout is the best state cost
  LqMppi mppi(DoubleIntegrator{}, Quadratic{}, s);
  const Eigen::Vector2d x0(2.0, 0.5);
  const auto& r = mppi.step(x0);
  REQUIRE(r.status == MppiStatus::Ok);
  const auto& S = mppi.rollout_costs();
  const auto best = static_cast<int>(std::min_element(S.begin(), S.end()) - S.begin());
  std::vector<float> sorted(S.begin(), S.end());
  std::sort(sorted.begin(), sorted.end());
  REQUIRE(sorted[1] > sorted[0]);  // a unique best rollout
  CHECK(r.effective_samples == Approx(1.0));
  for (int t = 0; t < s.horizon; ++t) {
    // Nominal was 0: the update is the best sample itself (float -> double, exact).
    CHECK(mppi.nominal(t, 0) == Approx(static_cast<double>(mppi.sample(best, t, 0))).margin(1e-12));
  }
}

TEST_CASE("MPPI converges to the finite-horizon LQR solution on a double integrator", "[control][mppi]") {
  // With the control-cost term (gamma = lambda), MPPI's fixed point is the mean of
  // q*(V) ~ exp(-S(V) / lambda) N(V; 0, Sigma) (Williams et al. 2017, sec. III); for a linear model
  // and quadratic S that is the minimiser of S(V) + lambda / 2 V^T Sigma^-1 V: an LQ problem with
  // input weight R = lambda / (2 sigma^2).
  MppiSettings s = lq_settings();
  s.rollouts = 1024;
  const Quadratic q;
  LqMppi mppi(DoubleIntegrator{}, q, s);
  const Eigen::Vector2d x0(5.0, 0.0);
  const int T = s.horizon;
  const double h = s.dt, R = s.lambda / (2.0 * s.sigma[0] * s.sigma[0]);
  Eigen::Matrix2d A;
  A << 1.0, h, 0.0, 1.0;
  const Eigen::Vector2d B(0.5 * h * h, h);
  const Eigen::Matrix2d Q = Eigen::Vector2d(q.q0, q.q1).asDiagonal();
  // Backward Riccati recursion for J = sum_t R u_t^2 + x_{t+1}^T Q x_{t+1}: with M = Q + P_{t+1},
  // K_t = (R + B^T M B)^-1 B^T M A, P_t = A^T M (A - B K_t), P_T = 0.
  std::vector<Eigen::RowVector2d> K(static_cast<std::size_t>(T));
  Eigen::Matrix2d Pn = Eigen::Matrix2d::Zero();
  for (int t = T - 1; t >= 0; --t) {
    const Eigen::Matrix2d M = Q + Pn;
    const double den = R + B.dot(M * B);
    K[static_cast<std::size_t>(t)] = (B.transpose() * M * A) / den;
    Pn = A.transpose() * M * (A - B * K[static_cast<std::size_t>(t)]);
  }
  std::vector<double> u_lqr(static_cast<std::size_t>(T));
  Eigen::Vector2d x = x0;
  for (int t = 0; t < T; ++t) {
    u_lqr[static_cast<std::size_t>(t)] = -K[static_cast<std::size_t>(t)].dot(x);
    x = A * x + B * u_lqr[static_cast<std::size_t>(t)];
  }
  // MPPI from U = 0, one iteration per step() at the same state, then the mean of the last 40
  // iterations' sequences: each is an importance-sampling estimate of the same mean with fresh
  // samples (the generator's stream advances with every iteration).
  mppi.reset(Eigen::Matrix<double, 1, 1>(0.0));
  std::vector<double> mean(static_cast<std::size_t>(T), 0.0);
  double ess = 0.0;
  const int warmup = 20, avg = 40;
  for (int it = 0; it < warmup + avg; ++it) {
    const auto& r = mppi.step(x0);
    REQUIRE(r.status == MppiStatus::Ok);
    if (it >= warmup) {
      for (int t = 0; t < T; ++t) mean[static_cast<std::size_t>(t)] += mppi.nominal(t, 0) / avg;
      ess += r.effective_samples / avg;
    }
    // The next iteration starts from this one's sequence without the warm-start shift (same x0).
    std::vector<double> keep(static_cast<std::size_t>(T));
    for (int t = 0; t < T; ++t) keep[static_cast<std::size_t>(t)] = mppi.nominal(t, 0);
    mppi.set_nominal(keep.data());
  }
  double max_err = 0.0, max_u = 0.0;
  for (int t = 0; t < T; ++t) {
    max_err = std::max(max_err, std::abs(mean[static_cast<std::size_t>(t)] - u_lqr[static_cast<std::size_t>(t)]));
    max_u = std::max(max_u, std::abs(u_lqr[static_cast<std::size_t>(t)]));
  }
  INFO("max |u_mppi - u_lqr| = " << max_err << ", max |u_lqr| = " << max_u << ", mean ESS = " << ess);
  // Tolerance: each iteration's estimate has a standard error of about sigma_post / sqrt(ESS),
  // with sigma_post <= sigma = 1 (the posterior is narrower than the proposal); averaged over 40
  // iterations that is <= 1 / sqrt(40 ESS). The bound is 5 of those standard errors plus the
  // self-normalised estimator's O(1 / ESS) bias, and it is checked to be well below |u_lqr|.
  const double tol = 5.0 / std::sqrt(avg * ess) + 1.0 / ess;
  INFO("tolerance " << tol);
  CHECK(max_u > 1.0);
  CHECK(tol < 0.1 * max_u);
  CHECK(max_err < tol);
}

TEST_CASE("MPPI gives bit-identical results for 1, 2 and 3 threads", "[control][mppi]") {
  const Circle c(40.0);
  auto m1 = make_dynamic<float>(1, c);
  auto m2 = make_dynamic<float>(2, c);
  auto m3 = make_dynamic<float>(3, c);
  for (int step = 0; step < 3; ++step) {
    const auto x0 = dynamic_x0(40.0 + step);
    m1.dynamics().set_conditions(4, model::Road{});
    m2.dynamics().set_conditions(4, model::Road{});
    m3.dynamics().set_conditions(4, model::Road{});
    const auto& r1 = m1.step(x0);
    const auto& r2 = m2.step(x0);
    const auto& r3 = m3.step(x0);
    REQUIRE(r1.status == MppiStatus::Ok);
    CHECK(r1.command == r2.command);
    CHECK(r1.command == r3.command);
    CHECK(r1.cost == r2.cost);
    CHECK(r1.cost == r3.cost);
    CHECK(m1.rollout_costs() == m2.rollout_costs());
    CHECK(m1.rollout_costs() == m3.rollout_costs());
  }
  // And the seed matters (the comparison above could not pass by everything being constant).
  MppiSettings s = dynamic_settings(1);
  s.seed = 43;
  control::DynamicMppi other(control::DynamicMppiModel(model::av24()), control::RaceCost(), s);
  c.apply(other.cost());
  other.reset(Eigen::Vector3d(0.0, 0.3, 0.0));
  auto m4 = make_dynamic<float>(1, c);
  const auto x0 = dynamic_x0(40.0);
  (void)other.step(x0);
  (void)m4.step(x0);
  CHECK(other.rollout_costs() != m4.rollout_costs());
}

TEST_CASE("MPPI float rollouts agree with double rollouts", "[control][mppi]") {
  const Circle c(40.0);
  auto mf = make_dynamic<float>(1, c);
  auto md = make_dynamic<double>(1, c);
  const auto x0 = dynamic_x0(40.0);
  const auto& rf = mf.step(x0);
  const auto& rd = md.step(x0);
  REQUIRE(rf.status == MppiStatus::Ok);
  REQUIRE(rd.status == MppiStatus::Ok);
  // Same counters, so the same samples up to the float Box-Muller (log and sincos to ~1 ulp).
  // Error budget of the float rollout: 12 steps of ~100 float operations, each rounding by
  // <= 6e-8 relative, accumulate at worst linearly, 12 x 100 x 6e-8 = 7e-5, and in practice as a
  // random walk (~3e-6); the implicit wheel and yaw updates damp rather than amplify it. 5e-5
  // relative (absolute below a cost of 1) sits between the two (measured: 7.5e-6) and still
  // catches a wrong lane or a wrong elementary function: an atan or a sin wrong by 1e-4 moves the
  // costs by far more.
  const auto& Sf = mf.rollout_costs();
  const auto& Sd = md.rollout_costs();
  double max_rel = 0.0;
  for (std::size_t k = 0; k < Sf.size(); ++k) {
    const double d = Sd[k];
    max_rel = std::max(max_rel, std::abs(static_cast<double>(Sf[k]) - d) / std::max(1.0, std::abs(d)));
  }
  INFO("max relative cost difference " << max_rel);
  CHECK(max_rel < 5e-5);
  CHECK(*std::max_element(Sd.begin(), Sd.end()) > 1.0);  // costs of a size where the relative bound bites
  // The command: the weights move by |dS| / lambda <= 5e-5 S / lambda (S / lambda ~ 10 here), so
  // by ~5e-4 relative; the updates are O(sigma), so 1% of sigma per input bounds the difference.
  CHECK(std::abs(rf.command[0] - rd.command[0]) < 1e-4);  // steering [rad], sigma 0.01
  CHECK(std::abs(rf.command[1] - rd.command[1]) < 1e-3);  // pedal, sigma 0.1
  CHECK(std::abs(rf.command[2] - rd.command[2]) < 2e3);   // brake [Pa], sigma 2e5
}

TEST_CASE("MPPI settings are validated and the message names the setting", "[control][mppi]") {
  const auto make = [](MppiSettings s) { return LqMppi(DoubleIntegrator{}, Quadratic{}, s); };
  MppiSettings s = lq_settings();
  s.rollouts = 0;
  CHECK_THROWS_WITH(make(s), Catch::StartsWith("MppiSettings: ") && Catch::Contains("rollouts = 0.000000"));
  s = lq_settings();
  s.lambda = 0.0;
  CHECK_THROWS_WITH(make(s), Catch::StartsWith("MppiSettings: ") && Catch::Contains("lambda = 0.000000"));
  s = lq_settings();
  s.sigma[0] = -1.0;
  CHECK_THROWS_WITH(make(s), Catch::StartsWith("MppiSettings: ") && Catch::Contains("sigma.0 = -1.000000"));
  s = lq_settings();
  s.sg_half_window = 2;
  s.sg_order = 5;
  CHECK_THROWS_WITH(make(s), Catch::StartsWith("MppiSettings: ") && Catch::Contains("sg_order = 5"));
  s = lq_settings();
  s.threads = 0;
  s.dt = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_WITH(make(s), Catch::StartsWith("MppiSettings: ") && Catch::Contains("threads = 0.000000") &&
                                 Catch::Contains("dt = nan"));
  // The dynamic model's explicit lags bound the step.
  MppiSettings d = dynamic_settings(1);
  d.dt = 0.1;
  CHECK_THROWS_WITH(control::DynamicMppi(control::DynamicMppiModel(), control::RaceCost(), d),
                    Catch::StartsWith("MppiSettings: ") && Catch::Contains("dt = 0.100000"));
  control::RaceCostSettings rc;
  rc.w_cte = -1.0;
  CHECK_THROWS_WITH(control::RaceCost(rc), Catch::StartsWith("RaceCostSettings: ") && Catch::Contains("w_cte = -1.000000"));
  CHECK_NOTHROW(make(lq_settings()));
}

TEST_CASE("MPPI step does not allocate after construction", "[control][mppi][alloc]") {
  const Circle c(40.0);
  auto m = make_dynamic<float>(2, c);  // with the pool's worker
  auto x0 = dynamic_x0(40.0);
  (void)m.step(x0);
  {  // positive control: the counter sees allocations
    const long long n0 = test::allocation_count();
    void* volatile v = ::operator new(64);
    ::operator delete(v);
    CHECK(test::allocation_count() > n0);
  }
  const long long n0 = test::allocation_count();
  const int e0 = ars_test::eigen_forbidden_allocations();
  Eigen::internal::set_is_malloc_allowed(false);
  int ok = 0;
  for (int i = 0; i < 5; ++i) {
    x0[model::DynState::X] += 0.8;
    c.apply(m.cost());  // the per-cycle path update copies into preallocated storage
    ok += m.step(x0).status == MppiStatus::Ok;
  }
  Eigen::internal::set_is_malloc_allowed(true);
  CHECK(test::allocation_count() == n0);
  CHECK(ars_test::eigen_forbidden_allocations() == e0);
  CHECK(ok == 5);
}

TEST_CASE("MPPI typed statuses: non-finite state, all rollouts infeasible, deadline", "[control][mppi]") {
  const Circle c(40.0);
  auto m = make_dynamic<float>(1, c);
  const auto& r0 = m.step(dynamic_x0(40.0));
  REQUIRE(r0.status == MppiStatus::Ok);
  const Eigen::Vector3d last = r0.command;

  auto bad = dynamic_x0(40.0);
  bad[model::DynState::vy] = std::numeric_limits<double>::quiet_NaN();
  const auto& r1 = m.step(bad);
  CHECK(r1.status == MppiStatus::NonFiniteState);
  CHECK(r1.command == last);  // held
  CHECK(r1.iterations == 0);

  // 20 m to the right of a 6 m half-width track: every rollout is outside the hard limit.
  auto off = dynamic_x0(40.0);
  off[model::DynState::Y] = -20.0;
  const auto& r2 = m.step(off);
  CHECK(r2.status == MppiStatus::AllRolloutsInfeasible);
  CHECK(r2.feasible == 0);
  CHECK(r2.command.allFinite());

  MppiSettings s = dynamic_settings(1);
  s.deadline = 1e-9;  // [s]
  control::DynamicMppi late(control::DynamicMppiModel(), control::RaceCost(), s);
  c.apply(late.cost());
  const auto& r3 = late.step(dynamic_x0(40.0));
  CHECK(r3.status == MppiStatus::DeadlineOverrun);
  CHECK(r3.solve_time > 1e-9);
  CHECK(r3.command.allFinite());
  CHECK(std::string(control::to_string(r3.status)) == "deadline_overrun");
}

TEST_CASE("Kinematic MPPI steers into a left-hand curve and tracks its speed", "[control][mppi]") {
  const Circle c(30.0);
  MppiSettings s;
  s.rollouts = 256;
  s.horizon = 25;
  s.dt = 0.04;
  s.control_dt = 0.04;
  s.lambda = 5.0;
  s.sigma = {0.02, 1.0, 0.0, 0.0};
  s.iterations = 3;
  control::KinematicMppi m(control::KinematicMppiModel(), control::RaceCost(), s);
  c.apply(m.cost());
  const Eigen::Vector4d x0(0.0, 0.0, 0.0, 25.0);  // on the line, 5 m/s slow
  const auto& r = m.step(x0);
  REQUIRE(r.status == MppiStatus::Ok);
  // Steady-state kinematic steering on R = 200 m: atan(L / R) = 0.0149 rad; the accel is positive.
  CHECK(r.command[0] > 0.005);
  CHECK(r.command[0] < 0.05);
  CHECK(r.command[1] > 0.0);
}

TEST_CASE("The signed-pedal dynamics equal the three-input model at the pedals it maps to", "[control][mppi]") {
  // Reference: DynamicMppiModel stepped with throttle = max(pedal, 0) and brake = brake_max
  // max(-pedal, 0) by hand, on double lanes; the two must agree to the last bit (same operations).
  const model::VehicleParams p = model::av24();
  control::DynamicMppiModelSettings ms;
  ms.throttle_max = 0.8;
  ms.brake_max = 4.0e6;
  const control::DynamicMppiModel base(p, ms);
  const control::DynamicPedalMppiModel pedal(p, ms);
  double lo[2], hi[2];
  pedal.input_bounds(lo, hi);
  CHECK(lo[1] == -1.0);
  CHECK(hi[1] == 1.0);
  CHECK(hi[0] == p.steering.delta_max);
  using P = simd::Pack<double, simd::kLanes<double>>;
  const model::DynamicSingleTrack dst(p);
  const auto x0 = dst.rolling_state(0.0, 0.0, 0.0, 30.0);
  for (const double u1 : {-1.0, -0.3, 0.0, 0.4, 1.0}) {
    P xa[control::DynamicPedalMppiModel::kNx], xb[control::DynamicPedalMppiModel::kNx];
    for (int i = 0; i < control::DynamicPedalMppiModel::kNx; ++i) xa[i] = xb[i] = P(x0[i]);
    const P ua[2] = {P(0.02), P(u1)};
    const P ub[3] = {P(0.02), P(0.8 * std::max(u1, 0.0)), P(4.0e6 * std::max(-u1, 0.0))};
    control::VehicleLanes<P> oa, ob;
    for (int k = 0; k < 5; ++k) {
      pedal.step(xa, ua, 0.02, oa);
      base.step(xb, ub, 0.02, ob);
    }
    for (int i = 0; i < control::DynamicPedalMppiModel::kNx; ++i) CHECK(xa[i][0] == xb[i][0]);
    const auto [thr, brk] = pedal.pedals(u1);
    CHECK(thr == 0.8 * std::max(u1, 0.0));
    CHECK(brk == 4.0e6 * std::max(-u1, 0.0));
  }
}

TEST_CASE("MPPI set_sigma takes effect from the next step and refuses bad values", "[control][mppi]") {
  MppiSettings s = lq_settings();
  s.record_samples = true;
  LqMppi m(DoubleIntegrator{}, Quadratic{}, s);
  m.set_sigma(0, 0.25);
  CHECK(m.settings().sigma[0] == 0.25);
  const Eigen::Vector2d x0(1.0, 0.0);
  REQUIRE(m.step(x0).status == MppiStatus::Ok);
  // The applied samples' spread is the new sigma: K T = 5120 draws of N(0, 0.25^2) (unbounded
  // input), whose sample standard deviation is within 3 standard errors, 3 x 0.25 / sqrt(2 x
  // 5120) = 0.0074, of 0.25 (the 16-bit Box-Muller's variance bias is 1e-4 relative).
  double ss = 0.0;
  for (int k = 0; k < s.rollouts; ++k)
    for (int t = 0; t < s.horizon; ++t) ss += static_cast<double>(m.sample(k, t, 0)) * m.sample(k, t, 0);
  CHECK(std::sqrt(ss / (s.rollouts * s.horizon)) == Approx(0.25).margin(0.0074));
  CHECK_THROWS_WITH(m.set_sigma(1, 0.1), Catch::Contains("input 1"));
  CHECK_THROWS_WITH(m.set_sigma(0, -1.0), Catch::Contains("sigma.0"));
  CHECK_THROWS_WITH(m.set_sigma(0, std::numeric_limits<double>::quiet_NaN()), Catch::Contains("sigma.0"));
  CHECK(m.settings().sigma[0] == 0.25);  // unchanged by the refused calls
}

// ---- the float lanes' approximations (ars/control/mppi_kernels.hpp), against the standard
// library in double over the ranges the rollouts use. Compiled here for the baseline (SSE2)
// build and once more in test_mppi_avx2 (AVX2 + FMA), so both vector widths are covered. One
// float ulp is 6e-8 relative: each bound below is the kernel's own fit error plus a few ulps of
// float evaluation, and is far below what the float-against-double rollout test above resolves
// (an atan or a sin wrong by 1e-4).

namespace {
using FV = simd::detail::VF;
constexpr int kVL = simd::detail::Vec<float>::L;

// max |f(x) - ref(x)| and max |f(x) - ref(x)| / |ref(x)| over n + 1 evenly spaced floats in [lo, hi].
template <typename F, typename R>
std::pair<double, double> kernel_error(F f, R ref, double lo, double hi, int n) {
  double ea = 0.0, er = 0.0;
  for (int i = 0; i <= n; i += kVL) {
    FV x;
    for (int l = 0; l < kVL; ++l) x[l] = static_cast<float>(lo + (hi - lo) * std::min(i + l, n) / n);
    const FV y = f(x);
    for (int l = 0; l < kVL; ++l) {
      const double r = ref(static_cast<double>(x[l]));
      const double e = std::abs(static_cast<double>(y[l]) - r);
      ea = std::max(ea, e);
      if (r != 0.0) er = std::max(er, e / std::abs(r));
    }
  }
  return {ea, er};
}
FV splat_v(float s) { return simd::detail::splat(s); }
}  // namespace

TEST_CASE("MPPI tyre kernels: atan and sin on the Magic Formula's ranges", "[control][mppi][numerics]") {
  const auto atan_ref = [](double x) { return std::atan(x); };
  // atan_tyre_v: the degree-7 fit's 1.2e-7 relative plus the evaluation's rounding (measured:
  // 2.3e-7 relative, 1.8e-7 absolute on [-1, 1]; 2.0e-7 / 1.7e-7 on [1, 1e3]). Bounds: 3e-7.
  const auto [a_abs, a_rel] = kernel_error(simd::detail::atan_tyre_v, atan_ref, -1.0, 1.0, 400000);
  const auto [b_abs, b_rel] = kernel_error(simd::detail::atan_tyre_v, atan_ref, 1.0, 1e3, 400000);
  INFO("atan: [-1, 1] abs " << a_abs << " rel " << a_rel << "; [1, 1e3] abs " << b_abs << " rel " << b_rel);
  CHECK(a_rel < 3e-7);
  CHECK(a_abs < 3e-7);
  CHECK(b_rel < 3e-7);
  CHECK(b_abs < 3e-7);
  // The limits: atan(0) = 0, atan(+inf) = pi/2, NaN through.
  const FV e = simd::detail::atan_tyre_v(FV{} + std::numeric_limits<float>::infinity());
  CHECK(e[0] == Approx(1.5707963267948966).epsilon(1e-7));
  CHECK(simd::detail::atan_tyre_v(FV{})[0] == 0.0f);
  CHECK(std::isnan(simd::detail::atan_tyre_v(splat_v(std::numeric_limits<float>::quiet_NaN()))[0]));
  // sin_tyre_v: the degree-4 fit's 8e-9 relative plus the evaluation and pi - x's rounding
  // (measured: 1.2e-7 absolute and relative on [-pi/2, pi]). Bounds: 2e-7.
  const auto [s_abs, s_rel] = kernel_error(simd::detail::sin_tyre_v, [](double x) { return std::sin(x); }, -kPi / 2,
                                           kPi, 400000);
  INFO("sin: abs " << s_abs << " rel " << s_rel);
  CHECK(s_abs < 2e-7);
  CHECK(s_rel < 2e-7);
  CHECK(std::isnan(simd::detail::sin_tyre_v(splat_v(std::numeric_limits<float>::quiet_NaN()))[0]));
}

TEST_CASE("MPPI float tyre forces agree with the double model's", "[control][mppi][numerics]") {
  // AxleTyre::forces on float packs (the specialised kernel) against the generic double forces()
  // over kappa in [-1, 1], alpha in [-0.4, 0.4] rad and three loads, both AV-24 axles. Measured:
  // 3.9e-7 of the axle's peak force; bound 1e-6 (a few ulps of each of the ~15 float operations
  // on the way, and 100x below a force error the rollouts would show).
  // The tabulated shapes (PreparedAxleTyre with tabulate, the AVX2 and AVX-512 builds' rollout
  // tyres: 8 or 16 quintic pieces in u = rho / (1 + rho)) the same way, out to 20x the peak
  // slips: the fit's 3e-7 (8 pieces) or 4e-9 (16) of the peak, measured in double over the AV-24
  // curves, plus float rounding; measured 8.3e-7 (AVX2) and 8.0e-7 (AVX-512); bound 2e-6, 50x
  // below a force error the rollouts would show.
  using P = simd::Pack<float, simd::kLanes<float>>;
  const model::VehicleParams p = model::av24();
  const model::AxleTyre axles[] = {{p.tyre_lon_front, p.tyre_lat_front}, {p.tyre_lon_rear, p.tyre_lat_rear}};
  // The largest force error over the grid, relative to the axle's peak force: float forces F
  // (on lanes) against the double model at slips kappa(i, l) and alpha(j).
  const auto max_error = [](const model::AxleTyre& t, const auto& F, const auto& kappa, const auto& alpha) {
    double e = 0.0;
    for (const double Fz : {500.0, 3000.0, 8000.0}) {
      const double peak = std::max(t.lon.D0 / t.lon.Fz0, t.lat.D0 / t.lat.Fz0) * Fz;
      for (int i = -100; i <= 100; ++i) {
        for (int j = -40; j <= 40; ++j) {
          P k, a, f;
          for (int l = 0; l < P::size; ++l) {
            k.set(l, static_cast<float>(kappa(i, l)));
            a.set(l, static_cast<float>(alpha(j)));
            f.set(l, static_cast<float>(Fz));
          }
          const auto Ff = F(k, a, f);
          for (int l = 0; l < P::size; ++l) {
            const auto D = t.forces(static_cast<double>(k[l]), static_cast<double>(a[l]), Fz);
            e = std::max({e, std::abs(Ff.Fx[l] - D.Fx) / peak, std::abs(Ff.Fy[l] - D.Fy) / peak});
          }
        }
      }
    }
    return e;
  };
  double err = 0.0, err_table = 0.0;
  for (const auto& t : axles) {
    const model::PreparedAxleTyre<P> tabled(t, true);
    CHECK(tabled.tabled == simd::detail::kHasShapeTable);
    err_table = std::max(err_table, max_error(t, tabled,  // to +-20 peak slips
                                              [&](int i, int l) { return 0.02 * i * t.kappa_peak * (1.0 + 0.01 * l); },
                                              [&](int j) { return 0.5 * j * t.alpha_peak; }));
    err = std::max(err, max_error(
                            t, [&](const P& k, const P& a, const P& f) { return t.forces(k, a, f); },
                            [](int i, int l) { return 0.01 * i + 1e-4 * l; }, [](int j) { return 0.01 * j; }));
  }
  INFO("max |F_float - F_double| / peak = " << err << ", tabulated " << err_table);
  CHECK(err < 1e-6);
  CHECK(err_table < 2e-6);
  // Pure slip stays pure: zero slip gives zero force, exactly.
  const auto F0 = axles[0].forces(P(0.0f), P(0.05f), P(3000.0f));
  CHECK(F0.Fx[0] == 0.0f);
  CHECK(F0.Fy[0] != 0.0f);
}

TEST_CASE("MPPI float Box-Muller draws agree with the double reference", "[control][mppi][numerics]") {
  // Every 16-bit radius value, with angles spread over all 65536 values: the float path (integer
  // quadrant reduction, Cephes polynomials, log without its checks) against std::log, std::sin and
  // std::cos in double on the same bits. Measured: 6.0e-7 absolute, at |z| <= 4.71 where one float
  // ulp is 4.8e-7; bound 1.5e-6 (3 ulps there).
  using P = simd::Pack<float, simd::kLanes<float>>;
  using PD = simd::Pack<double, simd::kLanes<double>>;
  std::uint32_t bits[P::size];
  double err = 0.0, ss = 0.0;
  for (std::uint32_t hi = 0; hi < (1u << 16); ++hi) {
    for (int l = 0; l < P::size; ++l)
      bits[l] = (hi << 16) | ((hi * 40503u + static_cast<std::uint32_t>(l) * 4099u) & 0xffffu);
    P z0, z1;
    simd::normal_pair(bits, z0, z1);
    for (int h = 0; h < P::size; h += PD::size) {
      PD d0, d1;
      simd::normal_pair(bits + h, d0, d1);
      for (int l = 0; l < PD::size; ++l) {
        err = std::max({err, std::abs(z0[h + l] - d0[l]), std::abs(z1[h + l] - d1[l])});
        ss += d0[l] * d0[l] + d1[l] * d1[l];
      }
    }
  }
  INFO("max |z_float - z_double| = " << err);
  CHECK(err < 1.5e-6);
  // And the draws are standard normal in the mean square (1 - 1e-4 for the 16-bit radius).
  CHECK(ss / (2.0 * P::size * 65536.0) == Approx(1.0).margin(0.01));
}

TEST_CASE("MPPI fast paths of sin/cos and tanh give the general path's bits", "[control][mppi][numerics]") {
  // sincos_v skips the reduction when every lane is below 0.78 rad, tanh_v the exp when every
  // lane is saturated (|x| >= 10). A vector with one lane outside takes the general path: the
  // other lanes must come out the same bit for bit.
  FV small, mixed;
  for (int l = 0; l < kVL; ++l) small[l] = mixed[l] = -0.77f + 1.54f * static_cast<float>(l) / kVL;
  mixed[kVL - 1] = 2.0f;
  FV s1, c1, s2, c2;
  simd::detail::sincos_v(small, s1, c1);
  simd::detail::sincos_v(mixed, s2, c2);
  for (int l = 0; l < kVL - 1; ++l) {
    CHECK(s1[l] == s2[l]);
    CHECK(c1[l] == c2[l]);
    CHECK(s1[l] == Approx(std::sin(static_cast<double>(small[l]))).margin(1e-7));
  }
  FV big, bmix;
  for (int l = 0; l < kVL; ++l) big[l] = bmix[l] = (l % 2 ? -1.0f : 1.0f) * (10.0f + 37.0f * static_cast<float>(l));
  bmix[kVL - 1] = 0.3f;
  const FV t1 = simd::detail::tanh_v(big), t2 = simd::detail::tanh_v(bmix);
  for (int l = 0; l < kVL - 1; ++l) {
    CHECK(t1[l] == t2[l]);
    CHECK(t1[l] == (l % 2 ? -1.0f : 1.0f));
  }
  CHECK(std::isnan(simd::detail::tanh_v(splat_v(std::numeric_limits<float>::quiet_NaN()))[0]));
  // abs_s and max_s on lanes: the scalar semantics but for the sign of a zero.
  using P = simd::Pack<float, simd::kLanes<float>>;
  CHECK(abs_s(P(-2.5f))[0] == 2.5f);
  CHECK(abs_s(P(3.0f))[0] == 3.0f);
  CHECK(max_s(P(std::numeric_limits<float>::quiet_NaN()), P(1.0f))[0] == 1.0f);  // NaN -> b, as max_s
  CHECK(min_s(P(-1.0f), P(2.0f))[0] == -1.0f);
}

TEST_CASE("MPPI float atan fast path gives the general path's bits", "[control][mppi][numerics]") {
  // atan_v skips its three-way reduction when every lane is within tan(pi/8): the other lanes of
  // a vector with one lane outside must come out the same bit for bit.
  FV small, mixed;
  for (int l = 0; l < kVL; ++l) small[l] = mixed[l] = -0.41f + 0.82f * static_cast<float>(l) / kVL;
  mixed[kVL - 1] = 3.0f;
  const FV a1 = simd::detail::atan_v(small), a2 = simd::detail::atan_v(mixed);
  for (int l = 0; l < kVL - 1; ++l) {
    CHECK(a1[l] == a2[l]);
    CHECK(a1[l] == Approx(std::atan(static_cast<double>(small[l]))).margin(2e-7));
  }
  CHECK(a2[kVL - 1] == Approx(std::atan(3.0)).margin(2e-7));
  CHECK(std::isnan(simd::detail::atan_v(splat_v(std::numeric_limits<float>::quiet_NaN()))[0]));
}

TEST_CASE("MPPI record gather: every lane gets its own record's fields", "[control][mppi][numerics]") {
  // simd::gather_fields (the raceline lookup's transpose, one vector path per width: 4, 8 and 16
  // float lanes per vector) against reading each lane's record one by one. The values are only
  // moved, so they must match exactly, for 2 and 4 fields, at every offset a 10-float record
  // allows, with repeated, reversed and scattered indices.
  using P = simd::Pack<float, simd::kLanes<float>>;
  struct Rec {
    float f[10];
  };
  std::vector<Rec> recs(97);
  for (std::size_t r = 0; r < recs.size(); ++r)
    for (int k = 0; k < 10; ++k) recs[r].f[k] = static_cast<float>(1000 * r + static_cast<std::size_t>(k)) + 0.25f;
  int mismatches = 0, checked = 0;
  for (int pattern = 0; pattern < 4; ++pattern) {
    int idx[P::size];
    for (int l = 0; l < P::size; ++l) {
      const int scattered = (37 * l + 11) % 97;
      idx[l] = pattern == 0 ? l : pattern == 1 ? P::size - 1 - l : pattern == 2 ? 5 : scattered;
    }
    for (std::size_t offset = 0; offset + 4 <= 10; ++offset) {
      P out4[4], out2[2];
      simd::gather_fields<4>(recs.data(), offset, idx, out4);
      simd::gather_fields<2>(recs.data(), offset, idx, out2);
      for (int l = 0; l < P::size; ++l) {
        const float* f = recs[static_cast<std::size_t>(idx[l])].f + offset;
        for (int k = 0; k < 4; ++k, ++checked) mismatches += out4[k][l] == f[k] ? 0 : 1;
        for (int k = 0; k < 2; ++k, ++checked) mismatches += out2[k][l] == f[k] ? 0 : 1;
      }
    }
  }
  INFO(checked << " fields checked on " << P::size << " lanes");
  CHECK(checked == 4 * 7 * 6 * P::size);
  CHECK(mismatches == 0);
}

TEST_CASE("MPPI float torque map: the prepared table gives simd::table_lookup's bits", "[control][mppi][numerics]") {
  // The prepared float table (DynamicSingleTrack::Constants on float lanes) evaluates one
  // segment's line with the accumulated prefix where every lane is in that segment, and the
  // clamped sum of all segments otherwise; both must equal simd::table_lookup (the unprepared
  // lane-wise interpolation) bit for bit, over lanes within one segment, across several, and
  // outside the table on both sides. And both are within 1e-6 of the peak torque of LinearTable
  // in double (measured: 5e-8).
  using P = simd::Pack<float, simd::kLanes<float>>;
  const auto& map = model::av24().powertrain.torque_map;
  const model::PreparedTable<P, 9> table(map);
  CHECK(table.one_segment_path);  // the AV-24 map's breakpoints are exact in float
  double err = 0.0;
  int mismatches = 0;
  for (int i = 0; i <= 900; ++i) {
    for (const double spread : {0.0, 1.0, 5.0, 400.0}) {
      P q;
      for (int l = 0; l < P::size; ++l) q.set(l, static_cast<float>(10.0 * i - 200.0 + spread * l));
      const P y = table(q);
      const P ref = simd::table_lookup(map, q, static_cast<P*>(nullptr));
      for (int l = 0; l < P::size; ++l) {
        mismatches += y[l] == ref[l] ? 0 : 1;
        err = std::max(err, std::abs(y[l] - map(static_cast<double>(q[l]))) / 567.0);
      }
    }
  }
  INFO("max error / peak " << err);
  CHECK(mismatches == 0);
  CHECK(err < 1e-6);
}

TEST_CASE("MPPI dynamic policy step is the linearly implicit Euler step of the model", "[control][mppi][numerics]") {
  // x+ = x + h f(x) / (1 + h j) on vy, r, omega_f, omega_r (j: the linear-tyre diagonal of the
  // Jacobian, DynamicMppiModel's documentation) and x + h f(x) on the other states, computed here
  // from the double model's derivative (gear and road given), against the policy's step with its
  // prepared constants (model and integrator). Double lanes: 1e-12 relative (measured: 0); float
  // lanes (float model and kernels): 5e-6 relative to the state's scale (measured: 1.3e-6, on
  // the load-transfer lag, whose rate amplifies the tyre forces' error; 4e-8 on the others).
  const model::VehicleParams p = model::av24();
  const model::DynamicSingleTrack dst(p);
  control::DynamicMppiModel pol(p);
  const model::Road road{-0.15, 0.0, 0.95, 0.8};
  const int gear = 5;
  pol.set_conditions(gear, road);
  const double h = 0.02;
  auto x = dst.rolling_state(120.0, -40.0, 0.75, 45.0);
  x[model::DynState::vy] = 0.4;
  x[model::DynState::r] = 0.12;
  x[model::DynState::omega_f] *= 1.01;
  x[model::DynState::omega_r] *= 1.03;
  x[model::DynState::delta] = 0.02;
  x[model::DynState::ax_lt] = 1.5;
  const Eigen::Vector3d u(0.03, 0.6, 0.0);
  model::DynOutputs<double> o;
  const auto f = dst.derivative(x, u, gear, road, nullptr, nullptr, &o);
  const auto stiff = [](const model::MagicFormula& mf) { return mf.B * mf.C * mf.D0 / mf.Fz0; };
  const double V = std::max(std::abs(x[model::DynState::vx]), model::DynamicSingleTrack::kSlipSpeedMin);
  const double mu = road.mu_scale, R2 = p.wheel_radius * p.wheel_radius, G = dst.overall_ratio(gear);
  const double Cf = stiff(p.tyre_lat_front) * o.Fz_f * mu, Cr = stiff(p.tyre_lat_rear) * o.Fz_r * mu;
  Eigen::Matrix<double, 10, 1> j = Eigen::Matrix<double, 10, 1>::Zero();
  j[model::DynState::vy] = (Cf + Cr) / (p.mass * V);
  j[model::DynState::r] = (Cf * p.lf * p.lf + Cr * p.lr * p.lr) / (p.Iz * V);
  j[model::DynState::omega_f] = stiff(p.tyre_lon_front) * o.Fz_f * mu * R2 / (p.Iw_front * V);
  j[model::DynState::omega_r] =
      stiff(p.tyre_lon_rear) * o.Fz_r * mu * R2 / ((p.Iw_rear + p.powertrain.engine_inertia * G * G) * V);
  Eigen::Matrix<double, 10, 1> ref;
  for (int i = 0; i < 10; ++i) ref[i] = x[i] + h * f[i] / (1.0 + h * j[i]);
  const auto run = [&](auto tag, double tol) {
    using P = decltype(tag);
    P xs[10];
    for (int i = 0; i < 10; ++i) xs[i] = P(x[i]);
    const P us[3] = {P(u[0]), P(u[1]), P(u[2])};
    control::VehicleLanes<P> out;
    pol.step(xs, us, h, out);
    for (int i = 0; i < 10; ++i) {
      INFO("state " << i << ": " << static_cast<double>(xs[i][0]) << " against " << ref[i]);
      CHECK(std::abs(static_cast<double>(xs[i][0]) - ref[i]) <= tol * std::max(1.0, std::abs(ref[i])));
    }
  };
  run(simd::Pack<double, simd::kLanes<double>>{}, 1e-12);
  run(simd::Pack<float, simd::kLanes<float>>{}, 5e-6);
}

TEST_CASE("RaceCost's cached first projection pass gives a fresh projection's bits", "[control][mppi]") {
  // The first of the two Gauss-Newton passes reuses the last second pass's station where every
  // lane is on it again; lanes whose cache is cleared before every step (so every pass gathers)
  // must give the same costs and station indices bit for bit, along a rollout that crosses many
  // stations.
  using P = simd::Pack<float, simd::kLanes<float>>;
  const Circle c(40.0);
  control::RaceCost cost;
  c.apply(cost);
  const double x0[4] = {0.0, 0.3, 0.0, 40.0};
  cost.begin(x0, 0.02, 50);
  control::RaceCost::Lanes<P> a, b;
  cost.init(a);
  cost.init(b);
  P hard_a(0.0f), hard_b(0.0f);
  const P u[2] = {P(0.0f), P(0.0f)};
  control::VehicleLanes<P> o{};
  int hits = 0;
  for (int t = 0; t < 50; ++t) {
    // Lanes on a circle of slightly different radii, 0.8 m per step (~0.4 stations).
    for (int l = 0; l < P::size; ++l) {
      const double ang = 0.8 * (t + 1) / Circle::Rc, rr = Circle::Rc - 1.0 + 0.15 * l;
      o.X.set(l, static_cast<float>(rr * std::sin(ang)));
      o.Y.set(l, static_cast<float>(Circle::Rc - rr * std::cos(ang)));
    }
    o.v = P(39.0f);
    for (int& i : b.idx) i = -1;
    bool same_station = true;
    for (int l = 0; l < P::size; ++l) same_station = same_station && a.idx[l] == static_cast<int>(a.sigma[l]);
    hits += same_station ? 1 : 0;
    const P ca = cost.stage(t, static_cast<const P*>(nullptr), u, u, o, a, hard_a);
    const P cb = cost.stage(t, static_cast<const P*>(nullptr), u, u, o, b, hard_b);
    for (int l = 0; l < P::size; ++l) {
      CHECK(ca[l] == cb[l]);
      CHECK(a.sigma[l] == b.sigma[l]);
      CHECK(a.idx[l] == b.idx[l]);
    }
  }
  CHECK(hits > 10);  // the cached path was taken
}
