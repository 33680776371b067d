# Adapters: the only place middleware and operating-system interfaces are used. Each is optional.
option(ARS_WITH_CAN "Build ars::can (DBC codec, SocketCAN transport, DBW watchdogs) and ars-dbw-node (Linux)" ON)
if(ARS_WITH_CAN)
  if(CMAKE_SYSTEM_NAME STREQUAL "Linux")
    add_subdirectory(can)
  else()
    message(STATUS "ars: ars::can needs Linux (SocketCAN), not built")
  endif()
endif()
