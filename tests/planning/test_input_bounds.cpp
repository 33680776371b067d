// Every setting has a range and every derived size is checked before it is allocated (issue 18,
// rules 1, 2 and 4). Table-driven: each bad input must throw ars::InputError whose message names
// the setting, station or quantity, and must do so before the work starts. The cases that
// crashed, hung or ran out of memory before (a 1e12 m track, a 1e7 m radius circle, a 1e9 s
// latency, 1e300 km/h, dt 1e-9, t_max 1e12, raceline steps of 1e-4 m and 1e-6 m) are in the
// tables; without the checks each of them takes minutes or gigabytes, so finishing the test
// case at all is part of what it checks.
#include <catch2/catch.hpp>

#include <cmath>
#include <functional>
#include <string>
#include <vector>

#include "ars/core/error.hpp"
#include "ars/model/dynamic_single_track.hpp"
#include "ars/planning/min_curvature.hpp"
#include "ars/planning/speed_profile.hpp"
#include "ars/sim/simulator.hpp"
#include "ars/track/embedded.hpp"
#include "ars/track/track.hpp"

using namespace ars;
using Catch::Matchers::Contains;

namespace {

struct Case {
  const char* name;
  std::function<void()> run;
  const char* message;  // a part of the error the user must see
};

void check_all(const std::vector<Case>& cases) {
  for (const Case& c : cases) {
    INFO(c.name);
    CHECK_THROWS_AS(c.run(), InputError);
    CHECK_THROWS_WITH(c.run(), Contains(c.message));
  }
}

std::vector<track::Station> circle(double radius, int n, double width = 5.0, double bank = 0.0) {
  std::vector<track::Station> st;
  for (int i = 0; i < n; ++i) {
    const double a = 2.0 * kPi * i / n;
    st.push_back({radius * std::cos(a), radius * std::sin(a), width, width, bank});
  }
  return st;
}

}  // namespace

TEST_CASE("tracks: sizes and geometry out of range are refused by name before the spline is fitted",
          "[track][bounded][bad_input]") {
  check_all({
      {"4 points at 1e12 m", [] { (void)track::Track(circle(1e12, 4)); }, "m from station 1; the limit is 1000"},
      {"radius 1e7 m circle of 60 points", [] { (void)track::Track(circle(1e7, 60)); }, "station 0 ("},
      {"radius 1e7 m circle at 1 km spacing",
       [] { (void)track::Track(circle(1e7, 70000)); }, "the centreline is 62831"},
      {"150 m width", [] { (void)track::Track(circle(500.0, 400, 150.0)); }, "a width over 100"},
      {"bank 100 rad", [] { (void)track::Track(circle(500.0, 400, 5.0, 100.0)); }, "bank 100.000000 rad is outside"},
      {"bank -0.9 rad", [] { (void)track::Track(circle(500.0, 400, 5.0, -0.9)); }, "station 0 (500.000000, 0.000000): bank"},
      // Found by fuzz_track_csv: a station that doubles back made the arc-length fit throw a bare
      // std::invalid_argument ("knots not increasing").
      {"a centreline that doubles back",
       [] {
         (void)track::Track({{0, 0, 5, 5, 0}, {100, 0, 5, 5, 0}, {100, 100, 5, 5, 0}, {50, 100, 5, 5, 0},
                             {60, 100.5, 5, 5, 0}, {0, 100, 5, 5, 0}});
       },
       "station 3 (50.000000, 100.000000): the centreline turns back by 177."},
  });
  // The edges of the ranges are accepted: 46 degrees of bank, 100 m each side.
  CHECK_NOTHROW(track::Track(circle(500.0, 400, 100.0, 0.8)));
}

TEST_CASE("the simulator's settings have ranges, and t_max / dt is bounded", "[sim][bounded][bad_input]") {
  const track::Track tr = track::lvms();
  const model::DynamicSingleTrack model(model::av24());
  const auto with = [&](auto set) {
    return [&, set] {
      sim::SimSettings s;
      set(s);
      (void)sim::Simulator(tr, model, s);
    };
  };
  check_all({
      {"actuation_latency 1e9 s", with([](sim::SimSettings& s) { s.actuation_latency = 1e9; }), "actuation_latency = "},
      {"dt 1e-9 s", with([](sim::SimSettings& s) { s.dt = 1e-9; }), "dt = 1e-09 is outside [1e-05, 0.010000] s"},
      {"t_max 1e12 s", with([](sim::SimSettings& s) { s.t_max = 1e12; s.laps = 0; }), "t_max = "},
      {"t_max / dt over 1e8", with([](sim::SimSettings& s) { s.t_max = 86400.0; s.dt = 1e-4; }), "physics steps; the limit is 1e8"},
      {"control_rate_hz 1e-9", with([](sim::SimSettings& s) { s.control_rate_hz = 1e-9; }), "control_rate_hz = "},
      {"laps -1", with([](sim::SimSettings& s) { s.laps = -1; }), "laps = -1.000000 is outside"},
      {"NaN lost_margin", with([](sim::SimSettings& s) { s.lost_margin = std::nan(""); }), "lost_margin = nan"},
      {"every failure at once", with([](sim::SimSettings& s) { s.dt = 0; s.log_rate_hz = -1; }), "dt = 0.000000 is outside [1e-05, 0.010000] s; log_rate_hz = "},
  });
}

TEST_CASE("vehicle parameters: every field has a physical range, all failures reported at once",
          "[model][bounded][bad_input]") {
  const auto with = [](auto set) {
    return [set] {
      model::VehicleParams p = model::av24();
      set(p);
      p.validate();
    };
  };
  using P = model::VehicleParams;
  check_all({
      {"width -5", with([](P& p) { p.width = -5; }), "width = -5.000000 is outside [0.100000, 3.000000] m"},
      {"length 0", with([](P& p) { p.length = 0; }), "length = 0.000000 is outside"},
      {"track_width -1.6", with([](P& p) { p.track_width = -1.6; }), "track_width = -1.600000"},
      {"mass 1e300", with([](P& p) { p.mass = 1e300; }), "mass = 1e+300 is outside [1.000000, 5000.000000] kg"},
      {"h_cog 1e6", with([](P& p) { p.h_cog = 1e6; }), "h_cog = 1000000.000000 is outside [0.000000, 2.000000] m"},
      {"steering.ratio 0", with([](P& p) { p.steering.ratio = 0; }), "steering.ratio = 0.000000 is outside [1.000000, 50.000000]"},
      {"engine_inertia 0", with([](P& p) { p.powertrain.engine_inertia = 0; }), "powertrain.engine_inertia = 0.000000"},
      {"engine_inertia -1", with([](P& p) { p.powertrain.engine_inertia = -1; }), "powertrain.engine_inertia = -1.000000"},
      {"redline below idle", with([](P& p) { p.powertrain.rpm_idle = 8000; }), "rpm_redline must be above powertrain.rpm_idle"},
      {"tyre E 2", with([](P& p) { p.tyre_lat_rear.E = 2; }), "tyre_lat_rear.E = 2.000000 is outside [-10.000000, 1.000000]"},
      {"dead_time 10 s", with([](P& p) { p.steering.dead_time = 10; }), "steering.dead_time = 10.000000"},
      {"two at once", with([](P& p) { p.width = -5; p.length = 0; }), "length = 0.000000 is outside [0.200000, 10.000000] m; width = -5.000000 is outside"},
  });
  CHECK_NOTHROW(model::av24().validate());
}

TEST_CASE("speed caps and raceline steps are bounded before the tables and the QP are sized",
          "[planning][bounded][bad_input]") {
  const track::Track tr = track::ims();
  const model::VehicleParams p = model::av24();
  const auto raceline = [&](auto set) {
    return [&, set] {
      planning::MinCurvatureSettings st;
      set(st);
      planning::MinCurvatureWorkspace ws;
      (void)planning::optimise_min_curvature(tr, st, ws);
    };
  };
  using M = planning::MinCurvatureSettings;
  check_all({
      {"vmax 1e300 km/h", [&] { (void)planning::vehicle_settings(p, 0.6, 1e300 / 3.6); }, "vehicle_settings: v_max = "},
      {"tyre limit at v_max 1e9", [&] { (void)planning::tyre_limit_settings(p, 1.0, 1e9); }, "is outside (0, 250.000000] m/s"},
      {"to_ggv at v_max inf",
       [] {
         planning::SpeedProfileSettings s;
         s.v_max = INFINITY;
         (void)planning::to_ggv(s);
       },
       "SpeedProfileSettings: v_max = inf is outside"},
      {"--step 1e-4", raceline([](M& st) { st.step_opt = 1e-4; }), "min curvature (step_opt): 4.02e+03 m at 0.0001 m needs 4.02e+07 stations; the limit is 1e+05"},
      {"--step-out 1e-6", raceline([](M& st) { st.step_out = 1e-6; }), "4.02e+03 m at 1e-06 m needs 4.02e+09 output samples; the limit is 1e+06"},
      {"--smooth 10 --step-prep 1e-5",
       raceline([](M& st) {
         st.reference.smoothing_length = 10;
         st.reference.step_prep = 1e-5;
       }),
       "reference line (step_prep): 4.02e+03 m at 1e-05 m needs 4.02e+08 samples; the limit is 1e+06"},
      {"dense QP at 1 m", raceline([](M& st) { st.structure = M::Structure::Dense; st.step_opt = 0.5; }), "the limit is 5e+03"},
  });
}
