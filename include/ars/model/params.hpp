#pragma once
/// @file params.hpp
/// Vehicle parameters for the single-track models, with an AV-24-class preset.
#include <string>
#include <utility>

#include "ars/core/error.hpp"
#include "ars/core/range_check.hpp"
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

  /// Throws InputError naming every parameter outside its physical range (the table at the
  /// definition below), each with its key, value and range.
  void validate() const;
  /// The range table itself: records every parameter outside its range into rc (validate()
  /// throws on them; a listing RangeCheck collects the table for docs/ranges.md).
  void check(RangeCheck& rc) const;
};

/// The physical range of every parameter, one table: wide enough for a 1:10 F1TENTH car (3.5 kg,
/// 5 cm wheels) and a heavy road car, narrow enough that a typo (a unit off by 10^3, a sign)
/// is caught. validate() reports every value outside its range at once, each by its key.
inline void VehicleParams::validate() const {
  RangeCheck rc;
  check(rc);
  if (!rc.ok()) throw InputError("invalid vehicle parameter(s): " + rc.errors());
}

inline void VehicleParams::check(RangeCheck& rc) const {
  rc("mass", mass, 1.0, 5000.0, "kg")("lf", lf, 0.05, 5.0, "m")("lr", lr, 0.05, 5.0, "m")("h_cog", h_cog, 0.0, 2.0, "m")(
      "Iz", Iz, 1e-3, 2e4, "kg m^2")("track_width", track_width, 0.1, 3.0, "m")("length", length, 0.2, 10.0, "m")(
      "width", width, 0.1, 3.0, "m")("wheel_radius", wheel_radius, 0.02, 1.0, "m")(
      "Iw_front", Iw_front, 1e-6, 50.0, "kg m^2")("Iw_rear", Iw_rear, 1e-6, 50.0, "kg m^2")(
      "rho_air", rho_air, 0.0, 2.0, "kg/m^3")("cd_a", cd_a, 0.0, 10.0, "m^2")(
      "cl_a_front", cl_a_front, -5.0, 20.0, "m^2")("cl_a_rear", cl_a_rear, -5.0, 20.0, "m^2")("c_rr", c_rr, 0.0, 0.1)(
      "tau_load_transfer", tau_load_transfer, 1e-3, 2.0, "s");
  const std::pair<const char*, const MagicFormula*> tyres[] = {{"tyre_lat_front", &tyre_lat_front},
                                                               {"tyre_lat_rear", &tyre_lat_rear},
                                                               {"tyre_lon_front", &tyre_lon_front},
                                                               {"tyre_lon_rear", &tyre_lon_rear}};
  for (const auto& [tyre, mf] : tyres) {
    const std::string n = tyre;
    rc((n + ".B").c_str(), mf->B, 1e-3, 100.0)((n + ".C").c_str(), mf->C, 1e-3, 5.0)(
        (n + ".D0").c_str(), mf->D0, 1e-3, 1e5, "N")((n + ".E").c_str(), mf->E, -10.0, 1.0)(
        (n + ".Fz0").c_str(), mf->Fz0, 1e-3, 1e5, "N");
  }
  rc("steering.tau", steering.tau, 1e-4, 1.0, "s")("steering.rate_max", steering.rate_max, 1e-3, 20.0, "rad/s")(
      "steering.dead_time", steering.dead_time, 0.0, 0.5, "s")("steering.delta_max", steering.delta_max, 1e-3, 1.2, "rad")(
      "steering.ratio", steering.ratio, 1.0, 50.0);
  const Powertrain& pt = powertrain;
  for (std::size_t k = 0; k < pt.torque_map.x.size(); ++k) {
    rc(("powertrain.torque_map_rpm." + std::to_string(k)).c_str(), pt.torque_map.x[k], 0.0, 3e4, "rpm");
    rc(("powertrain.torque_map_nm." + std::to_string(k)).c_str(), pt.torque_map.y[k], 0.0, 5e3, "N m");
  }
  if (!pt.torque_map.is_increasing()) rc.fail("powertrain.torque_map_rpm must increase");
  for (int g = 0; g < Powertrain::kNumGears; ++g)
    rc(("powertrain.gear_ratios." + std::to_string(g)).c_str(), pt.gear_ratios[g], 0.05, 20.0);
  rc("powertrain.final_drive", pt.final_drive, 0.05, 30.0)("powertrain.efficiency", pt.efficiency, 0.05, 1.0)(
      "powertrain.rpm_idle", pt.rpm_idle, 100.0, 2e4, "rpm")("powertrain.rpm_redline", pt.rpm_redline, 200.0, 3e4, "rpm")(
      "powertrain.rpm_limiter_band", pt.rpm_limiter_band, 0.0, 5e3, "rpm")(
      "powertrain.engine_inertia", pt.engine_inertia, 1e-5, 10.0, "kg m^2")(
      "powertrain.engine_brake_torque", pt.engine_brake_torque, 0.0, 2e3, "N m");
  if (!(pt.rpm_redline > pt.rpm_idle)) rc.fail("powertrain.rpm_redline must be above powertrain.rpm_idle");
  rc("brakes.torque_per_pa", brakes.torque_per_pa, 1e-9, 1.0, "N m/Pa")("brakes.bias_front", brakes.bias_front, 0.0, 1.0)(
      "brakes.pressure_max", brakes.pressure_max, 1.0, 5e7, "Pa");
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
