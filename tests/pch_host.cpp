// Compiled only to build the test programs' precompiled headers (tests/CMakeLists.txt).
