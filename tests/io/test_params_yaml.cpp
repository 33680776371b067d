// YAML vehicle parameter and scenario files (ars::io).
#include <catch2/catch.hpp>

#include <cstdio>
#include <filesystem>

#include "ars/io/params_yaml.hpp"

using namespace ars;

TEST_CASE("vehicle parameters round-trip through YAML exactly", "[io][yaml]") {
  model::VehicleParams p = model::av24();
  p.name = "test car";
  p.mass = 801.25;
  p.powertrain.gear_ratios[3] = 1.2345678901234567;
  p.tyre_lat_rear.E = -0.125;
  const auto file = std::filesystem::temp_directory_path() / "ars_test_vehicle.yaml";
  io::save_vehicle_params(p, file);
  const model::VehicleParams q = io::load_vehicle_params(file);
  std::filesystem::remove(file);
  CHECK(q.name == p.name);
  CHECK(q.mass == p.mass);  // %.17g round-trips doubles bit-exactly
  CHECK(q.powertrain.gear_ratios[3] == p.powertrain.gear_ratios[3]);
  CHECK(q.tyre_lat_rear.E == p.tyre_lat_rear.E);
  CHECK(q.tyre_lat_front.Fz0 == p.tyre_lat_front.Fz0);
  CHECK(q.powertrain.torque_map.y == p.powertrain.torque_map.y);
  // A second save is byte-identical: every field went through.
  CHECK(io::format_vehicle_params(q) == io::format_vehicle_params(p));
}

TEST_CASE("vehicle YAML errors name the key", "[io][yaml][bad_input]") {
  const std::string good = io::format_vehicle_params(model::av24());
  SECTION("unknown key") {
    CHECK_THROWS_WITH(io::parse_vehicle_params(good + "masss: 3\n", "car.yaml"),
                      Catch::Contains("car.yaml") && Catch::Contains("unknown key 'masss'"));
  }
  SECTION("missing key") {
    std::string s = good;
    const auto pos = s.find("\nIz:");
    REQUIRE(pos != std::string::npos);
    s.erase(pos + 1, s.find('\n', pos + 1) - pos);
    CHECK_THROWS_WITH(io::parse_vehicle_params(s), Catch::Contains("missing key 'Iz'"));
  }
  SECTION("not a number") {
    std::string s = good;
    const auto pos = s.find("\nmass:");
    s.replace(pos + 1, s.find('\n', pos + 1) - pos - 1, "mass: heavy");
    CHECK_THROWS_WITH(io::parse_vehicle_params(s), Catch::Contains("'mass' is not a number"));
  }
  SECTION("physically invalid") {
    std::string s = good;
    const auto pos = s.find("\nmass:");
    s.replace(pos + 1, s.find('\n', pos + 1) - pos - 1, "mass: -5");
    CHECK_THROWS_WITH(io::parse_vehicle_params(s), Catch::Contains("mass = -5.000000 is outside [1.000000, 5000.000000] kg"));
  }
  SECTION("syntax") {
    CHECK_THROWS_WITH(io::parse_vehicle_params("mass: [1, 2\n"), Catch::Contains("YAML syntax error"));
  }
}

TEST_CASE("scenario YAML: defaults, opponents and errors naming the key", "[io][yaml][scenario]") {
  const sim::Scenario s = io::parse_scenario(R"(
name: my_test
track: ims
laps: 3
vmax_kph: 180
seed: 17
opponents:
  - {s0: 120, lateral_offset: 3.5, speed_scale: 0.8}
)");
  CHECK(s.name == "my_test");
  CHECK(s.track == "ims");
  CHECK(s.laps == 3);
  CHECK(s.vmax_kph == 180.0);
  CHECK(s.seed == 17u);
  CHECK(s.dt == sim::Scenario{}.dt);  // an absent key keeps its default
  REQUIRE(s.opponents.size() == 1);
  CHECK(s.opponents[0].lateral_offset == 3.5);
  CHECK_THROWS_WITH(io::parse_scenario("name: a\nlapz: 2\n", "sc.yaml"), Catch::Contains("sc.yaml") && Catch::Contains("unknown key 'lapz'") && Catch::Contains("line 2"));
  CHECK_THROWS_WITH(io::parse_scenario("track: ims\n"), Catch::Contains("missing key 'name'"));
  CHECK_THROWS_WITH(io::parse_scenario("name: a\nlaps: 2.5\n"), Catch::Contains("'laps' must be an integer"));
  CHECK_THROWS_WITH(io::parse_scenario("name: a\nopponents:\n  - {s0: 1, speedscale: 2}\n"), Catch::Contains("unknown key 'opponents.0.speedscale'"));
  CHECK_THROWS_WITH(io::parse_scenario("name: a\ndt: -1\n"), Catch::Contains("dt = -1.000000 is outside [1e-05, 0.010000] s"));
}

TEST_CASE("scenario YAML: the line, the grip margin and the plant overrides, each range checked", "[io][yaml][scenario]") {
  const sim::Scenario s = io::parse_scenario(R"(
name: mismatch
kind: time_trial
line: inside
grip_margin: 0.95
plant: {tyre_peak_scale: 0.9, mass_scale: 1.05, cornering_stiffness_scale: 0.85, extra_latency: 0.02, steering_offset: -0.003}
)");
  CHECK(s.line == "inside");
  CHECK(s.grip_margin == 0.95);
  CHECK(s.plant.tyre_peak_scale == 0.9);
  CHECK(s.plant.mass_scale == 1.05);
  CHECK(s.plant.cornering_stiffness_scale == 0.85);
  CHECK(s.plant.extra_latency == 0.02);
  CHECK(s.plant.steering_offset == -0.003);
  CHECK_FALSE(s.plant.nominal());
  CHECK(io::parse_scenario("name: a\n").plant.nominal());  // absent: no mismatch
  CHECK_THROWS_WITH(io::parse_scenario("name: a\ngrip_margin: 0.3\n"), Catch::Contains("grip_margin = 0.300000 is outside [0.500000, 1.000000]"));
  CHECK_THROWS_WITH(io::parse_scenario("name: a\nplant: {tyre_peak_scale: 2}\n"),
                    Catch::Contains("plant.tyre_peak_scale = 2.000000 is outside [0.500000, 1.500000]"));
  CHECK_THROWS_WITH(io::parse_scenario("name: a\nplant: {grip: 1}\n"), Catch::Contains("unknown key 'plant.grip'"));
  CHECK_THROWS_WITH(io::parse_scenario("name: a\nplant: 3\n"), Catch::Contains("'plant' must be a map"));
}

TEST_CASE("the shipped example scenario file parses", "[io][yaml][scenario]") {
  const sim::Scenario s = io::load_scenario(std::filesystem::path(ARS_SOURCE_DIR) / "examples/scenarios/ims_follow.yaml");
  CHECK(s.name == "ims_follow");
  CHECK(s.track == "ims");
  CHECK(s.opponents.size() == 1);
}

TEST_CASE("vehicle YAML: nested aliases and deep nesting are refused within a fixed budget", "[io][yaml][bad_input][bounded]") {
  // The "billion laughs": 9 levels of 10 aliases each would expand to 10^9 leaves. yaml-cpp
  // loads it small (aliases share their node); the key walk stops at its node budget.
  std::string laughs = "a0: &a0 [x, x, x, x, x, x, x, x, x, x]\n";
  for (int i = 1; i <= 9; ++i) {
    laughs += "a" + std::to_string(i) + ": &a" + std::to_string(i) + " [";
    for (int j = 0; j < 10; ++j) laughs += (j ? ", *a" : "*a") + std::to_string(i - 1);
    laughs += "]\n";
  }
  CHECK_THROWS_AS(io::parse_vehicle_params(laughs, "laughs.yaml"), InputError);
  CHECK_THROWS_WITH(io::parse_vehicle_params(laughs, "laughs.yaml"),
                    Catch::Contains("laughs.yaml: the document expands to more than 100000 nodes"));
  // 40 levels of maps: the deepest real key is 3 levels down.
  std::string deep, indent;
  for (int i = 0; i < 40; ++i) {
    deep += indent + "k" + std::to_string(i) + ":\n";
    indent += "  ";
  }
  deep += indent + "v: 1\n";
  CHECK_THROWS_WITH(io::parse_vehicle_params(deep, "deep.yaml"),
                    Catch::Contains("deep.yaml: key 'k0.k1.k2.k3.k4.k5.k6.k7.k8.k9.k10.k11.k12.k13.k14.k15.k16' is nested deeper than 16 levels"));
  // A map as a key names the file and the line.
  CHECK_THROWS_WITH(io::parse_vehicle_params("mass: 700\n? {a: 1}\n: 2\n", "key.yaml"),
                    Catch::Contains("key.yaml: a key at the top level is not a plain name (line 2)"));
  // The file readers: a device is refused by name.
  CHECK_THROWS_WITH(io::load_vehicle_params("/dev/zero"), Catch::Contains("'/dev/zero' is not a regular file"));
  CHECK_THROWS_WITH(io::load_scenario("/dev/zero"), Catch::Contains("'/dev/zero' is not a regular file"));
}

TEST_CASE("scenario YAML: every numeric key has a range, the file and the key are named", "[io][yaml][scenario][bad_input][bounded]") {
  struct Case {
    const char* yaml;
    const char* message;
  };
  std::string many = "name: a\nopponents:\n";
  for (int i = 0; i < 20000; ++i) many += "  - {s0: 1}\n";
  const Case cases[] = {
      {"name: a\nmu: 100\n", "sc.yaml: mu = 100.000000 is outside [0.050000, 3.000000]"},
      {"name: a\ncontrol_rate_hz: 1e-9\n", "sc.yaml: control_rate_hz = 1e-09 is outside [1.000000, 1000.000000] Hz"},
      {"name: a\nactuation_latency: 1e9\n", "sc.yaml: actuation_latency = 1e+09 is outside [0.000000, 1.000000] s"},
      {"name: a\nvmax_kph: 1e300\n", "sc.yaml: vmax_kph = 1e+300 is outside [1.000000, 900.000000] km/h"},
      {"name: a\ndt: 1e-9\n", "sc.yaml: dt = 1e-09 is outside"},
      {"name: a\nt_max: 1e12\nlaps: 0\n", "sc.yaml: t_max = 1e+12 is outside"},
      {"name: a\nt_max: 86400\ndt: 1e-4\n", "sc.yaml: t_max / dt = 8.64e+08 physics steps; the limit is 1e8"},
      {"name: a\nopponents:\n  - {s0: 1, length: -4}\n", "sc.yaml: opponents.0.length = -4.000000 is outside [0.200000, 10.000000] m (line 3)"},
      {"name: a\nopponents:\n  - {s0: 1e300}\n", "sc.yaml: opponents.0.s0 = 1e+300 is outside"},
      {"name: a\nopponents:\n  - {s0: 1, speed_scale: -1}\n", "sc.yaml: opponents.0.speed_scale = -1.000000 is outside [0.000000, 2.000000]"},
      {many.c_str(), "sc.yaml: key 'opponents' lists 20000 opponents; the limit is 64 (line 3)"},
      {"name: a\nmu: 100\ndt: 0\n", "mu = 100.000000 is outside [0.050000, 3.000000]; dt = 0.000000 is outside"},
      // A sequence as a key: yaml-cpp's own conversion error, turned into an InputError.
      {"name: a\nparams:\n  ? [1, 2]\n  : 3\n", "sc.yaml: line 3: bad conversion"},
  };
  for (const Case& c : cases) {
    INFO(c.yaml);
    CHECK_THROWS_AS(io::parse_scenario(c.yaml, "sc.yaml"), InputError);
    CHECK_THROWS_WITH(io::parse_scenario(c.yaml, "sc.yaml"), Catch::Contains(c.message));
  }
}
