# A separate project that imports an installed ars, as a team's own stack would.
cmake_minimum_required(VERSION 3.25)
project(ars_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(ars 0.1 REQUIRED COMPONENTS core)
# Optional components are asked for the way a user would; their absence must not fail the import.
find_package(ars 0.1 QUIET COMPONENTS io)
message(STATUS "ars ${ars_VERSION}: core=${ars_core_FOUND} io=${ars_io_FOUND}")
if(ars_io_FOUND AND NOT TARGET ars::io)
  message(FATAL_ERROR "ars reported component io as found but ars::io is not defined")
endif()

add_executable(ars_consumer main.cpp)
target_link_libraries(ars_consumer PRIVATE ars::core)
target_compile_options(ars_consumer PRIVATE -Wall -Wextra -Werror)
