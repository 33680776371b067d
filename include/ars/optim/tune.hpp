#pragma once
/// @file tune.hpp
/// Derivative-free, bound-constrained tuning of a few real-valued knobs against an expensive,
/// possibly noisy objective (a closed-loop run's lap time and penalties, say), on NLopt's local
/// derivative-free algorithms (component ars::tune, needs NLopt; this header is std-only):
///
///  - BOBYQA: M. J. D. Powell, "The BOBYQA algorithm for bound constrained optimization without
///    derivatives", Report DAMTP 2009/NA06, University of Cambridge, 2009. A trust-region method
///    on a quadratic model interpolated through npt points; NLopt uses npt = 2n + 1, so the first
///    2n + 1 evaluations only build the model (Powell allows n + 2 <= npt <= (n+1)(n+2)/2). Few
///    evaluations on a smooth objective; the interpolation takes noise for curvature.
///  - SBPLX: NLopt's re-implementation of T. Rowan, "Functional stability analysis of numerical
///    algorithms", PhD thesis, University of Texas at Austin, 1990 (Subplex): Nelder-Mead on a
///    sequence of low-dimensional subspaces. Needs more evaluations, compares values only (never
///    fits them), so noise in the objective disturbs it less.
///
/// tune() evaluates the initial point first (and fails with a typed status when it is not
/// finite), hands the search to NLopt, maps a NaN or infinite value during the search to a finite
/// penalty, the worst finite cost seen so far plus max(1, |that cost|) (worse than every point
/// seen but of their scale, so that BOBYQA's model is not flattened by a huge value; counted, and
/// never passed to NLopt as NaN), and returns the best
/// point it evaluated: never worse than the initial one. The problem is validated at the boundary
/// (std::invalid_argument naming the parameter).
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "ars/core/range_check.hpp"

namespace ars::optim {

/// At most this many parameters: BOBYQA's model alone costs 2n + 1 evaluations, and a
/// closed-loop evaluation is seconds; more knobs than this is a different tool's job.
inline constexpr std::size_t kTuneMaxParameters = 32;
/// Bounds and initial values larger than this in magnitude are refused (the scaling of the
/// initial step and of the tolerances would lose all precision).
inline constexpr double kTuneMaxMagnitude = 1e15;

/// One knob: its name (for messages and results) and its box, in the knob's own units.
struct TuneParameter {
  std::string name;
  double lower = 0.0;    ///< lower bound [knob units]
  double upper = 1.0;    ///< upper bound, > lower [knob units]
  double initial = 0.5;  ///< starting point, in [lower, upper] [knob units]
};

struct TuneSettings {
  enum class Algorithm : std::uint8_t { Bobyqa, Sbplx };
  Algorithm algorithm = Algorithm::Bobyqa;
  /// Objective evaluations, the initial point's included [-]. BOBYQA spends its first 2n + 1 on
  /// the model; SBPLX's first simplex costs n + 1.
  int max_evaluations = 40;
  /// Stop when a step moves every knob by less than xtol_rel of its value (NLopt's xtol_rel) or
  /// of its range (xtol_abs = xtol_rel (upper - lower)); 0: off [-].
  double xtol_rel = 1e-3;
  /// Stop when a step changes the cost by less than this; 0: off [cost units].
  double ftol_abs = 0.0;
  /// The first steps (BOBYQA's initial trust radius, SBPLX's initial simplex) as this share of
  /// each knob's range [-].
  double initial_step_share = 0.25;

  /// The range table, into rc.
  void check(RangeCheck& rc) const {
    rc("max_evaluations", max_evaluations, 1, 100000)("xtol_rel", xtol_rel, 0.0, 1.0)(
        "ftol_abs", ftol_abs, 0.0, 1e12)("initial_step_share", initial_step_share, 1e-4, 0.5);
    if (algorithm != Algorithm::Bobyqa && algorithm != Algorithm::Sbplx)
      rc.fail("algorithm = " + std::to_string(static_cast<int>(algorithm)) + " is not bobyqa or sbplx");
  }
  /// Throws std::invalid_argument naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    rc.throw_if_any("TuneSettings");
  }
};

[[nodiscard]] constexpr const char* to_string(TuneSettings::Algorithm a) noexcept {
  switch (a) {
    case TuneSettings::Algorithm::Bobyqa: return "bobyqa";
    case TuneSettings::Algorithm::Sbplx: return "sbplx";
  }
  return "?";
}

enum class TuneStatus : std::uint8_t {
  ConvergedXtol,    ///< a step moved every knob by less than the x tolerance
  ConvergedFtol,    ///< a step changed the cost by less than ftol_abs
  MaxEvaluations,   ///< the evaluation budget is spent
  RoundoffLimited,  ///< NLopt stopped on round-off (the result is still the best point seen)
  ObjectiveFailed,  ///< the initial point's cost is not finite: no search was run
  InvalidProblem,   ///< NLopt refused the problem after tune()'s own checks (a bug if it happens)
  Failure,          ///< NLopt failed for another reason (the result is still the best point seen)
};

[[nodiscard]] constexpr const char* to_string(TuneStatus s) noexcept {
  switch (s) {
    case TuneStatus::ConvergedXtol: return "converged_xtol";
    case TuneStatus::ConvergedFtol: return "converged_ftol";
    case TuneStatus::MaxEvaluations: return "max_evaluations";
    case TuneStatus::RoundoffLimited: return "roundoff_limited";
    case TuneStatus::ObjectiveFailed: return "objective_failed";
    case TuneStatus::InvalidProblem: return "invalid_problem";
    case TuneStatus::Failure: return "failure";
  }
  return "?";
}

/// One objective evaluation, in order.
struct TuneEvaluation {
  std::vector<double> x;  ///< the point [knob units]
  double cost = 0.0;      ///< as the search saw it: the objective's value, or the penalty
  bool finite = true;     ///< false: the objective returned NaN or inf and `cost` is the penalty
};

struct TuneResult {
  std::vector<double> x;        ///< the best point evaluated (the initial one if nothing beat it)
  double cost = 0.0;            ///< its cost, the minimum over history (with ObjectiveFailed: initial_cost)
  double initial_cost = 0.0;    ///< the initial point's cost (NaN or inf with ObjectiveFailed)
  int evaluations = 0;          ///< objective calls, the initial one included
  int non_finite_evaluations = 0;  ///< of those, how many returned NaN or inf (penalised)
  int best_evaluation = 0;      ///< 0-based index into history of the best point
  TuneStatus status = TuneStatus::Failure;
  std::vector<TuneEvaluation> history;

  /// Whether x is the result of a search: false for ObjectiveFailed and InvalidProblem (x is
  /// then the initial point, unsearched); true for every other status, a stop on round-off or
  /// an NLopt failure included (x is still the best point seen).
  [[nodiscard]] bool ok() const noexcept {
    return status != TuneStatus::ObjectiveFailed && status != TuneStatus::InvalidProblem;
  }
};

/// Minimises `objective` over the box of `parameters` from their initial values. Throws
/// std::invalid_argument when a parameter is bad (empty or repeated name, lower >= upper, an
/// initial value outside its box, a non-finite or too large number; the message names the
/// parameter), when there are none or more than kTuneMaxParameters, or when `settings` is out
/// of range. An exception thrown by `objective` stops the search and propagates.
[[nodiscard]] TuneResult tune(const std::function<double(const std::vector<double>&)>& objective,
                              const std::vector<TuneParameter>& parameters, const TuneSettings& settings);

/// The problem checks of tune(), alone: throws std::invalid_argument naming the bad parameter.
void validate_tune_problem(const std::vector<TuneParameter>& parameters);

}  // namespace ars::optim
