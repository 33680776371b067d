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
execute_process(COMMAND ${TOOL} run race_control_flags --json OUTPUT_VARIABLE _json RESULT_VARIABLE _rc)
if(NOT _rc EQUAL 0)
  message(FATAL_ERROR "${TOOL} run race_control_flags failed (${_rc}):\n${_json}")
endif()
message("${_json}")
set(_failed "")
macro(_get var key)
  string(JSON ${var} ERROR_VARIABLE _err GET "${_json}" ${key})
  if(_err)
    message(FATAL_ERROR "no key '${key}' in the run's JSON")
  endif()
endmacro()
# _bound(KEY LESS_EQUAL|GREATER_EQUAL LIMIT): the figure against its bound.
macro(_bound key cmp limit)
  _get(_v ${key})
  if(NOT _v ${cmp} ${limit})
    string(APPEND _failed "\n  ${key} = ${_v}, not ${cmp} ${limit}")
  endif()
endmacro()
_get(_status status)
if(NOT _status STREQUAL "completed")
  string(APPEND _failed "\n  status = ${_status}, not completed")
endif()
_bound(track_limit_violations LESS_EQUAL 0)
_bound(collisions LESS_EQUAL 0)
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
