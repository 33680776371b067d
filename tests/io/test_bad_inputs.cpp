// Bad inputs to every loader and tool a user hands data to (issue 18), table-driven and written
// from the rules rather than from the code: a track file, a vehicle file, a scenario
// file, and the command lines of ars-raceline, ars-race-demo and ars-sim. Each case must be
// refused with the expected error class, a message that names the file, key, option or station,
// within a second and 200 MB:
//  - under AddressSanitizer (the test build) any single allocation over 200 MB aborts the
//    program, and so does a resident size over 512 MB (ASan's own shadow and quarantine
//    included; these cases peak at 70 MB) (__asan_default_options below), so an unchecked size
//    fails the test;
//  - in other builds the address space is capped at what the process had mapped at start plus
//    200 MB (RLIMIT_AS), for the same purpose.
// The loaders' and tools' own behaviour on good input is tested beside them; here every input
// is one that a car or a track cannot have, or a file that is not what it claims.
#include <catch2/catch.hpp>

#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "ars/core/error.hpp"
#include "ars/core/scalar.hpp"
#include "ars/io/params_yaml.hpp"
#include "ars/model/params.hpp"
#include "ars/track/csv.hpp"
#include "ars/track/embedded.hpp"
#include "scenario_runner.hpp"
#include "tool_args.hpp"

#if defined(__has_feature)
#if __has_feature(address_sanitizer)
#define ARS_TEST_ASAN 1
#endif
#endif
#if defined(__SANITIZE_ADDRESS__)
#define ARS_TEST_ASAN 1
#endif

#ifdef ARS_TEST_ASAN
// The size cases' memory bound under ASan, which reserves terabytes of shadow address space and
// so cannot run under RLIMIT_AS: one allocation over 256 MB is a report and an abort.
extern "C" const char* __asan_default_options() {
  return "max_allocation_size_mb=200:allocator_may_return_null=0:hard_rss_limit_mb=512";
}
#else
namespace {
/// The address space mapped now (the program, its libraries, Catch2's statics), from
/// /proc/self/statm (pages), plus 200 MB.
[[maybe_unused]] const bool kAddressSpaceCapped = [] {
  unsigned long pages = 0;
  if (std::FILE* f = std::fopen("/proc/self/statm", "r")) {
    if (std::fscanf(f, "%lu", &pages) != 1) pages = 0;
    std::fclose(f);
  }
  if (pages == 0) return false;
  const rlim_t now = static_cast<rlim_t>(pages) * static_cast<rlim_t>(::sysconf(_SC_PAGESIZE));
  const rlimit cap{now + (200ull << 20), now + (200ull << 20)};
  return setrlimit(RLIMIT_AS, &cap) == 0;
}();
}  // namespace
#endif

using namespace ars;
namespace fs = std::filesystem;
using Catch::Matchers::Contains;

namespace {

enum class Expect { Input, Parse, Argument };  // ars::InputError, ars::ParseError, std::invalid_argument

struct Case {
  std::string name;
  std::function<void()> run;
  Expect expect;
  std::vector<std::string> says;  ///< parts of the message the user must see
};

/// Wall-clock bound per case: the "within a second". The slowest case takes about
/// 0.05 s in the sanitizer build; the margin is for a loaded CI machine.
constexpr double kMaxSeconds = 1.0;

std::size_t check_cases(const std::vector<Case>& cases) {
  for (const Case& c : cases) {
    INFO("case: " << c.name);
    const auto t0 = std::chrono::steady_clock::now();
    std::string what, cls = "nothing (accepted)";
    try {
      c.run();
    } catch (const ParseError& e) {
      what = e.what();
      cls = "ParseError";
    } catch (const InputError& e) {
      what = e.what();
      cls = "InputError";
    } catch (const std::invalid_argument& e) {
      what = e.what();
      cls = "invalid_argument";
    } catch (const std::exception& e) {
      what = e.what();
      cls = "another std::exception";
    }
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    INFO("got " << cls << ": " << what);
    if (std::getenv("ARS_CASE_TIMES")) std::printf("%8.3f s  %s\n", seconds, c.name.c_str());
    switch (c.expect) {
      case Expect::Parse: CHECK(cls == "ParseError"); break;
      case Expect::Input: CHECK((cls == "InputError" || cls == "ParseError")); break;
      case Expect::Argument: CHECK(cls == "invalid_argument"); break;
    }
    for (const std::string& s : c.says) CHECK_THAT(what, Contains(s));
    CHECK(seconds < kMaxSeconds);
  }
  return cases.size();
}

/// A scratch folder for this process's files, removed at exit.
const fs::path& scratch() {
  static const struct Dir {
    fs::path p = fs::temp_directory_path() / ("ars_bad_inputs_" + std::to_string(::getpid()));
    Dir() { fs::create_directories(p); }
    ~Dir() {
      std::error_code ec;
      fs::remove_all(p, ec);
    }
  } dir;
  return dir.p;
}

fs::path write(const std::string& name, const std::string& text) {
  const fs::path p = scratch() / name;
  std::ofstream(p, std::ios::binary) << text;
  return p;
}

// ---- tracks -------------------------------------------------------------------------------

std::string csv_of(const std::vector<track::Station>& st, bool bank = false) {
  std::ostringstream o;
  o.precision(17);
  o << "# x_m,y_m,w_tr_right_m,w_tr_left_m" << (bank ? ",bank_rad" : "") << "\n";
  for (const auto& s : st) {
    o << s.x << "," << s.y << "," << s.w_right << "," << s.w_left;
    if (bank) o << "," << s.bank;
    o << "\n";
  }
  return o.str();
}

std::vector<track::Station> ring(double r, int n, double w = 6.0) {
  std::vector<track::Station> st;
  for (int i = 0; i < n; ++i) {
    const double a = 2 * kPi * i / n;
    st.push_back({r * std::cos(a), r * std::sin(a), w, w, 0.0});
  }
  return st;
}

/// A track file with one line changed: line `k` of a 200-station, 300 m radius ring (header is
/// line 1) replaced by `text`.
std::string ring_with_line(int k, const std::string& text) {
  std::istringstream in(csv_of(ring(300.0, 200)));
  std::string line, out;
  for (int n = 1; std::getline(in, line); ++n) out += (n == k ? text : line) + "\n";
  return out;
}

void load_track_text(const std::string& file, const std::string& text) { (void)track::load_track_csv(write(file, text)); }

Case track_case(const std::string& name, const std::string& text, Expect e, std::vector<std::string> says) {
  const std::string file = "t_" + std::to_string(std::hash<std::string>{}(name)) + ".csv";
  says.insert(says.begin(), file);
  return {name, [file, text] { load_track_text(file, text); }, e, says};
}

// ---- vehicles and scenarios -----------------------------------------------------------------

Case vehicle_case(const std::string& name, const std::function<void(model::VehicleParams&)>& edit, std::vector<std::string> says) {
  model::VehicleParams p = model::av24();
  edit(p);
  const std::string text = io::format_vehicle_params(p);
  says.insert(says.begin(), "v.yaml");
  return {"vehicle: " + name, [text] { (void)io::parse_vehicle_params(text, "v.yaml"); }, Expect::Input, says};
}

Case vehicle_text_case(const std::string& name, const std::string& text, std::vector<std::string> says) {
  says.insert(says.begin(), "v.yaml");
  return {"vehicle: " + name, [text] { (void)io::parse_vehicle_params(text, "v.yaml"); }, Expect::Input, says};
}

/// A scenario file as a user runs it: loaded through the tool's lookup, which adds the kinds'
/// params checks to the loader's.
Case scenario_case(const std::string& name, const std::string& body, std::vector<std::string> says) {
  const std::string file = "s_" + std::to_string(std::hash<std::string>{}(name)) + ".yaml";
  says.insert(says.begin(), file);
  return {"scenario: " + name,
          [file, body] { (void)apps::find_scenario(write(file, "name: bad\n" + body).string()); }, Expect::Input, says};
}

// ---- command lines --------------------------------------------------------------------------

Case raceline_case(const std::string& name, std::vector<std::string> argv, std::vector<std::string> says) {
  return {"ars-raceline " + name, [argv] {
            apps::Args a(argv);
            (void)apps::parse_raceline_args(a);
          },
          Expect::Argument, says};
}

Case demo_case(const std::string& name, std::vector<std::string> argv, std::vector<std::string> says) {
  return {"ars-race-demo " + name, [argv] {
            apps::Args a(argv);
            (void)apps::parse_race_demo_args(a, sim::Scenario{});
          },
          Expect::Argument, says};
}

Case sim_case(const std::string& name, std::vector<std::string> argv, std::vector<std::string> says) {
  return {"ars-sim " + name, [argv] {
            apps::Args a(argv);
            (void)apps::parse_sim_args(a);
          },
          Expect::Argument, says};
}



}  // namespace

TEST_CASE("bad track files are refused naming the file and the line or station", "[bad_input][track]") {
  const std::string ok = csv_of(ring(300.0, 200));
  std::vector<Case> cases{
      track_case("empty file", "", Expect::Parse, {"no stations"}),
      track_case("header only", "# x_m,y_m,w_tr_right_m,w_tr_left_m\n", Expect::Parse, {"no stations"}),
      track_case("three stations", csv_of(ring(300.0, 3)), Expect::Input, {"needs at least 4 stations, got 3"}),
      track_case("a word for a number", ring_with_line(5, "1.0,abc,6,6"), Expect::Parse, {":5:", "column 'y_m'", "abc"}),
      track_case("nan", ring_with_line(7, "nan,0,6,6"), Expect::Parse, {":7:", "x_m"}),
      track_case("inf", ring_with_line(7, "10,inf,6,6"), Expect::Parse, {":7:", "y_m"}),
      track_case("1e400 overflows", ring_with_line(7, "1e400,0,6,6"), Expect::Parse, {":7:", "x_m"}),
      track_case("trailing junk", ring_with_line(9, "300,0,6,6x"), Expect::Parse, {":9:", "w_tr_left_m"}),
      track_case("negative width", ring_with_line(3, "299.85,9.42,-6,6"), Expect::Parse, {":3:", "width must be positive"}),
      track_case("zero width", ring_with_line(3, "299.85,9.42,6,0"), Expect::Parse, {":3:", "width must be positive"}),
      track_case("three columns", ring_with_line(4, "1,2,3"), Expect::Parse, {":4:", "expected 4 columns, got 3"}),
      track_case("six columns", ring_with_line(2, "1,2,3,4,5,6"), Expect::Parse, {":2:", "expected 4 or 5 columns"}),
      track_case("one row with a bank column too many", ring_with_line(6, "1,2,3,4,0.1"), Expect::Parse,
                 {":6:", "expected 4 columns, got 5"}),
      track_case("150 m widths", csv_of(ring(500.0, 400, 150.0)), Expect::Input, {"station 0", "a width over 100"}),
      track_case("bank 100 rad", [] {
        auto st = ring(300.0, 200);
        st[17].bank = 100.0;
        return csv_of(st, true);
      }(), Expect::Input, {"station 17", "bank 100"}),
      track_case("bank -1 rad", [] {
        auto st = ring(300.0, 200);
        st[3].bank = -1.0;
        return csv_of(st, true);
      }(), Expect::Input, {"station 3", "bank -1"}),
      track_case("4 points at 1e12 m", csv_of(ring(1e12, 4)), Expect::Input, {"station 0", "the limit is 1000"}),
      track_case("60-point circle of radius 1e7 m", csv_of(ring(1e7, 60)), Expect::Input, {"station 0", "the limit is 1000"}),
      track_case("a station repeated", [] {
        auto st = ring(300.0, 200);
        st[41] = st[40];
        return csv_of(st);
      }(), Expect::Input, {"station 40", "coincides with station 41"}),
      track_case("a station that doubles back", [] {
        auto st = ring(300.0, 200);
        st[60].x = st[58].x;
        st[60].y = st[58].y + 0.5;
        return csv_of(st);
      }(), Expect::Input, {"turns back"}),
      track_case("a figure eight", [] {
        std::vector<track::Station> st;
        for (int i = 0; i < 400; ++i) {
          const double a = 2 * kPi * i / 400;
          st.push_back({300 * std::sin(a), 150 * std::sin(2 * a), 6, 6, 0.0});
        }
        return csv_of(st);
      }(), Expect::Input, {"the centreline crosses itself", "near station"}),
      track_case("90 m inside an 80 m circle", [] {
        auto st = ring(80.0, 200);
        for (auto& s : st) s.w_left = 90.0;
        return csv_of(st);
      }(), Expect::Input, {"the left boundary runs backwards", "near station"}),
      track_case("an ellipse whose inside edges meet", [] {
        std::vector<track::Station> st;
        for (int i = 0; i < 400; ++i) {
          const double a = 2 * kPi * i / 400;
          st.push_back({600 * std::cos(a), 40 * std::sin(a), 4, 45, 0.0});
        }
        return csv_of(st);
      }(), Expect::Input, {"the left boundary", "near station"}),
      track_case("a line of 5000 characters", "# x_m,y_m,w_tr_right_m,w_tr_left_m\n" + std::string(5000, '1') + "\n",
                 Expect::Parse, {":2:", "line longer than 4096"}),
      track_case("'# crossings:' without a number", "# crossings: some\n" + ok, Expect::Parse, {":1:", "needs a count"}),
      track_case("'# crossings:' twice", "# crossings: 1\n# crossings: 1\n" + ok, Expect::Parse, {":2:", "given twice"}),
      track_case("'# crossings:' too many", "# crossings: 100\n" + ok, Expect::Parse, {"0..8"}),
      track_case("ltpl file without a header", "1;2;3;4\n5;6;7;8\n", Expect::Parse, {"without a '#' header"}),
      track_case("ltpl header without a width column", "# x_ref_m;y_ref_m;width_right_m\n1;2;3\n", Expect::Parse,
                 {"header has no column 'width_left_m'"}),
      track_case("binary garbage", std::string("\x7f" "ELF\x02\x01\x01\0\0\0", 10) + "\n", Expect::Parse, {":1:"}),
  };
  // Files that are not what they claim: refused before a byte is read.
  const fs::path dir = scratch() / "a_directory.csv";
  fs::create_directories(dir);
  const fs::path fifo = scratch() / "a_fifo.csv";
  REQUIRE(::mkfifo(fifo.c_str(), 0600) == 0);
  const fs::path big = scratch() / "big.csv";
  std::ofstream(big) << ok;
  fs::resize_file(big, (64ull << 20) + 1);  // sparse: no 64 MiB written
  cases.push_back({"/dev/zero", [] { (void)track::load_track_csv("/dev/zero"); }, Expect::Input, {"/dev/zero", "not a regular file"}});
  cases.push_back({"a directory", [dir] { (void)track::load_track_csv(dir); }, Expect::Input, {"a_directory.csv", "not a regular file"}});
  cases.push_back({"a FIFO (would block)", [fifo] { (void)track::load_track_csv(fifo); }, Expect::Input, {"a_fifo.csv", "not a regular file"}});
  cases.push_back({"a file over 64 MiB", [big] { (void)track::load_track_csv(big); }, Expect::Input, {"big.csv", "67108865"}});
  cases.push_back({"no such file", [] { (void)track::load_track_csv(scratch() / "missing.csv"); }, Expect::Input, {"missing.csv"}});
  cases.push_back({"neither a track name nor a file", [] { (void)track::load("monza_typo"); }, Expect::Input,
                   {"'monza_typo' is neither an embedded track"}});
  (void)check_cases(cases);
  // The byte-order mark that spreadsheet exports write is accepted, not refused.
  CHECK(track::load_track_csv(write("bom.csv", "\xEF\xBB\xBF" + ok)).length() == Approx(2 * kPi * 300.0).epsilon(1e-3));
}

TEST_CASE("bad vehicle files are refused with the file and the key", "[bad_input][vehicle]") {
  using P = model::VehicleParams;
  std::vector<Case> cases{
      vehicle_case("width -5", [](P& p) { p.width = -5; }, {"width = -5"}),
      vehicle_case("length 0", [](P& p) { p.length = 0; }, {"length = 0"}),
      vehicle_case("track_width -1.6", [](P& p) { p.track_width = -1.6; }, {"track_width = -1.6"}),
      vehicle_case("rpm_redline below rpm_idle", [](P& p) { p.powertrain.rpm_redline = 900; p.powertrain.rpm_idle = 1000; },
                   {"powertrain.rpm_redline must be above powertrain.rpm_idle"}),
      vehicle_case("engine_inertia 0", [](P& p) { p.powertrain.engine_inertia = 0; }, {"powertrain.engine_inertia = 0"}),
      vehicle_case("engine_inertia -1", [](P& p) { p.powertrain.engine_inertia = -1; }, {"powertrain.engine_inertia = -1"}),
      vehicle_case("steering.ratio 0", [](P& p) { p.steering.ratio = 0; }, {"steering.ratio = 0"}),
      vehicle_case("mass 1e300", [](P& p) { p.mass = 1e300; }, {"mass = 1e+300"}),
      vehicle_case("mass 0", [](P& p) { p.mass = 0; }, {"mass = 0"}),
      vehicle_case("h_cog 1e6", [](P& p) { p.h_cog = 1e6; }, {"h_cog = 1000000"}),
      vehicle_case("h_cog negative", [](P& p) { p.h_cog = -0.1; }, {"h_cog = -0.1"}),
      vehicle_case("lf 0", [](P& p) { p.lf = 0; }, {"lf = 0"}),
      vehicle_case("lr 10", [](P& p) { p.lr = 10; }, {"lr = 10"}),
      vehicle_case("Iz 0", [](P& p) { p.Iz = 0; }, {"Iz = 0"}),
      vehicle_case("wheel_radius 5 m", [](P& p) { p.wheel_radius = 5; }, {"wheel_radius = 5"}),
      vehicle_case("Iw_front 0", [](P& p) { p.Iw_front = 0; }, {"Iw_front = 0"}),
      vehicle_case("rho_air -1", [](P& p) { p.rho_air = -1; }, {"rho_air = -1"}),
      vehicle_case("cd_a 100", [](P& p) { p.cd_a = 100; }, {"cd_a = 100"}),
      vehicle_case("cl_a_rear 100", [](P& p) { p.cl_a_rear = 100; }, {"cl_a_rear = 100"}),
      vehicle_case("c_rr 1", [](P& p) { p.c_rr = 1; }, {"c_rr = 1"}),
      vehicle_case("tau_load_transfer 0", [](P& p) { p.tau_load_transfer = 0; }, {"tau_load_transfer = 0"}),
      vehicle_case("tyre B 0", [](P& p) { p.tyre_lat_front.B = 0; }, {"tyre_lat_front.B = 0"}),
      vehicle_case("tyre D0 negative", [](P& p) { p.tyre_lat_rear.D0 = -1; }, {"tyre_lat_rear.D0 = -1"}),
      vehicle_case("tyre E 2", [](P& p) { p.tyre_lon_front.E = 2; }, {"tyre_lon_front.E = 2"}),
      vehicle_case("tyre Fz0 0", [](P& p) { p.tyre_lon_rear.Fz0 = 0; }, {"tyre_lon_rear.Fz0 = 0"}),
      vehicle_case("steering.tau 0", [](P& p) { p.steering.tau = 0; }, {"steering.tau = 0"}),
      vehicle_case("steering.dead_time 1 s", [](P& p) { p.steering.dead_time = 1; }, {"steering.dead_time = 1"}),
      vehicle_case("steering.delta_max 2 rad", [](P& p) { p.steering.delta_max = 2; }, {"steering.delta_max = 2"}),
      vehicle_case("steering.rate_max 0", [](P& p) { p.steering.rate_max = 0; }, {"steering.rate_max = 0"}),
      vehicle_case("gear ratio 0", [](P& p) { p.powertrain.gear_ratios[2] = 0; }, {"powertrain.gear_ratios.2 = 0"}),
      vehicle_case("final_drive 100", [](P& p) { p.powertrain.final_drive = 100; }, {"powertrain.final_drive = 100"}),
      vehicle_case("efficiency 0", [](P& p) { p.powertrain.efficiency = 0; }, {"powertrain.efficiency = 0"}),
      vehicle_case("rpm_idle 50", [](P& p) { p.powertrain.rpm_idle = 50; }, {"powertrain.rpm_idle = 50"}),
      vehicle_case("rpm_limiter_band -1", [](P& p) { p.powertrain.rpm_limiter_band = -1; }, {"powertrain.rpm_limiter_band = -1"}),
      vehicle_case("engine_brake_torque -5", [](P& p) { p.powertrain.engine_brake_torque = -5; },
                   {"powertrain.engine_brake_torque = -5"}),
      vehicle_case("torque map rpm decreasing", [](P& p) { p.powertrain.torque_map.x[1] = p.powertrain.torque_map.x[0] - 1; },
                   {"powertrain.torque_map_rpm must increase"}),
      vehicle_case("torque map negative torque", [](P& p) { p.powertrain.torque_map.y[0] = -10; }, {"powertrain.torque_map_nm.0 = -10"}),
      vehicle_case("brakes.bias_front 1.5", [](P& p) { p.brakes.bias_front = 1.5; }, {"brakes.bias_front = 1.5"}),
      vehicle_case("brakes.pressure_max 0", [](P& p) { p.brakes.pressure_max = 0; }, {"brakes.pressure_max = 0"}),
      vehicle_case("brakes.torque_per_pa 0", [](P& p) { p.brakes.torque_per_pa = 0; }, {"brakes.torque_per_pa = 0"}),
      vehicle_case("three things wrong at once", [](P& p) { p.mass = -1; p.width = 0; p.c_rr = 5; },
                   {"mass = -1", "width = 0", "c_rr = 5"}),
      vehicle_text_case("a key missing", "name: x\nmass: 800\n", {"missing key"}),
      vehicle_text_case("an unknown key", io::format_vehicle_params(model::av24()) + "mass_kg: 800\n", {"unknown key 'mass_kg'", "line"}),
      vehicle_text_case("a word for a number", [] {
        std::string t = io::format_vehicle_params(model::av24());
        const auto at = t.find("\nmass: ");
        return t.substr(0, at) + "\nmass: heavy" + t.substr(t.find('\n', at + 1));
      }(), {"key 'mass' is not a number", "line"}),
      vehicle_text_case("nan", [] {
        std::string t = io::format_vehicle_params(model::av24());
        const auto at = t.find("\nmass: ");
        return t.substr(0, at) + "\nmass: .nan" + t.substr(t.find('\n', at + 1));
      }(), {"key 'mass' is not finite"}),
      vehicle_text_case("a syntax error", "name: x\nmass: [800\n", {"YAML syntax error at line"}),
      vehicle_text_case("a list, not a map", "- 1\n- 2\n", {"a vehicle file must be a YAML map"}),
      vehicle_text_case("nested aliases (the billion laughs)", [] {
        std::string t = "a: &a [x, x, x, x, x, x, x, x, x, x]\n";
        for (char c = 'b'; c <= 'j'; ++c)
          t += std::string(1, c) + ": &" + c + " [*" + char(c - 1) + ", *" + char(c - 1) + ", *" + char(c - 1) + ", *" +
               char(c - 1) + ", *" + char(c - 1) + ", *" + char(c - 1) + ", *" + char(c - 1) + ", *" + char(c - 1) + ", *" +
               char(c - 1) + ", *" + char(c - 1) + "]\n";
        return t;
      }(), {"expands to more than 100000 nodes"}),
      vehicle_text_case("nested 20 deep", [] {
        std::string t = "mass: ";
        for (int i = 0; i < 20; ++i) t += "{k: ";
        return t + "1" + std::string(20, '}') + "\n";
      }(), {"key 'mass.k.k.k", "nested deeper than 16"}),
      vehicle_text_case("a map as a key", "? {a: 1}\n: 2\n", {"is not a plain name", "line"}),
      vehicle_text_case("a sequence as a key", "? [a, b]\n: 2\n", {"is not a plain name"}),
  };
  cases.push_back({"vehicle: /dev/zero", [] { (void)io::load_vehicle_params("/dev/zero"); }, Expect::Input, {"/dev/zero", "not a regular file"}});
  const fs::path big = write("big.yaml", "name: x\n");
  fs::resize_file(big, (1ull << 20) + 1);
  cases.push_back({"vehicle: a file over 1 MiB", [big] { (void)io::load_vehicle_params(big); }, Expect::Input, {"big.yaml", "1048577"}});
  cases.push_back({"vehicle: no such preset or file", [] { (void)apps::load_vehicle("av25"); }, Expect::Input, {"av25"}});
  (void)check_cases(cases);
}

TEST_CASE("bad scenario files are refused with the file and the key", "[bad_input][scenario]") {
  std::string many;
  for (int i = 0; i < 65; ++i) many += "  - {s0: " + std::to_string(10 * i) + "}\n";
  std::vector<Case> cases{
      {"scenario: no name", [] { (void)io::parse_scenario("laps: 1\n", "s.yaml"); }, Expect::Input, {"s.yaml", "missing key 'name'"}},
      scenario_case("an unknown top-level key", "lapz: 2\n", {"unknown key 'lapz'", "line 2"}),
      scenario_case("an unknown params key", "params: {pp_lookahead: 8}\n", {"unknown key 'params.pp_lookahead' for kind 'race'", "known: "}),
      scenario_case("a params key of another kind", "params: {fail_from: 3}\n", {"unknown key 'params.fail_from' for kind 'race'"}),
      scenario_case("a params value out of range", "params: {pp_lookahead_min: 1000}\n", {"params.pp_lookahead_min = 1000", "is outside [1.000000, 100.000000] m"}),
      scenario_case("a flag of 0.5", "params: {abs: 0.5}\n", {"params.abs is a flag: 0 or 1"}),
      scenario_case("a count of 1.5", "params: {grip_min_samples: 1.5}\n", {"params.grip_min_samples must be a whole number"}),
      scenario_case("a negative tc_band", "params: {tc_band: -1}\n", {"params.tc_band = -1"}),
      scenario_case("estimation params out of range", "kind: estimation\nparams: {outlier_prob: 2}\n", {"params.outlier_prob = 2"}),
      scenario_case("radar params out of range", "kind: radar\nparams: {ghost_probability: 1.5}\n", {"params.ghost_probability = 1.5"}),
      scenario_case("abs params on kind abs, a driver knob", "kind: abs\nparams: {pp_lookahead_min: 8}\n",
                    {"unknown key 'params.pp_lookahead_min' for kind 'abs'"}),
      scenario_case("a params value that is a word", "params: {abs: yes}\n", {"key 'params.abs' is not a number"}),
      scenario_case("params not a map", "params: 3\n", {"'params' must be a map of numbers"}),
      scenario_case("an unknown kind", "kind: drag_race\n", {"unknown kind 'drag_race'"}),
      scenario_case("mu 100", "mu: 100\n", {"mu = 100"}),
      scenario_case("mu 0", "mu: 0\n", {"mu = 0"}),
      scenario_case("control_rate_hz 1e-9", "control_rate_hz: 1e-9\n", {"control_rate_hz = 1e-09"}),
      scenario_case("control_rate_hz 1e6", "control_rate_hz: 1e6\n", {"control_rate_hz = 1000000"}),
      scenario_case("dt 1e-9", "dt: 1e-9\n", {"dt = 1e-09"}),
      scenario_case("dt 1 s", "dt: 1\n", {"dt = 1"}),
      scenario_case("t_max 1e12 with laps 0", "t_max: 1e12\nlaps: 0\n", {"t_max = 1e+12"}),
      scenario_case("t_max / dt over 1e8 steps", "t_max: 86400\ndt: 1e-4\n", {"physics steps; the limit is 1e8"}),
      scenario_case("actuation_latency 1e9", "actuation_latency: 1e9\n", {"actuation_latency = 1e+09"}),
      scenario_case("actuation_latency negative", "actuation_latency: -0.01\n", {"actuation_latency = -0.01"}),
      scenario_case("vmax_kph 1e300", "vmax_kph: 1e300\n", {"vmax_kph = 1e+300"}),
      scenario_case("start_speed_kph -1", "start_speed_kph: -1\n", {"start_speed_kph = -1"}),
      scenario_case("ax_max 0", "ax_max: 0\n", {"ax_max = 0"}),
      scenario_case("ax_min positive", "ax_min: 5\n", {"ax_min = 5"}),
      scenario_case("laps 1.5", "laps: 1.5\n", {"'laps' must be an integer"}),
      scenario_case("laps -1", "laps: -1\n", {"'laps' must be an integer in [0, 1000]"}),
      scenario_case("laps 1e6", "laps: 1000000\n", {"'laps' must be an integer in [0, 1000]"}),
      scenario_case("seed -1", "seed: -1\n", {"'seed' must be an integer"}),
      scenario_case("seed 1e20", "seed: 1e20\n", {"'seed' must be an integer"}),
      scenario_case("grip_margin 0.3", "grip_margin: 0.3\n", {"grip_margin = 0.3"}),
      scenario_case("grip_margin 2", "grip_margin: 2\n", {"grip_margin = 2"}),
      scenario_case("estimator maybe", "estimator: maybe\n", {"'estimator' must be true or false"}),
      scenario_case("a name that is a list", "description: [a, b]\n", {"'description' must be a string"}),
      scenario_case("65 opponents", "opponents:\n" + many, {"lists 65 opponents; the limit is 64"}),
      scenario_case("an opponent of negative length", "opponents:\n  - {length: -4}\n", {"opponents.0.length = -4"}),
      scenario_case("an opponent at s0 1e300", "opponents:\n  - {s0: 1e300}\n", {"opponents.0.s0 = 1e+300"}),
      scenario_case("an opponent at speed_scale -1", "opponents:\n  - {speed_scale: -1}\n", {"opponents.0.speed_scale = -1"}),
      scenario_case("an opponent 0 m wide", "opponents:\n  - {}\n  - {width: 0}\n", {"opponents.1.width = 0"}),
      scenario_case("an opponent 1 km to the side", "opponents:\n  - {lateral_offset: 1000}\n", {"opponents.0.lateral_offset = 1000"}),
      scenario_case("an unknown opponent key", "opponents:\n  - {speed: 50}\n", {"unknown key 'opponents.0.speed'"}),
      scenario_case("an opponent that is not a map", "opponents:\n  - 5\n", {"'opponents.0' must be a map"}),
      scenario_case("opponents not a list", "opponents: 3\n", {"'opponents' must be a list"}),
      scenario_case("plant mass_scale 3", "plant: {mass_scale: 3}\n", {"plant.mass_scale = 3"}),
      scenario_case("plant extra_latency 1 s", "plant: {extra_latency: 1}\n", {"plant.extra_latency = 1"}),
      scenario_case("plant steering_offset 0.2 rad", "plant: {steering_offset: 0.2}\n", {"plant.steering_offset = 0.2"}),
      scenario_case("an unknown plant key", "plant: {grip: 1}\n", {"unknown key 'plant.grip'"}),
      scenario_case("plant not a map", "plant: 1\n", {"'plant' must be a map"}),
      scenario_case("a YAML syntax error", "mu: [0.5\n", {"YAML syntax error at line"}),
      scenario_case("YAML nested 20,000 deep", "params: " + std::string(20000, '[') + std::string(20000, ']') + "\n",
                    {"YAML nested deeper than", "levels at line 2"}),
      scenario_case("a list for the whole file", "- a\n", {"YAML syntax error"}),
      scenario_case("a sequence as a key", "? [a]\n: 1\n", {"line"}),
      scenario_case("several numbers wrong at once", "mu: 100\ndt: 5\nvmax_kph: -1\n", {"mu = 100", "dt = 5", "vmax_kph = -1"}),
  };
  cases.push_back({"scenario: /dev/zero", [] { (void)io::load_scenario("/dev/zero"); }, Expect::Input, {"/dev/zero", "not a regular file"}});
  cases.push_back({"scenario: neither built in nor a file", [] { (void)apps::find_scenario("demo_lvmz"); }, Expect::Input,
                   {"unknown scenario 'demo_lvmz'", "built-in: "}});
  (void)check_cases(cases);
}

TEST_CASE("bad ars-raceline command lines are refused by option", "[bad_input][cli]") {
  const auto rl = [](std::vector<std::string> extra) {
    std::vector<std::string> v{"ims", "-o", "x.csv"};
    v.insert(v.end(), extra.begin(), extra.end());
    return v;
  };
  std::vector<Case> cases{
      raceline_case("--width -5", rl({"--width", "-5"}), {"option --width = -5 is outside [0.1, 20] m"}),
      raceline_case("--width 0", rl({"--width", "0"}), {"option --width = 0"}),
      raceline_case("--width 25", rl({"--width", "25"}), {"option --width = 25"}),
      raceline_case("--kappa-max 0", rl({"--kappa-max", "0"}), {"option --kappa-max = 0"}),
      raceline_case("--kappa-max 5", rl({"--kappa-max", "5"}), {"option --kappa-max = 5"}),
      raceline_case("--step 1e-4", rl({"--step", "1e-4"}), {"option --step = 0.0001"}),
      raceline_case("--step 1000", rl({"--step", "1000"}), {"option --step = 1000"}),
      raceline_case("--step-out 1e-6", rl({"--step-out", "1e-6"}), {"option --step-out = 1e-06"}),
      raceline_case("--smooth -1", rl({"--smooth", "-1"}), {"option --smooth = -1"}),
      raceline_case("--smooth 1e6", rl({"--smooth", "1e6"}), {"option --smooth = 1e+06"}),
      raceline_case("--step-prep 1e-5", rl({"--smooth", "10", "--step-prep", "1e-5"}), {"option --step-prep = 1e-05"}),
      raceline_case("--mu 0", rl({"--vehicle", "av24", "--mu", "0"}), {"option --mu = 0"}),
      raceline_case("--mu 10", rl({"--vehicle", "av24", "--mu", "10"}), {"option --mu = 10"}),
      raceline_case("--margin 0.3", rl({"--vehicle", "av24", "--margin", "0.3"}), {"option --margin = 0.3"}),
      raceline_case("--margin 1.5", rl({"--vehicle", "av24", "--margin", "1.5"}), {"option --margin = 1.5"}),
      raceline_case("--step abc", rl({"--step", "abc"}), {"option --step: 'abc' is not a number"}),
      raceline_case("--step nan", rl({"--step", "nan"}), {"option --step: 'nan' is not a number"}),
      raceline_case("--step inf", rl({"--step", "inf"}), {"option --step: 'inf' is not a number"}),
      raceline_case("--step 1e400", rl({"--step", "1e400"}), {"option --step: '1e400' is not a number"}),
      raceline_case("--step 3m", rl({"--step", "3m"}), {"option --step: '3m' is not a number"}),
      raceline_case("--step without a value", rl({"--step"}), {"option --step needs a value"}),
      raceline_case("an unknown option", rl({"--fast"}), {"unknown option '--fast'"}),
      raceline_case("two tracks", rl({"lvms"}), {"more than one TRACK given ('ims', 'lvms')"}),
      raceline_case("no track", {"-o", "x.csv"}, {"no TRACK given"}),
      raceline_case("no output", {"ims"}, {"no output file given"}),
      raceline_case("--mu without --vehicle", rl({"--mu", "0.9"}), {"--mu needs --vehicle"}),
      raceline_case("--margin without --vehicle", rl({"--margin", "0.9"}), {"--margin needs --vehicle"}),
      raceline_case("--mu with the tum_default profile", rl({"--vehicle", "tum_default", "--mu", "0.9"}),
                    {"--mu needs --vehicle with a vehicle model, not tum_default"}),
      raceline_case("an empty --vehicle", rl({"--vehicle", ""}), {"option --vehicle has an empty value"}),
      raceline_case("an empty TRACK", {"", "-o", "x.csv"}, {"an empty argument where TRACK was expected"}),
      raceline_case("--mu and --margin", rl({"--vehicle", "av24", "--mu", "0.9", "--margin", "0.9"}),
                    {"--mu and --margin exclude each other"}),
  };
  (void)check_cases(cases);
}

TEST_CASE("bad ars-race-demo and ars-sim command lines are refused by option", "[bad_input][cli]") {
  std::vector<Case> cases{
      demo_case("--laps 0", {"--laps", "0"}, {"option --laps = 0 is outside [1, 100]"}),
      demo_case("--laps 101", {"--laps", "101"}, {"option --laps = 101"}),
      demo_case("--laps 1.5", {"--laps", "1.5"}, {"option --laps needs an integer"}),
      demo_case("--laps 1e30", {"--laps", "1e30"}, {"option --laps needs an integer"}),
      demo_case("--vmax 5", {"--vmax", "5"}, {"option --vmax = 5 is outside [10, 400] km/h"}),
      demo_case("--vmax 500", {"--vmax", "500"}, {"option --vmax = 500"}),
      demo_case("--mu 0", {"--mu", "0"}, {"option --mu = 0"}),
      demo_case("--mu 2", {"--mu", "2"}, {"option --mu = 2"}),
      demo_case("--seed -1", {"--seed", "-1"}, {"option --seed = -1"}),
      demo_case("--seed 1e20", {"--seed", "1e20"}, {"option --seed"}),
      demo_case("--controller ppx", {"--controller", "ppx"}, {"--controller must be pp, lmpc or mppi"}),
      demo_case("--estimator maybe", {"--estimator", "maybe"}, {"--estimator must be on or off"}),
      demo_case("--track without a value", {"--track"}, {"option --track needs a value"}),
      demo_case("an unknown option", {"--turbo"}, {"unknown option '--turbo'"}),
      demo_case("a stray argument", {"lvms"}, {"unknown option 'lvms'"}),
      sim_case("no command", {}, {"no command given"}),
      sim_case("an unknown command", {"race"}, {"unknown command 'race'"}),
      sim_case("run without a scenario", {"run"}, {"run needs a scenario name or file"}),
      sim_case("run with an option for a scenario", {"run", "--json"}, {"run's scenario name or file missing before '--json'"}),
      sim_case("run with an empty scenario", {"run", ""}, {"run's scenario name or file is empty"}),
      sim_case("sweep merge of an empty file name", {"sweep", "merge", ""}, {"a shard file is empty"}),
      sim_case("run --seed -1", {"run", "demo_lvms", "--seed", "-1"}, {"option --seed = -1"}),
      sim_case("run --seed 1.5", {"run", "demo_lvms", "--seed", "1.5"}, {"option --seed needs an integer"}),
      sim_case("run --duration (export-sensors only)", {"run", "demo_lvms", "--duration", "5"}, {"unknown option '--duration'"}),
      sim_case("export-sensors --duration 0", {"export-sensors", "demo_lvms", "--out", "d", "--duration", "0"},
               {"option --duration = 0 is outside [0.001, 86400] s"}),
      sim_case("export-sensors --duration 1e9", {"export-sensors", "demo_lvms", "--out", "d", "--duration", "1e9"},
               {"option --duration = 1e+09"}),
      sim_case("export-sensors without --out", {"export-sensors", "demo_lvms"}, {"export-sensors needs --out DIR"}),
      sim_case("export-sensors --json", {"export-sensors", "demo_lvms", "--out", "d", "--json"}, {"unknown option '--json'"}),
      sim_case("list with an argument", {"list", "all"}, {"list takes no arguments"}),
      sim_case("sweep without a target", {"sweep"}, {"sweep needs a time-trial scenario"}),
      sim_case("sweep without seeds", {"sweep", "time_trial"}, {"sweep needs --seeds"}),
      sim_case("sweep --seeds 9-1", {"sweep", "time_trial", "--seeds", "9-1"}, {"'9-1' runs backwards"}),
      sim_case("sweep --seeds 1-1e7", {"sweep", "time_trial", "--seeds", "1-10000000"}, {"1000000"}),
      sim_case("sweep --seeds 1,4,4", {"sweep", "time_trial", "--seeds", "1,4,4"}, {"--seeds: seed 4 is listed twice"}),
      sim_case("sweep --seeds 1-5,3", {"sweep", "time_trial", "--seeds", "1-5,3"}, {"--seeds: seed 3 is listed twice"}),
      sim_case("sweep --threads 0", {"sweep", "time_trial", "--seeds", "1", "--threads", "0"}, {"option --threads = 0"}),
      sim_case("sweep --threads 1000", {"sweep", "time_trial", "--seeds", "1", "--threads", "1000"}, {"option --threads = 1000"}),
      sim_case("sweep --shard 3/3", {"sweep", "time_trial", "--seeds", "1-3", "--shard", "3/3"}, {"'3/3' is not I/N"}),
      sim_case("sweep --param of no one", {"sweep", "time_trial", "--seeds", "1", "--param", "boost=1"},
               {"'boost' is not one of the driver's knobs"}),
      sim_case("sweep --param without =", {"sweep", "time_trial", "--seeds", "1", "--param", "tc_band"}, {"--param needs KEY=VALUE"}),
      sim_case("sweep --param not a number", {"sweep", "time_trial", "--seeds", "1", "--param", "tc_band=wide"},
               {"--param tc_band: 'wide' is not a number"}),
      sim_case("sweep --param out of range", {"sweep", "time_trial", "--seeds", "1", "--param", "tc_band=100"},
               {"params.tc_band = 100"}),
      sim_case("sweep merge without files", {"sweep", "merge"}, {"sweep merge needs the JSON-lines files"}),
  };
  (void)check_cases(cases);
}

TEST_CASE("ars-sim refuses a scenario whose params the kind does not know before running it", "[bad_input][scenario]") {
  // Built-in scenarios reach run_scenario without the loader: the kind's table is checked there.
  sim::Scenario sc = apps::find_scenario("abs_straight");
  sc.params["abs_feed_forward"] = 2.0;
  CHECK_THROWS_WITH(apps::run_scenario(sc), Contains("scenario 'abs_straight': params.abs_feed_forward = 2"));
  sc.params = {{"speed", 1.0}};
  CHECK_THROWS_WITH(apps::run_scenario(sc), Contains("unknown key 'params.speed' for kind 'abs' (known: stop_speed_kph, abs_feed_forward)"));
  // And every built-in scenario passes its own kind's table.
  for (const sim::Scenario& s : apps::builtin_scenarios()) {
    INFO(s.name);
    CHECK(apps::scenario_param_problems(s).empty());
  }
}

TEST_CASE("the bad-input cases run under a memory bound", "[bad_input]") {
#ifdef ARS_TEST_ASAN
  CHECK_THAT(std::string(__asan_default_options()), Contains("max_allocation_size_mb=200"));
#else
  REQUIRE(kAddressSpaceCapped);
  rlimit cap{};
  REQUIRE(getrlimit(RLIMIT_AS, &cap) == 0);
  CHECK(cap.rlim_cur != RLIM_INFINITY);
  // A 300 MB allocation is refused under the cap, so an unchecked size fails instead of growing.
  CHECK_THROWS_AS(std::vector<char>(300u << 20), std::bad_alloc);
#endif
}
