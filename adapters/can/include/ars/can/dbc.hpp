#pragma once
/// A CAN database (Vector DBC) loaded at run time.
///
/// The IAC cars run revisions of the CAN1-INDY database that are not all public, so the layout
/// is read from the team's file rather than compiled in. The reader covers what a drive-by-wire
/// database uses: `BO_` messages, `SG_` signals (start bit, length, Intel `@1` / Motorola `@0`
/// byte order, sign, factor, offset, range, unit, receivers, the `M` / `mN` multiplexing
/// marks), `VAL_` value tables, `CM_` comments, `BA_DEF_` / `BA_DEF_DEF_` / `BA_` attributes
/// (of which `GenMsgCycleTime` gives a message's period) and `SIG_VALTYPE_` (IEEE float
/// signals). Statements it has no use for (`NS_`, `BS_`, `BU_`, `VAL_TABLE_`, `BO_TX_BU_`,
/// `EV_`, ...) are parsed past and counted in Database::skipped, never silently.
///
/// Every fault throws DbcError naming the file, the line and what is wrong; a signal that does
/// not fit its message's DLC, two signals that overlap outside multiplexing, and a duplicate
/// message id or name are faults, since a codec built on them would write wrong bits.
#include <cstdint>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "ars/can/frame.hpp"

namespace ars::can {

/// A fault in a DBC file (a SourceError: "file:line: fault").
class DbcError : public SourceError {
 public:
  using SourceError::SourceError;
};

enum class ByteOrder : std::uint8_t {
  Intel,     ///< `@1`: little endian, the start bit is the least significant bit
  Motorola,  ///< `@0`: big endian, the start bit is the most significant bit (DBC "sawtooth" numbering)
};

enum class ValueType : std::uint8_t {
  Integer,  ///< raw bits are an (un)signed integer, physical = raw * factor + offset
  Float32,  ///< `SIG_VALTYPE_ ... : 1`, 32 raw bits are an IEEE single
  Float64,  ///< `SIG_VALTYPE_ ... : 2`, 64 raw bits are an IEEE double
};

struct Signal {
  std::string name;
  std::uint16_t start_bit = 0;  ///< DBC start bit [bit]
  std::uint16_t length = 1;     ///< [bit], 1..64
  ByteOrder order = ByteOrder::Intel;
  bool is_signed = false;
  ValueType value_type = ValueType::Integer;
  double factor = 1.0;          ///< physical units per raw count
  double offset = 0.0;          ///< [physical unit]
  double minimum = 0.0;         ///< DBC range [physical unit]; minimum == maximum means "none given"
  double maximum = 0.0;
  std::string unit;
  std::vector<std::string> receivers;
  bool is_multiplexer = false;               ///< `M`: selects the multiplexed group
  std::optional<std::uint32_t> mux_value;    ///< `mN`: present only when the multiplexer reads N
  std::vector<std::pair<std::int64_t, std::string>> value_table;  ///< `VAL_` entries
  std::string comment;
  std::size_t line = 0;  ///< where the signal is defined in its file

  /// Whether the DBC gave a range (many databases write [0|0] for "none").
  [[nodiscard]] bool has_range() const { return minimum < maximum; }
};

struct Message {
  std::uint32_t id = 0;         ///< identifier without the DBC's extended-frame bit 31
  bool extended = false;        ///< 29-bit identifier (bit 31 set in the file)
  bool pseudo = false;          ///< Vector's VECTOR__INDEPENDENT_SIG_MSG holder, never on a bus
  std::string name;
  std::uint8_t dlc = 0;         ///< [bytes], 0..8
  std::string transmitter;
  std::vector<Signal> signals;
  std::optional<double> cycle_time;  ///< period from `BA_ "GenMsgCycleTime"` [s]
  std::string comment;
  std::size_t line = 0;

  [[nodiscard]] const Signal* find_signal(std::string_view n) const;
};

struct Database {
  std::string file;      ///< where it was read from (for messages)
  std::string version;
  std::vector<Message> messages;
  /// Statements read past without use, by keyword (`NS_`, `BU_`, `BA_DEF_`, ...), with counts.
  std::map<std::string, std::size_t> skipped;

  [[nodiscard]] const Message* find(std::uint32_t id, bool extended = false) const;
  [[nodiscard]] const Message* find(std::string_view name) const;
  /// As find(name), but throws std::out_of_range naming the message and the file when absent.
  [[nodiscard]] const Message& at(std::string_view name) const;
};

/// Limits of a read: a file past them is refused with a DbcError, before it is parsed.
struct DbcReadSettings {
  std::size_t max_file_bytes = 16u << 20;  ///< [bytes] (CAN1-INDY-V14 is 23 kB)
  std::size_t max_messages = 4096;         ///< [-] (an 11-bit bus has 2048 ids)
  std::size_t max_signals_per_message = 64;///< [-] (8 bytes hold at most 64 one-bit signals)
  std::size_t max_string = 64u << 10;      ///< characters in one quoted string [-]
};

/// Parses DBC text; `file` names it in errors.
[[nodiscard]] Database parse_dbc(std::string_view text, const std::string& file = "dbc",
                                 const DbcReadSettings& s = {});
/// Reads and parses a DBC file; refuses what is not a regular file or is over the size limit.
[[nodiscard]] Database load_dbc(const std::string& path, const DbcReadSettings& s = {});

}  // namespace ars::can
