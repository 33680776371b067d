// ars::tune: bound-constrained derivative-free tuning on NLopt (ars/optim/tune.hpp).
//
// NLopt's LN_BOBYQA is its translation of Powell's BOBYQA (Powell 2009, DAMTP 2009/NA06) with
// npt = 2n + 1 interpolation points; LN_SBPLX is its re-implementation of Rowan's Subplex (Rowan
// 1990, PhD thesis, UT Austin). This file only wraps them: the checks at the boundary, the
// initial evaluation, the budget, the penalty for non-finite values and the best point seen.
#include "ars/optim/tune.hpp"

#include <nlopt.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <exception>
#include <limits>
#include <set>
#include <stdexcept>
#include <string>

namespace ars::optim {

namespace {

std::string num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}

/// What the NLopt callback needs: the caller's objective, the evaluation record and the budget.
struct Search {
  const std::function<double(const std::vector<double>&)>* objective = nullptr;
  nlopt::opt* opt = nullptr;
  TuneResult* result = nullptr;
  int max_evaluations = 0;
  std::vector<double> x0;
  double f0 = 0.0;
  double worst_finite = 0.0;
  bool budget_spent = false;
  std::exception_ptr error;
  std::vector<double> x;  ///< scratch: the point NLopt asks for, as a vector

  /// Records one objective value; returns the cost the search sees.
  double record(double f) {
    TuneResult& r = *result;
    TuneEvaluation e{x, f, std::isfinite(f)};
    if (e.finite) {
      worst_finite = std::max(worst_finite, f);
      if (f < r.cost) {
        r.cost = f;
        r.x = x;
        r.best_evaluation = static_cast<int>(r.history.size());
      }
    } else {
      // Worse than every finite value seen, of their scale, and finite (never inf + 1).
      const double p = worst_finite + std::max(1.0, std::abs(worst_finite));
      e.cost = std::isfinite(p) ? p : std::numeric_limits<double>::max();
      ++r.non_finite_evaluations;
    }
    r.history.push_back(std::move(e));
    ++r.evaluations;
    return r.history.back().cost;
  }

  double operator()(unsigned n, const double* xs) {
    x.assign(xs, xs + n);
    // NLopt's first call is usually the initial point, evaluated already: not again.
    if (x == x0) return f0;
    if (error || result->evaluations >= max_evaluations) {
      budget_spent = !error;
      opt->force_stop();
      return result->cost;
    }
    double f = 0.0;
    try {
      f = (*objective)(x);
    } catch (...) {
      // NLopt's C++ wrapper would swallow it (into a failure code): keep it for the caller.
      error = std::current_exception();
      opt->force_stop();
      return result->cost;
    }
    return record(f);
  }

  static double trampoline(unsigned n, const double* xs, double* grad, void* data) {
    (void)grad;  // derivative-free algorithms only: NLopt passes nullptr
    return (*static_cast<Search*>(data))(n, xs);
  }
};

TuneStatus status_of(nlopt::result r) {
  switch (r) {
    case nlopt::XTOL_REACHED: return TuneStatus::ConvergedXtol;
    case nlopt::FTOL_REACHED: return TuneStatus::ConvergedFtol;
    case nlopt::MAXEVAL_REACHED: return TuneStatus::MaxEvaluations;
    // NLopt's generic success (and stopval, which is never set here). Both algorithms report
    // their tolerance stops as XTOL_REACHED or FTOL_REACHED in the tests; a generic success is
    // counted as the x tolerance, the only other way for them to stop by themselves.
    case nlopt::SUCCESS:
    case nlopt::STOPVAL_REACHED: return TuneStatus::ConvergedXtol;
    case nlopt::INVALID_ARGS: return TuneStatus::InvalidProblem;
    case nlopt::ROUNDOFF_LIMITED: return TuneStatus::RoundoffLimited;
    default: return TuneStatus::Failure;
  }
}

}  // namespace

void validate_tune_problem(const std::vector<TuneParameter>& parameters) {
  if (parameters.empty()) throw std::invalid_argument("tune: no parameters to tune");
  if (parameters.size() > kTuneMaxParameters)
    throw std::invalid_argument("tune: " + std::to_string(parameters.size()) + " parameters; the limit is " +
                                std::to_string(kTuneMaxParameters));
  std::set<std::string> names;
  for (std::size_t i = 0; i < parameters.size(); ++i) {
    const TuneParameter& p = parameters[i];
    const std::string who = "tune: parameter " + std::to_string(i) + (p.name.empty() ? "" : " '" + p.name + "'");
    if (p.name.empty()) throw std::invalid_argument(who + " has an empty name");
    if (!names.insert(p.name).second) throw std::invalid_argument(who + " is named twice");
    for (const auto& [what, v] : {std::pair{"lower", p.lower}, {"upper", p.upper}, {"initial", p.initial}})
      if (!(std::abs(v) <= kTuneMaxMagnitude))
        throw std::invalid_argument(who + ": " + what + " = " + num(v) + " is not a finite number of magnitude <= " +
                                    num(kTuneMaxMagnitude));
    if (!(p.lower < p.upper))
      throw std::invalid_argument(who + ": lower = " + num(p.lower) + " is not below upper = " + num(p.upper));
    if (!(p.initial >= p.lower && p.initial <= p.upper))
      throw std::invalid_argument(who + ": initial = " + num(p.initial) + " is outside [" + num(p.lower) + ", " +
                                  num(p.upper) + "]");
  }
}

TuneResult tune(const std::function<double(const std::vector<double>&)>& objective,
                const std::vector<TuneParameter>& parameters, const TuneSettings& settings) {
  settings.validate();
  validate_tune_problem(parameters);
  if (!objective) throw std::invalid_argument("tune: no objective function");
  const std::size_t n = parameters.size();
  std::vector<double> lo(n), hi(n), step(n), xtol_abs(n);
  TuneResult r;
  Search s;
  s.x0.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const TuneParameter& p = parameters[i];
    lo[i] = p.lower;
    hi[i] = p.upper;
    s.x0[i] = p.initial;
    const double range = p.upper - p.lower;
    step[i] = settings.initial_step_share * range;
    xtol_abs[i] = settings.xtol_rel * range;
  }

  // The initial point first: the reference the result is never worse than.
  r.cost = std::numeric_limits<double>::infinity();
  s.objective = &objective;
  s.result = &r;
  s.max_evaluations = settings.max_evaluations;
  s.x = s.x0;
  s.f0 = objective(s.x0);
  r.initial_cost = s.f0;
  r.x = s.x0;
  if (!std::isfinite(s.f0)) {
    r.history.push_back({s.x0, s.f0, false});
    r.evaluations = 1;
    r.non_finite_evaluations = 1;
    r.cost = s.f0;
    r.status = TuneStatus::ObjectiveFailed;
    return r;
  }
  s.worst_finite = s.f0;
  (void)s.record(s.f0);
  if (settings.max_evaluations <= 1) {
    r.status = TuneStatus::MaxEvaluations;
    return r;
  }

  nlopt::opt opt(settings.algorithm == TuneSettings::Algorithm::Bobyqa ? nlopt::LN_BOBYQA : nlopt::LN_SBPLX,
                 static_cast<unsigned>(n));
  s.opt = &opt;
  opt.set_lower_bounds(lo);
  opt.set_upper_bounds(hi);
  opt.set_initial_step(step);
  if (settings.xtol_rel > 0.0) {
    opt.set_xtol_rel(settings.xtol_rel);
    opt.set_xtol_abs(xtol_abs);
  }
  if (settings.ftol_abs > 0.0) opt.set_ftol_abs(settings.ftol_abs);
  // NLopt counts its own calls, the repeated initial point's included; the cap on the caller's
  // evaluations is Search's.
  opt.set_maxeval(settings.max_evaluations);
  opt.set_min_objective(&Search::trampoline, &s);

  std::vector<double> x = s.x0;
  double f = 0.0;
  try {
    r.status = status_of(opt.optimize(x, f));
  } catch (const nlopt::forced_stop&) {
    r.status = s.budget_spent ? TuneStatus::MaxEvaluations : TuneStatus::Failure;
  } catch (const nlopt::roundoff_limited&) {
    r.status = TuneStatus::RoundoffLimited;
  } catch (const std::invalid_argument&) {
    r.status = TuneStatus::InvalidProblem;
  } catch (const std::bad_alloc&) {
    throw;
  } catch (const std::runtime_error&) {
    r.status = TuneStatus::Failure;  // NLOPT_FAILURE
  }
  if (s.error) std::rethrow_exception(s.error);
  return r;
}

}  // namespace ars::optim
