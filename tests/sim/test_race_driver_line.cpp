// The path the race driver's controllers see in closed loop is the line it was given (the
// raceline), not the track's centreline: the online segment's curvature against both.
#include <catch2/catch.hpp>

#include <cmath>

#include "ars/planning/race_line.hpp"
#include "ars/sim/race_driver.hpp"
#include "ars/track/embedded.hpp"

using namespace ars;

TEST_CASE("closed loop on the raceline: the segment the controllers see has the raceline's curvature",
          "[sim][driver][line]") {
  const track::Track centre = track::load("lvms");
  const model::DynamicSingleTrack model(model::av24());
  const auto& p = model.params();
  planning::MinCurvatureSettings ms;
  ms.iterative = true;
  ms.width_opt = p.width + 1.0;
  const planning::Raceline rl = planning::optimise_min_curvature(centre, ms);
  REQUIRE(rl.status == planning::MinCurvatureStatus::Ok);
  const track::Track line = planning::raceline_track(centre, rl);
  const planning::SpeedProfile profile =
      planning::line_speed_profile(line, planning::tyre_limit_settings(p, 0.8, 70.0));

  sim::SimSettings ss;
  ss.laps = 0;
  ss.t_max = 25.0;  // the back straight, turns 1 and 2 and the front straight
  sim::Simulator simulator(centre, model, ss);
  const double s0 = 0.0;
  simulator.set_ego(model.rolling_state(line.position(s0).x(), line.position(s0).y(), line.heading(s0), 50.0), 3);
  sim::RaceDriverSettings ds;
  ds.lmpc = true;  // the time trials' driver: LMPC, pure pursuit as its backup
  ds.measure_solve_time = false;
  ds.lmpc_settings.delay = ss.actuation_latency + p.steering.dead_time;
  sim::RaceDriver<track::Track> driver(line, profile, p, ds);

  // Curvature of the segment from its headings (central differences over its 2 m step), against
  // the line's and the centreline's at the same places.
  double se_line = 0.0, se_centre = 0.0, max_kappa = 0.0;
  long n = 0;
  const double h = sim::RaceDriver<track::Track>::kSegmentStep;
  const auto run = simulator.run([&](const sim::EgoObservation& o) {
    const sim::Command c = driver(o);
    const auto& seg = driver.segment();
    const double psi = o.x[model::DynState::psi];
    const Eigen::Rotation2Dd R(psi);
    const Eigen::Vector2d p_map(o.x[model::DynState::X], o.x[model::DynState::Y]);
    for (int i = 1; i + 1 < sim::RaceDriver<track::Track>::kSegmentSamples; i += 4) {
      const auto k = static_cast<std::size_t>(i);
      const double kap = wrap_angle(seg.heading_vehicle[k + 1] - seg.heading_vehicle[k - 1]) / (2 * h);
      const Eigen::Vector2d q_map = p_map + R * seg.p_vehicle[k];
      const double k_line = line.curvature(seg.s[k]);
      const double k_centre = centre.curvature(centre.project(q_map).s);
      se_line += (kap - k_line) * (kap - k_line);
      se_centre += (kap - k_centre) * (kap - k_centre);
      max_kappa = std::max(max_kappa, std::abs(kap));
      ++n;
    }
    return c;
  });
  REQUIRE(run == sim::RunStatus::TimeLimit);
  REQUIRE(n > 1000);
  const double rms_line = std::sqrt(se_line / static_cast<double>(n));
  const double rms_centre = std::sqrt(se_centre / static_cast<double>(n));
  INFO("rms vs raceline " << rms_line << " 1/m, vs centreline " << rms_centre << " 1/m, max |kappa| " << max_kappa);
  CHECK(max_kappa > 2e-3);  // the run went through the turns
  // The central difference over 2 m is exact to kappa'' h^2 / 6 (~1e-7 1/m here); the raceline's
  // spline refit adds less than 1e-5. The centreline's turns are visibly different.
  CHECK(rms_line < 2e-5);
  CHECK(rms_centre > 20 * rms_line);
  CHECK(simulator.events().track_limit_violations == 0);
}

// The grip adaptation's plan choice against a brute-force reading of its rule: the highest plan
// whose scale does not exceed the estimate (1: the main profile), never one above it.
TEST_CASE("grip adaptation plans at the highest scale the estimate reaches, never above it", "[sim][driver][grip]") {
  const std::vector<double> scales{0.96, 0.92, 0.88, 0.84, 0.80, 0.76};
  std::vector<std::pair<double, int>> plans;
  for (const double k : scales) plans.emplace_back(k, 0);
  const auto scale_of = [&](double est) {
    const long i = sim::grip_plan_index(plans, est);
    return i < 0 ? 1.0 : plans[static_cast<std::size_t>(i)].first;
  };
  // Hand values at and around the breakpoints.
  CHECK(sim::grip_plan_index(plans, 1.0) == -1);
  CHECK(scale_of(0.999) == 0.96);  // the main plan needs the full estimate
  CHECK(scale_of(0.96) == 0.96);
  CHECK(scale_of(0.9599) == 0.92);
  CHECK(scale_of(0.90) == 0.88);
  CHECK(scale_of(0.5) == 0.76);  // below every plan: the most cautious one
  CHECK(sim::grip_plan_index(std::vector<std::pair<double, int>>{}, 0.7) == -1);
  // Every estimate on a 0.001 grid: the choice is a plan, at or below the estimate, and no plan
  // between it and the estimate is skipped.
  for (int i = 500; i <= 1000; ++i) {
    const double est = i / 1000.0;
    const double k = scale_of(est);
    double best = est >= 1.0 ? 1.0 : scales.back();
    for (const double s : scales)
      if (s <= est + 1e-9 && s > best && est < 1.0) best = s;
    INFO("estimate " << est);
    CHECK(k == best);
    if (est >= scales.back()) CHECK(k <= est + 1e-9);
  }
}
