// ars-race-demo: the closed-loop race demo. By default two laps of LVMS: the banking-aware lateral
// LMPC under the control manager (pure pursuit as its backup) and the throttle/brake PID on the
// minimum-curvature raceline, driving on the ESKF's estimate from the simulated GNSS, IMUs and
// wheel speeds; a summary table, and plots in out/ (the raceline and the driven line, the profile
// and the driven speed).
//   ars-race-demo [--track NAME|FILE.csv] [--laps N] [--vmax KPH] [--mu MU] [--seed N]
//                 [--controller pp|lmpc] [--estimator on|off]
//                 [--line raceline|centre|inside|outside|TRAJECTORY.csv] [--out DIR] [--json]
#include <iostream>
#include <optional>

#include "scenario_runner.hpp"
#include "tool_args.hpp"

int main(int argc, char** argv) {
  using namespace ars::apps;
  try {
    Args args(argc, argv);
    // The demo scenario (LVMS, two laps) on the LMPC and the estimator, unless told otherwise.
    ars::sim::Scenario base = find_scenario("demo_lvms");
    base.controller = "lmpc";
    base.estimator = true;
    const RaceDemoArgs demo = parse_race_demo_args(args, base);
    if (demo.help) {
      std::cout << kRaceDemoUsage;
      return 0;
    }
    const ars::sim::Scenario& sc = demo.scenario;
    const RunResult r = run_scenario(sc);
    print_summary(r.summary, demo.json);
    // The cross-track-error plot compares LMPC with pure pursuit on the same laps (the paper's
    // "Cross-Track Errors" figure): a second, pure-pursuit run for it.
    std::optional<RunResult> pp;
    if (sc.controller != "pp") {
      ars::sim::Scenario sp = sc;
      sp.controller = "pp";
      pp = run_scenario(sp);
    }
    const auto files = write_outputs(r, demo.out, pp ? &*pp : nullptr);
    std::cerr << "plots and log written to " << std::filesystem::absolute(demo.out).string() << "/:";
    for (const auto& f : files) std::cerr << " " << f.filename().string();
    std::cerr << "\n";
    return r.summary.status == "completed" ? 0 : 1;
  } catch (const std::exception& e) {
    std::cerr << "ars-race-demo: " << e.what() << "\n";
    return 2;
  }
}
