#pragma once
/// @file bounded_io.hpp
/// Bounded readers for the text files ars takes from users (tracks, trajectories, logs,
/// parameter and scenario files). Whatever a path names, it is refused or read within a fixed
/// memory and time budget: only regular files are opened (a device such as /dev/zero, a FIFO or
/// a directory is refused by name, before anything is read), the file size is checked against a
/// limit before the first byte is read, and a line longer than its limit stops the read at the
/// limit instead of growing a string until the machine runs out. A UTF-8 byte-order mark, as
/// spreadsheet exports write it, is skipped. Setup-time only: these allocate and throw.
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <istream>
#include <sstream>
#include <string>
#include <system_error>

#include "ars/core/error.hpp"

namespace ars {

/// The budget of a parsed document tree (YAML), for the walks over it: yaml-cpp shares an
/// aliased node rather than copying it, so nested aliases (the "billion laughs") load small but
/// expand without end when walked. The deepest key ars reads is three levels down and a file has
/// a few hundred keys. The library's loaders (ars::io) and the DDS nodes' configs share it.
inline constexpr int kMaxDocumentDepth = 16;
inline constexpr std::size_t kMaxDocumentNodes = 100'000;

/// What one file may make a reader hold.
struct FileLimits {
  std::uintmax_t max_bytes = 64ull << 20;  ///< file size at most [bytes] (1 .. 2^31)
  std::size_t max_line_length = 1 << 16;   ///< characters per line at most (16 .. 2^24)
};

namespace detail {
inline void check_limits(const FileLimits& l) {
  if (l.max_bytes < 1 || l.max_bytes > (1ull << 31))
    throw InputError("FileLimits: max_bytes must be in [1, 2^31], got " + std::to_string(l.max_bytes));
  if (l.max_line_length < 16 || l.max_line_length > (1u << 24))
    throw InputError("FileLimits: max_line_length must be in [16, 2^24], got " + std::to_string(l.max_line_length));
}
}  // namespace detail

/// Opens `path` for reading; `what` names the file's role in the messages ("track file").
/// Refuses a missing path, anything that is not a regular file and a file over l.max_bytes.
[[nodiscard]] inline std::ifstream open_bounded(const std::filesystem::path& path, const std::string& what,
                                                const FileLimits& l = {}) {
  detail::check_limits(l);
  const std::string name = what + " '" + path.string() + "'";
  std::error_code ec;
  const auto st = std::filesystem::status(path, ec);
  if (ec || !std::filesystem::exists(st)) throw InputError("cannot open " + name + ": no such file");
  if (!std::filesystem::is_regular_file(st))
    throw InputError(name + " is not a regular file (a directory, device or FIFO is refused)");
  const std::uintmax_t size = std::filesystem::file_size(path, ec);
  if (ec) throw InputError("cannot read the size of " + name + ": " + ec.message());
  if (size > l.max_bytes)
    throw InputError(name + " has " + std::to_string(size) + " bytes; the limit is " + std::to_string(l.max_bytes));
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError("cannot open " + name);
  return in;
}

/// The whole text of `path`, within the limits of open_bounded (a leading UTF-8 BOM dropped).
[[nodiscard]] inline std::string read_bounded(const std::filesystem::path& path, const std::string& what,
                                              const FileLimits& l = {}) {
  std::ifstream in = open_bounded(path, what, l);
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw InputError("read error in " + what + " '" + path.string() + "'");
  std::string text = std::move(ss).str();
  if (text.size() > l.max_bytes)  // grew since the size check (a file being written)
    throw InputError(what + " '" + path.string() + "' grew past " + std::to_string(l.max_bytes) + " bytes while read");
  if (text.compare(0, 3, "\xEF\xBB\xBF") == 0) text.erase(0, 3);
  return text;
}

/// Reads lines with a cap on their length. A trailing CR is dropped (Windows line ends), and so
/// is a UTF-8 byte-order mark at the start of the first line.
class BoundedLines {
 public:
  BoundedLines(std::istream& in, std::size_t max_line_length) : in_(in), max_(max_line_length) {
    if (max_ < 16 || max_ > (1u << 24))
      throw InputError("BoundedLines: max_line_length must be in [16, 2^24], got " + std::to_string(max_));
  }

  /// The next line into `line`; false at the end of the input. `too_long()` tells whether it
  /// stopped at the cap (the rest of that line is not read: the caller reports the error).
  bool next(std::string& line) {
    line.clear();
    too_long_ = false;
    std::streambuf* sb = in_.rdbuf();
    if (sb == nullptr || !in_.good()) return false;
    bool any = false;
    for (;;) {
      const auto c = sb->sbumpc();
      if (c == std::char_traits<char>::eof()) {
        in_.setstate(std::ios::eofbit);
        break;
      }
      any = true;
      if (c == '\n') break;
      if (line.size() >= max_) {
        too_long_ = true;
        break;
      }
      line.push_back(static_cast<char>(c));
    }
    if (!any) return false;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (first_ && line.compare(0, 3, "\xEF\xBB\xBF") == 0) line.erase(0, 3);
    first_ = false;
    return true;
  }
  [[nodiscard]] bool too_long() const { return too_long_; }
  [[nodiscard]] std::size_t max_line_length() const { return max_; }

 private:
  std::istream& in_;
  std::size_t max_;
  bool first_ = true;
  bool too_long_ = false;
};

}  // namespace ars
