// ars-dbw-node as a separate process over a socketpair, with this test as the DBW: a recorded
// command stream goes out as frames at the command rate with the right values; when the stream
// ends the node safe-stops within 100 ms plus one cycle; its last act is a safe-stop frame set;
// and its own recording replays through `ars-dbw-node replay` with nothing lost.
#include <catch2/catch.hpp>

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "ars/can/dbw.hpp"
#include "ars/can/transport.hpp"
#include "can_test_util.hpp"

extern char** environ;
using namespace ars::can;

namespace {

constexpr double kPiNode = 3.14159265358979323846;

struct Child {
  pid_t pid = -1;
  int wait() const {
    int st = 0;
    if (::waitpid(pid, &st, 0) != pid) return -1;
    return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
  }
};

/// Starts the node with `fd` as its descriptor 3 and stdout into `out`.
Child spawn_node(const std::vector<std::string>& args, int fd, const std::string& out) {
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_adddup2(&fa, fd, 3);
  posix_spawn_file_actions_addopen(&fa, 1, out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  std::vector<char*> argv;
  std::vector<std::string> all = {ARS_DBW_NODE};
  all.insert(all.end(), args.begin(), args.end());
  for (auto& a : all) argv.push_back(a.data());
  argv.push_back(nullptr);
  Child c;
  const int rc = posix_spawn(&c.pid, argv[0], &fa, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  REQUIRE(rc == 0);
  return c;
}

std::string slurp(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

struct Seen {
  double t;          // receive time since the first frame [s]
  ActuatorCommand c; // what the emulated DBW applies after this cycle's frames
};

}  // namespace

TEST_CASE("ars-dbw-node: command stream out at 100 Hz, safe stop 100 ms after it ends, replayable recording", "[can][node]") {
  const Database* db = ars_test::indy_dbc();
  if (!db) {
    WARN("../shared/data/can/CAN1-INDY-V14.dbc absent: skipped");
    return;
  }
  const auto dir = std::filesystem::temp_directory_path() / ("ars_dbw_node_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string cmds = (dir / "cmds.csv").string(), rec = (dir / "rec.log").string(), out = (dir / "out.json").string();
  {
    std::ofstream f(cmds);
    f << "t,delta,throttle,brake,gear\n";
    for (int k = 0; k <= 50; ++k) f << k * 0.01 << ",0.05,0.3,0,3\n";  // 0.5 s of commands
  }
  auto [node_end, dbw_end] = FdTransport::pair();
  const Child node = spawn_node({"run", "--dbc", ars_test::indy_dbc_path(), "--fd", "3", "--commands", cmds, "--duration", "1.2",
                                 "--record", rec},
                                node_end.fd(), out);
  node_end = FdTransport(-1);  // the child holds its copy

  DbwSettings ds;
  DbwEmulator emu(*db, ds, EmulatorSettings{});
  VehicleFeedback fb;
  std::array<CanFrame, DbwEmulator::kReports> reports;
  using clock = std::chrono::steady_clock;
  std::optional<clock::time_point> t0;
  std::vector<Seen> seen;
  std::size_t steering_frames = 0, sent_reports = 0;
  double next_report = 0.0;
  BaseToCarSummary base;
  CanFrame f;
  while (true) {
    const IoStatus st = dbw_end.receive(f, 0.002);
    const auto now = clock::now();
    if (st == IoStatus::Closed) break;
    REQUIRE((st == IoStatus::Ok || st == IoStatus::Timeout));
    if (!t0 && st == IoStatus::Ok) t0 = now;  // the node's first cycle
    if (!t0) continue;
    const double t = std::chrono::duration<double>(now - *t0).count();
    REQUIRE(t < 10.0);
    if (st == IoStatus::Ok) {
      emu.receive(f, t);
      if (f.id == db->at("steering_cmd").id) ++steering_frames;
      if (f.id == db->at("ct_report").id) seen.push_back({t, emu.applied(t)});  // the last frame of each cycle
    }
    if (t >= next_report) {  // the DBW's reports and the base station's heartbeat at 100 Hz
      base.heartbeat = (base.heartbeat + 1) % 16;
      emu.set_base(base);
      emu.reports(fb, reports);
      for (const auto& r : reports) {
        if (dbw_end.send(r) == IoStatus::Ok) ++sent_reports;
      }
      next_report += 0.01;
    }
  }
  REQUIRE(node.wait() == 0);
  const std::string summary = slurp(out);
  INFO(summary);
  REQUIRE(!seen.empty());

  // Rates: 1.2 s of 100 Hz cycles plus the final safe-stop set, within 10 % (scheduling).
  CHECK(steering_frames >= 108);
  CHECK(steering_frames <= 133);
  // Values while the stream runs: 0.05 rad x 15 of motor angle (0.5 deg counts), 30 %, gear 3.
  std::size_t nominal = 0;
  double t_safe = -1.0;
  for (const Seen& s : seen) {
    if (s.t < 0.45) {
      ++nominal;
      CHECK(s.c.delta == Approx(0.05).margin(0.25 * kPiNode / 180 / 15));
      CHECK(s.c.throttle == Approx(0.3).margin(5e-5));
      CHECK(s.c.brake == 0.0);
      CHECK(s.c.gear == 3);
    }
    if (t_safe < 0 && s.c.throttle == 0.0 && s.c.brake > 0.0) t_safe = s.t;
  }
  CHECK(nominal >= 40);
  // The stream's last command is at 0.5 s of the node's clock: the safe stop is due by
  // 0.5 + 0.1 + one 10 ms cycle. The node's own clock (its JSON summary) is held to that, with
  // 10 ms for the lateness of its cycles under load; the frames' arrival here, which adds two processes' scheduling
  // on a loaded 2-core sanitizer run (other tests and a compile share it), within 100 ms more.
  const auto k = summary.find("\"safe_stop_s\":");
  REQUIRE(k != std::string::npos);
  const double node_t_stop = std::stod(summary.substr(k + 14));
  CHECK(node_t_stop > 0.5 + 0.1);
  CHECK(node_t_stop <= 0.5 + 0.1 + 0.01 + 0.01);
  REQUIRE(t_safe > 0.0);
  CHECK(t_safe >= 0.5 + 0.1 - 0.05);
  CHECK(t_safe <= 0.5 + 0.1 + 0.01 + 0.1);
  // The last frame set: throttle 0, the full 2 MPa safe-stop brake, the steering held.
  CHECK(seen.back().c.throttle == 0.0);
  CHECK(seen.back().c.brake == 2e6);
  CHECK(seen.back().c.delta == Approx(0.05).margin(0.25 * kPiNode / 180 / 15));
  CHECK(summary.find("\"reasons\":\"lost_controller+shutdown\"") != std::string::npos);
  CHECK(summary.find("\"counter_gap\":0") != std::string::npos);
  CHECK(summary.find("\"unknown_id\":0") != std::string::npos);
  CHECK(summary.find("\"wrong_length\":0") != std::string::npos);

  // The recording holds every frame both ways and replays with nothing unknown or malformed.
  const std::string rep_out = (dir / "replay.json").string(), csv = (dir / "replay.csv").string();
  const Child replay = spawn_node({"replay", "--dbc", ars_test::indy_dbc_path(), "--log", rec, "--out", csv}, 0, rep_out);
  REQUIRE(replay.wait() == 0);
  const std::string rj = slurp(rep_out);
  INFO(rj);
  const std::size_t recorded = std::size_t(std::count(std::istreambuf_iterator<char>(std::ifstream(rec).rdbuf()), {}, '\n'));
  CHECK(recorded >= 5 * steering_frames);  // five command frames a cycle, plus the reports
  CHECK(rj.find("\"frames\":" + std::to_string(recorded) + ",\"decoded\":" + std::to_string(recorded)) != std::string::npos);
  CHECK(rj.find("\"faults\":{}") != std::string::npos);
  CHECK(slurp(csv).find("steering_cmd,steering_motor_ang_cmd,43") != std::string::npos);  // 0.05 x 15 rad = 42.97 deg -> 43.0
  std::filesystem::remove_all(dir);
}

TEST_CASE("ars-dbw-node: a silent DBW is a lost DBW; bad arguments are named", "[can][node]") {
  const Database* db = ars_test::indy_dbc();
  if (!db) {
    WARN("../shared/data/can/CAN1-INDY-V14.dbc absent: skipped");
    return;
  }
  const auto dir = std::filesystem::temp_directory_path() / ("ars_dbw_node2_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string out = (dir / "out.json").string();
  auto [node_end, dbw_end] = FdTransport::pair();
  const Child node = spawn_node({"run", "--dbc", ars_test::indy_dbc_path(), "--fd", "3", "--duration", "0.3"}, node_end.fd(), out);
  node_end = FdTransport(-1);
  CanFrame f;
  std::size_t frames = 0;
  while (dbw_end.receive(f, 5.0) == IoStatus::Ok) ++frames;
  REQUIRE(node.wait() == 0);
  CHECK(frames >= 5 * 25);
  const std::string summary = slurp(out);
  INFO(summary);
  CHECK(summary.find("lost_controller+lost_dbw+shutdown") != std::string::npos);
  // Bad arguments: exit 1 or 2 with the option named on stderr (checked by exit code here; the
  // CTest entries check the messages).
  const Child bad = spawn_node({"run", "--dbc", ars_test::indy_dbc_path(), "--fd", "3", "--rate", "5000"}, 0, out);
  CHECK(bad.wait() == 1);
  std::filesystem::remove_all(dir);
}
