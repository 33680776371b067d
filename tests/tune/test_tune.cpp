// ars::tune (ars/optim/tune.hpp): BOBYQA and SBPLX through tune() on analytic objectives with
// known minimisers, the evaluation budget, the best-point and never-worse guarantees, non-finite
// objective values, and the problem checks.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "ars/optim/tune.hpp"

namespace {

using ars::optim::TuneParameter;
using ars::optim::TuneResult;
using ars::optim::TuneSettings;
using ars::optim::TuneStatus;
using Algorithm = TuneSettings::Algorithm;
using Objective = std::function<double(const std::vector<double>&)>;

TuneSettings tune_settings(Algorithm a, int max_evaluations, double xtol_rel) {
  TuneSettings s;
  s.algorithm = a;
  s.max_evaluations = max_evaluations;
  s.xtol_rel = xtol_rel;
  return s;
}

/// The result's bookkeeping against the calls the objective counted itself.
void check_bookkeeping(const TuneResult& r, int calls, int max_evaluations) {
  REQUIRE(r.evaluations == calls);
  REQUIRE(r.history.size() == static_cast<std::size_t>(calls));
  REQUIRE(calls <= max_evaluations);
  double best = std::numeric_limits<double>::infinity();
  for (const auto& e : r.history) {
    REQUIRE(std::isfinite(e.cost));
    best = std::min(best, e.cost);
  }
  CHECK(r.cost == best);                    // the returned cost is the minimum of history
  CHECK(r.cost <= r.initial_cost);          // and never worse than the initial point
  CHECK(r.history[static_cast<std::size_t>(r.best_evaluation)].x == r.x);
  CHECK(r.history[static_cast<std::size_t>(r.best_evaluation)].cost == r.cost);
}

const char* name_of(Algorithm a) { return ars::optim::to_string(a); }

}  // namespace

// Tolerances: the searches stop when a step moves every coordinate by less than xtol_rel of its
// value or of its range (BOBYQA on its trust radius, SBPLX on its simplex size); at a smooth
// minimum the error left is of the order of those last steps. Each bound below is that stop
// tolerance times a margin (stated per case) for the last steps being larger than the
// tolerance, and for a flat valley. Measured with NLopt 2.7.1 (max |x - x*|, evaluations):
//   quadratic   BOBYQA 5e-15 (32)   SBPLX 8e-8 (227)
//   Rosenbrock  BOBYQA 1.2e-8 (182) SBPLX 1.2e-9 (379)
//   on a bound  BOBYQA 0 (25)       SBPLX 0 (72)
//   NaN region  BOBYQA 5e-9 (35)    SBPLX 2.2e-7 (120)
TEST_CASE("tune: a shifted quadratic's minimiser, BOBYQA and SBPLX", "[tune]") {
  const std::vector<double> c{0.3, -1.2, 2.5};
  const Objective f = [&](const std::vector<double>& x) {
    double s = 0.0;
    for (std::size_t i = 0; i < x.size(); ++i) s += static_cast<double>(i + 1) * (x[i] - c[i]) * (x[i] - c[i]);
    return s + 7.0;
  };
  const std::vector<TuneParameter> p{{"a", -3.0, 3.0, 2.0}, {"b", -3.0, 3.0, 2.0}, {"c", -3.0, 3.0, -2.0}};
  for (const Algorithm a : {Algorithm::Bobyqa, Algorithm::Sbplx}) {
    INFO(name_of(a));
    int calls = 0;
    const TuneResult r = ars::optim::tune([&](const std::vector<double>& x) { ++calls; return f(x); }, p,
                                          tune_settings(a, 2000, 1e-7));
    check_bookkeeping(r, calls, 2000);
    CHECK((r.status == TuneStatus::ConvergedXtol || r.status == TuneStatus::ConvergedFtol));
    // Range 6, xtol 1e-7: steps below 6e-7 at the stop; 1e-5 is a margin of 16 on that.
    for (std::size_t i = 0; i < c.size(); ++i) CHECK(std::abs(r.x[i] - c[i]) < 1e-5);
    CHECK(r.cost - 7.0 < 1e-7);
    CHECK(r.initial_cost == Approx(f({2.0, 2.0, -2.0})).epsilon(1e-15));
  }
}

TEST_CASE("tune: Rosenbrock in 2-D within bounds, BOBYQA and SBPLX", "[tune]") {
  // f = 100 (y - x^2)^2 + (1 - x)^2, minimum 0 at (1, 1) inside [-2, 2] x [-1, 3]; the classic
  // start (-1.2, 1) sits across the curved valley from it.
  const Objective rosen = [](const std::vector<double>& x) {
    return 100.0 * (x[1] - x[0] * x[0]) * (x[1] - x[0] * x[0]) + (1.0 - x[0]) * (1.0 - x[0]);
  };
  const std::vector<TuneParameter> p{{"x", -2.0, 2.0, -1.2}, {"y", -1.0, 3.0, 1.0}};
  for (const Algorithm a : {Algorithm::Bobyqa, Algorithm::Sbplx}) {
    INFO(name_of(a));
    int calls = 0;
    const TuneResult r = ars::optim::tune([&](const std::vector<double>& x) { ++calls; return rosen(x); }, p,
                                          tune_settings(a, 3000, 1e-8));
    check_bookkeeping(r, calls, 3000);
    CHECK((r.status == TuneStatus::ConvergedXtol || r.status == TuneStatus::ConvergedFtol));
    // The valley is ill-conditioned (Hessian eigenvalues ~1000 and ~0.4 at the minimum), so
    // along it the cost is flat: an error e along the valley costs ~0.2 e^2. xtol 1e-8 of a
    // range of 4 is 4e-8; 1e-5 is a margin of 250 for that flatness (and 2e-11 in f).
    CHECK(std::abs(r.x[0] - 1.0) < 1e-5);
    CHECK(std::abs(r.x[1] - 1.0) < 2e-5);
    CHECK(r.cost < 1e-8);
    CHECK(r.initial_cost == Approx(24.2));
  }
}

TEST_CASE("tune: a minimiser on the bounds", "[tune]") {
  // The unconstrained minimum (3, -1) lies outside [0, 2]^2: the box's is the corner (2, 0),
  // with the gradient pointing out of the box there (-2, 2): both knobs end on a bound.
  const Objective f = [](const std::vector<double>& x) {
    return (x[0] - 3.0) * (x[0] - 3.0) + (x[1] + 1.0) * (x[1] + 1.0) + 0.25 * x[0] * x[1];
  };
  const std::vector<TuneParameter> p{{"u", 0.0, 2.0, 0.5}, {"v", 0.0, 2.0, 1.5}};
  for (const Algorithm a : {Algorithm::Bobyqa, Algorithm::Sbplx}) {
    INFO(name_of(a));
    int calls = 0;
    const TuneResult r = ars::optim::tune([&](const std::vector<double>& x) { ++calls; return f(x); }, p,
                                          tune_settings(a, 1000, 1e-8));
    check_bookkeeping(r, calls, 1000);
    // Never outside the box, and on the bound: both clamp their steps to it exactly (measured
    // 0), so 1e-9 (xtol 1e-8 x range 2 / 20) only allows for a last step that ended inside.
    for (const auto& e : r.history) {
      REQUIRE(e.x[0] >= 0.0);
      REQUIRE(e.x[0] <= 2.0);
      REQUIRE(e.x[1] >= 0.0);
      REQUIRE(e.x[1] <= 2.0);
    }
    CHECK(r.x[0] > 2.0 - 1e-9);
    CHECK(r.x[1] < 1e-9);
  }
}

TEST_CASE("tune: the evaluation budget is honoured, the initial point counted", "[tune]") {
  const Objective rosen = [](const std::vector<double>& x) {
    return 100.0 * (x[1] - x[0] * x[0]) * (x[1] - x[0] * x[0]) + (1.0 - x[0]) * (1.0 - x[0]);
  };
  const std::vector<TuneParameter> p{{"x", -2.0, 2.0, -1.2}, {"y", -1.0, 3.0, 1.0}};
  for (const Algorithm a : {Algorithm::Bobyqa, Algorithm::Sbplx}) {
    // 1: the initial point only; 3: fewer than BOBYQA's 2n + 1 = 5 model points; 15: a short search.
    for (const int budget : {1, 3, 15}) {
      INFO(name_of(a) << ", budget " << budget);
      int calls = 0;
      const TuneResult r = ars::optim::tune([&](const std::vector<double>& x) { ++calls; return rosen(x); }, p,
                                            tune_settings(a, budget, 1e-10));
      check_bookkeeping(r, calls, budget);
      CHECK(calls == budget);  // Rosenbrock from (-1.2, 1) is not solved in 15 evaluations
      CHECK(r.status == TuneStatus::MaxEvaluations);
      CHECK(r.history.front().x == std::vector<double>{-1.2, 1.0});  // the initial point first
      if (budget == 15) CHECK(r.cost < r.initial_cost);
    }
  }
}

TEST_CASE("tune: NaN and inf values are penalised, counted, and never win", "[tune]") {
  // A bowl at (0.5, 0.5) whose objective fails (NaN, or inf) for x > 0.75: the first steps from
  // (0.7, 0.2), a quarter of the range, land there.
  for (const double bad : {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()}) {
    for (const Algorithm a : {Algorithm::Bobyqa, Algorithm::Sbplx}) {
      INFO(name_of(a) << ", failing value " << bad);
      int calls = 0, failures = 0;
      const Objective f = [&](const std::vector<double>& x) {
        ++calls;
        if (x[0] > 0.75) {
          ++failures;
          return bad;
        }
        return (x[0] - 0.5) * (x[0] - 0.5) + 2.0 * (x[1] - 0.5) * (x[1] - 0.5);
      };
      const TuneResult r = ars::optim::tune(f, {{"x", 0.0, 1.0, 0.7}, {"y", 0.0, 1.0, 0.2}}, tune_settings(a, 400, 1e-6));
      check_bookkeeping(r, calls, 400);  // every history cost finite, the best one returned
      CHECK(failures > 0);
      CHECK(r.non_finite_evaluations == failures);
      int flagged = 0;
      double worst_before = -std::numeric_limits<double>::infinity();
      for (const auto& e : r.history) {
        if (!e.finite) {
          ++flagged;
          CHECK(e.cost > worst_before);  // worse than every finite value seen before it
        } else {
          worst_before = std::max(worst_before, e.cost);
        }
      }
      CHECK(flagged == failures);
      CHECK(r.ok());
      // xtol 1e-6 of range 1: 1e-5 is a margin of 10.
      CHECK(std::abs(r.x[0] - 0.5) < 1e-5);
      CHECK(std::abs(r.x[1] - 0.5) < 1e-5);
    }
  }
}

TEST_CASE("tune: a non-finite initial point gives objective_failed and no search", "[tune]") {
  for (const Algorithm a : {Algorithm::Bobyqa, Algorithm::Sbplx}) {
    int calls = 0;
    const TuneResult r = ars::optim::tune(
        [&](const std::vector<double>&) {
          ++calls;
          return std::numeric_limits<double>::quiet_NaN();
        },
        {{"k", 0.0, 1.0, 0.5}}, tune_settings(a, 50, 1e-3));
    CHECK(calls == 1);
    CHECK(r.status == TuneStatus::ObjectiveFailed);
    CHECK(std::string(ars::optim::to_string(r.status)) == "objective_failed");
    CHECK_FALSE(r.ok());
    CHECK(r.evaluations == 1);
    CHECK(r.non_finite_evaluations == 1);
    CHECK(r.x == std::vector<double>{0.5});
    CHECK(std::isnan(r.initial_cost));
  }
}

TEST_CASE("tune: an exception from the objective stops the search and propagates", "[tune]") {
  int calls = 0;
  const auto f = [&](const std::vector<double>& x) {
    if (++calls == 4) throw std::logic_error("run 4 failed");
    return x[0] * x[0];
  };
  CHECK_THROWS_WITH(ars::optim::tune(f, {{"k", -1.0, 1.0, 0.5}}, tune_settings(Algorithm::Bobyqa, 50, 1e-3)), "run 4 failed");
  CHECK(calls == 4);
}

TEST_CASE("tune: bad problems and settings are refused, naming the parameter or setting", "[tune]") {
  const Objective f = [](const std::vector<double>& x) { return x[0]; };
  const TuneSettings ok = tune_settings(Algorithm::Sbplx, 10, 1e-3);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const struct {
    std::vector<TuneParameter> p;
    const char* message;
  } cases[] = {
      {{}, "no parameters"},
      {{{"", 0.0, 1.0, 0.5}}, "parameter 0 has an empty name"},
      {{{"gain", 0.0, 1.0, 0.5}, {"gain", 0.0, 2.0, 1.0}}, "parameter 1 'gain' is named twice"},
      {{{"gain", 1.0, 1.0, 1.0}}, "'gain': lower = 1 is not below upper = 1"},
      {{{"gain", 2.0, 1.0, 1.5}}, "'gain': lower = 2 is not below upper = 1"},
      {{{"gain", 0.0, 1.0, 1.5}}, "'gain': initial = 1.5 is outside [0, 1]"},
      {{{"gain", nan, 1.0, 0.5}}, "'gain': lower = nan is not a finite number"},
      {{{"gain", 0.0, std::numeric_limits<double>::infinity(), 0.5}}, "'gain': upper = inf is not a finite number"},
      {{{"gain", 0.0, 1e16, 0.5}}, "'gain': upper = 1e+16 is not a finite number of magnitude <= 1e+15"},
      {{{"gain", 0.0, 1.0, nan}}, "'gain': initial = nan"},
  };
  for (const auto& c : cases) {
    INFO(c.message);
    int calls = 0;
    CHECK_THROWS_AS(ars::optim::tune([&](const std::vector<double>& x) { ++calls; return f(x); }, c.p, ok),
                    std::invalid_argument);
    CHECK_THROWS_WITH(ars::optim::validate_tune_problem(c.p), Catch::Contains(c.message));
    CHECK(calls == 0);  // refused before any evaluation
  }
  std::vector<TuneParameter> many;
  for (std::size_t i = 0; i <= ars::optim::kTuneMaxParameters; ++i) {
    std::string name = std::to_string(i);  // (not "k" + std::to_string(i): GCC 12's -Wstringop-overflow false positive)
    name.insert(name.begin(), 'k');
    many.push_back({name, 0.0, 1.0, 0.5});
  }
  CHECK_THROWS_WITH(ars::optim::validate_tune_problem(many), Catch::Contains("33 parameters; the limit is 32"));

  const std::vector<TuneParameter> one{{"gain", 0.0, 1.0, 0.5}};
  const struct {
    TuneSettings s;
    const char* message;
  } bad_settings[] = {
      {tune_settings(Algorithm::Bobyqa, 0, 1e-3), "max_evaluations = 0.000000 is outside [1.000000, 100000.000000]"},
      {tune_settings(Algorithm::Bobyqa, 10, -1.0), "xtol_rel = -1.000000 is outside"},
      {tune_settings(Algorithm::Bobyqa, 10, nan), "xtol_rel = nan is outside"},
      {[] { TuneSettings s; s.initial_step_share = 0.9; return s; }(), "initial_step_share = 0.900000 is outside"},
      {[] { TuneSettings s; s.ftol_abs = -1.0; return s; }(), "ftol_abs = -1.000000 is outside"},
      {[] { TuneSettings s; s.algorithm = static_cast<Algorithm>(7); return s; }(), "algorithm = 7 is not bobyqa or sbplx"},
  };
  for (const auto& c : bad_settings) {
    INFO(c.message);
    CHECK_THROWS_WITH(ars::optim::tune(f, one, c.s), Catch::Contains("TuneSettings: ") && Catch::Contains(c.message));
  }
  // Every status has its own name.
  std::vector<std::string> names;
  for (const TuneStatus s : {TuneStatus::ConvergedXtol, TuneStatus::ConvergedFtol, TuneStatus::MaxEvaluations,
                             TuneStatus::RoundoffLimited, TuneStatus::ObjectiveFailed, TuneStatus::InvalidProblem,
                             TuneStatus::Failure})
    names.emplace_back(ars::optim::to_string(s));
  std::sort(names.begin(), names.end());
  CHECK(std::unique(names.begin(), names.end()) == names.end());
  CHECK(std::find(names.begin(), names.end(), "?") == names.end());
}

TEST_CASE("tune: ftol_abs stops a search on a flat objective", "[tune]") {
  // |x - 0.3| rounded to steps of 1e-3 has flat pieces: with ftol_abs the search stops on one
  // of them and says so (or on the x tolerance), long before the budget.
  TuneSettings s = tune_settings(Algorithm::Sbplx, 500, 0.0);
  s.ftol_abs = 1e-2;
  int calls = 0;
  const TuneResult r = ars::optim::tune(
      [&](const std::vector<double>& x) {
        ++calls;
        return std::round(std::abs(x[0] - 0.3) * 1e3) * 1e-3 + std::round(std::abs(x[1] + 0.2) * 1e3) * 1e-3;
      },
      {{"a", -1.0, 1.0, 0.9}, {"b", -1.0, 1.0, 0.9}}, s);
  check_bookkeeping(r, calls, 500);
  CHECK(r.status == TuneStatus::ConvergedFtol);
  CHECK(calls < 500);
}
