// The numeric CSV reader against hand-written files: exact values, and every malformed input
// refused with the source and the 1-based line named (never a short table or a NaN).
#include <catch2/catch.hpp>

#include <limits>
#include <sstream>
#include <string>

#include "ars/core/numeric_csv.hpp"

using ars::NumericCsv;
using ars::NumericCsvSettings;
using ars::ParseError;
using ars::read_numeric_csv;

namespace {
NumericCsv read(const std::string& text, const NumericCsvSettings& s = {}) {
  std::istringstream in(text);
  return read_numeric_csv(in, "log.csv", "t,x,y", s);
}
// The message of the ParseError that reading `text` raises, and its line.
std::pair<std::string, int> error_of(const std::string& text, const NumericCsvSettings& s = {}) {
  try {
    (void)read(text, s);
  } catch (const ParseError& e) {
    return {e.what(), e.line()};
  }
  return {"no error", 0};
}
}  // namespace

TEST_CASE("numeric csv: values read back exactly, CRLF line ends too", "[core][csv]") {
  // from_chars is correctly rounded, so the shortest round-trip text gives the same double.
  const double third = 1.0 / 3.0, tiny = 4.9406564584124654e-324, big = 1.7976931348623157e308;
  const NumericCsv t = read("t,x,y\r\n0,-1.5,2e3\r\n0.33333333333333331," + std::string("4.9406564584124654e-324,") +
                            "1.7976931348623157e308\n");
  REQUIRE(t.columns == 3);
  REQUIRE(t.rows() == 2);
  CHECK(t.value(0, 0) == 0.0);
  CHECK(t.value(0, 1) == -1.5);
  CHECK(t.value(0, 2) == 2000.0);
  CHECK(t.value(1, 0) == third);
  CHECK(t.value(1, 1) == tiny);
  CHECK(t.row(1)[2] == big);
  CHECK(read("t,x,y\n").rows() == 0);  // a header alone is an empty log, not an error
}

TEST_CASE("numeric csv: malformed input names the file and the line", "[core][csv]") {
  CHECK(error_of("") == std::pair<std::string, int>{"log.csv:1: empty file, expected the header 't,x,y'", 1});
  CHECK(error_of("t,x\n1,2\n").first == "log.csv:1: expected the header 't,x,y', got 't,x'");
  CHECK(error_of("t,x,y\n1,2,3\n1,2\n") == std::pair<std::string, int>{"log.csv:3: expected 3 columns, got 2", 3});
  CHECK(error_of("t,x,y\n1,2,3,4\n").first == "log.csv:2: expected 3 columns, got more");
  CHECK(error_of("t,x,y\n1,,3\n").first == "log.csv:2: column 2: not a finite number: ''");
  CHECK(error_of("t,x,y\n1,2,3x\n").first == "log.csv:2: column 3: not a finite number: '3x'");
  CHECK(error_of("t,x,y\n1, 2,3\n").first == "log.csv:2: column 2: not a finite number: ' 2'");
  CHECK(error_of("t,x,y\n1,2,3,\n").first == "log.csv:2: expected 3 columns, got more");
  // Non-finite values never enter the table, whatever their spelling.
  for (const char* bad : {"nan", "inf", "-inf", "1e999", "NaN"})
    CHECK(error_of(std::string("t,x,y\n1,2,") + bad + "\n").second == 2);
}

TEST_CASE("numeric csv: sizes are bounded before they are allocated", "[core][csv]") {
  NumericCsvSettings s;
  s.max_rows = 2;
  CHECK(read("t,x,y\n1,2,3\n4,5,6\n", s).rows() == 2);
  CHECK(error_of("t,x,y\n1,2,3\n4,5,6\n7,8,9\n", s) ==
        std::pair<std::string, int>{"log.csv:4: more than max_rows = 2 data lines", 4});
  s = NumericCsvSettings{};
  s.max_line_length = 16;
  CHECK(error_of("t,x,y\n1,2,3333333333333333\n", s).first == "log.csv:2: line longer than 16 characters");
  for (const std::size_t bad_rows : {std::size_t{0}, std::size_t{1'000'000'001}}) {
    NumericCsvSettings b;
    b.max_rows = bad_rows;
    CHECK_THROWS_AS(read("t,x,y\n", b), ars::InputError);
  }
  NumericCsvSettings b;
  b.max_line_length = 15;
  CHECK_THROWS_AS(read("t,x,y\n", b), ars::InputError);
  std::istringstream in("x\n");
  CHECK_THROWS_AS(read_numeric_csv(in, "log.csv", ""), ars::InputError);
  CHECK_THROWS_WITH(read_numeric_csv("/no/such/dir/log.csv", "t"), "cannot open CSV file '/no/such/dir/log.csv': no such file");
}
