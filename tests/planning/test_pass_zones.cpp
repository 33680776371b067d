// Where passes and lane changes fit (planning/pass_zones.hpp) and the behaviour planner's use of
// it: the zones against a brute-force search of hand-made profiles, the lane-change limit
// against v^2 kappa on a flat and a banked loop, and the attack rules against the pass time
// worked out by hand.
#include <catch2/catch.hpp>

#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "ars/core/rng.hpp"
#include "ars/planning/behaviour.hpp"
#include "ars/planning/pass_zones.hpp"

using namespace ars::planning;

// A namespace of its own: the unity build puts this file beside test_behaviour.cpp.
namespace pass_zones_test {

/// A loop with a constant bank, for PassZones' Line.
struct Loop {
  double L = 1000.0;
  double bank_rad = 0.0;
  [[nodiscard]] double length() const { return L; }
  [[nodiscard]] double bank(double) const { return bank_rad; }
};

SpeedProfile flat_profile(std::size_t n, double length, double v, double kappa) {
  SpeedProfile p;
  const double ds = length / static_cast<double>(n);
  for (std::size_t i = 0; i < n; ++i) p.s.push_back(ds * static_cast<double>(i));
  p.v.assign(n, v);
  p.kappa.assign(n, kappa);
  p.ax.assign(n, 0.0);
  return p;
}

/// The next zone station at or after s, by walking every station: the reference for room_ahead.
double brute_room(const std::vector<bool>& zone, double ds, double s) {
  const std::size_t n = zone.size();
  const auto i0 = static_cast<std::size_t>(s / ds);
  if (zone[i0 % n]) return 0.0;
  for (std::size_t k = 1; k <= n; ++k)
    if (zone[(i0 + k) % n]) return ds * static_cast<double>(i0 + k) - s;
  return std::numeric_limits<double>::infinity();
}

RaceControl green_flag(bool attack) { return {TrackFlag::Green, attack, 1e9}; }

}  // namespace pass_zones_test

using namespace pass_zones_test;

TEST_CASE("pass zones: room ahead equals a brute-force search, across the start line", "[behaviour][pass_zones]") {
  const Loop loop;
  const std::size_t n = 500;  // 2 m stations
  const double ds = loop.L / static_cast<double>(n);
  const SpeedProfile racing = flat_profile(n, loop.L, 50.0, 0.0);
  SpeedProfile passing = racing;
  std::vector<bool> zone(n, false);
  // Two zones: 3 % slower at stations 100-119 (below the 0.97 share by a hair) and one that
  // wraps the start line, 470-9, where the passing line turns tighter than kappa_max.
  for (std::size_t i = 100; i < 120; ++i) {
    passing.v[i] = 0.965 * 50.0;
    zone[i] = true;
  }
  for (std::size_t k = 470; k < 510; ++k) {
    passing.kappa[k % n] = 0.2;
    zone[k % n] = true;
  }
  passing.v[300] = 0.975 * 50.0;  // slower, but above the share: no zone
  PassZoneSettings zs;
  zs.kappa_max = 0.1;
  const PassZones z(loop, racing, passing, tum_default_settings(), zs);
  CHECK(z.zones() == 2);
  CHECK(z.zone_length() == Approx(60.0 * ds));
  ars::Rng rng(5);
  for (int k = 0; k < 2000; ++k) {
    const double s = rng.uniform(0.0, loop.L - 1e-9);
    INFO("s = " << s);
    // 1e-9 m: the two sum the same station lengths in a different order.
    CHECK(z.room_ahead(s) == Approx(brute_room(zone, ds, s)).margin(1e-9));
    CHECK(z.in_zone(s) == zone[static_cast<std::size_t>(s / ds)]);
    // Any lap, and negative s, are the same place.
    CHECK(z.room_ahead(s + 3.0 * loop.L) == Approx(z.room_ahead(s)).margin(1e-6));
    CHECK(z.room_ahead(s - loop.L) == Approx(z.room_ahead(s)).margin(1e-6));
  }
  // No zone at all: unlimited room.
  const PassZones none(loop, racing, racing, tum_default_settings());
  CHECK(none.zones() == 0);
  CHECK(none.room_ahead(123.0) == std::numeric_limits<double>::infinity());
  // A default-constructed one (no zones computed) allows everything.
  const PassZones empty;
  CHECK(empty.room_ahead(0.0) == std::numeric_limits<double>::infinity());
  CHECK(empty.lane_change_ok(0.0));
}

TEST_CASE("pass zones: lane changes wait where the racing line uses the side grip", "[behaviour][pass_zones]") {
  // TUM's default diagram: a_y 12 m/s^2 at every speed. At 30 m/s, kappa 0.012 asks 10.8 m/s^2
  // (0.9 of it) and kappa 0.005 asks 4.5 (0.375): the first is beyond the 0.8 default.
  const VelocityProfileSettings limits = tum_default_settings();
  const Loop flat;
  const std::size_t n = 100;
  SpeedProfile racing = flat_profile(n, flat.L, 30.0, 0.005);
  for (std::size_t i = 40; i < 60; ++i) racing.kappa[i] = 0.012;
  const PassZones z(flat, racing, racing, limits);
  const double ds = flat.L / static_cast<double>(n);
  CHECK(z.lane_change_ok(10.0 * ds + 1.0));
  CHECK_FALSE(z.lane_change_ok(45.0 * ds + 1.0));
  CHECK(z.busy_length() == Approx(20.0 * ds));
  CHECK(z.zones() == 0);  // the passing line is the racing line here: no pass zone
  // Banked toward the inside, gravity carries g sin(bank) of it: at 10 deg (1.70 m/s^2) the
  // tight part asks 9.10 of the 12 m/s^2 times cos(bank) = 11.82 (0.77): lane changes allowed.
  const Loop banked{1000.0, -10.0 * ars::kPi / 180.0};  // kappa > 0 turns left: bank < 0 is toward it
  const RoadPoint q(0.012, banked.bank_rad);
  REQUIRE(q.ay_tyre(30.0) == Approx(10.8 - ars::kGravity * std::sin(10.0 * ars::kPi / 180.0)));
  const PassZones zb(banked, racing, racing, limits);
  CHECK(q.ay_tyre(30.0) < 0.8 * q.ay_lim(limits, 30.0));
  CHECK(zb.lane_change_ok(45.0 * ds + 1.0));
  // Bad input is named.
  SpeedProfile short_one = flat_profile(50, flat.L, 30.0, 0.0);
  CHECK_THROWS_WITH(PassZones(flat, racing, short_one, limits), Catch::Contains("same >= 3 stations"));
  SpeedProfile nan_one = racing;
  nan_one.v[7] = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_WITH(PassZones(flat, racing, nan_one, limits), Catch::Contains("station 7"));
  PassZoneSettings bad;
  bad.slow_share = 1.2;
  CHECK_THROWS_WITH(PassZones(flat, racing, racing, limits, bad), Catch::Contains("slow_share"));
}

TEST_CASE("behaviour: an attack starts only if the pass and the merge end before the next zone", "[behaviour][pass_zones]") {
  // Leader 50 m ahead at 40 m/s, the line at 50 m/s: the pass takes (50 + 15) / 10 = 6.5 s and
  // the merge back 1.5 s, 8 s at 50 m/s = 400 m of road.
  const double v_line = 50.0, d_pass = 4.0;
  const std::vector<OpponentFrenet> lead{{1, 50.0, 0.0, 40.0}};
  {
    BehaviourPlanner bp;
    CHECK(bp.step(0.0, 0.0, d_pass, v_line, lead, green_flag(true), {399.0, true}).mode == BehaviourMode::Follow);
    CHECK(bp.step(0.1, 0.0, d_pass, v_line, lead, green_flag(true), {401.0, true}).mode == BehaviourMode::Attack);
  }
  {
    // Room enough, but a lane change may not begin here: follow.
    BehaviourPlanner bp;
    CHECK(bp.step(0.0, 0.0, d_pass, v_line, lead, green_flag(true), {1e4, false}).mode == BehaviourMode::Follow);
    CHECK(bp.step(0.1, 0.0, d_pass, v_line, lead, green_flag(true), {1e4, true}).mode == BehaviourMode::Attack);
  }
  {
    // In the attack the leader is 20 m ahead at 45 m/s: (20 + 15) / 5 + 1.5 = 8.5 s, 425 m.
    // With 300 m left to the zone, after the dwell, the attack is given up; the leader, on the
    // racing line, becomes the one to follow, and the ego stays out until that slot is free.
    BehaviourPlanner bp;
    REQUIRE(bp.step(0.0, 0.0, d_pass, v_line, lead, green_flag(true), {1e4, true}).mode == BehaviourMode::Attack);
    const std::vector<OpponentFrenet> closer{{1, 20.0, 0.0, 45.0}};
    CHECK(bp.step(0.5, 0.0, d_pass, v_line, closer, green_flag(true), {300.0, true}).mode == BehaviourMode::Attack);  // dwell
    CHECK(bp.step(1.05, 0.0, d_pass, v_line, closer, green_flag(true), {430.0, true}).mode == BehaviourMode::Attack);  // fits
    const BehaviourDecision d = bp.step(1.2, 0.0, d_pass, v_line, closer, green_flag(true), {300.0, true});
    CHECK(d.mode == BehaviourMode::Follow);
    CHECK(std::string(bp.transition(bp.logged() - 1).reason).find("would not end before the next corner") != std::string::npos);
    CHECK(d.passing_line);  // the move back waits for the next cycle's rules
    CHECK(d.has_leader);
    CHECK(d.leader_id == 1);  // followed from the passing line
    CHECK(d.gap == 20.0);
    // The next cycles after the dwell: the slot behind it is free (it is 20 m ahead, beyond
    // pass_done_gap) and the ego returns to the racing line, though not in a busy corner.
    CHECK(bp.step(2.3, 0.0, d_pass, v_line, closer, green_flag(true), {300.0, false}).passing_line);
    CHECK_FALSE(bp.step(2.4, 0.0, d_pass, v_line, closer, green_flag(true), {300.0, true}).passing_line);
    // No new attack while the pass does not fit.
    CHECK(bp.step(3.5, 0.0, d_pass, v_line, closer, green_flag(true), {300.0, true}).mode == BehaviourMode::Follow);
  }
  {
    // The pass is complete (target 20 m behind) inside a busy corner: stay out until it ends.
    BehaviourPlanner bp;
    REQUIRE(bp.step(0.0, 0.0, d_pass, v_line, lead, green_flag(true), {1e4, true}).mode == BehaviourMode::Attack);
    const std::vector<OpponentFrenet> passed{{1, -20.0, 0.0, 40.0}};
    CHECK(bp.step(1.5, 0.0, d_pass, v_line, passed, green_flag(true), {1e4, false}).mode == BehaviourMode::Attack);
    const BehaviourDecision d = bp.step(1.6, 0.0, d_pass, v_line, passed, green_flag(true), {1e4, true});
    CHECK(d.mode == BehaviourMode::Follow);
    CHECK_FALSE(d.passing_line);
  }
}
