// Perception module of the scenario tool: radar opponent tracking experiments (issue:
// perception).
#include "scenario_runner.hpp"

namespace ars::apps {

std::vector<ScenarioModule> perception_modules() { return {}; }

}  // namespace ars::apps
