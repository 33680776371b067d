# The race-control scenario's figures against issue 13's bounds (cmake -P; TOOL). The bounds
# compare two of the run's own figures, which a pass regex cannot, so they are read from its JSON:
#   - the yellow cap is reached at most 1 s later than the braking limit allows from the speed at
#     the flag (yellow_late_s <= 1), and never exceeded after that (yellow_max_over_cap_kph <= 0.5:
#     the speed loop's aim sits 1.8 km/h below the cap);
#   - the car stops within 1.1 times the braking distance from its speed at the red flag
#     (stop_ratio <= 1.1), in lane (|stop_line_offset_m| <= 1: under half a lane of the IAC's
#     ~4 m), with no track-limit violation;
#   - it resumes on green and completes the lap (status completed, resumed_s >= 0);
#   - two behaviour transitions (Follow -> Stop -> Follow): a yellow flag caps the speed only.
set(SCENARIO race_control_flags)
include(${CMAKE_CURRENT_LIST_DIR}/ScenarioJson.cmake)
_clean_run()
_bound(yellow_late_s LESS_EQUAL 1.0)
_bound(yellow_max_over_cap_kph LESS_EQUAL 0.5)
_bound(stop_ratio GREATER_EQUAL 0.0)
_bound(stop_ratio LESS_EQUAL 1.1)
_bound(stop_line_offset_m LESS_EQUAL 1.0)
_bound(stop_line_offset_m GREATER_EQUAL -1.0)
_bound(resumed_s GREATER_EQUAL 0.0)
_get(_n behaviour_transitions)
if(NOT _n EQUAL 2)
  string(APPEND _failed "\n  behaviour_transitions = ${_n}, not 2")
endif()
if(_failed)
  message(FATAL_ERROR "race_control_flags outside issue 13's bounds:${_failed}")
endif()
