#pragma once
// Shared by the CAN tests: the public CAN1-INDY-V14 database from ../shared, when present.
#include <filesystem>
#include <optional>
#include <string>

#include "ars/can/dbc.hpp"

namespace ars_test {

inline std::string indy_dbc_path() { return std::string(ARS_SHARED_DATA_DIR) + "/can/CAN1-INDY-V14.dbc"; }

/// The database, or nothing when ../shared is absent (the caller skips).
inline const ars::can::Database* indy_dbc() {
  static const std::optional<ars::can::Database> db = []() -> std::optional<ars::can::Database> {
    if (!std::filesystem::exists(indy_dbc_path())) return std::nullopt;
    return ars::can::load_dbc(indy_dbc_path());
  }();
  return db ? &*db : nullptr;
}

}  // namespace ars_test
