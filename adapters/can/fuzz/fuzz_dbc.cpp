// libFuzzer target: the DBC reader, and every codec built on what it accepts. Any input may be
// refused with DbcError; nothing may crash, leak, hang or read out of bounds, and a database the
// reader accepts must code every message it holds.
#include <cstddef>
#include <cstdint>
#include <string_view>
#include <vector>

#include "ars/can/codec.hpp"
#include "ars/can/dbc.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  ars::can::Database db;
  try {
    db = ars::can::parse_dbc(text, "fuzz.dbc");
  } catch (const ars::can::DbcError&) {
    return 0;
  }
  std::vector<double> v;
  for (const auto& m : db.messages) {
    if (m.pseudo) continue;
    const ars::can::MessageCodec mc(m);  // an accepted message must be codable: no throw here
    v.assign(mc.size(), 0.0);
    ars::can::CanFrame f;
    for (std::size_t i = 0; i < mc.size(); ++i) v[i] = 0.5 * (mc.signal(i).min() + mc.signal(i).max());
    (void)mc.encode(v, f);
    (void)mc.decode(f, v);
  }
  return 0;
}
