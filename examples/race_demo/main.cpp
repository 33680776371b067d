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

#include "cli.hpp"
#include "scenario_runner.hpp"

int main(int argc, char** argv) {
  using namespace ars::apps;
  try {
    ars::sim::Scenario sc = find_scenario("demo_lvms");
    sc.controller = "lmpc";  // default controller
    sc.estimator = true;  // default estimator
    std::string out = "out";
    bool json = false;
    Args args(argc, argv);
    while (!args.empty()) {
      const std::string a = args.next();
      if (a == "--track") {
        sc.track = args.value(a);
      } else if (a == "--laps") {
        const auto n = args.integer(a);
        if (n < 1 || n > 100) throw std::invalid_argument("--laps must be in 1..100");
        sc.laps = static_cast<int>(n);
      } else if (a == "--vmax") {
        sc.vmax_kph = args.number(a);
        if (sc.vmax_kph < 10 || sc.vmax_kph > 400) throw std::invalid_argument("--vmax must be in 10..400 km/h");
      } else if (a == "--mu") {
        sc.mu = args.number(a);
        if (sc.mu <= 0.1 || sc.mu > 1.5) throw std::invalid_argument("--mu must be in (0.1, 1.5]");
      } else if (a == "--seed") {
        const auto seed = args.integer(a);
        if (seed < 0) throw std::invalid_argument("--seed must be >= 0");
        sc.seed = static_cast<std::uint64_t>(seed);
      } else if (a == "--controller") {
        sc.controller = args.value(a);
        if (sc.controller != "pp" && sc.controller != "lmpc") throw std::invalid_argument("--controller must be pp or lmpc");
      } else if (a == "--estimator") {
        const std::string v = args.value(a);
        if (v != "on" && v != "off") throw std::invalid_argument("--estimator must be on or off");
        sc.estimator = v == "on";
      } else if (a == "--line") {
        sc.line = args.value(a);  // checked when the run is prepared, with the known names
      } else if (a == "--out") {
        out = args.value(a);
      } else if (a == "--json") {
        json = true;
      } else if (a == "-h" || a == "--help") {
        std::cout << "usage: ars-race-demo [--track NAME|FILE.csv] [--laps N] [--vmax KPH] [--mu MU] [--seed N]\n"
                     "                     [--controller pp|lmpc] [--estimator on|off]\n"
                     "                     [--line raceline|centre|inside|outside|TRAJECTORY.csv] [--out DIR] [--json]\n";
        return 0;
      } else {
        throw std::invalid_argument("unknown option '" + a + "'");
      }
    }
    sc.t_max = std::max(sc.t_max, 120.0 * sc.laps);
    const RunResult r = run_scenario(sc);
    print_summary(r.summary, json);
    // The cross-track-error plot compares LMPC with pure pursuit on the same laps (the paper's
    // "Cross-Track Errors" figure): a second, pure-pursuit run for it.
    std::optional<RunResult> pp;
    if (sc.controller != "pp") {
      ars::sim::Scenario sp = sc;
      sp.controller = "pp";
      pp = run_scenario(sp);
    }
    const auto files = write_outputs(r, out, pp ? &*pp : nullptr);
    std::cerr << "plots and log written to " << std::filesystem::absolute(out).string() << "/:";
    for (const auto& f : files) std::cerr << " " << f.filename().string();
    std::cerr << "\n";
    return r.summary.status == "completed" ? 0 : 1;
  } catch (const std::exception& e) {
    std::cerr << "ars-race-demo: " << e.what() << "\n";
    return 2;
  }
}
