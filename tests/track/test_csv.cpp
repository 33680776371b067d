// Track file readers: both formats, every malformed-line error, and the shared circuit data.
#include <catch2/catch.hpp>
#include <cmath>
#include <filesystem>
#include <sstream>
#include <string>
#include <vector>

#include "ars/core/error.hpp"
#include "ars/core/scalar.hpp"
#include "ars/track/csv.hpp"
#include "ars/track/embedded.hpp"
#include "test_support.hpp"

using ars::kPi;
using ars::test::kMile;
using ars::track::Track;

namespace {


/// A 12-station square-ish loop in racetrack-database form (one row per station).
std::string racetrack_rows(const std::string& extra_column = "") {
  std::ostringstream out;
  for (int i = 0; i < 12; ++i) {
    const double a = 2.0 * kPi * i / 12.0;
    out << 30.0 * std::cos(a) << "," << 30.0 * std::sin(a) << ",4.5,3.5" << extra_column << "\n";
  }
  return out.str();
}

Track read(const std::string& text, const std::string& name = "t") {
  std::istringstream in(text);
  return ars::track::read_track_csv(in, "mem.csv", name);
}

/// The 1-based line of the ParseError that reading `text` raises (0 if none or another error).
int error_line(const std::string& text) {
  try {
    read(text);
  } catch (const ars::ParseError& e) {
    return e.line();
  } catch (...) {
  }
  return 0;
}

}  // namespace

TEST_CASE("racetrack-database CSV parses with comments and blank lines and CRLF", "[track]") {
  const std::string text =
      "# x_m,y_m,w_tr_right_m,w_tr_left_m\n\n" + racetrack_rows() + "\n# end\n";
  const Track t = read(text, "circ");
  CHECK(t.name() == "circ");
  REQUIRE(t.stations().size() == 12);
  CHECK(t.stations()[0].x == Approx(30.0));
  CHECK(t.stations()[0].w_right == 4.5);
  CHECK(t.stations()[0].w_left == 3.5);
  CHECK(t.stations()[0].bank == 0.0);
  // 12 points on R = 30 m: the spline is within ~1e-4 relative of the circle's length
  CHECK(t.length() == Approx(2.0 * kPi * 30.0).epsilon(1e-3));

  std::string crlf;
  for (char c : text) crlf += (c == '\n') ? std::string("\r\n") : std::string(1, c);
  CHECK(read(crlf).length() == Approx(t.length()).epsilon(1e-12));
}

TEST_CASE("a fifth column is the banking", "[track]") {
  const Track t = read(racetrack_rows(", -0.05"));
  CHECK(t.stations()[3].bank == -0.05);
  CHECK(t.bank(7.0) == Approx(-0.05));
}

TEST_CASE("malformed lines throw ParseError naming the line", "[track]") {
  using Catch::Matchers::Contains;
  const std::string head = "# x_m,y_m,w_tr_right_m,w_tr_left_m\n" + racetrack_rows();  // lines 1-13
  // each bad line is line 14
  CHECK(error_line(head + "1,2,3\n") == 14);        // too few columns
  CHECK(error_line(head + "1,2,3,4,5,6\n") == 14);  // too many
  CHECK(error_line(head + "1,2,3,4,0.1\n") == 14);  // 5 columns after 4-column lines
  CHECK(error_line(head + "1,abc,3,4\n") == 14);    // not a number
  CHECK(error_line(head + "1,2.5x,3,4\n") == 14);   // trailing junk
  CHECK(error_line(head + "1,,3,4\n") == 14);       // empty field
  CHECK(error_line(head + "nan,2,3,4\n") == 14);    // non-finite
  CHECK(error_line(head + "1,inf,3,4\n") == 14);
  CHECK(error_line(head + "1,2,-3,4\n") == 14);    // negative width
  CHECK(error_line(head + "1,2,3,0\n") == 14);     // zero width
  CHECK(error_line("1;2\n") == 1);                 // ';' without a header line
  CHECK(error_line("1 2 3 4\n") == 1);             // no separator at all
  CHECK(error_line("# only a comment\n\n") == 2);  // no stations
  // the message carries source and line, and says what is wrong
  CHECK_THROWS_WITH(read(head + "1,abc,3,4\n"),
                    Contains("mem.csv:14") && Contains("abc") && Contains("y_m"));
  CHECK_THROWS_WITH(read(head + "1,2,-3,4\n"), Contains("w_tr_right_m") && Contains("positive"));
  // a bad loop (fewer than 4 stations) is the Track's InputError, naming the track
  CHECK_THROWS_WITH(read("0,0,1,1\n10,0,1,1\n5,5,1,1\n", "tri"), Contains("tri") && Contains("4"));
}

TEST_CASE("ltpl CSV is read by column name with banking", "[track]") {
  // columns shuffled relative to the real files to show they are found by name
  std::ostringstream text;
  text << "# some-uuid\n# y_ref_m; banking_rad; x_ref_m; width_left_m; extra; width_right_m\n";
  for (int i = 0; i < 10; ++i) {
    const double a = 2.0 * kPi * i / 10.0;
    text << 40.0 * std::sin(a) << "; -0.2; " << 40.0 * std::cos(a) << "; 3.25; 99; 4.75\n";
  }
  const Track t = read(text.str());
  REQUIRE(t.stations().size() == 10);
  CHECK(t.stations()[0].x == Approx(40.0));
  CHECK(t.stations()[0].y == Approx(0.0).margin(1e-12));
  CHECK(t.stations()[0].w_right == 4.75);
  CHECK(t.stations()[0].w_left == 3.25);
  CHECK(t.stations()[0].bank == -0.2);
  CHECK(t.curvature(3.0) > 0.0);  // counter-clockwise as written

  // header without a needed column: error on the header line
  CHECK(error_line("# a\n# x_ref_m; y_ref_m; width_left_m\n1; 2; 3\n") == 2);
  // row with the wrong column count against the header
  CHECK(error_line("# x_ref_m; y_ref_m; width_right_m; width_left_m\n1; 2; 3; 4\n1; 2; 3\n") == 3);
}

TEST_CASE("load_track_csv names the track after the file and reports missing files", "[track]") {
  using Catch::Matchers::Contains;
  CHECK_THROWS_AS(ars::track::load_track_csv("/nonexistent/x.csv"), ars::InputError);
  CHECK_THROWS_WITH(ars::track::load_track_csv("/nonexistent/x.csv"),
                    Contains("/nonexistent/x.csv"));
}

TEST_CASE("IMS.csv and the generated ims agree in length", "[track][data]") {
  ARS_REQUIRE_DATA("tracks/IMS.csv");
  const Track real = ars::track::load((ars::test::shared_data_dir() / "tracks/IMS.csv").string());
  CHECK(real.name() == "IMS");
  // survey centreline vs. the 2.5 mi public figure the generator uses: 1.5 % band
  CHECK(real.length() == Approx(ars::track::embedded("ims").length()).epsilon(0.015));
}

TEST_CASE("the ltpl LVMS file loads with banking and a 1.5 mi length", "[track][data]") {
  ARS_REQUIRE_DATA("tracks/ltpl/traj_ltpl_cl_LVMS_GPS.csv");
  const Track t = ars::track::load_track_csv(ars::test::shared_data_dir() /
                                             "tracks/ltpl/traj_ltpl_cl_LVMS_GPS.csv");
  // its reference line runs off-centre (inner lane), so 2 % around the 1.5 mi centreline figure
  CHECK(t.length() == Approx(1.5 * kMile).epsilon(0.02));
  // the file repeats its first point at the end; it is dropped, not a zero-length segment
  CHECK(t.stations().size() == 1637);
  double steepest = 0.0;
  for (double s = 0.0; s < t.length(); s += 2.0) {
    steepest = std::min(steepest, t.bank(s));
    // the turns (left, kappa > 0) rise to the right: negative ISO bank everywhere
    CHECK(t.bank(s) < 0.0);
  }
  CHECK(steepest == Approx(-0.3491).margin(1e-4));  // 20 degrees, as written in the file
}

TEST_CASE("every shared circuit file loads", "[track][data]") {
  ARS_REQUIRE_DATA("tracks/IMS.csv");
  std::vector<std::filesystem::path> files;
  for (const auto& dir :
       {ars::test::shared_data_dir() / "tracks", ars::test::shared_data_dir() / "tracks/ltpl"})
    for (const auto& e : std::filesystem::directory_iterator(dir))
      if (e.path().extension() == ".csv") files.push_back(e.path());
  CHECK(files.size() >= 25);
  for (const auto& f : files) {
    INFO(f.string());
    // Suzuka's bridge is the set's one crossing (test_crossings.cpp).
    Track t = ars::track::load_track_csv(f, {.crossings = f.stem() == "Suzuka" ? 1u : 0u});
    CHECK(t.name() == f.stem().string());
    // every circuit is between 1 km (the ltpl "LO" loop) and 7.1 km (Spa)
    CHECK(t.length() > 1000.0);
    CHECK(t.length() < 7100.0);
    // s is arc length: the knot polygon's length is the spline's to its chord error
    double poly = 0.0;
    const auto& c = t.centreline();
    for (std::size_t i = 0; i < c.size(); ++i)
      poly += (c.point((i + 1) % c.size()) - c.point(i)).norm();
    CHECK(t.length() == Approx(poly).epsilon(1e-4));
  }
}
