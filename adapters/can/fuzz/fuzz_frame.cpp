// libFuzzer target: candump -L lines and frame decoding. The input is read as log text, and its
// first bytes as a raw frame fed to the DBW report decoder and to every message codec of
// CAN1-INDY-V14 (when ../shared is present; a built-in fixture otherwise).
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "ars/can/codec.hpp"
#include "ars/can/dbc.hpp"
#include "ars/can/dbw.hpp"
#include "ars/can/frame.hpp"

namespace {
struct World {
  ars::can::Database db;
  std::vector<ars::can::MessageCodec> codecs;
  std::unique_ptr<ars::can::ReportDecoder> reports;
};
World& world() {
  static World w = [] {
    World x;
    const std::string indy = std::string(ARS_SHARED_DATA_DIR) + "/can/CAN1-INDY-V14.dbc";
    if (std::filesystem::exists(indy)) {
      x.db = ars::can::load_dbc(indy);
    } else {
      x.db = ars::can::parse_dbc("BO_ 100 m: 8 E\n SG_ a : 0|12@1- (0.5,1) [0|0] \"\" E\n SG_ b : 23|9@0+ (1,0) [0|0] \"\" E\n", "fixture");
    }
    for (const auto& m : x.db.messages)
      if (!m.pseudo) x.codecs.emplace_back(m);
    if (x.db.find("steering_report")) x.reports = std::make_unique<ars::can::ReportDecoder>(x.db, ars::can::DbwSettings{});
    return x;
  }();
  return w;
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  World& w = world();
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    std::istringstream in(text);
    (void)ars::can::read_log(in, "fuzz.log");
  } catch (const ars::can::LogError&) {
  }
  if (size < 6) return 0;
  ars::can::CanFrame f;
  std::uint32_t id;
  std::memcpy(&id, data, 4);
  f.extended = (id & 0x80000000u) != 0;
  f.id = id & (f.extended ? ars::can::kMaxExtendedId : 0x7FFu);
  f.remote = (data[4] & 1) != 0;
  f.len = std::uint8_t(data[5] % 9);
  for (std::size_t i = 0; i < 8 && 6 + i < size; ++i) f.data[i] = data[6 + i];
  if (w.reports) (void)w.reports->decode(f, 0.0);
  double v[64];
  for (const auto& mc : w.codecs) {
    f.id = mc.message().id;  // each codec sees the payload as its own message
    f.extended = mc.message().extended;
    (void)mc.decode(f, std::span<double>(v, mc.size()));
  }
  return 0;
}
