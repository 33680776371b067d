// Estimation module of the scenario tool: the state estimator in the loop and the localisation
// experiments (issue: estimation).
#include "ars/core/error.hpp"
#include "scenario_runner.hpp"

namespace ars::apps {

EstimatorBundle attach_estimator(RaceContext& ctx) {
  throw InputError("scenario '" + ctx.scenario.name + "': this build has no state estimator yet");
}

std::vector<ScenarioModule> estimation_modules() { return {}; }

}  // namespace ars::apps
