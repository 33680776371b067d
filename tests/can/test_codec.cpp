// The signal codec against frames computed by hand from the DBC bit-numbering rules, and against
// an independent reference: the field read as one 64-bit integer (little endian for Intel, big
// endian for Motorola), which is how the DBC convention is usually stated.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>
#include <random>

#include "ars/can/codec.hpp"
#include "can_test_util.hpp"

using namespace ars::can;

namespace {

Signal make(std::uint16_t start, std::uint16_t len, ByteOrder o, bool is_signed, double factor = 1.0, double offset = 0.0,
            double mn = 0.0, double mx = 0.0) {
  Signal s;
  s.name = "x";
  s.start_bit = start;
  s.length = len;
  s.order = o;
  s.is_signed = is_signed;
  s.factor = factor;
  s.offset = offset;
  s.minimum = mn;
  s.maximum = mx;
  return s;
}

/// Reference: Intel fields are bits start.. of the little-endian 64-bit word; a Motorola field
/// whose MSB is DBC bit `start` begins at big-endian position 8 * (start / 8) + 7 - start % 8.
std::uint64_t reference_raw(const std::uint8_t* d, const Signal& s) {
  const std::uint64_t mask = s.length == 64 ? ~0ull : ((1ull << s.length) - 1);
  if (s.order == ByteOrder::Intel) {
    std::uint64_t le = 0;
    for (int i = 7; i >= 0; --i) le = (le << 8) | d[i];
    return (le >> s.start_bit) & mask;
  }
  std::uint64_t be = 0;
  for (int i = 0; i < 8; ++i) be = (be << 8) | d[i];
  const int msb = 8 * (s.start_bit / 8) + 7 - s.start_bit % 8;
  return (be >> (64 - (msb + s.length))) & mask;
}

}  // namespace

TEST_CASE("codec: hand-computed Intel and Motorola frames", "[can][codec]") {
  std::uint8_t d[8] = {};
  SECTION("Intel 16 bits at bit 0: 0x1234 is bytes 34 12") {
    const Signal s = make(0, 16, ByteOrder::Intel, false);
    REQUIRE(SignalCodec(s).encode(double(0x1234), d) == EncodeStatus::Ok);
    CHECK(d[0] == 0x34);
    CHECK(d[1] == 0x12);
  }
  SECTION("Intel signed 12 bits at bit 12: -1 fills bits 12..23") {
    const Signal s = make(12, 12, ByteOrder::Intel, true);
    REQUIRE(SignalCodec(s).encode(-1.0, d) == EncodeStatus::Ok);
    CHECK(d[1] == 0xF0);
    CHECK(d[2] == 0xFF);
    CHECK(d[0] == 0x00);
    CHECK(d[3] == 0x00);
    CHECK(SignalCodec(s).decode(d) == -1.0);
  }
  SECTION("Motorola 16 bits with MSB at bit 7: big-endian bytes 12 34") {
    const Signal s = make(7, 16, ByteOrder::Motorola, false);
    REQUIRE(SignalCodec(s).encode(double(0x1234), d) == EncodeStatus::Ok);
    CHECK(d[0] == 0x12);
    CHECK(d[1] == 0x34);
  }
  SECTION("Motorola 16 bits at bit 29 (pt_report_1 engine_speed_rpm): 0x8001") {
    // MSB at byte 3 bit 5, then bits 4..0 of byte 3, all of byte 4, bits 7..6 of byte 5.
    const Signal s = make(29, 16, ByteOrder::Motorola, false);
    REQUIRE(SignalCodec(s).encode(double(0x8001), d) == EncodeStatus::Ok);
    CHECK(d[3] == 0x20);
    CHECK(d[4] == 0x00);
    CHECK(d[5] == 0x40);
    CHECK(SignalCodec(s).decode(d) == double(0x8001));
  }
  SECTION("Motorola 3 bits at bit 61 (gear_shift_status): 5 is byte 7 = 0x28") {
    const Signal s = make(61, 3, ByteOrder::Motorola, false);
    REQUIRE(SignalCodec(s).encode(5.0, d) == EncodeStatus::Ok);
    CHECK(d[7] == 0x28);
  }
  SECTION("factor 0.1: 123.4 km/h is raw 1234 = bytes D2 04") {
    const Signal s = make(0, 16, ByteOrder::Intel, false, 0.1);
    REQUIRE(SignalCodec(s).encode(123.4, d) == EncodeStatus::Ok);
    CHECK(d[0] == 0xD2);
    CHECK(d[1] == 0x04);
    CHECK(SignalCodec(s).decode(d) == Approx(123.4).margin(1e-9));
  }
  SECTION("offset -100, factor 0.1 (tyre temperatures): 20 degC is raw 1200") {
    const Signal s = make(7, 16, ByteOrder::Motorola, false, 0.1, -100.0, -100.0, 6453.5);
    REQUIRE(SignalCodec(s).encode(20.0, d) == EncodeStatus::Ok);
    CHECK(d[0] == 0x04);  // 1200 = 0x04B0
    CHECK(d[1] == 0xB0);
  }
}

TEST_CASE("codec: out of range is clamped to what the bits carry, never wrapped; NaN writes nothing", "[can][codec]") {
  // steering_motor_ang_cmd: 11 bits signed, factor 0.5. The DBC writes [-1024|1023] (raw units),
  // wider than the field's [-512, 511.5] deg: the intersection is the range.
  const Signal s = make(0, 11, ByteOrder::Intel, true, 0.5, 0.0, -1024, 1023);
  const SignalCodec c(s);
  CHECK(c.min() == -512.0);
  CHECK(c.max() == 511.5);
  std::uint8_t d[8] = {};
  CHECK(c.encode(600.0, d) == EncodeStatus::Clamped);
  CHECK(c.decode(d) == 511.5);  // a wrapped 600 would read as -424
  CHECK(c.encode(-1e9, d) == EncodeStatus::Clamped);
  CHECK(c.decode(d) == -512.0);
  std::uint8_t before[8];
  std::memcpy(before, d, 8);
  CHECK(c.encode(std::nan(""), d) == EncodeStatus::NonFinite);
  CHECK(c.encode(INFINITY, d) == EncodeStatus::NonFinite);
  CHECK(std::memcmp(before, d, 8) == 0);
  // A DBC range inside the field's: acc_pedal_cmd [-150|655.35] on 16 bits signed at 0.01.
  const SignalCodec acc(make(0, 16, ByteOrder::Intel, true, 0.01, 0.0, -150, 655.35));
  CHECK(acc.min() == -150.0);
  CHECK(acc.max() == Approx(327.67));
  // A range that the bits cannot reach is refused.
  CHECK_THROWS_AS(SignalCodec(make(0, 4, ByteOrder::Intel, false, 1.0, 0.0, 100, 200)), std::invalid_argument);
}

TEST_CASE("codec: random fields agree with the 64-bit-word reference and leave other bits alone", "[can][codec]") {
  std::mt19937_64 rng(7);
  for (int trial = 0; trial < 4000; ++trial) {
    const bool intel = rng() % 2;
    const auto len = std::uint16_t(1 + rng() % 64);
    std::uint16_t start;
    if (intel) {
      start = std::uint16_t(rng() % (65 - len));
    } else {
      // Any MSB position whose field stays inside the 8 bytes.
      while (true) {
        start = std::uint16_t(rng() % 64);
        if (!field_bits(start, len, ByteOrder::Motorola, 8).empty()) break;
      }
    }
    const Signal s = make(start, len, intel ? ByteOrder::Intel : ByteOrder::Motorola, rng() % 2);
    const SignalCodec c(s);
    std::uint8_t d[8], before[8];
    for (auto& b : d) b = std::uint8_t(rng());
    std::memcpy(before, d, 8);
    const std::uint64_t mask = len == 64 ? ~0ull : ((1ull << len) - 1);
    const std::uint64_t raw = rng() & mask;
    insert_bits(d, start, len, s.order, raw);
    REQUIRE(reference_raw(d, s) == raw);
    REQUIRE(extract_bits(d, start, len, s.order) == raw);
    // Exactly the field's bits may differ.
    const auto bits = field_bits(start, len, s.order, 8);
    REQUIRE(bits.size() == len);
    std::uint8_t field_mask[8] = {};
    for (auto b : bits) field_mask[b / 8] = std::uint8_t(field_mask[b / 8] | (1u << (b % 8)));
    for (int i = 0; i < 8; ++i) REQUIRE(((d[i] ^ before[i]) & ~field_mask[i]) == 0);
    if (len < 64) {
      const std::uint64_t span = std::uint64_t(c.raw_max()) - std::uint64_t(c.raw_min()) + 1;  // <= 2^63 here
      const auto r = std::int64_t(std::uint64_t(c.raw_min()) + rng() % span);
      REQUIRE(c.encode_raw(r, d) == EncodeStatus::Ok);
      REQUIRE(c.decode_raw(d) == r);
    }
  }
}

TEST_CASE("codec: every signal of CAN1-INDY-V14 round-trips encode -> decode", "[can][codec][indy]") {
  const Database* db = ars_test::indy_dbc();
  if (!db) {
    WARN("../shared/data/can/CAN1-INDY-V14.dbc absent: skipped");
    return;
  }
  std::mt19937_64 rng(11);
  std::size_t n_signals = 0;
  for (const Message& m : db->messages) {
    if (m.pseudo) continue;  // VECTOR__INDEPENDENT_SIG_MSG: signals parked outside any frame
    const MessageCodec mc(m);
    for (int trial = 0; trial < 50; ++trial) {
      std::vector<double> v(mc.size()), back(mc.size());
      for (std::size_t i = 0; i < mc.size(); ++i) {
        const SignalCodec& sc = mc.signal(i);
        const double lo = sc.min(), hi = sc.max();
        v[i] = lo + (hi - lo) * std::uniform_real_distribution<double>(0.0, 1.0)(rng);
      }
      CanFrame f;
      const EncodeReport rep = mc.encode(v, f);
      REQUIRE(rep.non_finite == 0);
      REQUIRE(rep.clamped == 0);
      REQUIRE(f.id == m.id);
      REQUIRE(f.len == m.dlc);
      REQUIRE(mc.decode(f, back) == DecodeStatus::Ok);
      for (std::size_t i = 0; i < mc.size(); ++i) {
        // One raw count is |factor|; rounding to the nearest count errs by half of it.
        INFO(m.name << "." << m.signals[i].name << " = " << v[i]);
        REQUIRE(std::abs(back[i] - v[i]) <= 0.5 * std::abs(m.signals[i].factor) * (1 + 1e-9) + 1e-9 * std::abs(v[i]));
      }
    }
    n_signals += m.signals.size();
  }
  CHECK(n_signals == 179);  // the 189 signal lines less the 10 of the independent-signal holder
}
