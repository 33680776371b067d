// The closed-loop simulator: determinism, latency, lap timing, contacts and bad commands.
#include <catch2/catch.hpp>

#include <cmath>

#include "ars/core/rng.hpp"
#include "ars/sim/race_driver.hpp"
#include "ars/track/csv.hpp"
#include "ars/track/embedded.hpp"
#include "test_support.hpp"

using namespace ars;
using S = model::DynState;

namespace {

struct Setup {
  track::Track track = track::embedded("lvms");
  model::DynamicSingleTrack model{model::av24()};
  planning::SpeedProfile profile;
  explicit Setup(double vmax = 60.0) {
    planning::SpeedProfileSettings ps;
    ps.v_max = vmax;
    profile = sim::centreline_speed_profile(track, model.params(), ps);
  }
  sim::Simulator make(sim::SimSettings ss, double v0 = 40.0) const {
    sim::Simulator s(track, model, ss);
    const double s0 = track.length() - 1.0;
    const Eigen::Vector2d p = track.position(s0);
    s.set_ego(model.rolling_state(p.x(), p.y(), track.heading(s0), v0), 3);
    return s;
  }
};

}  // namespace

TEST_CASE("rng streams are reproducible and standard normal", "[sim][rng]") {
  Rng a(42), b(42), c(43);
  bool differs = false;
  for (int i = 0; i < 100; ++i) {
    const auto x = a.next_u64();
    CHECK(x == b.next_u64());
    differs |= x != c.next_u64();
  }
  CHECK(differs);
  // Moments of 2e5 normals: the standard errors are 1/sqrt(n) = 2.2e-3 (mean) and
  // sqrt(2/n) = 3.2e-3 (variance); 5 sigma bounds.
  Rng r(7);
  const int n = 200000;
  double sum = 0, sum2 = 0;
  for (int i = 0; i < n; ++i) {
    const double z = r.normal();
    sum += z;
    sum2 += z * z;
  }
  CHECK(std::abs(sum / n) < 5 * 2.2e-3);
  CHECK(std::abs(sum2 / n - 1.0) < 5 * 3.2e-3);
}

TEST_CASE("a scenario replays bit-identically from its seed", "[sim][determinism]") {
  const Setup setup;
  auto run = [&](std::uint64_t seed) {
    sim::SimSettings ss;
    ss.laps = 0;
    ss.t_max = 8.0;
    ss.seed = seed;
    sim::Simulator s = setup.make(ss);
    // A task that draws from the simulator's RNG, as a sensor model would, and feeds the driver.
    double noise = 0.0;
    s.add_task(20.0, [&](const sim::Simulator& sm) { noise = 0.01 * sm.rng().normal(); });
    sim::RaceDriver<track::Track> driver(setup.track, setup.profile, setup.model.params());
    (void)s.run([&](const sim::EgoObservation& o) {
      sim::Command c = driver(o);
      c.delta += noise;
      return c;
    });
    return s.log();
  };
  const sim::RunLog a = run(1), b = run(1), c = run(2);
  REQUIRE(a.rows() == b.rows());
  REQUIRE(a.rows() > 700);  // 8 s at 100 Hz
  bool same = true, differs = false;
  for (std::size_t r = 0; r < a.rows(); ++r)
    for (std::size_t k = 0; k < a.columns().size(); ++k) {
      same &= a.at(r, k) == b.at(r, k);  // bit-identical, not approximately equal
      if (r < c.rows()) differs |= a.at(r, k) != c.at(r, k);
    }
  CHECK(same);
  CHECK(differs);  // and the seed matters
}

TEST_CASE("steering reaches the car after latency plus dead time", "[sim][latency]") {
  const Setup setup;
  sim::SimSettings ss;
  ss.laps = 0;
  ss.t_max = 1.0;
  ss.actuation_latency = 0.02;
  ss.log_rate_hz = 1000.0;
  sim::Simulator s = setup.make(ss);
  const double t_step = 0.5;
  (void)s.run([&](const sim::EgoObservation& o) {
    sim::Command c;
    c.gear = 3;
    c.delta = o.t >= t_step - 1e-9 ? 0.05 : 0.0;
    return c;
  });
  const auto t = s.log().column("t"), delta = s.log().column("delta");
  double t_move = -1;
  for (std::size_t i = 0; i < t.size(); ++i)
    if (delta[i] > 1e-9) { t_move = t[i]; break; }
  const double expected = t_step + ss.actuation_latency + setup.model.params().steering.dead_time;
  // The wheel moves in the first physics step after the delay: within one step (1 ms) + one log row.
  CHECK(t_move == Approx(expected).margin(2.1e-3));
}

TEST_CASE("closed loop on LVMS: laps complete, timed like the log says, inside the track", "[sim][closed_loop]") {
  const Setup setup(70.0);
  sim::SimSettings ss;
  ss.laps = 2;
  sim::Simulator s = setup.make(ss, 60.0);
  sim::RaceDriver<track::Track> driver(setup.track, setup.profile, setup.model.params());
  const sim::RunStatus st = s.run(driver);
  REQUIRE(st == sim::RunStatus::Completed);
  const auto& laps = s.events().lap_times;
  REQUIRE(laps.size() == 2);
  // A physical bound: no lap faster than the length at the speed cap.
  CHECK(laps[1] > setup.track.length() / 70.0);
  CHECK(s.events().track_limit_violations == 0);
  // The second lap agrees with the line crossings found independently in the 100 Hz log.
  const auto t = s.log().column("t"), sv = s.log().column("s");
  std::vector<double> crossings;
  for (std::size_t i = 1; i < t.size(); ++i)
    if (sv[i - 1] > 0.75 * setup.track.length() && sv[i] < 0.25 * setup.track.length()) {
      const double L = setup.track.length();
      const double f = (L - sv[i - 1]) / (L - sv[i - 1] + sv[i]);
      crossings.push_back(t[i - 1] + f * (t[i] - t[i - 1]));
    }
  // The car starts 1 m behind the line: the first crossing starts the clock.
  REQUIRE(crossings.size() == 3);
  // Interpolating across 10 ms rows of a 60 m/s car leaves ~1 ms of error.
  CHECK(crossings[1] - crossings[0] == Approx(laps[0]).margin(3e-3));
  CHECK(crossings[2] - crossings[1] == Approx(laps[1]).margin(3e-3));
  // The driven distance over the lap time is a speed the car could hold.
  CHECK(setup.track.length() / laps[1] < 70.0);
}

TEST_CASE("contacts with an opponent and track-limit exits are counted", "[sim][events]") {
  const Setup setup;
  sim::SimSettings ss;
  ss.laps = 0;
  ss.t_max = 12.0;
  sim::Simulator s = setup.make(ss, 50.0);
  sim::OpponentSpec slow;
  slow.s0 = 60.0;
  slow.lateral_offset = 0.0;
  slow.speed_scale = 0.3;  // far slower, on the ego's line: the blind driver will hit it
  s.add_opponent(slow, setup.profile);
  sim::OpponentSpec beside = slow;
  beside.lateral_offset = 7.0;  // a parallel line, never touched
  beside.s0 = 200.0;
  s.add_opponent(beside, setup.profile);
  sim::RaceDriver<track::Track> driver(setup.track, setup.profile, setup.model.params());
  (void)s.run(driver);
  CHECK(s.events().collisions >= 1);

  // A car that steers hard left leaves the track: counted once per exit, then the run stops.
  sim::Simulator s2 = setup.make(ss, 40.0);
  const sim::RunStatus st = s2.run([](const sim::EgoObservation&) {
    sim::Command c;
    c.delta = 0.1;
    c.gear = 3;
    c.throttle = 0.3;
    return c;
  });
  CHECK(st == sim::RunStatus::LeftTrack);
  CHECK(s2.events().track_limit_violations == 1);
}

TEST_CASE("non-finite commands are rejected and counted, never applied", "[sim][bad_input]") {
  const Setup setup;
  sim::SimSettings ss;
  ss.laps = 0;
  ss.t_max = 2.0;
  sim::Simulator s = setup.make(ss);
  sim::RaceDriver<track::Track> driver(setup.track, setup.profile, setup.model.params());
  int calls = 0;
  (void)s.run([&](const sim::EgoObservation& o) {
    sim::Command c = driver(o);
    if (++calls % 10 == 0) c.delta = std::nan("");
    if (calls % 25 == 0) c.gear = 9;
    return c;
  });
  CHECK(s.events().rejected_commands == 20 + 8 - 4);  // 200 calls: every 10th NaN, every 25th bad gear, 4 both
  CHECK(s.ego().allFinite());
  const auto d = s.log().column("delta");
  for (double v : d) REQUIRE(std::isfinite(v));
}

TEST_CASE("simulator settings are validated", "[sim][bad_input]") {
  const Setup setup;
  sim::SimSettings bad;
  bad.dt = 0.0;
  CHECK_THROWS_AS(sim::Simulator(setup.track, setup.model, bad), InputError);
  sim::SimSettings fast;
  fast.dt = 0.01;
  fast.control_rate_hz = 500.0;  // in its range, but faster than the 100 Hz physics
  CHECK_THROWS_WITH(sim::Simulator(setup.track, setup.model, fast), Catch::Contains("control period"));
  sim::SimSettings faster;
  faster.control_rate_hz = 5000.0;  // outside its range
  CHECK_THROWS_WITH(sim::Simulator(setup.track, setup.model, faster),
                    Catch::Contains("control_rate_hz = 5000.000000 is outside [1.000000, 1000.000000] Hz"));
}

TEST_CASE("closed loop on real circuits from the racetrack database completes a clean lap", "[sim][closed_loop][data]") {
  ARS_REQUIRE_DATA("tracks/Monza.csv");
  for (const char* name : {"IMS.csv", "Monza.csv"}) {
    const track::Track t = track::load_track_csv(ars::test::shared_data_dir() / "tracks" / name);
    const model::DynamicSingleTrack m(model::av24());
    planning::SpeedProfileSettings ps;
    ps.mu = 0.6;
    ps.v_max = 250.0 / 3.6;
    const planning::SpeedProfile prof = sim::centreline_speed_profile(t, m.params(), ps);
    sim::SimSettings ss;
    ss.laps = 1;
    ss.t_max = 400.0;
    sim::Simulator s(t, m, ss);
    const double s0 = t.length() - 1.0;
    const Eigen::Vector2d p = t.position(s0);
    s.set_ego(m.rolling_state(p.x(), p.y(), t.heading(s0), 30.0), 2);
    sim::RaceDriver<track::Track> driver(t, prof, m.params());
    INFO(name);
    CHECK(s.run(driver) == sim::RunStatus::Completed);
    CHECK(s.events().track_limit_violations == 0);
    // The lap cannot beat the planned profile's lap time by more than the profile's own slack.
    REQUIRE(s.events().lap_times.size() == 1);
    CHECK(s.events().lap_times[0] > 0.97 * prof.lap_time);
  }
}
