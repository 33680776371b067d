// Control module of the scenario tool: the race driver chosen by scenario.controller, and the
// control experiments (issue: control).
#include "ars/core/error.hpp"
#include "ars/sim/race_driver.hpp"
#include "scenario_runner.hpp"

namespace ars::apps {

DriverBundle make_race_driver(RaceContext& ctx) {
  const sim::Scenario& sc = ctx.scenario;
  if (sc.controller != "pp")
    throw InputError("scenario '" + sc.name + "': unknown controller '" + sc.controller + "' (known: pp)");
  sim::RaceDriverSettings ds;
  ds.control_dt = 1.0 / sc.control_rate_hz;
  ds.longitudinal.v_max = sc.vmax_kph / 3.6;
  auto driver = std::make_shared<sim::RaceDriver<track::Track>>(ctx.track, ctx.profile, ctx.model.params(), ds);
  return {[driver](const sim::EgoObservation& o) { return (*driver)(o); }, {}};
}

std::vector<ScenarioModule> control_modules() { return {}; }

}  // namespace ars::apps
