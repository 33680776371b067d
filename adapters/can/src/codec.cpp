#include "ars/can/codec.hpp"

#include <bit>
#include <cmath>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <string>

namespace ars::can {
namespace {

/// Next bit of a field, walking from the LSB for Intel and from the MSB for Motorola.
std::uint16_t motorola_next(std::uint16_t b) { return (b % 8 == 0) ? static_cast<std::uint16_t>(b + 15) : static_cast<std::uint16_t>(b - 1); }

}  // namespace

std::vector<std::uint16_t> field_bits(std::uint16_t start, std::uint16_t length, ByteOrder order, std::size_t dlc) {
  std::vector<std::uint16_t> bits;
  const std::size_t n_bits = 8 * dlc;
  if (length == 0 || length > 64) return bits;
  bits.reserve(length);
  if (order == ByteOrder::Intel) {
    if (std::size_t(start) + length > n_bits) return {};
    for (int i = length - 1; i >= 0; --i) bits.push_back(static_cast<std::uint16_t>(start + i));
  } else {
    std::uint16_t b = start;
    for (int i = 0; i < length; ++i) {
      if (b >= n_bits) return {};
      bits.push_back(b);
      if (i + 1 < length) b = motorola_next(b);
    }
  }
  return bits;
}

std::uint64_t extract_bits(const std::uint8_t* data, std::uint16_t start, std::uint16_t length, ByteOrder order) {
  std::uint64_t raw = 0;
  if (order == ByteOrder::Intel) {
    for (int i = 0; i < length; ++i) {
      const int b = start + i;
      raw |= std::uint64_t((data[b / 8] >> (b % 8)) & 1u) << i;
    }
  } else {
    std::uint16_t b = start;
    for (int i = 0; i < length; ++i) {
      raw = (raw << 1) | ((data[b / 8] >> (b % 8)) & 1u);
      b = motorola_next(b);
    }
  }
  return raw;
}

void insert_bits(std::uint8_t* data, std::uint16_t start, std::uint16_t length, ByteOrder order, std::uint64_t raw) {
  auto put = [&](int b, unsigned v) {
    const auto mask = static_cast<std::uint8_t>(1u << (b % 8));
    data[b / 8] = static_cast<std::uint8_t>(v ? (data[b / 8] | mask) : (data[b / 8] & ~mask));
  };
  if (order == ByteOrder::Intel) {
    for (int i = 0; i < length; ++i) put(start + i, unsigned((raw >> i) & 1u));
  } else {
    std::uint16_t b = start;
    for (int i = length - 1; i >= 0; --i) {
      put(b, unsigned((raw >> i) & 1u));
      b = motorola_next(b);
    }
  }
}

namespace {

std::pair<std::int64_t, std::int64_t> raw_range(const Signal& s) {
  if (s.length >= 64) {
    return s.is_signed ? std::pair{std::numeric_limits<std::int64_t>::min(), std::numeric_limits<std::int64_t>::max()}
                       : std::pair{std::int64_t(0), std::numeric_limits<std::int64_t>::max()};  // see decode_raw
  }
  if (s.is_signed) {
    const std::int64_t half = std::int64_t(1) << (s.length - 1);
    return {-half, half - 1};
  }
  return {0, static_cast<std::int64_t>((std::uint64_t(1) << s.length) - 1)};
}

}  // namespace

std::pair<double, double> physical_range(const Signal& s) {
  double lo = -std::numeric_limits<double>::max(), hi = std::numeric_limits<double>::max();
  if (s.value_type == ValueType::Float32) {
    lo = -double(std::numeric_limits<float>::max());
    hi = double(std::numeric_limits<float>::max());
  } else if (s.value_type == ValueType::Integer) {
    const auto [rmin, rmax] = raw_range(s);
    const double a = double(rmin) * s.factor + s.offset, b = double(rmax) * s.factor + s.offset;
    lo = std::min(a, b);
    hi = std::max(a, b);
  }
  if (s.has_range()) {
    lo = std::max(lo, s.minimum);
    hi = std::min(hi, s.maximum);
  }
  return {lo, hi};
}

SignalCodec::SignalCodec(const Signal& s) : s_(&s) {
  const std::string who = "signal '" + s.name + "'";
  if (s.length == 0 || s.length > 64) throw std::invalid_argument(who + ": length " + std::to_string(s.length) + " is not in 1..64");
  if (s.value_type == ValueType::Float32 && s.length != 32) throw std::invalid_argument(who + ": a float32 signal must be 32 bits");
  if (s.value_type == ValueType::Float64 && s.length != 64) throw std::invalid_argument(who + ": a float64 signal must be 64 bits");
  if (!std::isfinite(s.factor) || s.factor == 0.0 || !std::isfinite(s.offset))
    throw std::invalid_argument(who + ": factor must be finite and non-zero, offset finite");
  std::tie(raw_min_, raw_max_) = raw_range(s);
  std::tie(lo_, hi_) = physical_range(s);
  if (!(lo_ <= hi_))
    throw std::invalid_argument(who + ": its DBC range [" + std::to_string(s.minimum) + ", " + std::to_string(s.maximum) +
                                "] and the values its bits can carry do not overlap");
}

std::int64_t SignalCodec::decode_raw(const std::uint8_t* data) const {
  const std::uint64_t raw = extract_bits(data, s_->start_bit, s_->length, s_->order);
  if (s_->is_signed && s_->length < 64) {
    const std::uint64_t sign = std::uint64_t(1) << (s_->length - 1);
    return static_cast<std::int64_t>((raw ^ sign) - sign);  // sign extension without UB
  }
  return static_cast<std::int64_t>(raw);  // a 64-bit unsigned field above 2^63 reads as its two's complement
}

double SignalCodec::decode(const std::uint8_t* data) const {
  if (s_->value_type == ValueType::Float32) {
    const auto bits = static_cast<std::uint32_t>(extract_bits(data, s_->start_bit, 32, s_->order));
    return double(std::bit_cast<float>(bits));
  }
  if (s_->value_type == ValueType::Float64) return std::bit_cast<double>(extract_bits(data, s_->start_bit, 64, s_->order));
  return double(decode_raw(data)) * s_->factor + s_->offset;
}

EncodeStatus SignalCodec::encode(double physical, std::uint8_t* data) const {
  if (!std::isfinite(physical)) return EncodeStatus::NonFinite;
  EncodeStatus st = EncodeStatus::Ok;
  if (physical < lo_ || physical > hi_) {
    physical = std::min(std::max(physical, lo_), hi_);
    st = EncodeStatus::Clamped;
  }
  if (s_->value_type == ValueType::Float32) {
    insert_bits(data, s_->start_bit, 32, s_->order, std::bit_cast<std::uint32_t>(float(physical)));
    return st;
  }
  if (s_->value_type == ValueType::Float64) {
    insert_bits(data, s_->start_bit, 64, s_->order, std::bit_cast<std::uint64_t>(physical));
    return st;
  }
  const double r = std::nearbyint((physical - s_->offset) / s_->factor);
  // The range is closed, so rounding can only step past it by one count at an end.
  std::int64_t raw;
  if (r <= double(raw_min_)) raw = raw_min_;
  else if (r >= double(raw_max_)) raw = raw_max_;
  else raw = static_cast<std::int64_t>(r);
  insert_bits(data, s_->start_bit, s_->length, s_->order, static_cast<std::uint64_t>(raw));
  return st;
}

EncodeStatus SignalCodec::encode_raw(std::int64_t raw, std::uint8_t* data) const {
  EncodeStatus st = EncodeStatus::Ok;
  if (raw < raw_min_ || raw > raw_max_) {
    raw = std::min(std::max(raw, raw_min_), raw_max_);
    st = EncodeStatus::Clamped;
  }
  insert_bits(data, s_->start_bit, s_->length, s_->order, static_cast<std::uint64_t>(raw));
  return st;
}

MessageCodec::MessageCodec(const Message& m) : m_(&m) {
  if (m.pseudo) throw std::invalid_argument("message '" + m.name + "' holds independent signals and is never sent");
  if (m.dlc > kMaxDataBytes) throw std::invalid_argument("message '" + m.name + "': DLC over 8");
  codecs_.reserve(m.signals.size());
  for (std::size_t i = 0; i < m.signals.size(); ++i) {
    codecs_.emplace_back(m.signals[i]);
    if (m.signals[i].is_multiplexer) mux_index_ = int(i);
  }
}

std::size_t MessageCodec::index(std::string_view signal_name) const {
  for (std::size_t i = 0; i < m_->signals.size(); ++i)
    if (m_->signals[i].name == signal_name) return i;
  throw std::out_of_range("message '" + m_->name + "' has no signal '" + std::string(signal_name) + "'");
}

DecodeStatus MessageCodec::decode(const CanFrame& f, std::span<double> out, std::uint64_t* active) const {
  if (f.id != m_->id || f.extended != m_->extended) return DecodeStatus::WrongId;
  if (f.remote || f.error) return DecodeStatus::RemoteOrError;
  if (f.len != m_->dlc) return DecodeStatus::WrongLength;
  std::int64_t mux = -1;
  if (mux_index_ >= 0) mux = codecs_[std::size_t(mux_index_)].decode_raw(f.data.data());
  std::uint64_t mask = 0;
  const std::size_t n = std::min(out.size(), codecs_.size());
  for (std::size_t i = 0; i < n; ++i) {
    const auto& mv = m_->signals[i].mux_value;
    if (mv && std::int64_t(*mv) != mux) {
      out[i] = 0.0;
      continue;
    }
    out[i] = codecs_[i].decode(f.data.data());
    mask |= std::uint64_t(1) << i;
  }
  if (active) *active = mask;
  return DecodeStatus::Ok;
}

EncodeReport MessageCodec::encode(std::span<const double> values, CanFrame& f) const {
  EncodeReport rep;
  const std::size_t n = std::min(values.size(), codecs_.size());
  for (std::size_t i = 0; i < n; ++i)
    if (!std::isfinite(values[i])) ++rep.non_finite;
  if (rep.non_finite > 0 || n < codecs_.size()) {
    rep.non_finite += std::uint32_t(codecs_.size() - n);  // a missing value is no value
    return rep;
  }
  CanFrame g;
  g.id = m_->id;
  g.extended = m_->extended;
  g.len = m_->dlc;
  std::int64_t mux = -1;
  if (mux_index_ >= 0) {
    if (codecs_[std::size_t(mux_index_)].encode(values[std::size_t(mux_index_)], g.data.data()) == EncodeStatus::Clamped) ++rep.clamped;
    mux = codecs_[std::size_t(mux_index_)].decode_raw(g.data.data());
  }
  for (std::size_t i = 0; i < n; ++i) {
    if (int(i) == mux_index_) continue;
    const auto& mv = m_->signals[i].mux_value;
    if (mv && std::int64_t(*mv) != mux) continue;
    if (codecs_[i].encode(values[i], g.data.data()) == EncodeStatus::Clamped) ++rep.clamped;
  }
  f = g;
  return rep;
}

}  // namespace ars::can
