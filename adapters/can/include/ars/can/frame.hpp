#pragma once
/// Classic CAN frames and the can-utils `candump -L` log format.
///
/// A frame is the payload of Linux's `struct can_frame` without the kernel header: the
/// transports (transport.hpp) convert at the socket. The log format is can-utils' "log file"
/// format, one frame per line: `(SECONDS.MICROS) IFACE ID#DATA`, ID in 3 hex digits for an
/// 11-bit frame and 8 for a 29-bit one, `ID#R` for a remote request. CAN FD lines (`ID##...`)
/// are refused with their line number: the IAC car's CAN1 bus is classic CAN.
#include <array>
#include <cstdint>
#include <iosfwd>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace ars::can {

inline constexpr std::uint32_t kMaxStandardId = 0x7FF;      ///< 11-bit identifier range
inline constexpr std::uint32_t kMaxExtendedId = 0x1FFFFFFF; ///< 29-bit identifier range
inline constexpr std::size_t kMaxDataBytes = 8;              ///< classic CAN payload [bytes]

struct CanFrame {
  std::uint32_t id = 0;     ///< identifier without flags (11 or 29 bits)
  bool extended = false;    ///< 29-bit identifier
  bool remote = false;      ///< remote transmission request (no data)
  bool error = false;       ///< error frame reported by the controller
  std::uint8_t len = 0;     ///< payload length [bytes], 0..8
  std::array<std::uint8_t, kMaxDataBytes> data{};

  /// Whether the fields are in range (id fits its width, len <= 8).
  [[nodiscard]] bool valid() const {
    return len <= kMaxDataBytes && id <= (extended ? kMaxExtendedId : kMaxStandardId);
  }
  friend bool operator==(const CanFrame& a, const CanFrame& b) {
    if (a.id != b.id || a.extended != b.extended || a.remote != b.remote || a.error != b.error || a.len != b.len)
      return false;
    for (std::size_t i = 0; i < a.len && i < kMaxDataBytes; ++i)
      if (a.data[i] != b.data[i]) return false;
    return true;
  }
};

/// One line of a candump log: the receive time, the interface name and the frame.
struct LoggedFrame {
  double t = 0.0;           ///< receive time [s] (the log's clock, usually Unix time)
  std::string iface;        ///< interface name, e.g. "can0"
  CanFrame frame;
};

/// A fault in a file the adapter reads: what() is "source:line: fault" (line 0: the file itself).
class SourceError : public std::runtime_error {
 public:
  SourceError(const std::string& source, std::size_t line, const std::string& what)
      : std::runtime_error(source + ":" + std::to_string(line) + ": " + what), line_(line) {}
  [[nodiscard]] std::size_t line() const { return line_; }

 private:
  std::size_t line_;
};

/// A malformed candump log line.
class LogError : public SourceError {
 public:
  using SourceError::SourceError;
};

/// Parses one `candump -L` line. Throws LogError (with `source` and `line_no`) on any fault:
/// missing parentheses, a bad time, an identifier of the wrong width or out of range, odd or
/// non-hex data, more than 8 bytes, CAN FD, trailing characters.
[[nodiscard]] LoggedFrame parse_log_line(std::string_view line, const std::string& source = "log",
                                         std::size_t line_no = 1);

/// Formats a frame as a `candump -L` line (no newline), microseconds in the time stamp.
[[nodiscard]] std::string format_log_line(const LoggedFrame& f);

/// Limits of a log read: a log is refused, not read, when it breaks them.
struct LogReadSettings {
  std::size_t max_frames = 10'000'000;  ///< frames per file [-], 1..1e8
  std::size_t max_line = 256;           ///< characters per line [-] (a classic line is < 64)
};

/// Reads a whole candump log; blank lines are skipped, any other bad line throws LogError.
[[nodiscard]] std::vector<LoggedFrame> read_log(std::istream& in, const std::string& source,
                                                const LogReadSettings& s = {});
/// As read_log on a file; refuses a path that is not a regular file (a FIFO, a device).
[[nodiscard]] std::vector<LoggedFrame> read_log_file(const std::string& path, const LogReadSettings& s = {});

}  // namespace ars::can
