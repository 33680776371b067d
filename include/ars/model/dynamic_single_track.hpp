#pragma once
/// @file dynamic_single_track.hpp
/// Dynamic single-track ("bicycle") model in the form of Rajamani, "Vehicle Dynamics and Control",
/// 2nd ed. 2011, sec. 2.3 (lateral) and ch. 4 (longitudinal), extended with combined-slip Magic
/// Formula tyres, wheel spin, powertrain, brakes, aero, banking/grade and a steering actuator.
#include <Eigen/Core>
#include <cmath>
#include <type_traits>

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
    if (J_xdot_x == nullptr && J_xdot_u == nullptr) return eval(x, u, gear, road, trig, out);
    if (out != nullptr) (void)eval(x, u, gear, road, trig, out);
    const auto f = [&](const auto& xs, const auto& us) { return eval(xs, us, gear, road, trig, nullptr); };
    return evaluate_with_jacobians<kNx, kNx, kNu>(f, x, u, J_xdot_x, J_xdot_u);
  }

  /// The same x_dot without Jacobians, with the road's trigonometry given (trig = RoadTrig(road)),
  /// for callers that evaluate the model many times on one road.
  template <typename T>
  [[nodiscard]] State<T> derivative(const State<T>& x, const Input<T>& u, int gear, const Road& road,
                                    const RoadTrig& trig, std::type_identity_t<DynOutputs<T>>* out = nullptr) const {
    return eval(x, u, gear, road, trig, out);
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
  template <typename T>
  State<T> eval(const State<T>& x, const Input<T>& u, int gear, const Road& road, const RoadTrig& trig,
                std::type_identity_t<DynOutputs<T>>* out) const {
    using std::atan;
    using std::cos;
    using std::sin;
    using std::tan;
    using std::tanh;
    const VehicleParams& p = p_;
    const T vx = x[DynState::vx], vy = x[DynState::vy], r = x[DynState::r];
    const T psi = x[DynState::psi], delta = x[DynState::delta];
    const T wf = x[DynState::omega_f], wr = x[DynState::omega_r];
    const double L = p.wheelbase();
    const T R = T(p.wheel_radius);

    // Wheel-centre velocities in each wheel's frame (Rajamani eq. 2.29-2.30 in vector form).
    const T cd = cos(delta), sd = sin(delta);
    const T vyf_body = vy + T(p.lf) * r;
    const T vxf = vx * cd + vyf_body * sd;
    const T vyf = -vx * sd + vyf_body * cd;
    const T vyr = vy - T(p.lr) * r;
    const T den_f = max_s(abs_s(vxf), T(kSlipSpeedMin));
    const T den_r = max_s(abs_s(vx), T(kSlipSpeedMin));
    const T alpha_f = -atan(vyf / den_f);
    const T alpha_r = -atan(vyr / den_r);
    const T kappa_f = (wf * R - vxf) / den_f;
    const T kappa_r = (wr * R - vx) / den_r;

    // Normal loads: gravity normal to the road, the extra normal acceleration of a turn on a
    // banked (conical) surface, a_n = -a_y tan(bank) with a_y = vx r, lagged longitudinal load
    // transfer m ax h / L (Rajamani eq. 4.22-4.23) and aerodynamic downforce per axle.
    const double cb = trig.cb, sb = trig.sb, tb = trig.tb;
    const double cg = trig.cg, sg = trig.sg;
    const T v2 = vx * vx;
    const T q = T(0.5 * p.rho_air) * v2;
    const T a_normal = T(kGravity * cb * cg) - vx * r * T(tb);
    const T m = T(p.mass);
    const T transfer = m * x[DynState::ax_lt] * T(p.h_cog / L);
    const T Fz_f = max_s(T(m * a_normal * T(p.lr / L) - transfer + q * T(p.cl_a_front)), T(0.0));
    const T Fz_r = max_s(T(m * a_normal * T(p.lf / L) + transfer + q * T(p.cl_a_rear)), T(0.0));

    const T mu = T(road.mu_scale);
    AxleForces<T> ff = front_.forces(kappa_f, alpha_f, Fz_f);
    AxleForces<T> fr = rear_.forces(kappa_r, alpha_r, Fz_r);
    ff.Fx *= mu; ff.Fy *= mu; fr.Fx *= mu; fr.Fy *= mu;

    // Powertrain: torque map with a rev limiter fade and closed-throttle engine braking.
    const double G = overall_ratio(gear);
    const T throttle = clamp_s(u[DynInput::throttle], 0.0, 1.0);
    const T rpm = engine_rpm(wr, gear);
    T engine_torque = T(0.0);
    if (G > 0.0) {
      const Powertrain& pt = p.powertrain;
      const T fade = clamp_s(T(T(1.0) - (rpm - T(pt.rpm_redline)) / T(pt.rpm_limiter_band)), 0.0, 1.0);
      const T drag = T(pt.engine_brake_torque) * clamp_s(T(rpm / T(pt.rpm_redline)), 0.0, 1.0);
      engine_torque = throttle * pt.torque_map(rpm) * fade - (T(1.0) - throttle) * drag;
    }
    const T drive_torque = engine_torque * T(G * p.powertrain.efficiency);
    const T Iw_rear = T(p.Iw_rear + p.powertrain.engine_inertia * G * G);

    // Brakes: torque opposes the wheel spin; tanh keeps the sign change smooth at standstill.
    constexpr double omega_eps = 0.5;  // [rad/s]
    const T p_brake = clamp_s(u[DynInput::brake], 0.0, p.brakes.pressure_max);
    const T Tb = p_brake * T(p.brakes.torque_per_pa);
    const T Tb_f = Tb * T(p.brakes.bias_front) * tanh(wf / T(omega_eps));
    const T Tb_r = Tb * T(1.0 - p.brakes.bias_front) * tanh(wr / T(omega_eps));

    // Resistances: drag with the signed square, rolling resistance on the total normal load.
    const T F_drag = T(0.5 * p.rho_air * p.cd_a) * vx * abs_s(vx);
    const T F_roll = T(p.c_rr) * (Fz_f + Fz_r) * tanh(vx / T(0.5));
    // In-plane gravity in the road frame, rotated into the body frame by the yaw against the road.
    const double gx_road = -kGravity * sg, gy_road = -kGravity * sb * cg;
    const T dpsi = psi - T(road.heading);
    const T cdp = cos(dpsi), sdp = sin(dpsi);
    const T gx = cdp * T(gx_road) + sdp * T(gy_road);
    const T gy = -sdp * T(gx_road) + cdp * T(gy_road);

    // Front axle forces rotated into the body frame.
    const T Ffx_b = ff.Fx * cd - ff.Fy * sd;
    const T Ffy_b = ff.Fx * sd + ff.Fy * cd;
    const T Fx_tyres = Ffx_b + fr.Fx;

    State<T> xd;
    xd[DynState::X] = vx * cos(psi) - vy * sin(psi);
    xd[DynState::Y] = vx * sin(psi) + vy * cos(psi);
    xd[DynState::psi] = r;
    // Rajamani eq. 2.25-2.27 (planar, with the longitudinal terms of ch. 4) plus gravity.
    xd[DynState::vx] = (Fx_tyres - F_drag - F_roll) / m + vy * r + gx;
    xd[DynState::vy] = (Ffy_b + fr.Fy) / m - vx * r + gy;
    xd[DynState::r] = (T(p.lf) * Ffy_b - T(p.lr) * fr.Fy) / T(p.Iz);
    xd[DynState::omega_f] = (-ff.Fx * R - Tb_f) / T(p.Iw_front);
    xd[DynState::omega_r] = (drive_torque - fr.Fx * R - Tb_r) / Iw_rear;
    const SteeringActuator& st = p.steering;
    const T delta_cmd = clamp_s(u[DynInput::delta_cmd], -st.delta_max, st.delta_max);
    xd[DynState::delta] = clamp_s(T((delta_cmd - delta) / T(st.tau)), -st.rate_max, st.rate_max);
    // Tyre forces act at ground level, h below the CoG: they alone pitch the car.
    xd[DynState::ax_lt] = (Fx_tyres / m - x[DynState::ax_lt]) / T(p.tau_load_transfer);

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
