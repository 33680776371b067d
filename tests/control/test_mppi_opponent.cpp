// The MPPI race cost's opponent term (ars/control/mppi.hpp, RaceCost::set_opponents): its value
// against the formula of RaceCostSettings, w (1 - d^2 / r_safe^2) inside the safety radius plus
// the hard penalty inside the collision radius, and in closed loop: the kinematic MPPI on a
// straight road, with a slower car predicted at constant velocity ahead on its line, keeps
// clear of it, while the same run without the prediction drives into it (so the term is what
// keeps it clear).
#include <catch2/catch.hpp>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "ars/control/mppi.hpp"
#include "ars/model/kinematic_single_track.hpp"

using namespace ars;

namespace {

// A straight line along +x from x = -20 m, sampled every 2 m, with a constant speed profile.
struct Straight {
  static constexpr int kN = 400;
  static constexpr double ds = 2.0, x0 = -20.0;
  std::vector<double> x, y, h, v, wl, wr;
  Straight(double speed, double half_width) {
    for (int i = 0; i < kN; ++i) {
      x.push_back(x0 + ds * i);
      y.push_back(0.0);
      h.push_back(0.0);
      v.push_back(speed);
      wl.push_back(half_width);
      wr.push_back(half_width);
    }
  }
  void apply(control::RaceCost& c) const {
    c.set_path(kN, ds, x.data(), y.data(), h.data(), v.data(), wl.data(), wr.data());
  }
};

using P = simd::Pack<double, simd::kLanes<double>>;

// One stage cost on lanes at the given positions (on the line's tangent, at the profile speed),
// and the lanes' hard flags.
struct StageEval {
  std::vector<double> cost, hard;
};
StageEval stage_at(const control::RaceCost& cost, const std::vector<double>& X, const std::vector<double>& Y, double v,
                   int t) {
  StageEval e;
  for (std::size_t k0 = 0; k0 < X.size(); k0 += P::size) {
    control::VehicleLanes<P> o;
    for (int l = 0; l < P::size; ++l) {
      const std::size_t k = std::min(k0 + static_cast<std::size_t>(l), X.size() - 1);
      o.X.set(l, X[k]);
      o.Y.set(l, Y[k]);
    }
    o.psi = P(0.0);
    o.v = P(v);
    o.alpha_f = o.alpha_r = o.kappa_f = o.kappa_r = P(0.0);
    control::RaceCost::Lanes<P> ls;
    cost.init(ls);
    const P u[2] = {P(0.0), P(0.0)};
    P hard(0.0);
    const P* no_state = nullptr;  // the race cost reads the outputs, not the state
    const P c = cost.stage(t, no_state, u, u, o, ls, hard);
    for (int l = 0; l < P::size && k0 + static_cast<std::size_t>(l) < X.size(); ++l) {
      e.cost.push_back(c[l]);
      e.hard.push_back(hard[l]);
    }
  }
  return e;
}

}  // namespace

TEST_CASE("MPPI race cost: the opponent term equals w (1 - d^2/r_safe^2) plus the contact penalty", "[control][mppi]") {
  control::RaceCostSettings s;  // w_opponent 200, r_safe 10 m, r_collision 5 m, hard penalty 1e4
  const Straight line(30.0, 20.0);
  control::RaceCost with(s), without(s);
  line.apply(with);
  line.apply(without);
  // Two opponents over a 3-step horizon; step t = 1 is evaluated, opponent 0 at (50, 0) and
  // opponent 1 at (50, 30) then: the lanes see only opponent 0 within 10 m.
  const int T = 3;
  const std::vector<double> xy{40.0, 0.0, 50.0, 0.0, 60.0, 0.0,  // opponent 0, t = 0..2
                               40.0, 30.0, 50.0, 30.0, 60.0, 30.0};
  with.set_opponents(2, T, xy.data());
  const double x0[4] = {0.0, 0.0, 0.0, 30.0};
  with.begin(x0, 0.02, T);
  without.begin(x0, 0.02, T);
  // Centre distances to opponent 0 of 0, 3, 4.99, 5.01, 7, 9.99, 10, 15 m (along and across).
  const std::vector<double> d{0.0, 3.0, 4.99, 5.01, 7.0, 9.99, 10.0, 15.0};
  std::vector<double> X, Y;
  for (std::size_t i = 0; i < d.size(); ++i) {
    const double a = 0.3 * static_cast<double>(i);  // a different bearing per lane
    X.push_back(50.0 + d[i] * std::cos(a));
    Y.push_back(d[i] * std::sin(a));
  }
  const StageEval a = stage_at(with, X, Y, 30.0, 1), b = stage_at(without, X, Y, 30.0, 1);
  for (std::size_t i = 0; i < d.size(); ++i) {
    const double expected =
        s.w_opponent * std::max(0.0, 1.0 - d[i] * d[i] / (s.opponent_safe_radius * s.opponent_safe_radius)) +
        (d[i] < s.opponent_collision_radius ? s.hard_penalty : 0.0);
    INFO("d = " << d[i] << " m");
    // Double lanes: the two costs differ only by the opponent term; 1e-9 of the 1e4 penalty
    // covers the rounding of the positions' trigonometry.
    CHECK(a.cost[i] - b.cost[i] == Approx(expected).margin(1e-9 * s.hard_penalty));
    CHECK(a.hard[i] == (d[i] < s.opponent_collision_radius ? 1.0 : 0.0));
    CHECK(b.hard[i] == 0.0);
  }
  // Past the predictions' horizon the last predicted position holds (t = 7 reads t = 2: (60, 0)).
  const StageEval late = stage_at(with, {60.0}, {0.0}, 30.0, 7);
  const StageEval late_ref = stage_at(without, {60.0}, {0.0}, 30.0, 7);
  CHECK(late.cost[0] - late_ref.cost[0] == Approx(s.w_opponent + s.hard_penalty));
  // Bad input is refused by name, not read out of bounds.
  CHECK_THROWS_WITH(with.set_opponents(5, T, xy.data()), Catch::Contains("n must be in 0..4"));
  CHECK_THROWS_WITH(with.set_opponents(1, s.max_horizon + 1, xy.data()), Catch::Contains("horizon in 1..max_horizon"));
}

namespace {

struct OvertakeRun {
  double min_distance = std::numeric_limits<double>::infinity();  ///< centre to centre [m]
  double max_abs_y = 0.0;                                         ///< ego's lateral offset [m]
  double ego_x_end = 0.0, opp_x_end = 0.0;                        ///< [m]
  bool all_ok = true;
};

// The kinematic MPPI at 30 m/s behind a car at 20 m/s, 25 m ahead on its line, for 4 s; the
// plant is the MPPI's own kinematic model (the test is about the cost, not model mismatch), run
// with 5 ms Euler sub-steps under each 25 ms command.
OvertakeRun overtake(bool predict) {
  const double v_ego = 30.0, v_opp = 20.0, half_width = 8.0, dt = 0.025;
  const Straight line(v_ego, half_width);
  control::MppiSettings s;
  s.rollouts = 128;
  s.horizon = 40;  // 1 s
  s.dt = dt;
  s.control_dt = dt;
  s.lambda = 5.0;
  s.sigma = {0.02, 1.0, 0.0, 0.0};
  s.seed = 3;
  control::KinematicMppi m(control::KinematicMppiModel(), control::RaceCost(), s);
  line.apply(m.cost());
  const model::KinematicSingleTrack plant(control::KinematicMppiModelSettings{}.lf, control::KinematicMppiModelSettings{}.lr);
  Eigen::Vector4d x(0.0, 0.0, 0.0, v_ego);
  double opp_x = 25.0;
  std::vector<double> xy(static_cast<std::size_t>(2 * s.horizon));
  OvertakeRun run;
  for (int k = 0; k < 160; ++k) {  // 4 s: the 25 m gap closes at 10 m/s in 2.5 s
    if (predict) {
      for (int t = 0; t < s.horizon; ++t) {  // positions at the end of each prediction step
        xy[static_cast<std::size_t>(2 * t)] = opp_x + v_opp * dt * (t + 1);
        xy[static_cast<std::size_t>(2 * t + 1)] = 0.0;
      }
      m.cost().set_opponents(1, s.horizon, xy.data());
    }
    const auto& r = m.step(x);
    run.all_ok = run.all_ok && r.status == control::MppiStatus::Ok;
    const Eigen::Vector2d u = r.command;
    for (int j = 0; j < 5; ++j) x += 0.005 * plant.derivative(x, u);
    opp_x += v_opp * dt;
    run.min_distance = std::min(run.min_distance, std::hypot(x[0] - opp_x, x[1]));
    run.max_abs_y = std::max(run.max_abs_y, std::abs(x[1]));
  }
  run.ego_x_end = x[0];
  run.opp_x_end = opp_x;
  return run;
}

}  // namespace

TEST_CASE("Kinematic MPPI keeps clear of a predicted slower car on its line", "[control][mppi]") {
  const OvertakeRun with = overtake(true);
  const OvertakeRun blind = overtake(false);
  INFO("with the prediction: min distance " << with.min_distance << " m, max |y| " << with.max_abs_y << " m, ego ends at "
       << with.ego_x_end << " m, the car at " << with.opp_x_end << " m");
  INFO("without: min distance " << blind.min_distance << " m");
  CHECK(with.all_ok);
  // No contact: the centres never closer than the cost's collision radius (5 m; the plant is the
  // plan's own model, so the plan's clearance is the car's).
  CHECK(with.min_distance >= control::RaceCostSettings{}.opponent_collision_radius);
  // On the road: inside the hard limit, the 8 m edge less the car's half width.
  CHECK(with.max_abs_y <= 8.0 - control::RaceCostSettings{}.car_half_width);
  // And past it: 10 m/s faster on a 16 m wide road, the speed term repays the swerve.
  CHECK(with.ego_x_end > with.opp_x_end);
  // Blind, the same controller closes 10 m/s on a car on its line: it runs through it.
  CHECK(blind.min_distance < 1.0);
}
