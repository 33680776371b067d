#pragma once
/// @file params_yaml.hpp
/// YAML files for vehicle parameters and scenarios (component ars::io, needs yaml-cpp). Keys are
/// checked both ways: an unknown key and, for vehicle files, a missing key are errors naming it.
#include <filesystem>
#include <string>

#include "ars/core/bounded_io.hpp"
#include "ars/model/params.hpp"
#include "ars/sim/scenario.hpp"

namespace ars::io {

/// A vehicle or scenario file: a regular file of at most 1 MiB (they are a few kB).
inline constexpr FileLimits kYamlFileLimits{1u << 20, 1 << 16};
/// The document budget (ars/core/bounded_io.hpp says why).
inline constexpr int kYamlMaxDepth = kMaxDocumentDepth;
inline constexpr std::size_t kYamlMaxNodes = kMaxDocumentNodes;

/// Reads every VehicleParams field; throws InputError naming the file and the offending key.
[[nodiscard]] model::VehicleParams load_vehicle_params(const std::filesystem::path& file);
[[nodiscard]] model::VehicleParams parse_vehicle_params(const std::string& yaml, const std::string& source = "<string>");
/// Writes every field, so that the file loads back to the same parameters.
void save_vehicle_params(const model::VehicleParams& p, const std::filesystem::path& file);
[[nodiscard]] std::string format_vehicle_params(const model::VehicleParams& p);

/// Scenario file: `name` is required, other keys default to sim::Scenario's values.
[[nodiscard]] sim::Scenario load_scenario(const std::filesystem::path& file);
[[nodiscard]] sim::Scenario parse_scenario(const std::string& yaml, const std::string& source = "<string>");

}  // namespace ars::io
