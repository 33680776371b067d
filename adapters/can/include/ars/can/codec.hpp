#pragma once
/// Packing and unpacking of DBC signals in classic CAN frames.
///
/// Bit numbering (Vector's DBC convention): bit b of the frame is bit b % 8 of byte b / 8, bit 0
/// the least significant. An Intel (`@1`) signal occupies bits start .. start + length - 1, its
/// LSB at `start`. A Motorola (`@0`) signal starts at its MSB, `start`, and continues toward
/// lower bits in that byte, then from bit 7 of the next byte: the "sawtooth" order.
///
/// Encoding never wraps: a physical value outside what the signal can carry is clamped to the
/// intersection of the DBC range (when one is given) and the raw range, and reported as
/// Clamped; a NaN or infinity is refused (NonFinite) and leaves the frame unchanged, so that it
/// cannot reach an actuator as a wrong bit pattern.
#include <cstdint>
#include <span>
#include <string_view>
#include <utility>
#include <vector>

#include "ars/can/dbc.hpp"
#include "ars/can/frame.hpp"

namespace ars::can {

/// Raw bits of a field; `data` must hold the bytes the field touches (checked by the caller).
[[nodiscard]] std::uint64_t extract_bits(const std::uint8_t* data, std::uint16_t start, std::uint16_t length,
                                         ByteOrder order);
/// Writes the low `length` bits of `raw` into the field; the other bits of `data` are kept.
void insert_bits(std::uint8_t* data, std::uint16_t start, std::uint16_t length, ByteOrder order, std::uint64_t raw);
/// The frame bits (b = 8 * byte + bit) a field occupies, most significant first. Empty when the
/// field does not fit in `dlc` bytes.
[[nodiscard]] std::vector<std::uint16_t> field_bits(std::uint16_t start, std::uint16_t length, ByteOrder order,
                                                    std::size_t dlc);

/// The physical interval a signal can carry: the raw range through factor and offset,
/// intersected with the DBC range when one is given. `first > second` when they do not meet.
[[nodiscard]] std::pair<double, double> physical_range(const Signal& s);

enum class EncodeStatus : std::uint8_t { Ok, Clamped, NonFinite };

/// One signal's codec, with its ranges precomputed.
class SignalCodec {
 public:
  /// Throws std::invalid_argument when the signal cannot be coded (length 0 or > 64, a float
  /// of the wrong length, a zero factor, an empty physical range).
  explicit SignalCodec(const Signal& s);

  [[nodiscard]] double decode(const std::uint8_t* data) const;
  [[nodiscard]] std::int64_t decode_raw(const std::uint8_t* data) const;  ///< sign-extended raw value
  /// Writes `physical`; see the file comment on clamping and non-finite values.
  EncodeStatus encode(double physical, std::uint8_t* data) const;
  /// Writes a raw integer, clamped to the field's raw range (a counter, an enumeration).
  EncodeStatus encode_raw(std::int64_t raw, std::uint8_t* data) const;

  [[nodiscard]] double min() const { return lo_; }  ///< least value encode() writes [physical unit]
  [[nodiscard]] double max() const { return hi_; }  ///< greatest value encode() writes [physical unit]
  [[nodiscard]] std::int64_t raw_min() const { return raw_min_; }
  [[nodiscard]] std::int64_t raw_max() const { return raw_max_; }
  [[nodiscard]] const Signal& signal() const { return *s_; }

 private:
  const Signal* s_;
  double lo_, hi_;
  std::int64_t raw_min_, raw_max_;
};

enum class DecodeStatus : std::uint8_t {
  Ok,
  WrongId,        ///< the frame is not this message
  WrongLength,    ///< the frame's length is not the message's DLC
  RemoteOrError,  ///< a remote request or an error frame carries no signals
};

/// What an encode did to the values it was given.
struct EncodeReport {
  std::uint32_t clamped = 0;     ///< signals clamped into their range
  std::uint32_t non_finite = 0;  ///< signals refused; the frame is not written when any is
};

/// A whole message's codec. Signals are addressed by index (resolve names once with index()).
class MessageCodec {
 public:
  /// Throws std::invalid_argument for a pseudo message, a DLC over 8 or a signal SignalCodec
  /// refuses. The codec keeps a pointer to `m`: the Database must outlive it.
  explicit MessageCodec(const Message& m);

  [[nodiscard]] const Message& message() const { return *m_; }
  [[nodiscard]] std::size_t size() const { return codecs_.size(); }
  [[nodiscard]] const SignalCodec& signal(std::size_t i) const { return codecs_[i]; }
  /// Index of a signal; throws std::out_of_range naming the signal and the message.
  [[nodiscard]] std::size_t index(std::string_view signal_name) const;

  /// Decodes every signal into `out` (size() values, physical units). `active` gets bit i set
  /// when signal i is present (always, unless it is multiplexed and its group is not selected).
  DecodeStatus decode(const CanFrame& f, std::span<double> out, std::uint64_t* active = nullptr) const;
  /// Builds the frame from size() physical values. Multiplexed signals outside the group the
  /// multiplexer value selects are not written. No frame is written when any value is
  /// non-finite (the report says how many).
  EncodeReport encode(std::span<const double> values, CanFrame& f) const;

 private:
  const Message* m_;
  std::vector<SignalCodec> codecs_;
  int mux_index_ = -1;
};

}  // namespace ars::can
