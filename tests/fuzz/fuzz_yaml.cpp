// libFuzzer target: the vehicle and scenario YAML loaders (issue 18). Any input may be refused
// with ars::InputError naming the source; nothing may crash, hang or expand without bound (the
// alias and depth budgets), and no yaml-cpp exception may escape the loaders.
#include <cstddef>
#include <cstdint>
#include <string>

#include "ars/core/error.hpp"
#include "ars/io/params_yaml.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    (void)ars::io::parse_vehicle_params(text, "fuzz.yaml");
  } catch (const ars::InputError&) {
  }
  try {
    (void)ars::io::parse_scenario(text, "fuzz.yaml");
  } catch (const ars::InputError&) {
  }
  return 0;
}
