// Dynamic single-track model: checks against analytic vehicle-dynamics results, finite
// differences and integrator theory.
#include <catch2/catch.hpp>

#include <cmath>

#include "ars/model/dynamic_single_track.hpp"
#include "ars/model/integrators.hpp"
#include "ars/model/kinematic_single_track.hpp"

#ifdef ARS_HAVE_CERES
#include <ceres/jet.h>
#endif

using namespace ars;
using namespace ars::model;
using S = DynState;
using X = DynamicSingleTrack::State<double>;
using U = DynamicSingleTrack::Input<double>;

namespace {

/// A generic interior operating point: no clamp or table breakpoint is active, so f is smooth.
X interior_state(const DynamicSingleTrack& m) {
  X x = m.rolling_state(10.0, -5.0, 0.3, 35.0);
  x[S::vy] = 0.4;
  x[S::r] = 0.12;
  x[S::omega_f] *= 0.985;
  x[S::omega_r] *= 1.02;
  x[S::delta] = 0.02;
  x[S::ax_lt] = 1.5;
  return x;
}
U interior_input() { return U(0.03, 0.45, 4.0e5); }

/// Central finite differences of f at (x, u), step relative to each coordinate.
template <typename F>
void finite_difference(const F& f, const X& x, const U& u, Eigen::Matrix<double, 10, 10>& Jx,
                       Eigen::Matrix<double, 10, 3>& Ju) {
  for (int i = 0; i < 10; ++i) {
    const double h = 1e-6 * std::max(1.0, std::abs(x[i]));
    X xp = x, xm = x;
    xp[i] += h;
    xm[i] -= h;
    Jx.col(i) = (f(xp, u) - f(xm, u)) / (2 * h);
  }
  for (int i = 0; i < 3; ++i) {
    const double h = 1e-6 * std::max(1.0, std::abs(u[i]));
    U up = u, um = u;
    up[i] += h;
    um[i] -= h;
    Ju.col(i) = (f(x, up) - f(x, um)) / (2 * h);
  }
}

/// Largest entry error relative to the matrix scale: FD is accurate to ~1e-8 here, so 1e-5
/// (the bound) leaves room for round-off in the large wheel-spin rows.
template <typename A, typename B>
double rel_err(const A& a, const B& b) {
  return (a - b).cwiseAbs().maxCoeff() / std::max(1e-12, b.cwiseAbs().maxCoeff());
}

template <typename Integrator>
X simulate(const DynamicSingleTrack& m, X x, const U& u, int gear, const Road& road, double h, double T) {
  const int n = static_cast<int>(std::lround(T / h));
  for (int k = 0; k < n; ++k) x = Integrator::step(m, x, u, h, gear, road);
  return x;
}

/// Holds vx at v_ref with a PI on the throttle while the steering input stays fixed.
X cruise(const DynamicSingleTrack& m, X x, double delta, double v_ref, int gear, double T, const Road& road = {}) {
  const double h = 1e-3;
  double integ = 0.0;
  for (int k = 0; k < static_cast<int>(T / h); ++k) {
    const double e = v_ref - x[S::vx];
    integ += e * h;
    const double thr = std::clamp(0.2 + 0.5 * e + 0.5 * integ, 0.0, 1.0);
    x = Rk4::step(m, x, U(delta, thr, 0.0), h, gear, road);
  }
  return x;
}

VehicleParams no_resistance(VehicleParams p) {
  p.cd_a = 0.0;
  p.cl_a_front = 0.0;
  p.cl_a_rear = 0.0;
  p.c_rr = 0.0;
  p.powertrain.engine_brake_torque = 0.0;
  return p;
}

}  // namespace

TEST_CASE("dynamic model Jacobians match central finite differences (double)", "[model][jacobian]") {
  const DynamicSingleTrack m;
  const X x = interior_state(m);
  const U u = interior_input();
  const Road road{-0.15, 0.02, 1.0};
  Eigen::Matrix<double, 10, 10> Jx, Jx_fd;
  Eigen::Matrix<double, 10, 3> Ju, Ju_fd;
  const X f0 = m.derivative(x, u, 3, road, &Jx, &Ju);
  const auto f = [&](const X& xs, const U& us) { return X(m.derivative(xs, us, 3, road)); };
  CHECK((f0 - f(x, u)).norm() == Approx(0.0).margin(1e-12));  // the AD path returns the same value
  finite_difference(f, x, u, Jx_fd, Ju_fd);
  CHECK(rel_err(Jx, Jx_fd) < 1e-5);
  CHECK(rel_err(Ju, Ju_fd) < 1e-5);
  // The Jacobian is not trivially small: tyre stiffness shows up in d(vy_dot)/d(vy).
  CHECK(std::abs(Jx(S::vy, S::vy)) > 1.0);
}

#ifdef ARS_HAVE_CERES
TEST_CASE("dynamic model runs on ceres::Jet and its Jacobians agree", "[model][jacobian][jet]") {
  using J = ceres::Jet<double, 13>;
  const DynamicSingleTrack m;
  const X x = interior_state(m);
  const U u = interior_input();
  const Road road{-0.15, 0.02, 1.0};
  Eigen::Matrix<double, 10, 10> Jx_fd;
  Eigen::Matrix<double, 10, 3> Ju_fd;
  finite_difference([&](const X& xs, const U& us) { return X(m.derivative(xs, us, 3, road)); }, x, u, Jx_fd, Ju_fd);

  // (a) Jets seeded on x and u: Ceres's own derivative of x_dot.
  Eigen::Matrix<J, 10, 1> xj;
  Eigen::Matrix<J, 3, 1> uj;
  for (int i = 0; i < 10; ++i) xj[i] = J(x[i], i);
  for (int i = 0; i < 3; ++i) uj[i] = J(u[i], 10 + i);
  Eigen::Matrix<J, 10, 10> Jx_j;
  Eigen::Matrix<J, 10, 3> Ju_j;
  const Eigen::Matrix<J, 10, 1> fj = m.derivative(xj, uj, 3, road, &Jx_j, &Ju_j);
  Eigen::Matrix<double, 10, 10> Jx_ceres, Jx_ars;
  Eigen::Matrix<double, 10, 3> Ju_ceres, Ju_ars;
  for (int r = 0; r < 10; ++r) {
    for (int c = 0; c < 10; ++c) { Jx_ceres(r, c) = fj[r].v[c]; Jx_ars(r, c) = Jx_j(r, c).a; }
    for (int c = 0; c < 3; ++c) { Ju_ceres(r, c) = fj[r].v[10 + c]; Ju_ars(r, c) = Ju_j(r, c).a; }
  }
  CHECK(rel_err(Jx_ceres, Jx_fd) < 1e-5);
  CHECK(rel_err(Ju_ceres, Ju_fd) < 1e-5);
  // (b) the model's J_xdot_x output, evaluated on Jets, equals Ceres's derivative to round-off.
  CHECK(rel_err(Jx_ars, Jx_ceres) < 1e-12);
  CHECK(rel_err(Ju_ars, Ju_ceres) < 1e-12);
}
#endif

TEST_CASE("dynamic model in float agrees with double to float precision", "[model][float]") {
  const DynamicSingleTrack m;
  const X x = interior_state(m);
  const U u = interior_input();
  const X fd = m.derivative(x, u, 3, Road{});
  const Eigen::Matrix<float, 10, 1> ff = m.derivative(Eigen::Matrix<float, 10, 1>(x.cast<float>()),
                                                      Eigen::Matrix<float, 3, 1>(u.cast<float>()), 3, Road{});
  // float has 24 bits (6e-8); the slip differences w R - V cancel ~3 digits, hence 1e-3.
  for (int i = 0; i < 10; ++i) CHECK(ff[i] == Approx(fd[i]).epsilon(1e-3).margin(1e-3));
}

TEST_CASE("RK4 converges with fourth order", "[model][integrator]") {
  const DynamicSingleTrack m;
  X x0 = interior_state(m);
  x0[S::delta] = 0.03;  // equal to the command: the rate limit stays inactive
  const U u = interior_input();
  const Road road{};
  const double T = 0.2;
  const X ref = simulate<Rk4>(m, x0, u, 3, road, 1e-5, T);
  const double e1 = (simulate<Rk4>(m, x0, u, 3, road, 2e-3, T) - ref).norm();
  const double e2 = (simulate<Rk4>(m, x0, u, 3, road, 1e-3, T) - ref).norm();
  const double e3 = (simulate<Rk4>(m, x0, u, 3, road, 5e-4, T) - ref).norm();
  // Observed order log2(e(h)/e(h/2)); 4 +- 0.35 allows for the not-yet-asymptotic fast wheel mode.
  CHECK(std::log2(e1 / e2) == Approx(4.0).margin(0.35));
  CHECK(std::log2(e2 / e3) == Approx(4.0).margin(0.35));
}

TEST_CASE("linearly implicit Euler is stable on stiff wheel spin where RK4 is not", "[model][integrator]") {
  const DynamicSingleTrack m;
  X x0 = m.rolling_state(0, 0, 0, 0.8);  // slip time constant ~0.25 ms at this speed
  x0[S::omega_f] += 0.05;                 // slightly spun-up front wheel, must settle to rolling
  const U u(0.0, 0.0, 0.0);
  const double h = 2e-3;                  // RK4 limit: h |lambda| < 2.79, here ~8
  const X rk = simulate<Rk4>(m, x0, u, 0, Road{}, h, 0.2);
  const X ie = simulate<LinearlyImplicitEuler>(m, x0, u, 0, Road{}, h, 0.2);
  INFO("rk omega_f " << rk[S::omega_f] << " vx " << rk[S::vx]);
  CHECK((!std::isfinite(rk[S::omega_f]) || std::abs(rk[S::omega_f] * m.params().wheel_radius - rk[S::vx]) > 0.05));
  REQUIRE(std::isfinite(ie[S::omega_f]));
  // Settled to free rolling: omega R within 1% of the (slowly decaying) speed.
  CHECK(ie[S::omega_f] * m.params().wheel_radius == Approx(ie[S::vx]).epsilon(0.01));
}

TEST_CASE("steady-state cornering matches the analytic understeer gradient", "[model][cornering]") {
  // Rajamani eq. 3.15: delta = L/R + K a_y with K = m/L (lr/Cf - lf/Cr), Cf,Cr axle cornering
  // stiffnesses (B C D of the Magic Formula at the static load). Yaw-rate gain r/delta = v/(L + K v^2).
  auto check = [](VehicleParams p, double v, double delta, int gear) {
    p = no_resistance(p);
    const DynamicSingleTrack m(p);
    const double L = p.wheelbase();
    const double Cf = p.tyre_lat_front.B * p.tyre_lat_front.C * p.tyre_lat_front.D0;
    const double Cr = p.tyre_lat_rear.B * p.tyre_lat_rear.C * p.tyre_lat_rear.D0;
    const double K = p.mass / L * (p.lr / Cf - p.lf / Cr);
    X x = m.rolling_state(0, 0, 0, v);
    x[S::delta] = delta;
    x = cruise(m, x, delta, v, gear, 12.0);
    const double r = x[S::r], vx = x[S::vx];
    const double gain_expected = vx / (L + K * vx * vx);
    INFO("K = " << K << ", r/delta = " << r / delta << ", expected " << gain_expected);
    // 0.3%: the MF cubic term at B*alpha ~ 0.02 and the small drive force's combined-slip effect.
    CHECK(r / delta == Approx(gain_expected).epsilon(3e-3));
    const double K_measured = (delta - L * r / vx) / (vx * r);
    return std::pair{K, K_measured};
  };
  // AV-24 as identified: nearly neutral, K ~ 5e-5 rad s^2/m.
  auto [K1, K1m] = check(av24(), 50.0, 0.001, 4);
  CHECK(K1m == Approx(K1).epsilon(0.15));  // K is 4% of the gain here; 15% of it is 0.6% of delta
  // A strongly understeering variant (front stiffness halved): the gain drops by half.
  VehicleParams us = av24();
  us.tyre_lat_front.B *= 0.5;
  auto [K2, K2m] = check(us, 30.0, 0.002, 3);
  CHECK(K2 > 1e-3);
  CHECK(K2m == Approx(K2).epsilon(0.03));
}

TEST_CASE("on a banked turn at the neutral speed the car holds the circle with no lateral tyre force", "[model][banking]") {
  // Neutral speed on a bank phi: v^2 = g R tan(phi) for a horizontal circle of radius R. In the
  // road plane the path's radius is R / cos(phi).
  VehicleParams p = no_resistance(av24());
  const DynamicSingleTrack m(p);
  const double phi = 20.0 * kPi / 180.0, R = 220.0;
  const double v = std::sqrt(kGravity * R * std::tan(phi));
  const double R_plane = R / std::cos(phi);
  Road road{-phi, 0.0, 1.0, 0.0};  // left turn, right edge higher (ISO roll < 0)
  const double r = v / R_plane;
  const double beta = std::atan(p.lr * r / v);  // zero slip angles on both axles: vy = lr r
  X x = m.rolling_state(0, -R_plane, -beta, v * std::cos(beta));  // on the circle, moving east
  x[S::vy] = v * std::sin(beta);
  x[S::r] = r;
  x[S::delta] = std::atan(p.wheelbase() * r / v);
  double max_fy = 0.0, max_dev = 0.0;
  DynOutputs<double> out;
  for (int k = 0; k < 10000; ++k) {  // 10 s, ~1.6 laps of the circle's arc
    road.heading = std::atan2(x[S::Y], x[S::X]) + kPi / 2;  // the circle's tangent
    x = Rk4::step(m, x, U(x[S::delta], 0.0, 0.0), 1e-3, 0, road);
    (void)m.derivative(x, U(x[S::delta], 0.0, 0.0), 0, road, nullptr, nullptr, &out);
    max_fy = std::max({max_fy, std::abs(out.Fy_f), std::abs(out.Fy_r)});
    max_dev = std::max(max_dev, std::abs(std::hypot(x[S::X], x[S::Y]) - R_plane));
  }
  // 1 N against ~4 kN axle loads, and 2 cm of drift in 10 s, bound the integration error.
  CHECK(max_fy < 1.0);
  CHECK(max_dev < 0.02);
  CHECK(std::hypot(x[S::vx], x[S::vy]) == Approx(v).epsilon(1e-4));
  // Control: 20% faster from the same pose, the same fixed steering, no longer holds the circle.
  X x2 = m.rolling_state(0, -R_plane, -beta, 1.2 * v * std::cos(beta));
  x2[S::vy] = 1.2 * v * std::sin(beta);
  x2[S::r] = 1.2 * r;
  x2[S::delta] = x[S::delta];
  double dev2 = 0.0;
  for (int k = 0; k < 5000; ++k) {
    road.heading = std::atan2(x2[S::Y], x2[S::X]) + kPi / 2;
    x2 = Rk4::step(m, x2, U(x2[S::delta], 0.0, 0.0), 1e-3, 0, road);
    dev2 = std::max(dev2, std::abs(std::hypot(x2[S::X], x2[S::Y]) - R_plane));
  }
  CHECK(dev2 > 1.0);
}

TEST_CASE("dynamic and kinematic models agree at low speed", "[model][kinematic]") {
  const DynamicSingleTrack m(no_resistance(av24()));
  const KinematicSingleTrack k(m.params().lf, m.params().lr);
  const double v = 5.0, delta = 0.05;
  X x = m.rolling_state(0, 0, 0, v);
  x[S::delta] = delta;
  x = cruise(m, x, delta, v, 1, 6.0);
  INFO("vx " << x[S::vx] << " vy " << x[S::vy] << " r " << x[S::r] << " delta " << x[S::delta]);
  const double v_cog = std::hypot(x[S::vx], x[S::vy]);  // the PI holds v only roughly
  Eigen::Vector4d xk(0, 0, 0, v_cog);
  const Eigen::Vector2d uk(delta, 0.0);
  const Eigen::Vector4d xkd = k.derivative(xk, uk);
  // Kinematic yaw rate v cos(beta) tan(delta) / L; the dynamic one differs by K v^2 / L ~ 1e-5.
  CHECK(x[S::r] == Approx(xkd[KinState::psi]).epsilon(1e-3));
  // Side slip: kinematic beta = atan(lr tan(delta) / L), less the rear slip angle the dynamic
  // model needs to carry its share of a_y: alpha_r = m a_y lf / (L Cr) (linear range).
  const VehicleParams& p = m.params();
  const double Cr = p.tyre_lat_rear.B * p.tyre_lat_rear.C * p.tyre_lat_rear.D0;
  const double alpha_r = p.mass * v_cog * x[S::r] * p.lf / (p.wheelbase() * Cr);
  CHECK(std::atan2(x[S::vy], x[S::vx]) == Approx(k.slip_angle(delta) - alpha_r).epsilon(0.02));
  CHECK(alpha_r < 0.15 * k.slip_angle(delta));  // low speed: the kinematic term dominates
}

TEST_CASE("coast-down from 250 km/h matches analytic drag and rolling resistance", "[model][coastdown]") {
  // m_eff v' = -(c_rr m g + (k_d + c_rr k_l) v^2) with k_d = rho CdA / 2, k_l = rho ClA / 2 and
  // m_eff = m + (Iw_f + Iw_r)/R^2 (free-rolling wheels in neutral). Closed form:
  // v(t) = sqrt(a/b) tan(atan(v0 sqrt(b/a)) - sqrt(a b) t) with v' = -(a + b v^2).
  VehicleParams p = av24();
  p.powertrain.engine_brake_torque = 0.0;
  const DynamicSingleTrack m(p);
  const double m_eff = p.mass + (p.Iw_front + p.Iw_rear) / (p.wheel_radius * p.wheel_radius);
  const double kd = 0.5 * p.rho_air * p.cd_a, kl = 0.5 * p.rho_air * (p.cl_a_front + p.cl_a_rear);
  const double a = p.c_rr * p.mass * kGravity / m_eff, b = (kd + p.c_rr * kl) / m_eff;
  const double v0 = 250.0 / 3.6;
  X x = m.rolling_state(0, 0, 0, v0);
  for (double t_check : {5.0, 15.0, 30.0}) {
    x = simulate<Rk4>(m, x, U(0, 0, 0), 0, Road{}, 1e-3, t_check - (t_check == 5.0 ? 0.0 : t_check == 15.0 ? 5.0 : 15.0));
    const double v_exact = std::sqrt(a / b) * std::tan(std::atan(v0 * std::sqrt(b / a)) - std::sqrt(a * b) * t_check);
    // 0.05%: the tyres' rolling slip and the tanh smoothing of rolling resistance are O(1e-4).
    CHECK(x[S::vx] == Approx(v_exact).epsilon(5e-4));
  }
  CHECK(x[S::vx] < 0.6 * v0);  // the check covered a real deceleration
}

TEST_CASE("braking sweep peaks at the Magic Formula's peak slip", "[model][tyre]") {
  const DynamicSingleTrack m;
  const MagicFormula& mf = m.params().tyre_lon_front;
  REQUIRE(mf.E == 0.0);
  const double lambda_peak = std::tan(kPi / (2.0 * mf.C)) / mf.B;  // d/dx of C atan(Bx) hits pi/2
  CHECK(magic_formula_peak_slip(mf) == Approx(lambda_peak).epsilon(1e-9));
  // Ramp the brake pressure at 40 m/s and follow the front axle's Fx/Fz against its slip ratio.
  X x = m.rolling_state(0, 0, 0, 40.0);
  double best_mu = 0.0, best_lambda = 0.0;
  DynOutputs<double> out;
  for (int k = 0; k < 3000; ++k) {
    const double pressure = 2.0e3 * k;  // 0 -> 6 MPa over 3 s
    const U u(0, 0, pressure);
    x = Rk4::step(m, x, u, 2e-4, 0, Road{});
    (void)m.derivative(x, u, 0, Road{}, nullptr, nullptr, &out);
    const double mu = -out.Fx_f / out.Fz_f;
    if (mu > best_mu) { best_mu = mu; best_lambda = out.slip_ratio_f(); }
    if (out.slip_ratio_f() > 0.5) break;  // locked
  }
  // Resolution: the slip passes the peak within a few steps; 0.01 is 10% of the peak slip.
  CHECK(best_lambda == Approx(lambda_peak).margin(0.01));
  CHECK(best_mu == Approx(mf.D0 / mf.Fz0).epsilon(0.01));  // the peak force is D (per load)
}
