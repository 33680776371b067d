// candump -L lines: the can-utils log format, read and written, and its malformed lines.
#include <catch2/catch.hpp>

#include <sstream>

#include "ars/can/frame.hpp"

using namespace ars::can;

TEST_CASE("candump -L: standard, extended, remote and error frames round-trip", "[can][log]") {
  const char* lines[] = {
      "(1436509052.249713) vcan0 44C#8AB4ABBA",
      "(0000000001.000000) can0 57A#F4010700",
      "(1700000000.123456) can1 18FEF1FE#0102030405060708",
      "(0000000010.500000) can0 123#R",
      "(0000000010.500000) can0 123#R3",
      "(0000000010.500000) can0 7FF#",
      "(0000000011.000000) can0 20000004#0004000000000000",
  };
  for (const char* l : lines) {
    INFO(l);
    const LoggedFrame f = parse_log_line(l);
    CHECK(format_log_line(f) == l);
  }
  const LoggedFrame a = parse_log_line(lines[0]);
  CHECK(a.t == Approx(1436509052.249713).epsilon(1e-15));
  CHECK(a.iface == "vcan0");
  CHECK(a.frame.id == 0x44C);
  CHECK_FALSE(a.frame.extended);
  CHECK(a.frame.len == 4);
  CHECK(a.frame.data[0] == 0x8A);
  CHECK(a.frame.data[3] == 0xBA);
  const LoggedFrame e = parse_log_line(lines[2]);
  CHECK(e.frame.extended);
  CHECK(e.frame.id == 0x18FEF1FEu);
  CHECK(parse_log_line(lines[4]).frame.remote);
  CHECK(parse_log_line(lines[4]).frame.len == 3);
  CHECK(parse_log_line(lines[6]).frame.error);
  CHECK(parse_log_line("  (1.5) can0 001#00\r").frame.len == 1);  // leading blanks, CRLF
}

TEST_CASE("candump -L: malformed lines name the source, the line and the fault", "[can][log][errors]") {
  const std::pair<const char*, const char*> bad[] = {
      {"1.0 can0 123#00", "expected '('"},
      {"(1.0 can0 123#00", "closing ')'"},
      {"(abc) can0 123#00", "bad time stamp"},
      {"(-1.0) can0 123#00", "bad time stamp"},
      {"(nan) can0 123#00", "bad time stamp"},
      {"(1.0) can0 12#00", "3 hex digits"},
      {"(1.0) can0 1234#00", "3 hex digits"},
      {"(1.0) can0 800#00", "11-bit range"},
      {"(1.0) can0 12G#00", "not hexadecimal"},
      {"(1.0) can0 123#0", "odd number"},
      {"(1.0) can0 123#0G", "not hexadecimal"},
      {"(1.0) can0 123#000102030405060708", "at most 8"},
      {"(1.0) can0 123##1000102", "CAN FD"},
      {"(1.0) can0 123", "ID#DATA"},
      {"(1.0) ", "interface"},
      {"(1.0) averyveryverylonginterface 123#00", "interface"},
      {"(1.0) can0 123#R9", "remote-request length"},
  };
  for (const auto& [line, says] : bad) {
    INFO(line);
    try {
      (void)parse_log_line(line, "drive.log", 17);
      FAIL("accepted");
    } catch (const LogError& e) {
      const std::string what = e.what();
      INFO(what);
      CHECK(e.line() == 17);
      CHECK(what.rfind("drive.log:17: ", 0) == 0);
      CHECK(what.find(says) != std::string::npos);
    }
  }
}

TEST_CASE("candump -L: a log is read whole, blank lines skipped, limits enforced", "[can][log]") {
  std::istringstream in("(1.0) can0 123#00\n\n(2.0) can0 124#0102\n");
  const auto frames = read_log(in, "x.log");
  REQUIRE(frames.size() == 2);
  CHECK(frames[1].frame.id == 0x124);
  std::istringstream bad("(1.0) can0 123#00\n(2.0) can0 12#00\n");
  CHECK_THROWS_WITH(read_log(bad, "x.log"), Catch::StartsWith("x.log:2: "));
  // An endless line is cut at the limit, not read into memory.
  std::istringstream endless(std::string(100000, 'x'));
  CHECK_THROWS_WITH(read_log(endless, "zero", {}), Catch::Contains("longer than 256"));
  LogReadSettings s;
  s.max_frames = 1;
  std::istringstream two("(1.0) can0 123#00\n(2.0) can0 124#00\n");
  CHECK_THROWS_WITH(read_log(two, "x.log", s), Catch::Contains("max_frames"));
  CHECK_THROWS_WITH(read_log_file("/dev/zero"), Catch::Contains("not a regular file"));
}
