# Compares docs/ranges.md with what `ars-sim ranges` prints now (cmake -P; TOOL, PAGE).
execute_process(COMMAND ${TOOL} ranges OUTPUT_VARIABLE _now RESULT_VARIABLE _rc)
if(NOT _rc EQUAL 0)
  message(FATAL_ERROR "${TOOL} ranges failed (${_rc})")
endif()
file(READ ${PAGE} _page)
if(NOT _now STREQUAL _page)
  message(FATAL_ERROR "${PAGE} differs from the code's range tables; regenerate it:\n"
                      "  ${TOOL} ranges > ${PAGE}")
endif()
