// The kinematic MPPI tracker (ars/control/mppi_kinematic_tracker.hpp) against references it does
// not compute: on a circle, driving the kinematic model itself, its steady steering is the
// geometric atan(L / R); through the throttle/brake PID pair on the simulator's dynamic plant, a
// speed step reaches the profile's speed; the settings' range table, the shared window, and no
// allocation per step.
#include "optim/eigen_malloc_guard.hpp"  // first: the Eigen allocation hook (see that file)

#include <catch2/catch.hpp>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "alloc_counter.hpp"
#include "ars/control/longitudinal.hpp"
#include "ars/control/mppi_kinematic_tracker.hpp"
#include "ars/control/mppi_tracker.hpp"
#include "ars/core/scalar.hpp"
#include "ars/model/dynamic_single_track.hpp"
#include "ars/model/kinematic_single_track.hpp"
#include "ars/model/params.hpp"
#include "ars/sim/simulator.hpp"
#include "ars/track/embedded.hpp"
#include "ars/track/track.hpp"

using namespace ars;
using control::KinematicMppiTracker;
using control::KinematicMppiTrackerSettings;
using model::DynState;

namespace {

// A counter-clockwise oval, flat: s = 0 at the origin heading east, the first arc (centre
// (straight, radius)) from s = straight.
track::Track kmt_oval(double straight, double radius, double half_width = 8.0) {
  const track::RoadSection sec{half_width, 0.0};
  const std::vector<track::Piece> pieces{track::straight(straight, sec), track::arc(radius, kPi, sec),
                                         track::straight(straight, sec, true), track::arc(radius, kPi, sec)};
  return track::Track(track::build_loop(pieces), "oval");
}

// Small enough for the sanitizer build: 256 rollouts over 1 s (25 steps of 40 ms), at 50 Hz.
KinematicMppiTrackerSettings kmt_settings() {
  KinematicMppiTrackerSettings s;
  s.mppi.rollouts = 256;
  s.mppi.horizon = 25;
  s.mppi.dt = 0.04;
  s.mppi.control_dt = 0.02;
  s.mppi.seed = 3;
  return s;
}

Eigen::Matrix<double, DynState::size, 1> kmt_dyn_state(double X, double Y, double psi, double v) {
  Eigen::Matrix<double, DynState::size, 1> x = Eigen::Matrix<double, DynState::size, 1>::Zero();
  x[DynState::X] = X;
  x[DynState::Y] = Y;
  x[DynState::psi] = psi;
  x[DynState::vx] = v;
  return x;
}

}  // namespace

TEST_CASE("Kinematic MPPI tracker: steady steering on a circle is atan(L / R)", "[control][mppi]") {
  const model::VehicleParams p = model::av24();
  const double R = 200.0, straight = 500.0, v_ref = 20.0;
  const track::Track t = kmt_oval(straight, R);
  KinematicMppiTracker trk(p, kmt_settings());
  // The plant is the kinematic model itself (1 ms Euler substeps), so the only reference is the
  // geometry: a CoG circle of radius R needs tan(delta) = L / (R cos beta), beta = atan(lr tan
  // delta / L): 0.01486 rad here, within 2e-5 of atan(L / R).
  const model::KinematicSingleTrack kin(p.lf, p.lr);
  const double s0 = straight + 20.0;
  const Eigen::Vector2d q0 = t.position(s0);
  model::KinematicSingleTrack::State<double> xk(q0.x(), q0.y(), t.heading(s0), v_ref);
  const auto speed_at = [&](double) { return v_ref; };
  const double delta_ref = std::atan(p.wheelbase() / R);
  double sum_delta = 0.0, max_d = 0.0, max_dv = 0.0;
  int n = 0;
  std::optional<double> hint;
  for (int k = 0; k < 400; ++k) {  // 8 s at 50 Hz, all inside the arc (628 m long)
    const Eigen::Vector2d q(xk[0], xk[1]);
    const track::FrenetPose f = t.project(q, xk[2], hint);
    hint = f.s;
    control::KinematicMppiTrackerInput in;
    in.x = kmt_dyn_state(xk[0], xk[1], xk[2], xk[3]);
    in.s = f.s;
    const auto& r = trk.step(t, speed_at, in);
    REQUIRE(r.status == control::MppiStatus::Ok);
    const Eigen::Vector2d u = trk.command();
    for (int i = 0; i < 20; ++i) xk += 1e-3 * kin.derivative(xk, u);
    if (k >= 250) {  // the last 3 s
      sum_delta += u[0];
      ++n;
      max_d = std::max(max_d, std::abs(f.d));
      max_dv = std::max(max_dv, std::abs(xk[3] - v_ref));
    }
  }
  const double mean_delta = sum_delta / n;
  INFO("mean steering " << mean_delta << " rad, atan(L/R) = " << delta_ref << ", max |d| " << max_d << " m");
  CHECK(mean_delta == Approx(delta_ref).epsilon(0.10));  // within 10 %
  CHECK(max_d < 0.3);
  CHECK(max_dv < 0.5);
}

TEST_CASE("Kinematic MPPI tracker: a speed step through the PID pair on the dynamic plant", "[control][mppi]") {
  // The simulator's dynamic single-track plant on a 3 km straight, 15 m/s start against a
  // 20 m/s profile: the tracker plans the acceleration, the throttle/brake PID pair turns its
  // plan (the speed speed_preview ahead, the acceleration as feed-forward) into pedals.
  const model::VehicleParams p = model::av24();
  const track::Track t = kmt_oval(3000.0, 500.0);
  const model::DynamicSingleTrack dst(p);
  sim::SimSettings ss;
  ss.laps = 0;
  ss.t_max = 8.0;
  ss.control_rate_hz = 50.0;
  sim::Simulator sim(t, dst, ss);
  sim.set_ego(dst.rolling_state(100.0, 0.0, 0.0, 15.0), 1);
  KinematicMppiTracker trk(p, kmt_settings());
  control::LongitudinalController lon(p);
  const double v_ref = 20.0;
  const double ratio = p.powertrain.gear_ratios[0] * p.powertrain.final_drive;
  const auto speed_at = [&](double) { return v_ref; };
  double v_max = 0.0, t_reach = -1.0, d_max = 0.0, v_end = 0.0;
  const sim::RunStatus st = sim.run([&](const sim::EgoObservation& o) {
    control::KinematicMppiTrackerInput in;
    in.x = o.x;
    in.s = o.frenet.s;
    (void)trk.step(t, speed_at, in);
    const double v = o.x[DynState::vx];
    const control::LongitudinalCommand lc = lon.step(trk.speed_target(), trk.command()[1], v, o.out.engine_rpm, ratio, 0.02);
    v_max = std::max(v_max, v);
    if (t_reach < 0 && v >= v_ref - 0.5) t_reach = o.t;
    if (o.t > 6.0) d_max = std::max(d_max, std::abs(o.frenet.d));
    v_end = v;
    sim::Command c;
    c.delta = trk.command()[0];
    c.throttle = lc.throttle;
    c.brake = lc.brake;
    c.gear = 1;
    return c;
  });
  INFO("reached 19.5 m/s at " << t_reach << " s, peak " << v_max << " m/s, final " << v_end << " m/s");
  CHECK(st == sim::RunStatus::TimeLimit);
  // 5 m/s at the plan's 6 m/s^2 bound takes ~1 s; the PID's lag and the torque available in
  // first gear allow 4 s.
  CHECK(t_reach > 0.0);
  CHECK(t_reach < 4.0);
  CHECK(v_max < v_ref + 0.8);
  // The plan carries no integral action on the speed: measured 0.58 m/s below the profile at
  // the end (seed 3), where the speed cost's spread across rollouts is below lambda.
  CHECK(std::abs(v_end - v_ref) < 1.0);
  CHECK(d_max < 0.3);
}

TEST_CASE("Kinematic MPPI tracker settings: range table, window checks, allocation-free step", "[control][mppi]") {
  const model::VehicleParams p = model::av24();
  KinematicMppiTrackerSettings s;
  const auto table = range_table(s);
  CHECK(find_range(table, "accel_max").hi == 100.0);
  CHECK(find_range(table, "mppi.rollouts").lo == 1.0);
  CHECK(find_range(table, "window_length").unit == "m");
  s.window_length = 5.0;  // shorter than window_back + window_ds
  RangeCheck rc;
  s.check(rc);
  CHECK(rc.errors().find("window_length") != std::string::npos);
  KinematicMppiTrackerSettings big;
  big.window_ds = 0.1;  // 2001 stations > cost.max_points = 1024
  RangeCheck rc2;
  big.check(rc2);
  CHECK(rc2.errors().find("max_points") != std::string::npos);
  KinematicMppiTrackerSettings bad;
  bad.accel_min = 1.0;
  CHECK_THROWS_AS(KinematicMppiTracker(p, bad), std::invalid_argument);

  // The window is the dynamic tracker's: the same stations for the same path and settings.
  const track::Track t = kmt_oval(1000.0, 300.0);
  KinematicMppiTracker trk(p, kmt_settings());
  control::MppiTracker dyn(p);
  const auto speed_at = [](double) { return 20.0; };
  control::KinematicMppiTrackerInput in;
  in.x = kmt_dyn_state(200.0, 0.0, 0.0, 20.0);
  in.s = 200.0;
  (void)trk.step(t, speed_at, in);
  control::MppiTrackerInput din;
  din.x = model::DynamicSingleTrack(p).rolling_state(200.0, 0.0, 0.0, 20.0);
  din.s = 200.0;
  (void)dyn.step(t, speed_at, din);
  REQUIRE(trk.window_x().size() == dyn.window_x().size());
  CHECK(trk.window_x() == dyn.window_x());
  CHECK(trk.window_y() == dyn.window_y());
  CHECK(trk.window_x().front() == Approx(200.0 - s.window_back).margin(1e-6));

  // A non-finite station holds the last command.
  const Eigen::Vector2d last = trk.command();
  in.s = std::nan("");
  CHECK(trk.step(t, speed_at, in).status == control::MppiStatus::NonFiniteState);
  CHECK(trk.command() == last);

  // No allocation once built (the per-cycle window and path copy included).
  in.s = 200.0;
  const long long n0 = test::allocation_count();
  const int e0 = ars_test::eigen_forbidden_allocations();
  Eigen::internal::set_is_malloc_allowed(false);
  int ok = 0;
  for (int i = 0; i < 5; ++i) {
    in.x[DynState::X] += 0.4;
    in.s += 0.4;
    ok += trk.step(t, speed_at, in).status == control::MppiStatus::Ok;
    (void)trk.speed_target();
  }
  Eigen::internal::set_is_malloc_allowed(true);
  CHECK(test::allocation_count() == n0);
  CHECK(ars_test::eigen_forbidden_allocations() == e0);
  CHECK(ok == 5);
}

namespace {

// The simulator's dynamic model (RK4, 0.1 ms steps) from x over one control period per command
// [delta, throttle, brake]: the reference for the dynamic tracker's delay compensation.
Eigen::Matrix<double, DynState::size, 1> reference_delay(const model::VehicleParams& p,
                                                         Eigen::Matrix<double, DynState::size, 1> x,
                                                         const std::vector<Eigen::Vector3d>& commands, double period,
                                                         int gear, const model::Road& road) {
  const model::DynamicSingleTrack m(p);
  const int n = static_cast<int>(std::lround(period / 1e-4));
  for (const Eigen::Vector3d& u : commands)
    for (int k = 0; k < n; ++k)
      x = model::Rk4::step(m, x, model::DynamicSingleTrack::Input<double>(u[0], u[1], u[2]), period / n, gear, road);
  return x;
}

}  // namespace

TEST_CASE("Dynamic MPPI tracker: the delay compensation starts from the state the commands in flight reach",
          "[control][mppi]") {
  const model::VehicleParams p = model::av24();
  const track::Track t = kmt_oval(1000.0, 300.0);
  control::MppiTrackerSettings s;
  s.mppi.rollouts = 128;
  s.mppi.horizon = 10;
  s.mppi.control_dt = 0.01;
  s.mppi.seed = 5;
  s.delay = 0.04;  // four control periods in flight
  control::MppiTracker trk(p, s);
  const auto speed_at = [](double) { return 45.0; };
  control::MppiTrackerInput in;
  in.x = model::DynamicSingleTrack(p).rolling_state(200.0, 0.3, 0.0, 40.0);
  in.x[DynState::delta] = 0.01;  // the wheels turned a little: the primed commands hold it
  in.s = 200.0;
  in.gear = 5;
  in.road = model::Road{0.0, 0.0, 1.0, 0.0};
  const double tmax = s.model.throttle_max, bmax = s.model.brake_max;
  const auto three = [&](const Eigen::Vector2d& u) {  // the signed pedal as throttle and brake
    return Eigen::Vector3d(u[0], tmax * std::max(u[1], 0.0), bmax * std::max(-u[1], 0.0));
  };
  // Two references. (a) The rollouts' own model in double, stepped by hand at the tracker's
  // 5 ms under the same commands: the ring's order and the pedal mapping, to rounding (1e-9).
  // (b) The simulator's model, RK4 at 0.1 ms: the tracker's first-order linearly implicit Euler
  // is off by about h/2 |x''| t over t = 40 ms at h = 5 ms. |x''| is bounded by 15 m/s^2 of
  // deceleration on the position (1.5e-3 m); by the jerk of a 2 MPa brake step through the
  // brake's lag, ~1000 m/s^3 over the last 10 ms, on the speed (0.025 -> 0.03 m/s); by the yaw
  // rate's rise to v delta / L = 0.13 rad/s within ~0.05 s, |r'| <= 3 rad/s^2, on the yaw
  // (3e-4 rad); by the 0.6 rad/s rate limit over the 0.04 s lag, 15 rad/s^2, on the steering
  // (3e-4 rad).
  const control::DynamicPedalMppiModel own(p, s.model);
  const auto own_delay = [&](Eigen::Matrix<double, DynState::size, 1> x, const std::vector<Eigen::Vector2d>& cmds) {
    control::DynamicPedalMppiModel m = own;
    m.set_conditions(in.gear, in.road);
    control::DynamicPedalMppiModel::Outputs<double> out;
    for (const Eigen::Vector2d& u : cmds)
      for (int j = 0; j < 2; ++j) m.step(x.data(), u.data(), 0.005, out);
    return x;
  };
  const auto check_state = [&](const Eigen::Matrix<double, DynState::size, 1>& got,
                               const std::vector<Eigen::Vector2d>& cmds) {
    const Eigen::Matrix<double, DynState::size, 1> a = own_delay(in.x, cmds);
    for (int i = 0; i < DynState::size; ++i) CHECK(got[i] == Approx(a[i]).margin(1e-9));
    std::vector<Eigen::Vector3d> c3;
    for (const Eigen::Vector2d& u : cmds) c3.push_back(three(u));
    const Eigen::Matrix<double, DynState::size, 1> ref = reference_delay(p, in.x, c3, 0.01, in.gear, in.road);
    CHECK(got[DynState::X] == Approx(ref[DynState::X]).margin(1.5e-3));
    CHECK(got[DynState::Y] == Approx(ref[DynState::Y]).margin(1.5e-3));
    CHECK(got[DynState::vx] == Approx(ref[DynState::vx]).margin(0.03));
    CHECK(got[DynState::delta] == Approx(ref[DynState::delta]).margin(3e-4));
    CHECK(got[DynState::psi] == Approx(ref[DynState::psi]).margin(3e-4));
  };
  // Step 1: nothing sent yet, the ring holds the wheels' angle and no pedal.
  const auto& r1 = trk.step(t, speed_at, in);
  REQUIRE(r1.status == control::MppiStatus::Ok);
  const Eigen::Vector2d prime(0.01, 0.0);
  check_state(trk.start_state(), {prime, prime, prime, prime});
  CHECK(trk.start_state()[DynState::X] > in.x[DynState::X] + 0.04 * 39.0);  // it did move on
  const Eigen::Vector2d u1 = r1.command;
  // Step 2: the oldest primed command made way for step 1's; then the manager overrides it
  // (2 MPa of brake: the signed pedal -2e6 / brake_max).
  (void)trk.step(t, speed_at, in);
  check_state(trk.start_state(), {prime, prime, prime, u1});
  trk.set_applied(0.03, 0.0, 2.0e6);
  (void)trk.step(t, speed_at, in);
  check_state(trk.start_state(), {prime, prime, u1, Eigen::Vector2d(0.03, -2.0e6 / bmax)});
  // Without the setting the rollouts start from the measured state itself.
  control::MppiTracker plain(p, [&] {
    control::MppiTrackerSettings q = s;
    q.delay = 0.0;
    return q;
  }());
  (void)plain.step(t, speed_at, in);
  CHECK(plain.start_state() == in.x);
  // Out of range: named.
  control::MppiTrackerSettings bad = s;
  bad.delay = -0.1;
  CHECK_THROWS_WITH(control::MppiTracker(p, bad), Catch::Contains("delay"));
}
