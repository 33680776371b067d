// ars-dbw-node's DDS side (issue 16), as a process: this test is the controller on DDS and the
// DBW on the CAN socketpair. Commands published on the raptor_dbw_interface topics reach the
// bus with their values; the DBW's reports come back as ROS messages, and the CAN -> DDS
// latency of the wheel speeds is measured (p50, p99); when the commands stop, the node reports
// the safe stop on /ars/dbw_mode within the 100 ms timeout plus a cycle.
#include <catch2/catch.hpp>

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <optional>
#include <vector>

#include "ars/can/dbw.hpp"
#include "ars/can/transport.hpp"
#include "can/can_test_util.hpp"
#include "convert.hpp"
#include "dds.hpp"

extern char** environ;
using namespace ars;
using namespace ars::dds;

namespace {

pid_t spawn_node(const std::vector<std::string>& args, int fd, const std::string& out) {
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_adddup2(&fa, fd, 3);
  posix_spawn_file_actions_addopen(&fa, 1, out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  std::vector<std::string> all = {ARS_DBW_NODE};
  all.insert(all.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& a : all) argv.push_back(a.data());
  argv.push_back(nullptr);
  pid_t pid = -1;
  const int rc = posix_spawn(&pid, argv[0], &fa, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  REQUIRE(rc == 0);
  return pid;
}

double percentile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(q * static_cast<double>(v.size() - 1))];
}

}  // namespace

TEST_CASE("ars-dbw-node --dds: DDS commands to CAN, CAN reports to DDS, the safe stop on /ars/dbw_mode", "[dds][can][node]") {
  const can::Database* db = ars_test::indy_dbc();
  if (!db) {
    WARN("../shared/data/can/CAN1-INDY-V14.dbc absent: skipped");
    return;
  }
  ::setenv("CYCLONEDDS_URI", "file://" ARS_SOURCE_DIR "/adapters/dds/config/cyclonedds-loopback.xml", 1);
  const int domain = 170 + static_cast<int>(::getpid() % 25);  // away from the other live tests' 200..229
  const std::string out = (std::filesystem::temp_directory_path() / ("ars_dbw_dds_" + std::to_string(::getpid()) + ".json")).string();
  auto [node_end, dbw_end] = can::FdTransport::pair();
  const pid_t node = spawn_node({"run", "--dbc", ars_test::indy_dbc_path(), "--fd", "3", "--dds", "--domain", std::to_string(domain),
                                 "--duration", "8"},
                                node_end.fd(), out);
  node_end = can::FdTransport(-1);

  Participant p(domain);
  const std::string pre = "/raptor_dbw_interface";
  Writer<SteeringCmdMsg> steer_w(p, pre + "/steering_cmd", Qos::Reliable);
  Writer<AcceleratorCmdMsg> accel_w(p, pre + "/accelerator_pedal_cmd", Qos::Reliable);
  Writer<BrakeCmdMsg> brake_w(p, pre + "/brake_cmd", Qos::Reliable);
  Writer<GearCmdMsg> gear_w(p, pre + "/gear_cmd", Qos::Reliable);
  Reader<WheelSpeedMsg> wheel_r(p, pre + "/wheel_speed_report", Qos::SensorData);
  Reader<SteeringReportMsg> steer_r(p, pre + "/steering_report", Qos::SensorData);
  Reader<PtReportMsg> pt_r(p, pre + "/pt_report", Qos::SensorData);
  Reader<RaceControlMsg> rc_r(p, pre + "/race_control_report", Qos::Reliable);
  Reader<GearCmdMsg> mode_r(p, "/ars/dbw_mode", Qos::Reliable);
  REQUIRE(wait_until([&] { return steer_w.matched() && gear_w.matched() && wheel_r.matched() && mode_r.matched(); },
                     std::chrono::milliseconds(10000)));

  can::DbwSettings ds;
  can::DbwEmulator emu(*db, ds, can::EmulatorSettings{});
  can::VehicleFeedback fb;
  fb.speed = 30.0;
  fb.engine_rpm = 5200.0;
  fb.gear = 3;
  std::array<can::CanFrame, can::DbwEmulator::kReports> reports;
  can::BaseToCarSummary base;
  base.track_flag = 2;
  base.round_target_speed = 50.0;
  using clock = std::chrono::steady_clock;
  const auto t0 = clock::now();
  const auto now = [&] { return std::chrono::duration<double>(clock::now() - t0).count(); };
  // Command stream for 2 s, then silence; reports and the heartbeat throughout.
  const sim::Command cmd{0.05, 0.3, 0.0, 3};
  std::vector<double> sent_at;     // wall time [s] of the k-th wheel-speed frame
  std::vector<double> latency_ms;  // CAN frame sent -> its DDS message taken
  std::size_t wheel_msgs = 0, wheel_mismatch = 0, steer_msgs = 0, pt_msgs = 0, rc_msgs = 0;
  std::optional<can::ActuatorCommand> applied_mid;
  double t_mode_nominal = -1, t_mode_stop = -1;
  std::uint8_t counter = 0;
  double next_cmd = 0, next_rep = 0;
  const double t_cmd_end = 2.0, t_end = 3.0;
  can::CanFrame f;
  while (now() < t_end) {
    const double t = now();
    if (t >= next_cmd && t < t_cmd_end) {
      DbwCommandMsgs m;
      to_dbw(cmd, ds.steering_ratio, counter++, m);
      steer_w.write(m.steering);
      accel_w.write(m.accelerator);
      brake_w.write(m.brake);
      gear_w.write(m.gear);
      next_cmd += 0.01;
    }
    if (t >= next_rep) {
      // The k-th report carries a wheel speed that names it: 20 m/s + k x 0.05 m/s.
      const double v = 20.0 + 0.05 * static_cast<double>(sent_at.size() % 200);
      fb.wheels = {v, v, v, v};
      base.heartbeat = (base.heartbeat + 1) % 16;
      emu.set_base(base);
      emu.reports(fb, reports);
      for (const auto& r : reports) (void)dbw_end.send(r);
      sent_at.push_back(now());
      next_rep += 0.01;
    }
    while (dbw_end.receive(f, 0.0005) == can::IoStatus::Ok) emu.receive(f, now());
    if (t > 1.0 && t < 1.9 && !applied_mid) applied_mid = emu.applied(now());
    (void)wheel_r.take([&](const WheelSpeedMsg& m, const dds_sample_info_t&) {
      const double taken = now();
      ++wheel_msgs;
      const double v = static_cast<double>(m.front_left) / 3.6;  // km/h on the wire
      const double k = std::round((v - 20.0) / 0.05);
      // Match with the most recent frame that carried this value (the index repeats every 200).
      for (std::size_t i = sent_at.size(); i-- > 0;)
        if (static_cast<double>(i % 200) == k) {
          latency_ms.push_back(1e3 * (taken - sent_at[i]));
          return;
        }
      ++wheel_mismatch;
    });
    steer_msgs += static_cast<std::size_t>(steer_r.take([](const SteeringReportMsg&, const dds_sample_info_t&) {}));
    pt_msgs += static_cast<std::size_t>(pt_r.take([&](const PtReportMsg& m, const dds_sample_info_t&) {
      CHECK(m.engine_rpm == Approx(5200.0).margin(1.0));
      CHECK(m.current_gear == 3);
    }));
    rc_msgs += static_cast<std::size_t>(rc_r.take([&](const RaceControlMsg& m, const dds_sample_info_t&) {
      CHECK(m.track_flag == 2);
      CHECK(m.round_target_speed == Approx(50.0 / 0.44704).margin(1.0));  // mph on the wire
    }));
    (void)mode_r.take([&](const GearCmdMsg& m, const dds_sample_info_t&) {
      if (m.data == 0 && t_mode_nominal < 0) t_mode_nominal = now();
      if (m.data == 1 && t_mode_nominal >= 0 && t_mode_stop < 0) t_mode_stop = now();
    });
  }
  ::kill(node, SIGTERM);
  int status = 0;
  REQUIRE(::waitpid(node, &status, 0) == node);
  CHECK(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 0);
  std::filesystem::remove(out);

  // The commands reached the bus: 0.05 rad at 0.5 deg of motor angle resolution, 30 % pedal, gear 3.
  REQUIRE(applied_mid);
  CHECK(applied_mid->delta == Approx(0.05).margin(0.25 * 3.14159265358979 / 180 / ds.steering_ratio));
  CHECK(applied_mid->throttle == Approx(0.3).margin(5e-5));
  CHECK(applied_mid->gear == 3);
  // Every report kind came back; the wheel speeds by value, none lost beyond a few at start-up.
  INFO("wheel messages " << wheel_msgs << " of " << sent_at.size() << " frames");
  CHECK(wheel_msgs + 10 >= sent_at.size());
  CHECK(wheel_mismatch == 0);
  CHECK(steer_msgs > 100);
  CHECK(pt_msgs > 100);
  CHECK(rc_msgs > 100);
  REQUIRE(latency_ms.size() > 100);
  const double p50 = percentile(latency_ms, 0.5), p99 = percentile(latency_ms, 0.99);
  std::printf("ars-dbw-node CAN -> DDS wheel speed latency: p50 %.3f ms, p99 %.3f ms over %zu reports\n", p50, p99,
              latency_ms.size());
  // Loose bounds (a sanitizer build on a shared 2-core machine): the figures go to BENCHMARK.md.
  CHECK(p50 < 5.0);
  CHECK(p99 < 50.0);
  // The mode: nominal once commands flow, safe stop within 100 ms + one 10 ms cycle of the last
  // one (plus the DDS hop and this loop's 0.5 ms polling).
  CHECK(t_mode_nominal >= 0);
  REQUIRE(t_mode_stop >= 0);
  CHECK(t_mode_stop - t_cmd_end < 0.1 + 0.01 + 0.02);
}
