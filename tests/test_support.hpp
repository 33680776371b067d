#pragma once
/// Helpers shared by the unit tests.
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <string>

namespace ars::test {

/// The shared data folder: $ARS_DATA_DIR if set, else ../shared/data beside the checkout.
inline std::filesystem::path shared_data_dir() {
  if (const char* env = std::getenv("ARS_DATA_DIR")) return env;
  return ARS_SHARED_DATA_DIR;
}

/// Exit code that CTest reports as "skipped" (SKIP_RETURN_CODE in ars_add_test).
inline constexpr int kSkipReturnCode = 4;

/// The international mile, in which the ovals' lengths are published.
inline constexpr double kMile = 1609.344;  ///< [m]

}  // namespace ars::test

/// Skips the current test case (CTest runs each case on its own) when a data file is absent.
#define ARS_REQUIRE_DATA(relpath)                                                        \
  do {                                                                                   \
    const auto ars_data_path_ = ::ars::test::shared_data_dir() / (relpath);              \
    if (!std::filesystem::exists(ars_data_path_)) {                                      \
      std::cout << "SKIPPED: data file not found: " << ars_data_path_ << std::endl;     \
      std::exit(::ars::test::kSkipReturnCode);                                           \
    }                                                                                    \
  } while (0)
