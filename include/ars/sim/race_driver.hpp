#pragma once
/// @file race_driver.hpp
/// The ARS1-style driver used by the demo: Pure Pursuit on a path, the throttle/brake PID pair on
/// a speed profile, and RPM-based gear selection, wired to the simulator's observation.
#include "ars/control/longitudinal.hpp"
#include "ars/control/pure_pursuit.hpp"
#include "ars/planning/speed_profile.hpp"
#include "ars/sim/simulator.hpp"

namespace ars::sim {

struct RaceDriverSettings {
  control::PurePursuitSettings pure_pursuit{};
  control::LongitudinalSettings longitudinal{};
  control::GearSettings gears{};
  double control_dt = 0.01;  ///< [s]
  double preview = 0.5;      ///< speed-target preview [s]
  /// Traction control: the throttle is scaled down linearly once the rear slip kappa_r passes
  /// tc_slip, reaching zero at twice that. Well below the Magic Formula peak (~0.1): under
  /// combined slip every bit of rear kappa costs lateral grip, and corner exits spin first.
  double tc_slip = 0.03;     ///< [-]
  /// Brake slip guard, the same law on the brake pressure with the larger of the two axles'
  /// slip ratios lambda: it keeps the wheels from locking (a full ABS is a separate controller).
  double brake_slip = 0.08;  ///< [-]
};

template <control::FollowablePath Path>
class RaceDriver {
 public:
  RaceDriver(const Path& path, const planning::SpeedProfile& profile, const model::VehicleParams& p,
             RaceDriverSettings s = {})
      : path_(path), profile_(profile), p_(p), s_(fill(s, p)), pp_(s_.pure_pursuit),
        lon_(p, s_.longitudinal), gears_(p, s_.gears) {}

  Command operator()(const EgoObservation& o) {
    using model::DynState;
    const double psi = o.x[DynState::psi];
    const Eigen::Vector2d p_cog(o.x[DynState::X], o.x[DynState::Y]);
    const Eigen::Vector2d p_rear = p_cog - p_.lr * Eigen::Vector2d(std::cos(psi), std::sin(psi));
    const double v = std::hypot(o.x[DynState::vx], o.x[DynState::vy]);
    const double s_rear = o.frenet.s - p_.lr;
    const control::PurePursuitResult pp = pp_.step(path_, p_rear, psi, v, s_rear);
    Command c;
    c.delta = pp.delta;
    if (gear_ == 0) gear_ = gears_.best_gear(o.x[DynState::omega_r]);
    c.gear = gear_ = gears_.step(gear_, o.x[DynState::omega_r], s_.control_dt);
    const double L = path_.length();
    // The speed target is the profile's minimum over the next `preview` seconds: the actuators
    // lag, and a braking point seen late cannot be made up.
    const double s_ahead = o.frenet.s + v * s_.preview;
    double v_target = profile_.speed_at(s_ahead, L);
    for (int i = 0; i < 4; ++i)
      v_target = std::min(v_target, profile_.speed_at(o.frenet.s + v * s_.preview * i / 4.0, L));
    const double ratio = p_.powertrain.gear_ratios[c.gear - 1] * p_.powertrain.final_drive;
    const control::LongitudinalCommand lc =
        lon_.step(v_target, profile_.accel_at(s_ahead, L), v, o.out.engine_rpm, ratio, s_.control_dt);
    const double kr = o.out.kappa_r;
    const double tc = std::clamp(2.0 - kr / s_.tc_slip, 0.0, 1.0);
    c.throttle = lc.throttle * tc;
    const double lambda = std::max(o.out.slip_ratio_f(), o.out.slip_ratio_r());
    c.brake = lc.brake * std::clamp(2.0 - lambda / s_.brake_slip, 0.0, 1.0);
    last_pp_ = pp;
    return c;
  }

  void set_speed_cap(double v_max) { lon_.set_speed_cap(v_max); }
  [[nodiscard]] const control::PurePursuitResult& last_pure_pursuit() const { return last_pp_; }

 private:
  static RaceDriverSettings fill(RaceDriverSettings s, const model::VehicleParams& p) {
    s.pure_pursuit.wheelbase = p.wheelbase();
    s.pure_pursuit.delta_max = p.steering.delta_max;
    return s;
  }
  const Path& path_;
  planning::SpeedProfile profile_;
  model::VehicleParams p_;
  RaceDriverSettings s_;
  control::PurePursuit pp_;
  control::LongitudinalController lon_;
  control::GearSelector gears_;
  int gear_ = 0;
  control::PurePursuitResult last_pp_{};
};

/// Speed profile along a track's centreline for a vehicle: curvature and banking sampled every
/// `step` metres, downforce and drag from the vehicle parameters.
template <typename TrackT>
[[nodiscard]] planning::SpeedProfile centreline_speed_profile(const TrackT& track, const model::VehicleParams& p,
                                                              planning::SpeedProfileSettings st, double step = 2.0) {
  const auto n = static_cast<std::size_t>(std::max(8.0, std::round(track.length() / step)));
  std::vector<double> kappa(n), bank(n);
  const double ds = track.length() / static_cast<double>(n);
  for (std::size_t i = 0; i < n; ++i) {
    kappa[i] = track.curvature(ds * static_cast<double>(i));
    bank[i] = track.bank(ds * static_cast<double>(i));
  }
  st.downforce_per_mass = 0.5 * p.rho_air * (p.cl_a_front + p.cl_a_rear) / p.mass;
  st.drag_per_mass = 0.5 * p.rho_air * p.cd_a / p.mass;
  return planning::compute_speed_profile(kappa, bank, track.length(), st);
}

}  // namespace ars::sim
