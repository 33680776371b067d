// Bounded readers (issue 18, rule 3): every file reader refuses what is not a regular file before
// reading a byte, checks the size before reading, stops a line at its cap, and accepts a UTF-8
// byte-order mark. Each case asserts the error class and that the message names the file (and
// the line where there is one). The oversized files are sparse (resize_file), so the size check
// is what keeps the test from reading gigabytes; a device or FIFO that were read would hang the
// test (/dev/zero never ends, a FIFO without a writer blocks in open), so the refusal is what
// lets it finish.
#include <catch2/catch.hpp>

#include <sys/stat.h>

#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <string>
#include <vector>

#include "ars/core/bounded_io.hpp"
#include "ars/core/error.hpp"
#include "ars/core/numeric_csv.hpp"
#include "ars/planning/race_line.hpp"
#include "ars/track/csv.hpp"

namespace fs = std::filesystem;
using Catch::Matchers::Contains;

namespace {

struct TempDir {
  fs::path dir;
  TempDir() {
    dir = fs::temp_directory_path() / ("ars_bounded_io_" + std::to_string(::getpid()));
    fs::create_directories(dir);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(dir, ec);
  }
  fs::path write(const std::string& name, const std::string& text) const {
    const fs::path p = dir / name;
    std::ofstream(p, std::ios::binary) << text;
    return p;
  }
  fs::path sparse(const std::string& name, std::uintmax_t bytes) const {
    const fs::path p = write(name, "");
    fs::resize_file(p, bytes);
    return p;
  }
};

// A 4-station square track (100 m sides, 5 m each side), comma format.
std::string square_track() {
  return "# x_m,y_m,w_tr_right_m,w_tr_left_m\n0,0,5,5\n100,0,5,5\n100,100,5,5\n0,100,5,5\n";
}

// The three path readers, each named for the messages.
struct Reader {
  const char* name;
  std::function<void(const fs::path&)> read;
};
const std::vector<Reader>& readers() {
  static const std::vector<Reader> r{
      {"track", [](const fs::path& p) { (void)ars::track::load_track_csv(p); }},
      {"numeric csv", [](const fs::path& p) { (void)ars::read_numeric_csv(p.string(), "t,x"); }},
      {"trajectory", [](const fs::path& p) { (void)ars::planning::read_trajectory(p.string()); }},
  };
  return r;
}

}  // namespace

TEST_CASE("readers refuse what is not a regular file, naming it, before reading", "[core][io][bounded]") {
  TempDir tmp;
  const fs::path fifo = tmp.dir / "fifo.csv";
  REQUIRE(::mkfifo(fifo.c_str(), 0600) == 0);
  const std::vector<fs::path> paths{"/dev/zero", "/dev/null", tmp.dir, fifo};
  for (const Reader& r : readers()) {
    for (const fs::path& p : paths) {
      INFO(r.name << " on " << p);
      CHECK_THROWS_AS(r.read(p), ars::InputError);
      CHECK_THROWS_WITH(r.read(p), Contains("'" + p.string() + "' is not a regular file"));
    }
    const fs::path missing = tmp.dir / "no_such.csv";
    CHECK_THROWS_WITH(r.read(missing), Contains("'" + missing.string() + "': no such file"));
  }
}

TEST_CASE("readers check the file size before reading it", "[core][io][bounded]") {
  TempDir tmp;
  // Sparse: the size is on record, no disk and no read. Over every reader's limit.
  const fs::path big = tmp.sparse("big.csv", (2ull << 30) + 1);
  for (const Reader& r : readers()) {
    INFO(r.name);
    CHECK_THROWS_AS(r.read(big), ars::InputError);
    CHECK_THROWS_WITH(r.read(big), Contains("'" + big.string() + "' has 2147483649 bytes; the limit is"));
  }
  // The track limit is 64 MiB: one byte over is refused with both numbers.
  const fs::path over = tmp.sparse("over.csv", (64ull << 20) + 1);
  CHECK_THROWS_WITH(ars::track::load_track_csv(over), Contains("has 67108865 bytes; the limit is 67108864"));
  // read_bounded (the YAML loaders' reader) by its own limit.
  const fs::path yaml = tmp.sparse("big.yaml", 2000);
  CHECK_THROWS_WITH(ars::read_bounded(yaml, "YAML file", ars::FileLimits{1000, 256}),
                    Contains("YAML file '" + yaml.string() + "' has 2000 bytes; the limit is 1000"));
}

TEST_CASE("a line longer than its cap stops the read and names the line", "[core][io][bounded]") {
  TempDir tmp;
  const std::string long_line(100'000, '1');  // no newline for 100 kB
  const fs::path track = tmp.write("long.csv", "0,0,5,5\n" + long_line + "\n");
  CHECK_THROWS_AS(ars::track::load_track_csv(track), ars::ParseError);
  CHECK_THROWS_WITH(ars::track::load_track_csv(track), Contains(track.string() + ":2: line longer than 4096"));
  const fs::path traj = tmp.write("long_traj.csv", "# s;x;y;psi;kappa;vx;ax\n" + long_line);
  CHECK_THROWS_WITH(ars::planning::read_trajectory(traj.string()), Contains(traj.string() + ":2: line longer than 4096"));
  const fs::path log = tmp.write("long_log.csv", "t,x\n" + long_line);
  ars::NumericCsvSettings s;
  s.max_line_length = 64;
  CHECK_THROWS_WITH(ars::read_numeric_csv(log.string(), "t,x", s), Contains(log.string() + ":2: line longer than 64"));

  // The cap holds on a stream too: BoundedLines never holds more than its limit of one line.
  std::istringstream in(std::string(10'000, 'x') + "\nshort\n");
  ars::BoundedLines lines(in, 100);
  std::string line;
  REQUIRE(lines.next(line));
  CHECK(lines.too_long());
  CHECK(line.size() == 100);
  CHECK_THROWS_AS(ars::BoundedLines(in, 8), ars::InputError);  // the cap itself has a range
}

TEST_CASE("a UTF-8 byte-order mark, as spreadsheets write it, is accepted", "[core][io][bounded]") {
  TempDir tmp;
  const std::string bom = "\xEF\xBB\xBF";
  const ars::track::Track plain = ars::track::load_track_csv(tmp.write("plain.csv", square_track()));
  const ars::track::Track with_bom = ars::track::load_track_csv(tmp.write("bom.csv", bom + square_track()));
  CHECK(with_bom.length() == plain.length());
  // Without a comment line first: the BOM sits in front of the first number.
  const std::string data = "0,0,5,5\n100,0,5,5\n100,100,5,5\n0,100,5,5\n";
  CHECK(ars::track::load_track_csv(tmp.write("bom_data.csv", bom + data)).length() == plain.length());
  const ars::NumericCsv csv = ars::read_numeric_csv(tmp.write("bom_log.csv", bom + "t,x\n0,1\n0.5,2\n").string(), "t,x");
  REQUIRE(csv.rows() == 2);
  CHECK(csv.value(1, 1) == 2.0);
  CHECK(ars::read_bounded(tmp.write("bom.yaml", bom + "a: 1\n"), "YAML file") == "a: 1\n");
  // Only at the start: a BOM inside a line is a bad number, reported with its line.
  CHECK_THROWS_WITH(ars::read_numeric_csv(tmp.write("mid.csv", "t,x\n0,1\n" + bom + "1,2\n").string(), "t,x"),
                    Contains(":3: column 1: not a finite number"));
}

TEST_CASE("FileLimits and the reader settings have ranges", "[core][io][bounded]") {
  TempDir tmp;
  const fs::path p = tmp.write("t.csv", square_track());
  CHECK_THROWS_WITH(ars::open_bounded(p, "file", ars::FileLimits{0, 1024}), Contains("max_bytes must be in [1, 2^31]"));
  CHECK_THROWS_WITH(ars::open_bounded(p, "file", ars::FileLimits{1024, 4}), Contains("max_line_length must be in [16, 2^24]"));
  CHECK_NOTHROW(ars::open_bounded(p, "file", ars::FileLimits{1024, 16}));
}
