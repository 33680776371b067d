#pragma once
/// @file dynamic_single_track.hpp
/// Dynamic single-track ("bicycle") model in the form of Rajamani, "Vehicle Dynamics and Control",
/// 2nd ed. 2011, sec. 2.3 (lateral) and ch. 4 (longitudinal), extended with combined-slip Magic
/// Formula tyres, wheel spin, powertrain, brakes, aero, banking/grade and a steering actuator.
#include <Eigen/Core>
#include <cmath>
#include <cstddef>
#include <tuple>
#include <type_traits>

#include "ars/core/interp.hpp"
#include "ars/core/scalar.hpp"
#include "ars/model/jacobian.hpp"
#include "ars/model/params.hpp"
#include "ars/model/tyre.hpp"

namespace ars::model {

/// Road surface under the car. bank is the road's roll about its own direction `heading` with the
/// ISO 8855 sign (positive: left edge higher), so a counter-clockwise oval has bank < 0 in its
/// turns; grade is positive uphill along `heading`. Gravity's in-plane pull acts in the road's
/// frame, so a car yawed against the road (side slip) feels it rotated into its body frame.
struct Road {
  double bank = 0.0;      ///< [rad]
  double grade = 0.0;     ///< [rad]
  double mu_scale = 1.0;  ///< friction scale on both axles [-]
  double heading = 0.0;   ///< road tangent direction, map frame [rad]; irrelevant on flat ground
};

/// The trigonometry of a Road's bank and grade, which the model needs on every evaluation. A
/// caller that holds the road over many evaluations (the MPPI's rollouts) computes it once and
/// passes it to derivative(); the values are those the model would compute itself.
struct RoadTrig {
  double cb = 1.0, sb = 0.0, tb = 0.0;  ///< cos, sin, tan of the bank [-]
  double cg = 1.0, sg = 0.0;            ///< cos, sin of the grade [-]

  RoadTrig() = default;
  explicit RoadTrig(const Road& road)
      : cb(std::cos(road.bank)), sb(std::sin(road.bank)), tb(std::tan(road.bank)),
        cg(std::cos(road.grade)), sg(std::sin(road.grade)) {}
};

/// Indices of the dynamic model's state x (all in SI; body frame x forward, y left, z up).
struct DynState {
  static constexpr int X = 0;        ///< map east [m]
  static constexpr int Y = 1;        ///< map north [m]
  static constexpr int psi = 2;      ///< yaw, ENU [rad]
  static constexpr int vx = 3;       ///< body longitudinal velocity [m/s]
  static constexpr int vy = 4;       ///< body lateral velocity [m/s]
  static constexpr int r = 5;        ///< yaw rate [rad/s]
  static constexpr int omega_f = 6;  ///< front wheel spin [rad/s]
  static constexpr int omega_r = 7;  ///< rear wheel spin [rad/s]
  static constexpr int delta = 8;    ///< road-wheel steering angle [rad]
  static constexpr int ax_lt = 9;    ///< lagged longitudinal acceleration driving load transfer [m/s^2]
  static constexpr int size = 10;
};

/// Indices of the input u.
struct DynInput {
  static constexpr int delta_cmd = 0;  ///< commanded road-wheel angle [rad]
  static constexpr int throttle = 1;   ///< pedal [0, 1]
  static constexpr int brake = 2;      ///< brake line pressure [Pa]
  static constexpr int size = 3;
};

/// Quantities derived while evaluating the model (for logs, controllers and tests).
template <typename T>
struct DynOutputs {
  T engine_rpm{};      ///< [rpm]
  T engine_torque{};   ///< [N m]
  T kappa_f{}, kappa_r{};  ///< longitudinal slip (w R - V)/V, SAE sign [-]
  T alpha_f{}, alpha_r{};  ///< slip angles [rad]
  T Fz_f{}, Fz_r{};    ///< axle normal loads [N]
  T Fx_f{}, Fy_f{};    ///< front axle forces in the wheel frame [N]
  T Fx_r{}, Fy_r{};    ///< rear axle forces [N]
  T ax{}, ay{};        ///< body accelerations [m/s^2] (ay = vy_dot + vx r)
  /// The paper's slip ratio lambda = (V - w R)/V (ARS2 ABS), positive when braking [-].
  [[nodiscard]] T slip_ratio_f() const { return -kappa_f; }
  [[nodiscard]] T slip_ratio_r() const { return -kappa_r; }
};

/// sin and cos of one argument. Generic: the two functions, as the model called them before;
/// the MPPI's packs overload it (ars/control/mppi_kernels.hpp, found by argument-dependent lookup)
/// with one shared range reduction, where separate calls ran it twice (their results are the
/// separate functions' bit for bit).
template <typename T>
inline void sin_cos(const T& x, T& s, T& c) {
  using std::cos;
  using std::sin;
  s = sin(x);
  c = cos(x);
}

/// A lookup table held with whatever the scalar type needs set up once (see
/// DynamicSingleTrack::Constants). Generic: LinearTable's own operator() on a copy of the table,
/// so every scalar computes what a call on the table computes. The MPPI's float packs specialise
/// it (ars/control/mppi_kernels.hpp) with the segments' constants converted once.
template <typename T, std::size_t N>
struct PreparedTable {
  LinearTable<N> table;
  explicit PreparedTable(const LinearTable<N>& t) : table(t) {}
  [[nodiscard]] T operator()(const T& q) const { return table(q); }
};

/// Stateless dynamic single-track model; rear-wheel drive, brakes on both axles.
class DynamicSingleTrack {
 public:
  static constexpr int kNx = DynState::size;
  static constexpr int kNu = DynInput::size;
  template <typename T> using State = Eigen::Matrix<T, kNx, 1>;
  template <typename T> using Input = Eigen::Matrix<T, kNu, 1>;

  /// Below this speed the slip denominators are held, keeping slips finite at standstill.
  static constexpr double kSlipSpeedMin = 1.0;  ///< [m/s]

  explicit DynamicSingleTrack(const VehicleParams& p = av24())
      : p_(p), front_(p.tyre_lon_front, p.tyre_lat_front), rear_(p.tyre_lon_rear, p.tyre_lat_rear) {
    p_.validate();
  }

  [[nodiscard]] const VehicleParams& params() const { return p_; }
  [[nodiscard]] const AxleTyre& front_tyre() const { return front_; }
  [[nodiscard]] const AxleTyre& rear_tyre() const { return rear_; }

  /// State derivative x_dot = f(x, u; gear, road), with optional exact Jacobians (forward AD)
  /// and derived outputs. gear 0 is neutral, 1..6 the sequential gears.
  template <typename T>
  [[nodiscard]] State<T> derivative(const State<T>& x, const Input<T>& u, int gear, const Road& road,
                                    std::type_identity_t<Eigen::Matrix<T, kNx, kNx>>* J_xdot_x = nullptr,
                                    std::type_identity_t<Eigen::Matrix<T, kNx, kNu>>* J_xdot_u = nullptr,
                                    std::type_identity_t<DynOutputs<T>>* out = nullptr) const {
    const RoadTrig trig(road);
    if (J_xdot_x == nullptr && J_xdot_u == nullptr) return eval(x, u, Constants<T>(*this, gear, road, trig), out);
    if (out != nullptr) (void)eval(x, u, Constants<T>(*this, gear, road, trig), out);
    const auto f = [&](const auto& xs, const auto& us) {
      return eval(xs, us, Constants<typename std::decay_t<decltype(xs)>::Scalar>(*this, gear, road, trig), nullptr);
    };
    return evaluate_with_jacobians<kNx, kNx, kNu>(f, x, u, J_xdot_x, J_xdot_u);
  }

  /// The same x_dot without Jacobians, with the road's trigonometry given (trig = RoadTrig(road)),
  /// for callers that evaluate the model many times on one road.
  template <typename T>
  [[nodiscard]] State<T> derivative(const State<T>& x, const Input<T>& u, int gear, const Road& road,
                                    const RoadTrig& trig, std::type_identity_t<DynOutputs<T>>* out = nullptr) const {
    return eval(x, u, Constants<T>(*this, gear, road, trig), out);
  }

  /// Everything derivative() evaluates that depends on the parameters, the gear and the road
  /// only, in the scalar type T: each member is the value the equations used inline (the same
  /// double expression, converted to T once), so the result is the same bit for bit. A caller
  /// that evaluates the model many times in one gear on one road (the MPPI's rollouts) builds it
  /// once and passes it to the overload below; for a pack scalar that saves converting and
  /// broadcasting some forty constants on every evaluation.
  template <typename T>
  struct Constants {
    Constants(const DynamicSingleTrack& model, int gear, const Road& road, const RoadTrig& trig)
        : Constants(model.p_, model.front_, model.rear_, model.overall_ratio(gear), road, trig) {}
    /// The same with the axles' tyres prepared by the caller (kept across calls where preparing
    /// them costs more than a copy: the MPPI's tabulated float tyres).
    Constants(const DynamicSingleTrack& model, int gear, const Road& road, const RoadTrig& trig,
              const PreparedAxleTyre<T>& front_tyre, const PreparedAxleTyre<T>& rear_tyre)
        : Constants(model.p_, front_tyre, rear_tyre, model.overall_ratio(gear), road, trig) {}

    T lf, lr, R, slip_speed_min;
    T half_rho;           ///< 0.5 rho_air
    T g_normal, tan_bank; ///< g cos(bank) cos(grade), tan(bank)
    T m, h_over_L, lr_over_L, lf_over_L, cl_a_front, cl_a_rear, mu;
    double G;             ///< overall ratio of the gear (0: neutral)
    T rpm_per_omega, rpm_redline, rpm_limiter_band, engine_brake_torque, drive_ratio, Iw_rear;
    T pressure_max, torque_per_pa, bias_front, bias_rear, omega_eps;
    T drag_coeff, c_rr, half;  ///< 0.5 rho_air cd_a, c_rr, 0.5
    T heading, gx_road, gy_road;
    T Iz, Iw_front, delta_max, neg_delta_max, steer_tau, rate_max, neg_rate_max, tau_load_transfer;
    PreparedAxleTyre<T> front, rear;
    PreparedTable<T, std::tuple_size_v<decltype(Powertrain{}.torque_map.x)>> torque_map;

   private:
    template <typename Tyre>
    Constants(const VehicleParams& p, const Tyre& f, const Tyre& r, double g, const Road& road, const RoadTrig& trig)
        : lf(T(p.lf)), lr(T(p.lr)), R(T(p.wheel_radius)), slip_speed_min(T(kSlipSpeedMin)),
          half_rho(T(0.5 * p.rho_air)), g_normal(T(kGravity * trig.cb * trig.cg)), tan_bank(T(trig.tb)),
          m(T(p.mass)), h_over_L(T(p.h_cog / p.wheelbase())), lr_over_L(T(p.lr / p.wheelbase())),
          lf_over_L(T(p.lf / p.wheelbase())), cl_a_front(T(p.cl_a_front)), cl_a_rear(T(p.cl_a_rear)),
          mu(T(road.mu_scale)), G(g), rpm_per_omega(T(g * 60.0 / (2.0 * kPi))),
          rpm_redline(T(p.powertrain.rpm_redline)), rpm_limiter_band(T(p.powertrain.rpm_limiter_band)),
          engine_brake_torque(T(p.powertrain.engine_brake_torque)), drive_ratio(T(g * p.powertrain.efficiency)),
          Iw_rear(T(p.Iw_rear + p.powertrain.engine_inertia * g * g)), pressure_max(T(p.brakes.pressure_max)),
          torque_per_pa(T(p.brakes.torque_per_pa)), bias_front(T(p.brakes.bias_front)),
          bias_rear(T(1.0 - p.brakes.bias_front)), omega_eps(T(kOmegaEps)), drag_coeff(T(0.5 * p.rho_air * p.cd_a)),
          c_rr(T(p.c_rr)), half(T(0.5)), heading(T(road.heading)), gx_road(T(-kGravity * trig.sg)),
          gy_road(T(-kGravity * trig.sb * trig.cg)), Iz(T(p.Iz)), Iw_front(T(p.Iw_front)),
          delta_max(T(p.steering.delta_max)), neg_delta_max(T(-p.steering.delta_max)), steer_tau(T(p.steering.tau)),
          rate_max(T(p.steering.rate_max)), neg_rate_max(T(-p.steering.rate_max)),
          tau_load_transfer(T(p.tau_load_transfer)), front(f), rear(r), torque_map(p.powertrain.torque_map) {}
  };

  /// The same x_dot with the constants of one gear and road given (k = Constants<T>(*this, gear,
  /// road, RoadTrig(road))).
  template <typename T>
  [[nodiscard]] State<T> derivative(const State<T>& x, const Input<T>& u, const Constants<T>& k,
                                    std::type_identity_t<DynOutputs<T>>* out = nullptr) const {
    return eval(x, u, k, out);
  }

  /// Overall ratio engine speed / rear wheel speed in a gear; 0 in neutral.
  [[nodiscard]] double overall_ratio(int gear) const {
    if (gear <= 0 || gear > Powertrain::kNumGears) return 0.0;
    return p_.powertrain.gear_ratios[gear - 1] * p_.powertrain.final_drive;
  }

  /// Engine speed from the rear wheel speed [rpm]; 0 in neutral.
  template <typename T>
  [[nodiscard]] T engine_rpm(const T& omega_rear, int gear) const {
    return omega_rear * T(overall_ratio(gear) * 60.0 / (2.0 * kPi));
  }

  /// A state rolling straight at speed v with free-rolling wheels.
  [[nodiscard]] State<double> rolling_state(double X, double Y, double psi, double v) const {
    State<double> x = State<double>::Zero();
    x[DynState::X] = X;
    x[DynState::Y] = Y;
    x[DynState::psi] = psi;
    x[DynState::vx] = v;
    x[DynState::omega_f] = v / p_.wheel_radius;
    x[DynState::omega_r] = v / p_.wheel_radius;
    return x;
  }

 private:
  /// Brakes: the wheel speed over which tanh smooths the brake torque's sign change [rad/s].
  static constexpr double kOmegaEps = 0.5;

  template <typename T>
  State<T> eval(const State<T>& x, const Input<T>& u, const Constants<T>& k,
                std::type_identity_t<DynOutputs<T>>* out) const {
    using std::atan;
    using std::tanh;
    const T vx = x[DynState::vx], vy = x[DynState::vy], r = x[DynState::r];
    const T psi = x[DynState::psi], delta = x[DynState::delta];
    const T wf = x[DynState::omega_f], wr = x[DynState::omega_r];
    const T R = k.R;

    // Wheel-centre velocities in each wheel's frame (Rajamani eq. 2.29-2.30 in vector form).
    T cd, sd;
    sin_cos(delta, sd, cd);
    const T vyf_body = vy + k.lf * r;
    const T vxf = vx * cd + vyf_body * sd;
    const T vyf = -vx * sd + vyf_body * cd;
    const T vyr = vy - k.lr * r;
    const T den_f = max_s(abs_s(vxf), k.slip_speed_min);
    const T den_r = max_s(abs_s(vx), k.slip_speed_min);
    const T alpha_f = -atan(vyf / den_f);
    const T alpha_r = -atan(vyr / den_r);
    const T kappa_f = (wf * R - vxf) / den_f;
    const T kappa_r = (wr * R - vx) / den_r;

    // Normal loads: gravity normal to the road, the extra normal acceleration of a turn on a
    // banked (conical) surface, a_n = -a_y tan(bank) with a_y = vx r, lagged longitudinal load
    // transfer m ax h / L (Rajamani eq. 4.22-4.23) and aerodynamic downforce per axle.
    const T v2 = vx * vx;
    const T q = k.half_rho * v2;
    const T a_normal = k.g_normal - vx * r * k.tan_bank;
    const T m = k.m;
    const T transfer = m * x[DynState::ax_lt] * k.h_over_L;
    const T Fz_f = max_s(T(m * a_normal * k.lr_over_L - transfer + q * k.cl_a_front), T(0.0));
    const T Fz_r = max_s(T(m * a_normal * k.lf_over_L + transfer + q * k.cl_a_rear), T(0.0));

    const T mu = k.mu;
    AxleForces<T> ff = k.front(kappa_f, alpha_f, Fz_f);
    AxleForces<T> fr = k.rear(kappa_r, alpha_r, Fz_r);
    ff.Fx *= mu; ff.Fy *= mu; fr.Fx *= mu; fr.Fy *= mu;

    // Powertrain: torque map with a rev limiter fade and closed-throttle engine braking.
    const T throttle = clamp_s(u[DynInput::throttle], 0.0, 1.0);
    const T rpm = wr * k.rpm_per_omega;  // engine_rpm(wr, gear)
    T engine_torque = T(0.0);
    if (k.G > 0.0) {
      const T fade = clamp_s(T(T(1.0) - (rpm - k.rpm_redline) / k.rpm_limiter_band), 0.0, 1.0);
      const T drag = k.engine_brake_torque * clamp_s(T(rpm / k.rpm_redline), 0.0, 1.0);
      engine_torque = throttle * k.torque_map(rpm) * fade - (T(1.0) - throttle) * drag;
    }
    const T drive_torque = engine_torque * k.drive_ratio;
    const T Iw_rear = k.Iw_rear;

    // Brakes: torque opposes the wheel spin; tanh keeps the sign change smooth at standstill.
    const T p_brake = clamp_s(u[DynInput::brake], 0.0, k.pressure_max);
    const T Tb = p_brake * k.torque_per_pa;
    const T Tb_f = Tb * k.bias_front * tanh(wf / k.omega_eps);
    const T Tb_r = Tb * k.bias_rear * tanh(wr / k.omega_eps);

    // Resistances: drag with the signed square, rolling resistance on the total normal load.
    const T F_drag = k.drag_coeff * vx * abs_s(vx);
    const T F_roll = k.c_rr * (Fz_f + Fz_r) * tanh(vx / k.half);
    // In-plane gravity in the road frame, rotated into the body frame by the yaw against the road.
    const T dpsi = psi - k.heading;
    T cdp, sdp;
    sin_cos(dpsi, sdp, cdp);
    const T gx = cdp * k.gx_road + sdp * k.gy_road;
    const T gy = -sdp * k.gx_road + cdp * k.gy_road;

    // Front axle forces rotated into the body frame.
    const T Ffx_b = ff.Fx * cd - ff.Fy * sd;
    const T Ffy_b = ff.Fx * sd + ff.Fy * cd;
    const T Fx_tyres = Ffx_b + fr.Fx;

    T cpsi, spsi;
    sin_cos(psi, spsi, cpsi);
    State<T> xd;
    xd[DynState::X] = vx * cpsi - vy * spsi;
    xd[DynState::Y] = vx * spsi + vy * cpsi;
    xd[DynState::psi] = r;
    // Rajamani eq. 2.25-2.27 (planar, with the longitudinal terms of ch. 4) plus gravity.
    xd[DynState::vx] = (Fx_tyres - F_drag - F_roll) / m + vy * r + gx;
    xd[DynState::vy] = (Ffy_b + fr.Fy) / m - vx * r + gy;
    xd[DynState::r] = (k.lf * Ffy_b - k.lr * fr.Fy) / k.Iz;
    xd[DynState::omega_f] = (-ff.Fx * R - Tb_f) / k.Iw_front;
    xd[DynState::omega_r] = (drive_torque - fr.Fx * R - Tb_r) / Iw_rear;
    const T delta_cmd = clamp_s(u[DynInput::delta_cmd], k.neg_delta_max, k.delta_max);
    xd[DynState::delta] = clamp_s(T((delta_cmd - delta) / k.steer_tau), k.neg_rate_max, k.rate_max);
    // Tyre forces act at ground level, h below the CoG: they alone pitch the car.
    xd[DynState::ax_lt] = (Fx_tyres / m - x[DynState::ax_lt]) / k.tau_load_transfer;

    if (out != nullptr) {
      out->engine_rpm = rpm;
      out->engine_torque = engine_torque;
      out->kappa_f = kappa_f;
      out->kappa_r = kappa_r;
      out->alpha_f = alpha_f;
      out->alpha_r = alpha_r;
      out->Fz_f = Fz_f;
      out->Fz_r = Fz_r;
      out->Fx_f = ff.Fx;
      out->Fy_f = ff.Fy;
      out->Fx_r = fr.Fx;
      out->Fy_r = fr.Fy;
      out->ax = xd[DynState::vx] - vy * r;
      out->ay = xd[DynState::vy] + vx * r;
    }
    return xd;
  }

  VehicleParams p_;
  AxleTyre front_;
  AxleTyre rear_;
};

}  // namespace ars::model
