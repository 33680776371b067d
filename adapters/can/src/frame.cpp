#include "ars/can/frame.hpp"

#include "ars/core/bounded_io.hpp"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <istream>
#include <system_error>

namespace ars::can {
namespace {

int hex_value(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

}  // namespace

LoggedFrame parse_log_line(std::string_view line, const std::string& source, std::size_t line_no) {
  auto fail = [&](const std::string& what) -> LogError { return LogError(source, line_no, what); };
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  LoggedFrame out;
  std::size_t i = 0;
  auto skip_spaces = [&] {
    while (i < line.size() && (line[i] == ' ' || line[i] == '\t')) ++i;
  };
  skip_spaces();
  if (i >= line.size() || line[i] != '(') throw fail("expected '(' and a time stamp, as candump -L writes");
  const std::size_t close = line.find(')', i);
  if (close == std::string_view::npos) throw fail("the time stamp has no closing ')'");
  const std::string_view ts = line.substr(i + 1, close - i - 1);
  {
    double t = 0.0;
    const auto r = std::from_chars(ts.data(), ts.data() + ts.size(), t);
    if (r.ec != std::errc() || r.ptr != ts.data() + ts.size() || !std::isfinite(t) || t < 0.0)
      throw fail("bad time stamp '" + std::string(ts) + "' (seconds, non-negative)");
    out.t = t;
  }
  i = close + 1;
  skip_spaces();
  const std::size_t iface_begin = i;
  while (i < line.size() && line[i] != ' ' && line[i] != '\t') ++i;
  out.iface = std::string(line.substr(iface_begin, i - iface_begin));
  if (out.iface.empty() || out.iface.size() > 15) throw fail("missing or over-long interface name (at most 15 characters)");
  skip_spaces();
  const std::size_t hash = line.find('#', i);
  if (hash == std::string_view::npos) throw fail("expected ID#DATA");
  const std::string_view id = line.substr(i, hash - i);
  if (id.size() != 3 && id.size() != 8)
    throw fail("identifier '" + std::string(id) + "' must have 3 hex digits (11-bit) or 8 (29-bit)");
  std::uint32_t v = 0;
  for (char c : id) {
    const int h = hex_value(c);
    if (h < 0) throw fail("identifier '" + std::string(id) + "' is not hexadecimal");
    v = (v << 4) | std::uint32_t(h);
  }
  CanFrame& f = out.frame;
  if (id.size() == 8) {
    constexpr std::uint32_t kErrFlag = 0x20000000;  // CAN_ERR_FLAG as candump prints it
    f.error = (v & kErrFlag) != 0;
    f.extended = !f.error;
    v &= kMaxExtendedId;
  } else if (v > kMaxStandardId) {
    throw fail("identifier 0x" + std::string(id) + " is over the 11-bit range");
  }
  f.id = v;
  std::string_view rest = line.substr(hash + 1);
  while (!rest.empty() && (rest.back() == ' ' || rest.back() == '\t')) rest.remove_suffix(1);
  if (!rest.empty() && rest.front() == '#') throw fail("CAN FD frames (ID##...) are not supported on this classic-CAN bus");
  if (!rest.empty() && (rest.front() == 'R' || rest.front() == 'r')) {
    f.remote = true;
    rest.remove_prefix(1);
    if (!rest.empty()) {  // candump writes the requested length as one digit after R
      if (rest.size() != 1 || rest[0] < '0' || rest[0] > '8') throw fail("bad remote-request length '" + std::string(rest) + "'");
      f.len = std::uint8_t(rest[0] - '0');
    }
    return out;
  }
  if (rest.size() % 2 != 0) throw fail("data '" + std::string(rest) + "' has an odd number of hex digits");
  if (rest.size() / 2 > kMaxDataBytes) throw fail("data has " + std::to_string(rest.size() / 2) + " bytes; classic CAN carries at most 8");
  for (std::size_t k = 0; k < rest.size(); k += 2) {
    const int hi = hex_value(rest[k]), lo = hex_value(rest[k + 1]);
    if (hi < 0 || lo < 0) throw fail("data '" + std::string(rest) + "' is not hexadecimal");
    f.data[k / 2] = std::uint8_t(hi * 16 + lo);
  }
  f.len = std::uint8_t(rest.size() / 2);
  return out;
}

std::string format_log_line(const LoggedFrame& lf) {
  const CanFrame& f = lf.frame;
  char head[64];
  const double t = std::isfinite(lf.t) && lf.t >= 0 ? lf.t : 0.0;
  const auto sec = static_cast<unsigned long long>(t);
  auto usec = static_cast<unsigned long>(std::llround((t - double(sec)) * 1e6));
  unsigned long long s = sec;
  if (usec >= 1000000) {
    usec -= 1000000;
    ++s;
  }
  std::snprintf(head, sizeof head, "(%010llu.%06lu) ", s, usec);
  std::string out = head;
  out += lf.iface.empty() ? "can0" : lf.iface;
  char id[16];
  if (f.error) std::snprintf(id, sizeof id, " %08X#", unsigned(0x20000000u | (f.id & kMaxExtendedId)));
  else if (f.extended) std::snprintf(id, sizeof id, " %08X#", unsigned(f.id & kMaxExtendedId));
  else std::snprintf(id, sizeof id, " %03X#", unsigned(f.id & kMaxStandardId));
  out += id;
  if (f.remote) {
    out += 'R';
    if (f.len > 0) out += char('0' + std::min<int>(f.len, 8));
    return out;
  }
  static constexpr char kHex[] = "0123456789ABCDEF";
  for (std::size_t k = 0; k < f.len && k < kMaxDataBytes; ++k) {
    out += kHex[f.data[k] >> 4];
    out += kHex[f.data[k] & 0xF];
  }
  return out;
}

std::vector<LoggedFrame> read_log(std::istream& in, const std::string& source, const LogReadSettings& s) {
  std::vector<LoggedFrame> frames;
  std::string line;
  std::size_t line_no = 0;
  char c;
  // Read by character with a length cap: an endless line (a device, a binary file) must fail
  // with a message, not grow a string until memory runs out.
  while (true) {
    line.clear();
    bool got = false;
    while (in.get(c)) {
      got = true;
      if (c == '\n') break;
      if (line.size() >= s.max_line)
        throw LogError(source, line_no + 1, "line longer than " + std::to_string(s.max_line) + " characters");
      line += c;
    }
    if (!got) break;
    ++line_no;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    if (frames.size() >= s.max_frames)
      throw LogError(source, line_no, "more than " + std::to_string(s.max_frames) + " frames; the limit is max_frames");
    frames.push_back(parse_log_line(line, source, line_no));
  }
  return frames;
}

std::vector<LoggedFrame> read_log_file(const std::string& path, const LogReadSettings& s) {
  // The library's bounded opener (a regular file only); max_frames bounds what is kept.
  std::ifstream in;
  try {
    in = open_bounded(path, "CAN log", FileLimits{1ull << 31, FileLimits{}.max_line_length});
  } catch (const InputError& e) {
    throw LogError(path, 0, e.what());
  }
  return read_log(in, path, s);
}

}  // namespace ars::can
