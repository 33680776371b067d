// The behavioural planner against a scripted table of situations and the transitions the rules
// give, by hand; plus hysteresis (no chattering on a gap that hovers at a threshold).
#include <catch2/catch.hpp>

#include <limits>
#include <string>
#include <vector>

#include "ars/planning/behaviour.hpp"

using namespace ars::planning;

namespace {

struct Row {
  double t;
  std::vector<OpponentFrenet> cars;
  RaceControl rc;
  BehaviourMode mode;
  bool passing;
  const char* why;  // what the row checks
};

RaceControl green(bool attack = false) { return {TrackFlag::Green, attack, 1e9}; }

}  // namespace

TEST_CASE("behaviour: scripted race against the transition table", "[behaviour]") {
  BehaviourSettings s;  // attack within 80 m, exit 110 m, dwell 1 s; lines at d = 0 and d = 4
  BehaviourPlanner bp(s);
  const double d_line = 0.0, d_pass = 4.0, v_line = 60.0;
  const OpponentFrenet slow_ahead_100{7, 100.0, 0.0, 50.0}, slow_ahead_70{7, 70.0, 0.0, 50.0};
  const std::vector<Row> rows = {
      {0.0, {}, green(), BehaviourMode::Follow, false, "empty track: follow (free running)"},
      {1.0, {slow_ahead_100}, green(true), BehaviourMode::Follow, false, "leader beyond the attack gap"},
      {2.0, {slow_ahead_70}, green(false), BehaviourMode::Follow, false, "within the gap but no permission"},
      {3.0, {slow_ahead_70, {9, 10.0, 4.0, 55.0}}, green(true), BehaviourMode::Follow, false, "passing line blocked"},
      {4.0, {slow_ahead_70}, green(true), BehaviourMode::Attack, true, "permission, gap, faster line, clear: attack"},
      {4.5, {{7, -20.0, 0.0, 50.0}}, green(true), BehaviourMode::Attack, true, "passed, but inside the 1 s dwell"},
      {5.2, {{7, -20.0, 0.0, 50.0}}, green(true), BehaviourMode::Follow, false, "passed and racing line clear: back"},
      {6.5, {{7, -30.0, 0.0, 58.0}}, green(), BehaviourMode::Defend, false, "car 30 m behind on our line: defend"},
      {7.6, {{7, -30.0, 0.0, 58.0}, {3, 120.0, 0.0, 55.0}}, green(), BehaviourMode::Follow, false, "a leader ahead: follow"},
      {7.7, {}, {TrackFlag::Red, false, 1e9}, BehaviourMode::Stop, false, "red flag: stop at once, inside the dwell"},
      {8.0, {}, green(), BehaviourMode::Stop, false, "green inside the dwell: still stopped"},
      {8.8, {}, green(), BehaviourMode::Follow, false, "green after the dwell: go"},
      {10.0, {slow_ahead_70}, {TrackFlag::Yellow, true, 20.0}, BehaviourMode::Follow, false, "yellow: no attack"},
      {11.0, {slow_ahead_70}, green(true), BehaviourMode::Attack, true, "green again: attack"},
      {12.5, {slow_ahead_70}, green(false), BehaviourMode::Follow, true, "permission withdrawn: follow, still on the passing line"},
      {14.0, {{7, 30.0, 0.0, 50.0}}, green(false), BehaviourMode::Follow, true, "racing line occupied 30 m ahead: stay out"},
      {15.0, {}, green(false), BehaviourMode::Follow, false, "racing line free: back on it"},
  };
  for (const Row& r : rows) {
    INFO("t = " << r.t << ": " << r.why);
    const BehaviourDecision d = bp.step(r.t, d_line, d_pass, v_line, r.cars, r.rc);
    CHECK(d.mode == r.mode);
    CHECK(d.passing_line == r.passing);
    if (r.rc.flag == TrackFlag::Yellow) CHECK(d.speed_cap == 20.0);
    if (r.mode == BehaviourMode::Stop) CHECK(d.speed_cap == 0.0);
  }
  // Every change was logged with its reason, in order.
  REQUIRE(bp.logged() == 8);
  CHECK(bp.transition(0).to == BehaviourMode::Attack);
  CHECK(std::string(bp.transition(0).reason).find("attack allowed") != std::string::npos);
  CHECK(bp.transition(3).to == BehaviourMode::Follow);  // defend -> follow, "leader ahead"
  CHECK(std::string(bp.transition(3).reason) == "leader ahead");
  CHECK(bp.transition(4).to == BehaviourMode::Stop);
  CHECK(bp.transition(4).t == 7.7);
}

TEST_CASE("behaviour: a pass must end before the next car on the passing line", "[behaviour]") {
  BehaviourPlanner bp;  // pass_done_gap 15 m, pass_clear_ahead 40 m, dwell 1 s
  const double v_line = 60.0;
  // The leader 60 m ahead at 50 m/s: the pass takes (60 + 15) / (60 - 50) = 7.5 s. A car on the
  // passing line 100 m ahead at 50 m/s is caught by 10 m/s * 7.5 s = 75 m, 25 m left >= 15 m:
  // the pass is on. At 52 m/s it would be 100 - 8 * 7.5 = 40 m: also on. 90 m ahead at 47 m/s:
  // 90 - 13 * 7.5 = -7.5 m, caught before the pass ends: refused.
  const OpponentFrenet leader{1, 60.0, 0.0, 50.0};
  const std::vector<OpponentFrenet> far_ok{leader, {2, 100.0, 4.0, 50.0}};
  const std::vector<OpponentFrenet> caught{leader, {2, 90.0, 4.0, 47.0}};
  CHECK(bp.step(0.0, 0.0, 4.0, v_line, caught, green(true)).mode == BehaviourMode::Follow);
  CHECK(bp.step(0.1, 0.0, 4.0, v_line, far_ok, green(true)).mode == BehaviourMode::Attack);
  // In the attack a slower car appears 30 m ahead on the passing line: after the dwell it is
  // aborted (the pass would run into it), and the car stays the leader on the passing line.
  const std::vector<OpponentFrenet> blocked{{1, 10.0, 0.0, 50.0}, {3, 30.0, 4.0, 45.0}};
  CHECK(bp.step(0.5, 0.0, 4.0, v_line, blocked, green(true)).mode == BehaviourMode::Attack);  // dwell
  const BehaviourDecision d = bp.step(1.2, 0.0, 4.0, v_line, blocked, green(true));
  CHECK(d.mode == BehaviourMode::Follow);
  CHECK(d.passing_line);
  CHECK(d.leader_id == 3);
  CHECK(std::string(bp.transition(bp.logged() - 1).reason).find("blocked") != std::string::npos);
}

TEST_CASE("behaviour: no merge back between a faster car behind and a slower one ahead", "[behaviour]") {
  BehaviourPlanner bp;
  const double v_line = 60.0;
  const std::vector<OpponentFrenet> start{{1, 60.0, 0.0, 50.0}};
  REQUIRE(bp.step(0.0, 0.0, 4.0, v_line, start, green(true)).mode == BehaviourMode::Attack);
  // Passed (20 m behind at 50 m/s), but a car 60 m ahead on the line at 45 m/s: merging would
  // put us in front of a faster car while we slow for the slower one. Stay on the passing line.
  const std::vector<OpponentFrenet> sandwich{{1, -20.0, 0.0, 50.0}, {2, 60.0, 0.0, 45.0}};
  const BehaviourDecision d = bp.step(2.0, 0.0, 4.0, v_line, sandwich, green(true));
  CHECK(d.mode == BehaviourMode::Attack);
  CHECK(d.passing_line);
  // The car ahead at 55 m/s, faster than the one behind: merging is safe.
  const std::vector<OpponentFrenet> safe{{1, -20.0, 0.0, 50.0}, {2, 60.0, 0.0, 55.0}};
  const BehaviourDecision e = bp.step(2.1, 0.0, 4.0, v_line, safe, green(true));
  CHECK(e.mode == BehaviourMode::Follow);
  CHECK_FALSE(e.passing_line);
}

TEST_CASE("behaviour: without permission a car on any lane ahead is the leader", "[behaviour]") {
  BehaviourPlanner bp;
  const std::vector<OpponentFrenet> beside{{4, 50.0, -4.0, 45.0}};  // on the other lane
  const BehaviourDecision no = bp.step(0.0, 0.0, 4.0, 60.0, beside, green(false));
  CHECK(no.has_leader);
  CHECK(no.leader_id == 4);
  CHECK(no.gap == 50.0);
  // With permission it is not on our line: no leader (the Frenet planner keeps the clearance).
  BehaviourPlanner bp2;
  CHECK_FALSE(bp2.step(0.0, 0.0, 4.0, 60.0, beside, green(true)).has_leader);
  BehaviourSettings lanes;
  lanes.no_pass_without_permission = false;
  BehaviourPlanner bp3(lanes);
  CHECK_FALSE(bp3.step(0.0, 0.0, 4.0, 60.0, beside, green(false)).has_leader);
}

TEST_CASE("behaviour: no chattering on a gap hovering at the attack threshold", "[behaviour]") {
  BehaviourSettings s;
  BehaviourPlanner bp(s);
  // The leader's gap wobbles +-3 m around 80 m every cycle for 20 s; attack is allowed.
  for (int k = 0; k < 2000; ++k) {
    const double gap = 80.0 + ((k % 2) ? 3.0 : -3.0);
    const OpponentFrenet car{1, gap, 0.0, 50.0};
    (void)bp.step(0.01 * k, 0.0, 4.0, 60.0, std::span<const OpponentFrenet>(&car, 1), green(true));
  }
  // One entry into Attack; leaving needs 110 m (hysteresis), so it stays.
  CHECK(bp.transitions() == 1);
  CHECK(bp.mode() == BehaviourMode::Attack);
  // And a car that crosses the defend range (40 m behind) every cycle changes the mode at most
  // once a dwell (1 s): 20 s allow at most 20 changes, where the raw condition flips 2000 times.
  BehaviourPlanner bp2(s);
  for (int k = 0; k < 2000; ++k) {
    const OpponentFrenet car{2, (k % 2) ? -39.0 : -41.0, 0.0, 58.0};
    (void)bp2.step(0.01 * k, 0.0, 4.0, 60.0, std::span<const OpponentFrenet>(&car, 1), green());
  }
  CHECK(bp2.transitions() <= 20);
  CHECK(bp2.transitions() >= 2);
  BehaviourSettings bad;
  bad.attack_exit_gap = 10.0;  // below attack_gap: no hysteresis
  CHECK_THROWS_WITH(BehaviourPlanner(bad), Catch::Contains("attack_exit_gap"));
}

TEST_CASE("behaviour: a busy stretch stops an attack's move out, and the move back only with pass zones", "[behaviour]") {
  const double v_line = 60.0;
  const std::vector<OpponentFrenet> slow_ahead{{1, 60.0, 0.0, 50.0}};
  const std::vector<OpponentFrenet> passed{{1, -20.0, 0.0, 50.0}};
  // The lane-change rule alone: no lane change may begin here, a move back may.
  const PassRoom busy{std::numeric_limits<double>::infinity(), false, true};  // move_back_anywhere
  // With pass zones the move back waits for the stretch to end too.
  const PassRoom busy_zones{std::numeric_limits<double>::infinity(), false, false};
  const PassRoom free_road{};
  {
    BehaviourPlanner bp;
    CHECK(bp.step(0.0, 0.0, 4.0, v_line, slow_ahead, green(true), busy).mode == BehaviourMode::Follow);
    CHECK(bp.step(0.1, 0.0, 4.0, v_line, slow_ahead, green(true), free_road).mode == BehaviourMode::Attack);
    // Passed after the 1 s dwell, in a busy stretch: back on the racing line.
    const BehaviourDecision d = bp.step(1.5, 0.0, 4.0, v_line, passed, green(true), busy);
    CHECK(d.mode == BehaviourMode::Follow);
    CHECK_FALSE(d.passing_line);
  }
  {
    BehaviourPlanner bp;
    REQUIRE(bp.step(0.0, 0.0, 4.0, v_line, slow_ahead, green(true), free_road).mode == BehaviourMode::Attack);
    const BehaviourDecision d = bp.step(1.5, 0.0, 4.0, v_line, passed, green(true), busy_zones);
    CHECK(d.mode == BehaviourMode::Attack);
    CHECK(d.passing_line);
    const BehaviourDecision e = bp.step(1.6, 0.0, 4.0, v_line, passed, green(true), free_road);
    CHECK(e.mode == BehaviourMode::Follow);
    CHECK_FALSE(e.passing_line);
  }
}
