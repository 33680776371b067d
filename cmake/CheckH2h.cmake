# A head-to-head pass run (kind h2h) against issue 13's bounds (cmake -P; TOOL, SCENARIO):
#   - the run completes with no contact and no track-limit violation;
#   - at least one pass, the first within one lap of the ego's own travel;
#   - alongside a car (under 10 m apart fore and aft, edge to edge) the lateral gap stays >= 1.5 m;
#   - on LVMS the pass is made at >= 200 km/h.
include(${CMAKE_CURRENT_LIST_DIR}/ScenarioJson.cmake)
_clean_run()
_bound(passes GREATER_EQUAL 1)
_bound(laps_at_first_pass GREATER_EQUAL 0.0)
_bound(laps_at_first_pass LESS_EQUAL 1.0)
_bound(min_clearance_m GREATER_EQUAL 1.5)
if(SCENARIO MATCHES "lvms")
  _bound(pass_speed_kph GREATER_EQUAL 200.0)
endif()
if(_failed)
  message(FATAL_ERROR "${SCENARIO} outside issue 13's bounds:${_failed}")
endif()
