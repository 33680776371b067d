# Adapters: the only place middleware and operating-system interfaces are used. Each is optional.
if(ARS_WITH_CAN)
  if(CMAKE_SYSTEM_NAME STREQUAL "Linux")
    add_subdirectory(can)
  else()
    message(STATUS "ars: ars::can needs Linux (SocketCAN), not built")
  endif()
endif()
