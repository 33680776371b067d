#pragma once
/// @file params.hpp
/// Vehicle parameters for the single-track models, with an AV-24-class preset.
#include <string>

#include "ars/core/error.hpp"
#include "ars/core/interp.hpp"

namespace ars::model {

/// Pacejka Magic Formula coefficients for one axle (Pacejka, "Tire and Vehicle Dynamics", 2012).
/// The peak D scales linearly with the axle load from its value D0 at the nominal load Fz0.
struct MagicFormula {
  double B = 10.0;     ///< stiffness factor [-]
  double C = 1.6;      ///< shape factor [-]
  double D0 = 3000.0;  ///< peak force at the nominal load [N]
  double E = 0.0;      ///< curvature factor [-]
  double Fz0 = 3000.0; ///< nominal axle load at which D0 holds [N]
};

/// Steering actuator: first-order lag with a rate limit; the dead time is applied by the caller
/// (the simulator's command delay line), since a pure delay is not an ODE state.
struct SteeringActuator {
  double tau = 0.04;          ///< lag time constant [s] (assumed; typical EPS-by-wire)
  double rate_max = 0.6;      ///< road-wheel angle rate limit [rad/s] (assumed)
  double dead_time = 0.03;    ///< transport delay [s] (assumed)
  double delta_max = 0.279;   ///< road-wheel angle limit [rad] (published AV-24 identification)
  double ratio = 15.0;        ///< steering-wheel to road-wheel ratio [-] (AWSIM AV-21 docs)
};

/// Engine full-load torque over engine speed, gearbox and final drive.
struct Powertrain {
  /// Full-load torque [N m] over engine speed [rpm]. Anchored on AWSIM's AV-21 figures
  /// (567 N m @ 5860 rpm, 473 hp = 352.7 kW @ 6110 rpm -> 551 N m, redline 7500 rpm); the shape
  /// between the anchors is assumed for a turbo I4.
  LinearTable<9> torque_map{{1000, 2000, 3000, 4000, 5000, 5860, 6110, 7000, 7500},
                            {220, 330, 440, 515, 555, 567, 551, 480, 430}};
  double gear_ratios[6] = {2.9167, 1.8750, 1.3809, 1.1154, 0.9600, 0.8889};  ///< AWSIM AV-21 docs
  double final_drive = 3.0;        ///< [-] AWSIM AV-21 docs
  double efficiency = 0.95;        ///< driveline efficiency [-] (assumed)
  double rpm_idle = 1000.0;        ///< [rpm]
  double rpm_redline = 7500.0;     ///< rev limiter cuts torque above this [rpm] (AWSIM)
  double rpm_limiter_band = 200.0; ///< torque fades to zero over this band above redline [rpm]
  double engine_inertia = 0.08;    ///< crank-side rotating inertia [kg m^2] (assumed)
  double engine_brake_torque = 40; ///< closed-throttle drag torque at redline [N m] (assumed)
  static constexpr int kNumGears = 6;
};

/// Hydraulic brakes: pressure to torque per axle with a front bias.
struct Brakes {
  double torque_per_pa = 1.4e-3;   ///< total brake torque per line pressure [N m / Pa] (assumed)
  double bias_front = 0.58;        ///< share of brake torque on the front axle [-] (assumed)
  double pressure_max = 6.0e6;     ///< [Pa] (assumed)
};

/// All parameters of the dynamic and kinematic single-track models.
struct VehicleParams {
  std::string name = "av24";
  double mass = 787.0;         ///< [kg] published AV-24 identification (with fuel/driverless kit)
  double lf = 1.7238;          ///< CoG to front axle [m] (published AV-24 identification)
  double lr = 1.248;           ///< CoG to rear axle [m] (published AV-24 identification)
  double h_cog = 0.275;        ///< CoG height [m] (published AV-24 identification)
  double Iz = 1000.0;          ///< yaw inertia [kg m^2] (published AV-24 identification)
  double track_width = 1.64;   ///< [m] (assumed, Dallara IL-15 class)
  double length = 4.9;         ///< overall length for collision checks [m] (IL-15 class)
  double width = 1.93;         ///< overall width for collision checks [m] (IL-15 class)
  double wheel_radius = 0.312; ///< rolling radius [m] (published AV-24 identification)
  double Iw_front = 2.4;       ///< front axle spin inertia, both wheels [kg m^2] (assumed)
  double Iw_rear = 2.8;        ///< rear axle spin inertia, both wheels [kg m^2] (assumed)

  MagicFormula tyre_lat_front{17.2, 1.67, 2651.0, 0.18, 0.0};   ///< published AV-24 identification
  MagicFormula tyre_lat_rear{17.5, 1.76, 3452.0, -0.08, 0.0};   ///< published AV-24 identification
  /// Longitudinal MF: not published; B and C put the peak at slip 0.10, a typical race-tyre
  /// figure, and D0 follows the lateral peak-to-load ratio with mu ~ 1.05 (AV-24 identification).
  MagicFormula tyre_lon_front{13.96, 1.65, 0.0, 0.0, 0.0};
  MagicFormula tyre_lon_rear{13.96, 1.65, 0.0, 0.0, 0.0};

  double rho_air = 1.2;        ///< air density [kg/m^3]
  double cd_a = 0.8581;        ///< drag coefficient times area [m^2] (AWSIM AV-21: Cd 0.8581 on 1 m^2)
  double cl_a_front = 0.65;    ///< front downforce coefficient times area [m^2] (AWSIM AV-21)
  double cl_a_rear = 1.18;     ///< rear downforce coefficient times area [m^2] (AWSIM AV-21)
  double c_rr = 0.015;         ///< rolling resistance coefficient [-] (assumed, racing slick)
  double tau_load_transfer = 0.05;  ///< pitch lag of the longitudinal load transfer [s] (assumed)

  SteeringActuator steering{};
  Powertrain powertrain{};
  Brakes brakes{};

  double wheelbase() const { return lf + lr; }
  /// Static axle loads on level ground without aero [N].
  double static_load_front() const { return mass * kGravity * lr / wheelbase(); }
  double static_load_rear() const { return mass * kGravity * lf / wheelbase(); }

  /// Throws InputError naming the first parameter that is out of its physical range.
  void validate() const;

};

namespace detail {
inline void require(bool ok, const char* what) {
  if (!ok) throw InputError(std::string("invalid vehicle parameter: ") + what);
}
}  // namespace detail

inline void VehicleParams::validate() const {
  using detail::require;
  require(mass > 0, "mass must be > 0");
  require(lf > 0 && lr > 0, "lf and lr must be > 0");
  require(h_cog >= 0, "h_cog must be >= 0");
  require(Iz > 0, "Iz must be > 0");
  require(wheel_radius > 0, "wheel_radius must be > 0");
  require(Iw_front > 0 && Iw_rear > 0, "Iw_front and Iw_rear must be > 0");
  for (const MagicFormula* mf : {&tyre_lat_front, &tyre_lat_rear, &tyre_lon_front, &tyre_lon_rear}) {
    require(mf->B > 0 && mf->C > 0 && mf->D0 > 0 && mf->Fz0 > 0, "tyre B, C, D0, Fz0 must be > 0");
    require(mf->E <= 1.0, "tyre E must be <= 1");
  }
  require(rho_air >= 0 && cd_a >= 0 && c_rr >= 0, "aero and rolling coefficients must be >= 0");
  require(tau_load_transfer > 0, "tau_load_transfer must be > 0");
  require(steering.tau > 0 && steering.rate_max > 0 && steering.delta_max > 0, "steering tau, rate_max, delta_max must be > 0");
  require(steering.dead_time >= 0, "steering dead_time must be >= 0");
  require(powertrain.torque_map.is_increasing(), "torque_map rpm breakpoints must increase");
  for (double g : powertrain.gear_ratios) require(g > 0, "gear ratios must be > 0");
  require(powertrain.final_drive > 0, "final_drive must be > 0");
  require(powertrain.efficiency > 0 && powertrain.efficiency <= 1, "efficiency must be in (0, 1]");
  require(brakes.bias_front >= 0 && brakes.bias_front <= 1, "brake bias_front must be in [0, 1]");
  require(brakes.torque_per_pa > 0 && brakes.pressure_max > 0, "brake torque_per_pa and pressure_max must be > 0");
}

/// AV-24-class preset (Dallara IL-15 chassis, 2.0 l turbo I4). Sources per field above; the MF
/// nominal loads are the static axle loads of this same parameter set, since the identification
/// reports D at the car's own static load.
[[nodiscard]] inline VehicleParams av24() {
  VehicleParams p;
  p.tyre_lat_front.Fz0 = p.static_load_front();
  p.tyre_lat_rear.Fz0 = p.static_load_rear();
  const double mu_lon = 1.05;  // AV-24 identification, mu ~ 1.05
  p.tyre_lon_front.Fz0 = p.static_load_front();
  p.tyre_lon_front.D0 = mu_lon * p.static_load_front();
  p.tyre_lon_rear.Fz0 = p.static_load_rear();
  p.tyre_lon_rear.D0 = mu_lon * p.static_load_rear();
  return p;
}

}  // namespace ars::model
