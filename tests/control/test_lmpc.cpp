// Lateral LMPC: the error model against the nonlinear single-track model's exact Jacobian and
// steady state, the condensed QP against a brute-force minimisation of the cost by forward
// simulation (unconstrained: closed form; constrained: no feasible perturbation does better),
// typed failures and no allocation per step. The closed loops on LVMS are in
// test_lmpc_closed_loop.cpp (the closed-loop program, tests/CMakeLists.txt).
#include "optim/eigen_malloc_guard.hpp"  // first: the Eigen allocation hook (see that file)

#include <catch2/catch.hpp>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "alloc_counter.hpp"
#include "ars/control/lmpc.hpp"
#include "ars/core/rng.hpp"
#include "ars/model/dynamic_single_track.hpp"
#include "ars/track/embedded.hpp"

using namespace ars;
using control::LateralMpc;
using control::LmpcSettings;

namespace {

struct ConstPath {
  double kappa = 0.0, bank_angle = 0.0;
  [[nodiscard]] double curvature(double) const { return kappa; }
  [[nodiscard]] double bank(double) const { return bank_angle; }
};

// The MPC's cost evaluated by simulating its own discrete model step by step: independent of the
// condensing (Psi, W, the rank update) that the QP is built from.
double simulated_cost(const LateralMpc& mpc, const LmpcSettings& s, const ConstPath& path, double v,
                      const Eigen::Matrix<double, 5, 1>& x0, const Eigen::VectorXd& U, double u_prev) {
  const control::LateralErrorModel m = mpc.linearise(v, path.kappa, 0.0, path.bank_angle);
  LateralMpc::Mat Ad;
  LateralMpc::Vec Bd, cd;
  LateralMpc::discretise(m, s.dt, Ad, Bd, cd);
  Eigen::Matrix<double, 5, 1> x = x0;
  double J = 0.0, up = u_prev;
  const double q[4] = {s.q_ey, s.q_ey_dot, s.q_epsi, s.q_epsi_dot};
  const double ref[4] = {0.0, 0.0, m.e_psi_ss, 0.0};
  for (Eigen::Index k = 0; k < U.size(); ++k) {
    x = Ad * x + Bd * U(k) + cd;
    const double w = k == U.size() - 1 ? s.terminal_scale : 1.0;
    for (int i = 0; i < 4; ++i) J += w * q[i] * (x(i) - ref[i]) * (x(i) - ref[i]);
    J += s.r_u * (U(k) - m.delta_ss) * (U(k) - m.delta_ss) + s.r_du * (U(k) - up) * (U(k) - up);
    up = U(k);
  }
  return 0.5 * J;  // the QP's 1/2 U^T G U + a^T U convention
}

LmpcSettings small_settings() {
  LmpcSettings s;
  s.horizon = 12;
  s.delay = 0.0;  // no replay: x0 is the QP's initial state
  return s;
}

}  // namespace

TEST_CASE("LMPC error model matches the nonlinear model's Jacobian on a straight", "[control][lmpc]") {
  // On a straight at zero slip, e_y' = vy and e_psi' = r, so the error model's rows are the
  // single-track model's d(vy')/d(vy, r, delta) and d(r')/d(...) (Rajamani eq. 2.31 = 2.45).
  const model::VehicleParams p = model::av24();
  const model::DynamicSingleTrack dst(p);
  const LateralMpc mpc(p);
  for (double v : {20.0, 50.0, 75.0}) {
    const auto m = mpc.linearise(v, 0.0, 0.0, 0.0);
    const auto x = dst.rolling_state(0, 0, 0, v);
    Eigen::Matrix<double, 10, 10> J;
    (void)dst.derivative(x, model::DynamicSingleTrack::Input<double>(0, 0, 0), 4, model::Road{}, &J, nullptr);
    using S = model::DynState;
    // Exact AD Jacobian vs the closed form: agreement to rounding (1e-9 relative); the normal
    // loads differ only by rolling resistance, which the lateral rows do not see.
    const auto rel = [](double a, double b) { return std::abs(a - b) / std::max(1.0, std::abs(b)); };
    CHECK(rel(m.A(1, 1), J(S::vy, S::vy)) < 1e-9);
    CHECK(rel(m.A(1, 3), J(S::vy, S::r) + v) < 1e-9);  // vy' has -vx r; e_y'' = vy' + v e_psi'
    CHECK(rel(m.A(1, 4), J(S::vy, S::delta)) < 1e-9);
    CHECK(rel(m.A(3, 1), J(S::r, S::vy)) < 1e-9);
    CHECK(rel(m.A(3, 3), J(S::r, S::r)) < 1e-9);
    CHECK(rel(m.A(3, 4), J(S::r, S::delta)) < 1e-9);
  }
}

TEST_CASE("LMPC steady state holds the nonlinear model in a banked corner", "[control][lmpc]") {
  // The linearisation point (side slip e_psi_ss, steering delta_ss) must be an equilibrium of
  // the nonlinear model on a curve: vy' and r' vanish there, up to the inverse-Magic-Formula
  // table's interpolation (48 points: force error ~1e-3 of the peak -> ~0.02 m/s^2).
  const model::VehicleParams p = model::av24();
  const model::DynamicSingleTrack dst(p);
  const LateralMpc mpc(p);
  struct Case { double v, R, bank; };
    // Cases inside the friction circle (grip use 0.5-0.8): LVMS turn 1-2 on 20 deg, a flat
  // hairpin-ish corner, a mildly banked sweeper.
  for (const Case c : {Case{60.0, 232.0, -20.0 * kPi / 180}, Case{22.0, 80.0, 0.0}, Case{35.0, 150.0, -0.1}}) {
    const double kappa = 1.0 / c.R;
    const auto m = mpc.linearise(c.v, kappa, 0.0, c.bank);
    using S = model::DynState;
    auto x = dst.rolling_state(0, 0, m.e_psi_ss, c.v);  // road heading 0, car yawed by e_psi_ss
    // vy from e_y' = vx sin(e_psi) + vy cos(e_psi) = 0.
    x[S::vy] = -c.v * std::tan(m.e_psi_ss);
    x[S::r] = c.v * kappa;
    x[S::delta] = m.delta_ss;
    const double cd = std::cos(m.delta_ss), sd = std::sin(m.delta_ss);
    x[S::omega_f] = (x[S::vx] * cd + (x[S::vy] + p.lf * x[S::r]) * sd) / p.wheel_radius;
    model::Road road;
    road.bank = c.bank;
    const auto xd = dst.derivative(x, model::DynamicSingleTrack::Input<double>(m.delta_ss, 0, 0), 4, road);
    // An equilibrium: no lateral or yaw acceleration. 0.15 m/s^2 is ~1% of the 10-20 m/s^2 the
    // tyres deliver here (table interpolation, small-angle terms); 0.05 rad/s^2 likewise.
    CHECK(std::abs(xd[S::vy]) < 0.15);
    CHECK(std::abs(xd[S::r]) < 0.05);
    // And the equilibrium is a real corner: the linearisation's steering is well above the
    // kinematic L kappa on the flat curves (tyre slip), not a degenerate zero.
    CHECK(m.delta_ss > 0.5 * p.wheelbase() * kappa);
  }
}

TEST_CASE("LMPC unconstrained solution equals the least-squares minimiser", "[control][lmpc]") {
  LmpcSettings s = small_settings();
  s.delta_max = 5.0;   // bounds far away: unconstrained
  s.rate_max = 1e3;
  const model::VehicleParams p = model::av24();
  LateralMpc mpc(p, s);
  const ConstPath path{1.0 / 300.0, -0.2};
  control::LmpcObservation o;
  o.e_y = 0.4;
  o.e_psi = -0.01;
  o.vx = 55.0;
  o.vy = 0.3;
  o.r = 55.0 / 300.0 + 0.02;
  o.delta = 0.01;
  const auto& r = mpc.step(path, o);
  REQUIRE(r.status == control::LmpcStatus::Optimal);
  // Brute force: the cost is quadratic in U, so central differences of the simulated cost give
  // its gradient and Hessian exactly up to rounding; the minimiser is -H^{-1} g.
  const auto N = static_cast<Eigen::Index>(s.horizon);
  Eigen::Matrix<double, 5, 1> x0;
  x0 << o.e_y, o.vx * std::sin(o.e_psi) + o.vy * std::cos(o.e_psi), o.e_psi, o.r - o.vx * path.kappa, o.delta;
  const auto J = [&](const Eigen::VectorXd& U) { return simulated_cost(mpc, s, path, o.vx, x0, U, 0.0); };
  const double h = 1e-2;
  Eigen::MatrixXd H(N, N);
  Eigen::VectorXd g(N), z = Eigen::VectorXd::Zero(N);
  for (Eigen::Index i = 0; i < N; ++i) {
    Eigen::VectorXd ei = Eigen::VectorXd::Zero(N);
    ei(i) = h;
    g(i) = (J(ei) - J(-ei)) / (2 * h);
    for (Eigen::Index j = 0; j < N; ++j) {
      Eigen::VectorXd ej = Eigen::VectorXd::Zero(N);
      ej(j) = h;
      H(i, j) = (J(ei + ej) - J(ei - ej) - J(ej - ei) + J(-ei - ej)) / (4 * h * h);
    }
  }
  const Eigen::VectorXd U_ref = H.ldlt().solve(-g);
  (void)z;
  // Rounding in the differenced cost (~1e-13 relative at J ~ 1) over h^2 = 1e-4 limits the
  // reference to ~1e-8 rad.
  CHECK((mpc.inputs() - U_ref).cwiseAbs().maxCoeff() < 1e-6);
  CHECK(r.delta == Approx(U_ref(0)).margin(1e-6));
}

TEST_CASE("LMPC with active angle and rate bounds: feasible and no feasible point does better",
          "[control][lmpc]") {
  LmpcSettings s = small_settings();
  s.delta_max = 0.02;
  s.rate_max = 0.15;  // 6 mrad per 40 ms step
  const model::VehicleParams p = model::av24();
  LateralMpc mpc(p, s);
  const ConstPath path{1.0 / 150.0, 0.0};  // needs ~0.03 rad: the angle bound binds
  control::LmpcObservation o;
  o.e_y = -1.0;
  o.vx = 40.0;
  o.r = 40.0 / 150.0;
  const auto& r = mpc.step(path, o);
  REQUIRE(r.status == control::LmpcStatus::Optimal);
  const Eigen::VectorXd U = mpc.inputs();
  const auto N = U.size();
  const double step_max = s.rate_max * s.dt;
  int active = 0;
  for (Eigen::Index k = 0; k < N; ++k) {
    CHECK(std::abs(U(k)) <= s.delta_max + 1e-9);
    const double du = U(k) - (k > 0 ? U(k - 1) : 0.0);
    CHECK(std::abs(du) <= step_max + 1e-9);
    if (std::abs(std::abs(U(k)) - s.delta_max) < 1e-9 || std::abs(std::abs(du) - step_max) < 1e-9) ++active;
  }
  CHECK(active >= 3);  // the test is about constraints: they must bind
  Eigen::Matrix<double, 5, 1> x0;
  x0 << o.e_y, 0.0, 0.0, 0.0, 0.0;
  const auto J = [&](const Eigen::VectorXd& V) { return simulated_cost(mpc, s, path, o.vx, x0, V, 0.0); };
  const double J0 = J(U);
  // Convex problem: a KKT point is the global minimum, so every feasible point costs at least
  // as much. Feasible points W by a random walk inside the rate and angle bounds; the segment
  // from U to W is feasible (convex set), so points near U on it probe every feasible direction.
  Rng rng(11);
  int worse_or_equal = 0;
  const int trials = 2000;
  for (int t = 0; t < trials; ++t) {
    Eigen::VectorXd W(N);
    double prev = 0.0;
    for (Eigen::Index k = 0; k < N; ++k) {
      W(k) = std::clamp(prev + rng.uniform(-step_max, step_max), -s.delta_max, s.delta_max);
      prev = W(k);
    }
    const double lam = std::pow(10.0, rng.uniform(-4.0, 0.0));
    const Eigen::VectorXd V = U + lam * (W - U);
    // 1e-12: rounding of J ~ 1 over 12 steps.
    if (J(V) >= J0 - 1e-12) ++worse_or_equal;
  }
  CHECK(worse_or_equal == trials);
}

TEST_CASE("LMPC reports infeasible and invalid input with a typed status and a finite command",
          "[control][lmpc]") {
  LmpcSettings s = small_settings();
  s.ey_limit = 0.5;  // a hard corridor the car is far outside of, with rate-limited steering
  LateralMpc mpc(model::av24(), s);
  const ConstPath path{0.0, 0.0};
  control::LmpcObservation o;
  o.vx = 50.0;
  o.e_y = 0.2;
  REQUIRE(mpc.step(path, o).status == control::LmpcStatus::Optimal);
  const double held = mpc.result().delta;
  o.e_y = 3.0;
  const auto& r = mpc.step(path, o);
  CHECK(r.status == control::LmpcStatus::Infeasible);
  CHECK(r.qp_status == optim::QpStatus::Infeasible);
  CHECK(std::isfinite(r.delta));
  CHECK(r.delta == held);
  o.e_y = std::numeric_limits<double>::quiet_NaN();
  const auto& r2 = mpc.step(path, o);
  CHECK(r2.status == control::LmpcStatus::InvalidInput);
  CHECK(std::isfinite(r2.delta));
  CHECK(std::abs(r2.delta) <= s.delta_max);
  CHECK_THROWS_AS(LateralMpc(model::av24(), [] { LmpcSettings b; b.horizon = 1; return b; }()), InputError);
}

TEST_CASE("LMPC step does not allocate after construction", "[control][lmpc][alloc]") {
  LmpcSettings s;  // N = 40 with delay compensation, the race configuration
  s.ey_limit = 3.0;
  LateralMpc mpc(model::av24(), s);
  const track::Track tr = track::lvms();
  control::LmpcObservation o;
  o.vx = 60.0;
  o.s = 100.0;
  o.e_y = 0.3;
  (void)mpc.step(tr, o);  // the first solve sizes the dense factor's copy of G
  // Positive controls: both counters see allocations.
  {
    const long long n0 = test::allocation_count();
    // A direct call, not a new-expression: clang may elide a new/delete pair it can see whole.
    void* volatile v = ::operator new(64);
    ::operator delete(v);
    CHECK(test::allocation_count() > n0);
    const int e0 = ars_test::eigen_forbidden_allocations();
    Eigen::internal::set_is_malloc_allowed(false);
    Eigen::VectorXd big(64);
    big.setZero();
    Eigen::internal::set_is_malloc_allowed(true);
    CHECK(ars_test::eigen_forbidden_allocations() > e0);
  }
  const long long n0 = test::allocation_count();
  const int e0 = ars_test::eigen_forbidden_allocations();
  Eigen::internal::set_is_malloc_allowed(false);
  int optimal = 0;
  for (int i = 0; i < 50; ++i) {
    o.s += 0.6;
    o.e_y = 0.3 * std::sin(0.1 * i);
    if (mpc.step(tr, o, [](double) { return 65.0; }).status == control::LmpcStatus::Optimal) ++optimal;
  }
  Eigen::internal::set_is_malloc_allowed(true);
  CHECK(test::allocation_count() == n0);
  CHECK(ars_test::eigen_forbidden_allocations() == e0);
  CHECK(optimal == 50);
}
