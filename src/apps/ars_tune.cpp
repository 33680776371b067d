// ars-tune: tunes a scenario's knobs (its `params`) with BOBYQA or SBPLX on the closed-loop
// objective of a tune file (docs/tune.md); writes the tuned knobs as a params overlay that
// `ars-sim run NAME --params FILE` applies.
//   ars-tune JOB.yaml --out RESULT.yaml [--threads N] [--quiet]
#include <array>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <stdexcept>
#include <string>
#include <vector>

#include "ars/core/error.hpp"

#include "cli.hpp"
#include "tune_app.hpp"

namespace {

constexpr const char* kUsage =
    "usage: ars-tune JOB.yaml --out RESULT.yaml [--threads N] [--quiet]\n"
    "  JOB.yaml     the scenario, seeds, knobs {min, max, initial}, objective weights, algorithm\n"
    "  --out FILE   the tuned knobs as a params overlay: ars-sim run NAME --params FILE\n"
    "  --threads N  seeds run N at a time [1, 64] (1)\n"
    "  --quiet      no line per evaluation\n"
    "  the file format: docs/tune.md\n";

constexpr std::array kTuneOptions{
    ars::apps::OptionSpec{"--threads", 1, 64, "", "seeds run this many at a time", true},
};

}  // namespace

int main(int argc, char** argv) {
  using namespace ars;
  try {
    apps::Args args(argc, argv);
    std::string job_file, out;
    int threads = 1;
    bool quiet = false;
    while (!args.empty()) {
      const std::string a = args.next();
      if (a == "-h" || a == "--help") {
        std::cout << kUsage;
        return 0;
      } else if (a == "--out") {
        out = args.value(a);
      } else if (a == "--threads") {
        threads = static_cast<int>(args.number(kTuneOptions[0]));
      } else if (a == "--quiet") {
        quiet = true;
      } else if (a.empty() || a[0] == '-') {
        throw std::invalid_argument("unknown option '" + a + "'");
      } else if (job_file.empty()) {
        job_file = a;
      } else {
        throw std::invalid_argument("more than one JOB.yaml given ('" + job_file + "', '" + a + "')");
      }
    }
    if (job_file.empty()) {
      std::cerr << kUsage;
      return 2;
    }
    if (out.empty()) throw std::invalid_argument("no result file given (--out RESULT.yaml)");
    const tune_app::TuneJob job = tune_app::load_tune_job(job_file);
    // Fail on an unwritable result before any run, not after the last.
    if (!std::ofstream(out, std::ios::app)) throw InputError("cannot write " + out);
    std::printf("ars-tune: %s, %zu knob(s), %zu seed(s), %s, at most %d evaluations\n", job.scenario.c_str(),
                job.parameters.size(), job.seeds.size(), optim::to_string(job.settings.algorithm),
                job.settings.max_evaluations);
    std::fflush(stdout);
    const tune_app::TuneReport rep = tune_app::run_tune_job(
        job, threads, [&](std::size_t i, const std::vector<double>& x, const tune_app::Figures& f) {
          if (quiet) return;
          std::printf("%s\n", tune_app::format_evaluation(job, i, x, f).c_str());
          std::fflush(stdout);
        });
    const optim::TuneResult& r = rep.result;
    std::ofstream o(out);
    o << tune_app::format_result(job, rep);
    if (!o) throw InputError("error while writing " + out);
    std::printf("ars-tune: %s after %d evaluations (%d non-finite): cost %.6g -> %.6g (evaluation %d)\n",
                optim::to_string(r.status), r.evaluations, r.non_finite_evaluations, r.initial_cost, r.cost,
                r.best_evaluation + 1);
    for (std::size_t i = 0; i < job.parameters.size() && i < r.x.size(); ++i)
      std::printf("  %s: %.9g -> %.9g\n", job.parameters[i].name.c_str(), job.parameters[i].initial, r.x[i]);
    std::printf("wrote %s\n", out.c_str());
    return r.ok() ? 0 : 1;
  } catch (const std::exception& e) {
    std::cerr << "ars-tune: " << e.what() << "\n";
    return 2;
  }
}
