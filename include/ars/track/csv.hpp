#pragma once
/// @file csv.hpp
/// Track files. Two formats, told apart by the field separator of the first data line:
///  - TUM racetrack-database (github.com/TUMFTM/racetrack-database): `x_m,y_m,w_tr_right_m,
///    w_tr_left_m` with an optional 5th column `bank_rad`; `#` lines are comments.
///  - TUM ltpl reference lines (github.com/TUMFTM/sim_vehicle_dynamics, traj_ltpl_cl_*.csv):
///    `;`-separated, the last `#` line before the data names the columns; x_ref_m, y_ref_m,
///    width_right_m, width_left_m and (if present) banking_rad are taken by name.
#include <array>
#include <charconv>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <istream>
#include <optional>
#include <string>
#include <string_view>
#include <system_error>
#include <utility>
#include <vector>

#include "ars/core/bounded_io.hpp"
#include "ars/core/error.hpp"
#include "ars/track/track.hpp"

namespace ars::track {

namespace detail {

inline std::string_view trim(std::string_view s) {
  const auto first = s.find_first_not_of(" \t\r\n");
  if (first == std::string_view::npos) return {};
  const auto last = s.find_last_not_of(" \t\r\n");
  return s.substr(first, last - first + 1);
}

inline std::vector<std::string_view> split(std::string_view line, char sep) {
  std::vector<std::string_view> out;
  for (std::size_t pos = 0;;) {
    const auto next = line.find(sep, pos);
    out.push_back(trim(line.substr(pos, next == std::string_view::npos ? next : next - pos)));
    if (next == std::string_view::npos) return out;
    pos = next + 1;
  }
}

/// Reads one file's lines and raises ParseErrors that name the file and the 1-based line.
class CsvLines {
 public:
  /// A station line is under 100 characters; 4096 leaves room for any comment a user writes.
  static constexpr std::size_t kMaxLineLength = 4096;

  CsvLines(std::istream& in, std::string source) : in_(in, kMaxLineLength), source_(std::move(source)) {}

  /// Next data line (comments and blank lines skipped, their text kept as last_comment()).
  bool next(std::string_view& line) {
    while (in_.next(buffer_)) {
      ++line_no_;
      if (in_.too_long()) fail("line longer than " + std::to_string(kMaxLineLength) + " characters");
      const std::string_view t = trim(buffer_);
      if (t.empty()) continue;
      if (t.front() == '#') {
        last_comment_ = std::string(trim(t.substr(1)));
        comment_line_ = line_no_;
        read_directive(last_comment_);
        continue;
      }
      line = t;
      return true;
    }
    return false;
  }

  [[noreturn]] void fail(const std::string& what) const { fail_at(line_no_, what); }
  [[noreturn]] void fail_at(int line, const std::string& what) const {
    throw ParseError(source_, line, what);
  }
  [[nodiscard]] int line_no() const { return line_no_; }
  /// The `# crossings: N` declaration, if the file has one (TrackOptions::crossings).
  [[nodiscard]] const std::optional<std::size_t>& crossings() const { return crossings_; }
  [[nodiscard]] const std::string& last_comment() const { return last_comment_; }
  [[nodiscard]] int comment_line() const { return comment_line_; }

  /// A finite number filling the whole field; `column` names it in the error.
  [[nodiscard]] double number(std::string_view field, std::string_view column) const {
    if (!field.empty() && field.front() == '+') field.remove_prefix(1);  // from_chars rejects '+'
    double v = 0.0;
    const auto [end, ec] = std::from_chars(field.data(), field.data() + field.size(), v);
    if (field.empty() || ec != std::errc() || end != field.data() + field.size())
      fail("column '" + std::string(column) + "': not a number: '" + std::string(field) + "'");
    if (!std::isfinite(v)) fail("column '" + std::string(column) + "': non-finite value");
    return v;
  }

 private:
  /// `crossings: N` in a comment declares the track's bridges; any other comment is free text.
  void read_directive(std::string_view c) {
    constexpr std::string_view kKey = "crossings:";
    if (c.substr(0, kKey.size()) != kKey) return;
    const std::string_view v = trim(c.substr(kKey.size()));
    std::size_t n = 0;
    const auto [end, ec] = std::from_chars(v.data(), v.data() + v.size(), n);
    if (v.empty() || ec != std::errc() || end != v.data() + v.size() || n > TrackOptions::kMaxCrossings)
      fail("'# crossings:' needs a count in 0.." + std::to_string(TrackOptions::kMaxCrossings) + ", got '" +
           std::string(v) + "'");
    if (crossings_) fail("'# crossings:' is given twice");
    crossings_ = n;
  }

  BoundedLines in_;
  std::optional<std::size_t> crossings_;
  std::string source_;
  std::string buffer_;
  std::string last_comment_;
  int line_no_ = 0;
  int comment_line_ = 0;
};

/// For each Station field (x, y, w_right, w_left, bank): its column name in the file and the
/// column holding it (nullopt: absent, which only the bank may be; it is then 0).
struct ColumnMap {
  std::array<std::string_view, 5> names;
  std::array<std::optional<std::size_t>, 5> index;
  std::size_t columns;
};

inline Station parse_station(CsvLines& lines, const std::vector<std::string_view>& fields,
                             const ColumnMap& map) {
  if (fields.size() != map.columns)
    lines.fail("expected " + std::to_string(map.columns) + " columns, got " +
               std::to_string(fields.size()));
  std::array<double, 5> v{};
  for (std::size_t k = 0; k < v.size(); ++k)
    if (map.index[k]) v[k] = lines.number(fields[*map.index[k]], map.names[k]);
  for (std::size_t k : {2u, 3u})
    if (!(v[k] > 0.0))
      lines.fail("column '" + std::string(map.names[k]) + "': width must be positive");
  return {v[0], v[1], v[2], v[3], v[4]};
}

/// ltpl: the header (last comment line) names the columns; the station fields are found by name.
inline ColumnMap ltpl_columns(const CsvLines& lines) {
  if (lines.comment_line() == 0) lines.fail("';'-separated file without a '#' header line");
  ColumnMap map{{"x_ref_m", "y_ref_m", "width_right_m", "width_left_m", "banking_rad"}, {}, 0};
  const std::vector<std::string_view> header = split(lines.last_comment(), ';');
  map.columns = header.size();
  for (std::size_t k = 0; k < map.names.size(); ++k)
    for (std::size_t c = 0; c < header.size(); ++c)
      if (header[c] == map.names[k]) map.index[k] = c;
  for (std::size_t k = 0; k < 4; ++k)
    if (!map.index[k])
      lines.fail_at(lines.comment_line(),
                    "header has no column '" + std::string(map.names[k]) + "'");
  return map;
}

}  // namespace detail

/// Reads a track in either format (see the file comment). Throws ars::ParseError naming
/// source_name and the line for malformed input, ars::InputError for a bad loop (Track's checks).
/// A `# crossings: N` comment in the file overrides options.crossings.
inline Track read_track_csv(std::istream& in, const std::string& source_name,
                            std::string track_name, TrackOptions options = {}) {
  detail::CsvLines lines(in, source_name);
  std::string_view line;
  if (!lines.next(line)) lines.fail("no stations");
  const char sep = line.find(';') != std::string_view::npos ? ';' : ',';
  detail::ColumnMap map{
      {"x_m", "y_m", "w_tr_right_m", "w_tr_left_m", "bank_rad"}, {0, 1, 2, 3, std::nullopt}, 4};
  if (sep == ';') {
    map = detail::ltpl_columns(lines);
  } else {
    map.columns = detail::split(line, sep).size();
    if (map.columns != 4 && map.columns != 5)
      lines.fail("expected 4 or 5 columns (x_m,y_m,w_tr_right_m,w_tr_left_m[,bank_rad]), got " +
                 std::to_string(map.columns));
    if (map.columns == 5) map.index[4] = 4;
  }
  std::vector<Station> stations;
  do {
    stations.push_back(detail::parse_station(lines, detail::split(line, sep), map));
  } while (lines.next(line));
  if (lines.crossings()) options.crossings = *lines.crossings();
  try {
    return Track(std::move(stations), std::move(track_name), options);
  } catch (const ParseError&) {
    throw;
  } catch (const InputError& e) {
    throw InputError(source_name + ": " + e.what());  // the loop's problems, named with the file
  }
}

/// A track file: a regular file of at most 64 MiB (a real circuit at 1 m spacing is under 1 MiB),
/// lines of at most 4096 characters.
inline constexpr FileLimits kTrackFileLimits{64ull << 20, detail::CsvLines::kMaxLineLength};

/// Loads a track file; the track is named after the file's stem.
inline Track load_track_csv(const std::filesystem::path& file, TrackOptions options = {}) {
  std::ifstream in = open_bounded(file, "track file", kTrackFileLimits);
  return read_track_csv(in, file.string(), file.stem().string(), options);
}

}  // namespace ars::track
