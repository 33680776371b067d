#pragma once
/// ars-tune's job (docs/tune.md): a YAML file that names a scenario, its seeds, the knobs to tune
/// with their boxes, the objective's weights and the search settings; the closed-loop objective
/// built from it (the scenario run at each seed, the figures averaged); and the result file, a
/// scenario-format params overlay that `ars-sim run NAME --params FILE` applies. Shared by
/// ars-tune (src/apps/ars_tune.cpp) and tests/tune; needs ars::io's yaml-cpp and the scenario
/// runner (ars_apps), so it is not part of the installed component.
#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "ars/core/range_check.hpp"
#include "ars/optim/tune.hpp"

namespace ars::tune_app {

/// Which lap of a run the objective scores: the fastest, the mean of all completed laps, or the
/// last (a time trial's flying lap).
enum class LapFigure : std::uint8_t { Best, Mean, Last };

[[nodiscard]] constexpr const char* to_string(LapFigure f) noexcept {
  switch (f) {
    case LapFigure::Best: return "best";
    case LapFigure::Mean: return "mean";
    case LapFigure::Last: return "last";
  }
  return "?";
}

/// The weights of one run's cost; the cost of an evaluation is the mean over the seeds of
///   lap_time * lap [s] + track_limit_violation * violations + collision * contacts
///   + cte_rms * RMS |cte| [m] + cte_max * max |cte| [m] + steer_rate_rms * RMS steering-command
///   rate [rad/s] + no_finish * (the run did not finish).
/// Units: cost units (seconds of lap time at lap_time = 1) per unit of each figure.
struct ObjectiveWeights {
  double lap_time = 1.0;                ///< per second of the lap figure [1/s]
  double track_limit_violation = 30.0;  ///< per track-limit violation [-]
  double collision = 100.0;             ///< per contact with an opponent [-]
  double cte_rms = 0.0;                 ///< per metre of RMS cross-track error to the ego's line [1/m]
  double cte_max = 5.0;                 ///< per metre of the largest |cross-track error| [1/m]
  double steer_rate_rms = 0.0;          ///< per rad/s of RMS road-wheel command rate, the control effort [s/rad]
  double no_finish = 1000.0;            ///< per run that did not finish (left the track, failed, or timed out short of its laps) [-]

  void check(RangeCheck& rc) const {
    rc("objective.lap_time", lap_time, 0.0, 1e6, "1/s")("objective.track_limit_violation", track_limit_violation, 0.0, 1e6)(
        "objective.collision", collision, 0.0, 1e6)("objective.cte_rms", cte_rms, 0.0, 1e6, "1/m")(
        "objective.cte_max", cte_max, 0.0, 1e6, "1/m")("objective.steer_rate_rms", steer_rate_rms, 0.0, 1e6, "s/rad")(
        "objective.no_finish", no_finish, 0.0, 1e6);
  }
};

/// At most this many seeds per evaluation (each one is a closed-loop run).
inline constexpr std::size_t kMaxSeeds = 1000;

struct TuneJob {
  std::string source = "<string>";  ///< the file it was read from (messages, the result's header)
  std::string scenario;             ///< a built-in scenario's name or a scenario YAML file
  std::vector<std::uint64_t> seeds{0};
  LapFigure lap = LapFigure::Best;
  ObjectiveWeights objective{};
  optim::TuneSettings settings{};
  std::vector<optim::TuneParameter> parameters;  ///< min, max and initial in the knob's own units
};

/// A job from YAML text. Every key is checked: an unknown key, a value of the wrong type or out
/// of its range, an unknown scenario, a knob the scenario's kind does not take (or one that is a
/// flag or a count, not a real number), a box outside the knob's own range or with min >= max, an
/// initial value outside the box: InputError naming `source` and the key.
[[nodiscard]] TuneJob parse_tune_job(const std::string& yaml, const std::string& source = "<string>");
[[nodiscard]] TuneJob load_tune_job(const std::filesystem::path& file);

/// One evaluation's figures, each the mean over the seeds' runs.
struct Figures {
  double cost = 0.0;                    ///< the objective (ObjectiveWeights) [cost units]
  double lap_time_s = 0.0;              ///< the lap figure; a run without a lap counts t_max (0 for laps: 0) [s]
  double track_limit_violations = 0.0;  ///< [-]
  double collisions = 0.0;              ///< [-]
  double cte_rms_m = 0.0;               ///< RMS cross-track error to the ego's line [m]
  double cte_max_m = 0.0;               ///< largest |cross-track error| [m]
  double steer_rate_rms = 0.0;          ///< RMS rate of the road-wheel angle command [rad/s]
  double not_finished = 0.0;            ///< share of the runs that did not finish [-]
  int runs = 0;
};

struct TuneReport {
  optim::TuneResult result;
  std::vector<Figures> figures;  ///< per evaluation, in result.history's order
};

/// Called after each evaluation: its 0-based index, the point and its figures.
using Progress = std::function<void(std::size_t, const std::vector<double>&, const Figures&)>;

/// The figures of the job's scenario at `x` (one value per job.parameters entry, set over the
/// scenario's params), run at every seed, up to `threads` at a time.
[[nodiscard]] Figures evaluate(const TuneJob& job, const std::vector<double>& x, int threads = 1);

/// Tunes the job's knobs (optim::tune on evaluate()).
[[nodiscard]] TuneReport run_tune_job(const TuneJob& job, int threads = 1, const Progress& progress = {});

/// One line for an evaluation: its number, the knobs, the cost and the figures.
[[nodiscard]] std::string format_evaluation(const TuneJob& job, std::size_t index, const std::vector<double>& x,
                                            const Figures& f);

/// The result file: a scenario-format YAML (kind params_overlay, so that `ars-sim run` refuses it
/// as a scenario of its own) with the tuned knobs under `params`, and the job, the before/after
/// figures and the evaluation count in its header comments and description.
[[nodiscard]] std::string format_result(const TuneJob& job, const TuneReport& report);

}  // namespace ars::tune_app
