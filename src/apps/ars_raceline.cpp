// ars-raceline: offline minimum-curvature raceline (Heilmeier et al. 2020) with its velocity
// profile, written in the widely used semicolon-separated trajectory format.
//   ars-raceline TRACK -o RACELINE.csv [--vehicle tum_default|av24|FILE.yaml] [--iterative]
//                [--width W] [--kappa-max K] [--step S] [--step-out S] [--smooth L]
//                [--step-prep S] [--mu MU | --margin M]
#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>

#include "ars/planning/min_curvature.hpp"
#include "ars/track/embedded.hpp"
#include "scenario_runner.hpp"
#include "tool_args.hpp"

namespace {

struct Vehicle {
  ars::planning::VelocityProfileSettings profile;
  double width_opt;  ///< [m] vehicle width plus margins
};

// A car's own tyres at `margin` of their peak (the ideal lap at 1, the figure the time trials
// compare with), or with --mu a uniform friction ratio instead.
Vehicle vehicle_preset(const std::string& name, double mu, double margin) {
  if (name == "tum_default") return {ars::planning::tum_default_settings(), 3.4};  // 2.0 m car + 0.7 m a side
  const ars::model::VehicleParams p = ars::apps::load_vehicle(name);
  if (mu > 0) return {ars::planning::vehicle_settings(p, mu, 360.0 / 3.6), p.width + 1.0};
  return {ars::planning::tyre_limit_settings(p, margin, 360.0 / 3.6), p.width + 1.0};
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

int main(int argc, char** argv) {
  using namespace ars;
  try {
    apps::Args args(argc, argv);
    const apps::RacelineArgs ra = apps::parse_raceline_args(args);
    if (ra.help) {
      std::cout << apps::kRacelineUsage;
      return 0;
    }
    planning::MinCurvatureSettings st = ra.settings;
    const std::string& vehicle = ra.vehicle;
    const double mu = ra.mu.value_or(-1.0), margin = ra.margin.value_or(1.0);

    const auto t0 = std::chrono::steady_clock::now();
    const track::Track track = track::load(ra.track);
    const Vehicle veh = vehicle_preset(vehicle, mu, margin);
    st.width_opt = ra.width.value_or(veh.width_opt);
    const double t_track = seconds_since(t0);
    std::cerr << "ars-raceline: " << track.name() << ", " << track.length() << " m; optimising"
              << (st.iterative ? " (iterative)" : "") << " at " << st.step_opt << " m...\n";

    const auto t1 = std::chrono::steady_clock::now();
    const planning::Raceline rl = planning::optimise_min_curvature(track, st);
    const double t_opt = seconds_since(t1);
    if (rl.status == planning::MinCurvatureStatus::QpFailed) {
      std::cerr << "ars-raceline: the QP failed (" << optim::to_string(rl.qp_status) << "); nothing written\n";
      // The likely causes, checked on the centreline every metre: a curvature limit below the
      // track's own curvature, or a car wider than the track less the curvature's room.
      double k_max = 0.0, s_k = 0.0, w_min = 1e300, s_w = 0.0;
      for (double s = 0.0; s < track.length(); s += 1.0) {
        const double k = std::abs(track.curvature(s)), w = track.width_left(s) + track.width_right(s);
        if (k > k_max) { k_max = k; s_k = s; }
        if (w < w_min) { w_min = w; s_w = s; }
      }
      if (k_max > st.kappa_max)
        std::cerr << "ars-raceline: the centreline's curvature reaches " << k_max << " 1/m at s = " << s_k
                  << " m, above --kappa-max " << st.kappa_max << " (a line that tight may not fit the track there)\n";
      std::cerr << "ars-raceline: the narrowest point is " << w_min << " m wide at s = " << s_w
                << " m, for an optimisation width of " << st.width_opt << " m\n";
      return 1;
    }
    const auto t2 = std::chrono::steady_clock::now();
    const planning::SpeedProfile vp = planning::raceline_speed_profile(rl, veh.profile);
    const double t_vel = seconds_since(t2);

    std::ofstream f(ra.out);
    if (!f) throw InputError("cannot write " + ra.out);
    f << "# s_m; x_m; y_m; psi_rad; kappa_radpm; vx_mps; ax_mps2\n";
    char buf[256];
    for (std::size_t i = 0; i < rl.s.size(); ++i) {
      std::snprintf(buf, sizeof buf, "%.7f; %.7f; %.7f; %.7f; %.7f; %.7f; %.7f\n", rl.s[i], rl.x[i], rl.y[i],
                    rl.psi[i], rl.kappa[i], vp.v[i], vp.ax[i]);
      f << buf;
    }
    if (!f) throw InputError("error while writing " + ra.out);

    std::printf("track            %s (%.1f m)\n", track.name().c_str(), track.length());
    std::printf("vehicle          %s, optimisation width %.2f m, kappa_max %.3f 1/m\n", vehicle.c_str(), st.width_opt,
                st.kappa_max);
    std::printf("status           %s, %d QP(s), linearisation error %.4f 1/m\n", planning::to_string(rl.status),
                rl.iterations, rl.linearisation_error);
    std::printf("lap time         %.3f s\n", vp.lap_time);
    std::printf("sum kappa^2 ds   %.5f 1/m\n", rl.kappa_sq_integral);
    std::printf("max |kappa|      %.5f 1/m\n", rl.max_abs_kappa);
    std::printf("raceline length  %.1f m (%zu samples) -> %s\n", rl.length, rl.s.size(), ra.out.c_str());
    std::printf("timing           track %.1f ms, optimisation %.1f ms, velocity profile %.1f ms\n", 1e3 * t_track,
                1e3 * t_opt, 1e3 * t_vel);
    return rl.status == planning::MinCurvatureStatus::Ok ? 0 : 1;
  } catch (const std::exception& e) {
    std::cerr << "ars-raceline: " << e.what() << "\n" << apps::kRacelineUsage;
    return 2;
  }
}
