// ars-sim: the scenario runner, the regression harness for the paper's experiments.
//   ars-sim list
//   ars-sim run NAME|FILE.yaml [--seed N] [--json] [--out DIR]
#include <iostream>

#include "cli.hpp"
#include "scenario_runner.hpp"

namespace {
int usage(std::ostream& os, int code) {
  os << "usage: ars-sim list\n"
        "       ars-sim run NAME|FILE.yaml [--seed N] [--json] [--out DIR]\n";
  return code;
}
}  // namespace

int main(int argc, char** argv) {
  using namespace ars::apps;
  try {
    Args args(argc, argv);
    if (args.empty()) return usage(std::cerr, 2);
    const std::string cmd = args.next();
    if (cmd == "list") {
      for (const auto& s : builtin_scenarios()) std::cout << s.name << "\t" << s.description << "\n";
      return 0;
    }
    if (cmd == "-h" || cmd == "--help") return usage(std::cout, 0);
    if (cmd != "run") {
      std::cerr << "ars-sim: unknown command '" << cmd << "'\n";
      return usage(std::cerr, 2);
    }
    if (args.empty()) throw std::invalid_argument("run needs a scenario name or file");
    ars::sim::Scenario sc = find_scenario(args.next());
    bool json = false;
    std::string out;
    while (!args.empty()) {
      const std::string a = args.next();
      if (a == "--seed") {
        const auto seed = args.integer(a);
        if (seed < 0) throw std::invalid_argument("--seed must be >= 0");
        sc.seed = static_cast<std::uint64_t>(seed);
      } else if (a == "--json") {
        json = true;
      } else if (a == "--out") {
        out = args.value(a);
      } else {
        throw std::invalid_argument("unknown option '" + a + "'");
      }
    }
    const RunResult r = run_scenario(sc);
    print_summary(r.summary, json);
    if (!out.empty()) {
      for (const auto& f : write_outputs(r, out)) std::cerr << "wrote " << f.string() << "\n";
    }
    return r.summary.status == "completed" ? 0 : 1;
  } catch (const std::exception& e) {
    std::cerr << "ars-sim: " << e.what() << "\n";
    return 2;
  }
}
