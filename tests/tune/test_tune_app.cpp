// ars-tune's job file reader (src/tune/tune_app.hpp): a good file, and each bad key, box and knob
// named in the error; and one short closed-loop tuning through tune() whose result file loads
// back as the params overlay of `ars-sim run NAME --params FILE`.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "ars/core/error.hpp"
#include "ars/io/params_yaml.hpp"
#include "scenario_runner.hpp"
#include "tool_args.hpp"
#include "tune_app.hpp"

namespace {

using ars::tune_app::parse_tune_job;
using ars::tune_app::TuneJob;

/// The message parse_tune_job throws for `yaml` (empty when it parses).
std::string job_error(const std::string& yaml) {
  try {
    (void)parse_tune_job(yaml, "job.yaml");
  } catch (const ars::InputError& e) {
    return e.what();
  }
  return "";
}

/// A scratch folder of this process, removed at the end of the test case.
struct ScratchDir {
  std::filesystem::path path =
      std::filesystem::temp_directory_path() / ("ars_test_tune_" + std::to_string(::getpid()));
  ScratchDir() { std::filesystem::create_directories(path); }
  ~ScratchDir() {
    std::error_code ec;
    std::filesystem::remove_all(path, ec);
  }
  ScratchDir(const ScratchDir&) = delete;
  ScratchDir& operator=(const ScratchDir&) = delete;
  [[nodiscard]] std::string write(const std::string& name, const std::string& text) const {
    const std::filesystem::path f = path / name;
    std::ofstream(f) << text;
    return f.string();
  }
};

}  // namespace

TEST_CASE("tune job: a good file parses, every key read", "[tune][tune_app]") {
  const TuneJob job = parse_tune_job(R"(
scenario: pp_ims_205
seeds: [1, 2]
algorithm: sbplx
max_evaluations: 30
xtol_rel: 1e-4
ftol_abs: 0.01
initial_step_share: 0.2
lap: mean
objective: {lap_time: 1.0, track_limit_violation: 30.0, collision: 100.0, cte_rms: 2.0, cte_max: 5.0,
            steer_rate_rms: 0.5, no_finish: 1000.0}
parameters:
  pp_lookahead_gain: {min: 0.05, max: 1.0, initial: 0.9}
  pp_lookahead_min: {min: 2, max: 20}
)", "job.yaml");
  CHECK(job.scenario == "pp_ims_205");
  CHECK(job.source == "job.yaml");
  CHECK(job.seeds == std::vector<std::uint64_t>{1, 2});
  CHECK(job.settings.algorithm == ars::optim::TuneSettings::Algorithm::Sbplx);
  CHECK(job.settings.max_evaluations == 30);
  CHECK(job.settings.xtol_rel == 1e-4);
  CHECK(job.settings.ftol_abs == 0.01);
  CHECK(job.settings.initial_step_share == 0.2);
  CHECK(job.lap == ars::tune_app::LapFigure::Mean);
  CHECK(job.objective.cte_rms == 2.0);
  CHECK(job.objective.steer_rate_rms == 0.5);
  REQUIRE(job.parameters.size() == 2);
  CHECK(job.parameters[0].name == "pp_lookahead_gain");
  CHECK(job.parameters[0].lower == 0.05);
  CHECK(job.parameters[0].upper == 1.0);
  CHECK(job.parameters[0].initial == 0.9);
  // No initial: the scenario's own value (pp_ims_205 sets a look-ahead of 8 m).
  CHECK(job.parameters[1].name == "pp_lookahead_min");
  CHECK(job.parameters[1].initial == 8.0);
  // A seed range as ars-sim sweep writes it; the defaults of everything else.
  const TuneJob minimal = parse_tune_job("scenario: time_trial_road\nseeds: 1-3,7\n"
                                         "parameters: {lmpc_q_ey: {min: 1, max: 100, initial: 10}}\n");
  CHECK(minimal.seeds == std::vector<std::uint64_t>{1, 2, 3, 7});
  CHECK(minimal.settings.algorithm == ars::optim::TuneSettings::Algorithm::Bobyqa);
  CHECK(minimal.settings.max_evaluations == 40);
  CHECK(minimal.lap == ars::tune_app::LapFigure::Best);
  CHECK(minimal.objective.no_finish == 1000.0);
}

TEST_CASE("tune job: bad keys, boxes and knobs are named in the error", "[tune][tune_app]") {
  const std::string head = "scenario: pp_ims_205\n";
  const std::string knob = "parameters: {pp_lookahead_gain: {min: 0.1, max: 1.0, initial: 0.5}}\n";
  const struct {
    std::string yaml;
    const char* message;
  } cases[] = {
      {head + "algoritm: bobyqa\n" + knob, "job.yaml: unknown key 'algoritm' (line 2)"},
      {head + "objective: {lap_tme: 1}\n" + knob, "unknown key 'objective.lap_tme' (line 2)"},
      {head + "parameters: {pp_lookahead_gain: {min: 0.1, max: 1.0, inital: 0.5}}\n",
       "unknown key 'parameters.pp_lookahead_gain.inital'"},
      {head + "parameters: {pp_lookahead_gain: {min: 1.0, max: 0.5, initial: 0.7}}\n",
       "'parameters.pp_lookahead_gain': min = 1 is not below max = 0.5"},
      {head + "parameters: {pp_lookahead_gain: {min: 0.1, max: 5, initial: 0.5}}\n",
       "'parameters.pp_lookahead_gain': [0.1, 5] leaves the knob's range [0, 3] s"},
      {head + "parameters: {pp_lookahead_gain: {min: 0.1, max: 1, initial: 2}}\n",
       "'parameters.pp_lookahead_gain': initial = 2 is outside [min, max] = [0.1, 1]"},
      {head + "parameters: {pp_lookahead_gain: {max: 1, initial: 0.5}}\n", "missing key 'parameters.pp_lookahead_gain.min'"},
      {head + "parameters: {pp_gain: {min: 0.1, max: 1, initial: 0.5}}\n",
       "unknown knob 'parameters.pp_gain' for scenario 'pp_ims_205' of kind 'race'"},
      {head + "parameters: {abs: {min: 0, max: 1, initial: 1}}\n", "knob 'parameters.abs' is a flag, not a real number"},
      {head + "parameters: {grip_min_samples: {min: 1, max: 9, initial: 2}}\n", "knob 'parameters.grip_min_samples' is a count"},
      {head + "parameters: {lmpc_q_ey: {min: 1, max: 100}}\n",
       "missing key 'parameters.lmpc_q_ey.initial' (scenario 'pp_ims_205' does not set lmpc_q_ey)"},
      {head + "parameters: {}\n", "key 'parameters' is empty"},
      {head, "missing key 'parameters'"},
      {knob, "missing key 'scenario'"},
      {"scenario: no_such_scenario\n" + knob, "job.yaml: scenario: unknown scenario 'no_such_scenario'"},
      {head + "algorithm: newuoa\n" + knob, "key 'algorithm' = 'newuoa' is not bobyqa or sbplx"},
      {head + "lap: fastest\n" + knob, "key 'lap' = 'fastest' is not best, mean or last"},
      {head + "max_evaluations: 0\n" + knob, "key 'max_evaluations' = 0 must be an integer in [1, 100000]"},
      {head + "max_evaluations: 2.5\n" + knob, "key 'max_evaluations' = 2.5 must be an integer"},
      {head + "initial_step_share: 0.9\n" + knob, "job.yaml: initial_step_share = 0.900000 is outside [0.000100, 0.500000]"},
      {head + "objective: {collision: -1}\n" + knob, "objective.collision = -1.000000 is outside [0.000000, 1000000.000000]"},
      {head + "xtol_rel: .nan\n" + knob, "key 'xtol_rel' is not finite"},
      {head + "xtol_rel: fast\n" + knob, "key 'xtol_rel' is not a number"},
      {head + "seeds: 9-1\n" + knob, "key 'seeds': range '9-1' runs backwards"},
      {head + "seeds: []\n" + knob, "key 'seeds' lists 0 seeds"},
      {head + "seeds: [1, -2]\n" + knob, "key 'seeds.1' = -2 must be an integer"},
      {head + "objective: [1, 2]\n" + knob, "key 'objective' must be a map"},
      {"[1, 2]\n", "job.yaml: a tune file must be a YAML map"},
      {head + "parameters: {pp_lookahead_gain: {min: 0.1, max: 1.0, initial: 0.5}\n", "YAML syntax error at line"},
  };
  for (const auto& c : cases) {
    INFO(c.yaml);
    CHECK_THAT(job_error(c.yaml), Catch::Contains(c.message));
  }
}

TEST_CASE("tune job: a short closed-loop tuning, whose result loads back as a params overlay", "[tune][tune_app]") {
  // The cheapest closed loop: 6 s of LVMS's front straight and turn 1 on the centreline with pure
  // pursuit from 150 km/h (about 0.1 s a run under the sanitizers), scored on the cross-track
  // error; three evaluations of BOBYQA (the initial point and two of its 2n + 1 = 3 model points).
  const ScratchDir dir;
  const std::string scenario = dir.write("smoke.yaml", R"(name: tune_smoke
track: lvms
line: centre
controller: pp
laps: 0
t_max: 6
vmax_kph: 200
start_speed_kph: 150
params: {pp_lookahead_min: 8}
)");
  const TuneJob job = parse_tune_job("scenario: " + scenario + R"(
seeds: [3]
max_evaluations: 3
objective: {lap_time: 1, cte_rms: 10, cte_max: 5}
parameters:
  pp_lookahead_gain: {min: 0.1, max: 1.2, initial: 1.0}
)",
                                     "smoke_job.yaml");
  std::vector<std::string> lines;
  const ars::tune_app::TuneReport rep = ars::tune_app::run_tune_job(
      job, 1, [&](std::size_t i, const std::vector<double>& x, const ars::tune_app::Figures& f) {
        lines.push_back(ars::tune_app::format_evaluation(job, i, x, f));
      });
  const ars::optim::TuneResult& r = rep.result;
  REQUIRE(r.ok());
  CHECK(r.evaluations == 3);
  CHECK(r.status == ars::optim::TuneStatus::MaxEvaluations);
  REQUIRE(rep.figures.size() == 3);
  REQUIRE(lines.size() == 3);
  CHECK_THAT(lines[0], Catch::StartsWith("eval 1  pp_lookahead_gain=1  cost "));
  for (const auto& f : rep.figures) {
    CHECK(f.runs == 1);
    CHECK(f.not_finished == 0.0);  // a time-limited run (laps: 0) finishes at t_max
    CHECK(f.lap_time_s == 0.0);    // and has no lap to time
    CHECK(f.cte_max_m > 0.0);
    CHECK(f.cost == Approx(10.0 * f.cte_rms_m + 5.0 * f.cte_max_m));
  }
  CHECK(r.cost <= r.initial_cost);
  CHECK(r.cost == rep.figures[static_cast<std::size_t>(r.best_evaluation)].cost);

  // The result file: a scenario-format params overlay, the tuned value exactly.
  const std::string text = ars::tune_app::format_result(job, rep);
  CHECK_THAT(text, Catch::Contains("# Run with:  ars-sim run " + scenario + " --params THIS_FILE"));
  CHECK_THAT(text, Catch::Contains("evaluations: 3 of at most 3 (0 non-finite)"));
  CHECK_THAT(text, Catch::Contains("#   before    1 "));
  const ars::sim::Scenario overlay = ars::io::parse_scenario(text, "result.yaml");
  CHECK(overlay.name == "tune_smoke");
  CHECK(overlay.kind == "params_overlay");
  REQUIRE(overlay.params.size() == 1);
  CHECK(overlay.params.at("pp_lookahead_gain") == r.x[0]);
  // ars-sim run NAME --params FILE sets it over the scenario's own params; the file alone is
  // refused as a scenario (its kind is no scenario kind).
  const std::string result = dir.write("result.yaml", text);
  ars::sim::Scenario sc = ars::apps::find_scenario(scenario);
  ars::apps::apply_params_file(sc, result);
  CHECK(sc.params.at("pp_lookahead_gain") == r.x[0]);
  CHECK(sc.params.at("pp_lookahead_min") == 8.0);
  CHECK_THROWS_WITH(ars::apps::find_scenario(result), Catch::Contains("unknown kind 'params_overlay'"));
  CHECK_THROWS_AS(ars::apps::apply_params_file(sc, (dir.path / "missing.yaml").string()), ars::InputError);

  // --threads: two seeds on two threads give the figures of one thread.
  TuneJob two = job;
  two.seeds = {3, 4};
  const ars::tune_app::Figures serial = ars::tune_app::evaluate(two, {0.5}, 1);
  const ars::tune_app::Figures parallel = ars::tune_app::evaluate(two, {0.5}, 2);
  CHECK(serial.runs == 2);
  CHECK(parallel.cost == serial.cost);
  CHECK(parallel.cte_max_m == serial.cte_max_m);
}
