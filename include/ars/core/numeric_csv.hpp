#pragma once
/// @file numeric_csv.hpp
/// A checked reader for the plain numeric CSV logs that tools and examples exchange (sensor
/// samples, estimates): a fixed header line, then one finite number per column on every line.
/// Setup-time only: it allocates and throws. Every failure names the source and the 1-based line
/// (ars::ParseError), so a bad log is never half read, silently truncated or turned into NaNs.
#include <charconv>
#include <cmath>
#include <cstddef>
#include <fstream>
#include <istream>
#include <string>
#include <string_view>
#include <system_error>
#include <vector>

#include "ars/core/bounded_io.hpp"
#include "ars/core/error.hpp"
#include "ars/core/range_check.hpp"

namespace ars {

/// Limits on what one file may make the reader allocate.
struct NumericCsvSettings {
  std::size_t max_rows = 10'000'000;  ///< data lines at most (1 .. 1e9); more is an error, not a cut
  std::size_t max_line_length = 4096;  ///< characters per line at most (16 .. 1e6)

  /// The range table (the ranges above), into rc.
  void check(RangeCheck& rc) const {
    rc("max_rows", static_cast<double>(max_rows), 1.0, 1e9)("max_line_length", static_cast<double>(max_line_length), 16.0, 1e6);
  }
  /// Throws InputError naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    if (!rc.ok()) throw InputError("NumericCsvSettings: " + rc.errors());
  }
};

/// The rows of a numeric CSV file, row-major: value(r, c) is column c of data line r.
struct NumericCsv {
  std::size_t columns = 0;
  std::vector<double> values;

  [[nodiscard]] std::size_t rows() const { return columns == 0 ? 0 : values.size() / columns; }
  [[nodiscard]] double value(std::size_t row, std::size_t column) const { return values[row * columns + column]; }
  /// Pointer to the first of the row's `columns` values.
  [[nodiscard]] const double* row(std::size_t r) const { return values.data() + r * columns; }
};

/// Reads `in` (named `source` in errors). The first line must equal `header` (a trailing CR is
/// ignored, so Windows line ends read too); its comma count fixes the number of columns.
[[nodiscard]] inline NumericCsv read_numeric_csv(std::istream& in, const std::string& source,
                                                 const std::string& header, const NumericCsvSettings& s = {}) {
  s.validate();
  if (header.empty()) throw InputError("read_numeric_csv: the header must name at least one column");
  NumericCsv out;
  out.columns = 1;
  for (const char c : header) out.columns += c == ',' ? 1 : 0;

  std::string line;
  BoundedLines lines(in, s.max_line_length);
  const auto next_line = [&](int line_no) {
    if (!lines.next(line)) return false;
    if (lines.too_long())
      throw ParseError(source, line_no, "line longer than " + std::to_string(s.max_line_length) + " characters");
    return true;
  };
  if (!next_line(1)) throw ParseError(source, 1, "empty file, expected the header '" + header + "'");
  if (line != header) throw ParseError(source, 1, "expected the header '" + header + "', got '" + line + "'");

  for (int line_no = 2; next_line(line_no); ++line_no) {
    if (out.rows() >= s.max_rows)
      throw ParseError(source, line_no, "more than max_rows = " + std::to_string(s.max_rows) + " data lines");
    std::size_t column = 0;
    for (std::size_t pos = 0; pos <= line.size(); ++column) {
      const std::size_t comma = line.find(',', pos);
      const std::size_t end = comma == std::string::npos ? line.size() : comma;
      if (column == out.columns)  // count first: a long row must not grow the table
        throw ParseError(source, line_no, "expected " + std::to_string(out.columns) + " columns, got more");
      double v = 0.0;
      const auto [ptr, ec] = std::from_chars(line.data() + pos, line.data() + end, v);
      if (ec != std::errc() || ptr != line.data() + end || !std::isfinite(v))
        throw ParseError(source, line_no, "column " + std::to_string(column + 1) + ": not a finite number: '" +
                                              line.substr(pos, end - pos) + "'");
      out.values.push_back(v);
      pos = end + 1;
    }
    if (column != out.columns)
      throw ParseError(source, line_no,
                       "expected " + std::to_string(out.columns) + " columns, got " + std::to_string(column));
  }
  if (in.bad()) throw InputError(source + ": read error");
  return out;
}

/// A numeric CSV (sensor logs): a regular file of at most 2 GiB, lines of at most 65536.
inline constexpr FileLimits kNumericCsvFileLimits{1ull << 31, 1 << 16};

/// Opens and reads `path` (see the stream overload): only a regular file, of at most 2 GiB.
[[nodiscard]] inline NumericCsv read_numeric_csv(const std::string& path, const std::string& header,
                                                 const NumericCsvSettings& s = {}) {
  std::ifstream in = open_bounded(path, "CSV file", kNumericCsvFileLimits);
  return read_numeric_csv(in, path, header, s);
}

}  // namespace ars
