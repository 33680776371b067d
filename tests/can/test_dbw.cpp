// The drive-by-wire layer on the real CAN1-INDY-V14 database: command frames against the unit
// conversions, rolling counters against their DBC maxima, the report decoder against the
// emulated DBW, and the watchdogs against a scripted timeline.
#include <catch2/catch.hpp>

#include <cmath>

#include "ars/can/dbw.hpp"
#include "ars/can/transport.hpp"
#include "can_test_util.hpp"

using namespace ars::can;

namespace {
constexpr double kPi = 3.14159265358979323846;

double decode(const Database& db, const CanFrame& f, const char* message, const char* signal) {
  const MessageCodec mc(db.at(message));
  std::vector<double> v(mc.size());
  REQUIRE(mc.decode(f, v) == DecodeStatus::Ok);
  return v[mc.index(signal)];
}
}  // namespace

#define REQUIRE_INDY(db)                                                \
  const Database* db = ars_test::indy_dbc();                            \
  if (!db) {                                                            \
    WARN("../shared/data/can/CAN1-INDY-V14.dbc absent: skipped");       \
    return;                                                             \
  }

TEST_CASE("dbw: a command becomes the five frames in the DBC's units", "[can][dbw]") {
  REQUIRE_INDY(db);
  DbwSettings s;  // ratio 15
  DbwCommandEncoder enc(*db, s);
  CommandFrames out;
  ActuatorCommand c{0.1, 0.5, 1.5e6, 3};
  CtStatus ct{7, 3, 2};
  REQUIRE(enc.encode(c, ct, out));
  // 0.1 rad at the road wheel x 15 = 85.94 deg of steering motor; one count is 0.5 deg.
  CHECK(decode(*db, out.frames[0], "steering_cmd", "steering_motor_ang_cmd") == Approx(0.1 * 15 * 180 / kPi).margin(0.25));
  CHECK(decode(*db, out.frames[1], "accelerator_cmd", "acc_pedal_cmd") == Approx(50.0).margin(0.005));
  CHECK(decode(*db, out.frames[2], "brake_pressure_cmd", "brake_pressure_cmd") == 1500.0);  // [kPa]
  CHECK(decode(*db, out.frames[3], "gear_shift_cmd", "desired_gear") == 3.0);
  CHECK(decode(*db, out.frames[4], "ct_report", "ct_state") == 7.0);
  CHECK(decode(*db, out.frames[4], "ct_report", "track_cond_ack") == 3.0);
  CHECK(decode(*db, out.frames[4], "ct_report", "veh_sig_ack") == 2.0);
  CHECK(out.frames[0].id == 0x57A);
  CHECK(out.frames[4].id == 0x57C);
  CHECK(enc.counts().clamped == 0);
}

TEST_CASE("dbw: rolling counters count up and wrap at their DBC maximum", "[can][dbw]") {
  REQUIRE_INDY(db);
  DbwCommandEncoder enc(*db, DbwSettings{});
  CommandFrames out;
  // ct_state_rolling_counter is [0|9]: 0..9 then 0; the command counters are [0|255].
  for (int k = 0; k < 600; ++k) {
    REQUIRE(enc.encode({}, {}, out));
    CHECK(decode(*db, out.frames[4], "ct_report", "ct_state_rolling_counter") == double(k % 10));
    CHECK(decode(*db, out.frames[0], "steering_cmd", "steering_motor_cmd_counter") == double(k % 256));
    CHECK(decode(*db, out.frames[2], "brake_pressure_cmd", "brk_pressure_cmd_counter") == double(k % 256));
  }
}

TEST_CASE("dbw: limits are clamped and counted, non-finite commands refused", "[can][dbw]") {
  REQUIRE_INDY(db);
  DbwCommandEncoder enc(*db, DbwSettings{});
  CommandFrames out;
  REQUIRE(enc.encode({1.0, 2.0, 1e8, 9}, {}, out));
  CHECK(enc.counts().clamped == 4);
  CHECK(decode(*db, out.frames[0], "steering_cmd", "steering_motor_ang_cmd") == Approx(0.279 * 15 * 180 / kPi).margin(0.25));
  CHECK(decode(*db, out.frames[1], "accelerator_cmd", "acc_pedal_cmd") == Approx(100.0).margin(0.005));
  CHECK(decode(*db, out.frames[2], "brake_pressure_cmd", "brake_pressure_cmd") == 6000.0);
  CHECK(decode(*db, out.frames[3], "gear_shift_cmd", "desired_gear") == 6.0);
  const CommandFrames before = out;
  CHECK_FALSE(enc.encode({std::nan(""), 0.0, 0.0, 1}, {}, out));
  CHECK_FALSE(enc.encode({0.0, INFINITY, 0.0, 1}, {}, out));
  CHECK(enc.counts().non_finite == 2);
  CHECK(out.frames == before.frames);  // nothing written
  DbwSettings bad;
  bad.steering_ratio = 0.0;
  bad.cycle = 1.0;
  CHECK_THROWS_WITH(DbwCommandEncoder(*db, bad), Catch::Contains("steering_ratio") && Catch::Contains("cycle"));
}

TEST_CASE("dbw: the emulated DBW's reports decode to the vehicle state; faults counted by reason", "[can][dbw]") {
  REQUIRE_INDY(db);
  DbwSettings s;
  DbwEmulator emu(*db, s, EmulatorSettings{});
  ReportDecoder dec(*db, s);
  VehicleFeedback fb;
  fb.wheels = {70.1, 70.2, 71.0, 71.3};
  fb.speed = 70.5;
  fb.engine_rpm = 6543;
  fb.gear = 5;
  fb.delta = -0.05;
  fb.throttle = 0.42;
  fb.brake_front = 1.2e6;
  fb.brake_rear = 0.8e6;
  emu.set_base({5, 2, 1, 3, 12, 1234.0, 44.704});
  std::array<CanFrame, DbwEmulator::kReports> frames;
  for (int cycle = 0; cycle < 3; ++cycle) {
    emu.reports(fb, frames);
    for (const auto& f : frames) CHECK(dec.decode(f, 0.01 * cycle) != ReportKind::None);
  }
  const Reports& r = dec.reports();
  // Quantisation: 0.1 km/h per count, 0.5 deg of motor, 0.1 % of pedal, 1 kPa, 1 mph.
  CHECK(r.wheel_speed.value.fl == Approx(70.1).margin(0.05 / 3.6));
  CHECK(r.wheel_speed.value.rr == Approx(71.3).margin(0.05 / 3.6));
  CHECK(r.steering.value.delta == Approx(-0.05).margin(0.25 * kPi / 180 / 15));
  CHECK(r.accelerator.value.throttle == Approx(0.42).margin(0.0005));
  CHECK(r.brake.value.front == Approx(1.2e6).margin(500));
  CHECK(r.powertrain.value.engine_rpm == Approx(6543).margin(0.5));
  CHECK(r.powertrain.value.gear == 5);
  CHECK(r.powertrain.value.speed == Approx(70.5).margin(0.05 / 3.6));
  CHECK(r.base_summary.value.track_flag == 2);
  CHECK(r.base_summary.value.round_target_speed == Approx(44.704).margin(0.5 * 0.44704));
  CHECK(r.steering.t == 0.02);
  CHECK(dec.faults(FrameFault::CounterGap) == 0);
  // A lost frame shows as a counter gap; the report is still taken.
  emu.reports(fb, frames);  // not delivered
  emu.reports(fb, frames);
  CHECK(dec.decode(frames[1], 0.05) == ReportKind::Steering);
  CHECK(dec.faults(FrameFault::CounterGap) == 1);
  // Unknown id, a DBC message the stack does not read, a wrong DLC, a remote request.
  CanFrame f;
  f.id = 0x123;
  f.len = 8;
  CHECK(dec.decode(f, 0.06) == ReportKind::None);
  f.id = db->at("Tire_Temp_FL_1").id;
  CHECK(dec.decode(f, 0.06) == ReportKind::None);
  CanFrame short_frame = frames[0];
  short_frame.len = 7;
  CHECK(dec.decode(short_frame, 0.06) == ReportKind::None);
  CanFrame rtr = frames[0];
  rtr.remote = true;
  CHECK(dec.decode(rtr, 0.06) == ReportKind::None);
  CHECK(dec.faults(FrameFault::UnknownId) == 1);
  CHECK(dec.faults(FrameFault::Unused) == 1);
  CHECK(dec.faults(FrameFault::WrongLength) == 1);
  CHECK(dec.faults(FrameFault::RemoteOrError) == 1);
}

TEST_CASE("dbw: the supervisor's safe stop on a lost controller, DBW and base station", "[can][dbw][watchdog]") {
  SupervisorSettings s;  // 0.1 s, 0.1 s, 1 s; 2 MPa at 4 MPa/s
  const double dt = 0.01;
  Reports r;
  auto feed_reports = [&](DbwSupervisor& sup, double t, int heartbeat) {
    r.steering.t = t;
    r.diagnostic.t = t;
    r.base_summary.t = t;
    r.base_summary.value.heartbeat = heartbeat;
    sup.on_reports(r, t);
  };
  SECTION("commands stop at 1.0 s: safe stop within 100 ms plus one cycle") {
    DbwSupervisor sup(s, 0.0);
    double t_stop = -1.0;
    ActuatorCommand last_out;
    for (int k = 0; k <= 200; ++k) {
      const double t = k * dt;
      feed_reports(sup, t, k % 16);
      if (t <= 1.0 + 1e-9) sup.on_command({0.02, 0.6, 2e5, 4}, t);
      const ActuatorCommand out = sup.step(t);
      if (sup.mode() == DbwMode::SafeStop && t_stop < 0) {
        t_stop = t;
        CHECK(out.throttle == 0.0);
        CHECK(out.delta == 0.02);  // steering held
        CHECK(out.gear == 4);
        CHECK(out.brake >= 2e5);   // never below what was asked
      }
      if (t_stop >= 0) {
        // The ramp: 4 MPa/s from the 0.2 MPa already asked, up to 2 MPa.
        CHECK(out.brake == Approx(std::min(2e6, 2e5 + 4e6 * (t - t_stop))));
        CHECK(out.throttle == 0.0);
      }
      last_out = out;
    }
    REQUIRE(t_stop > 0);
    CHECK(t_stop > 1.1 - 1e-9);
    CHECK(t_stop <= 1.1 + dt + 1e-9);
    CHECK(sup.reasons() == kLostController);
    CHECK(last_out.brake == 2e6);
    // Latched: a command that comes back does not release the stop.
    sup.on_command({0.0, 1.0, 0.0, 4}, 2.01);
    CHECK(sup.step(2.01).throttle == 0.0);
    sup.reset(2.02);
    sup.on_command({0.0, 1.0, 0.0, 4}, 2.02);
    feed_reports(sup, 2.02, 3);
    CHECK(sup.step(2.02).throttle == 1.0);
  }
  SECTION("the DBW goes silent: lost_dbw") {
    DbwSupervisor sup(s, 0.0);
    double t_stop = -1.0;
    for (int k = 0; k <= 100; ++k) {
      const double t = k * dt;
      if (t <= 0.5 + 1e-9) feed_reports(sup, t, k % 16);
      sup.on_command({0.0, 0.3, 0.0, 3}, t);
      (void)sup.step(t);
      if (sup.mode() == DbwMode::SafeStop && t_stop < 0) t_stop = t;
    }
    CHECK(t_stop > 0.6 - 1e-9);
    CHECK(t_stop <= 0.6 + dt + 1e-9);
    CHECK(sup.reasons() == kLostDbw);
  }
  SECTION("the base station's heartbeat freezes: a red flag after base_timeout") {
    for (const bool stop : {true, false}) {
      SupervisorSettings bs = s;
      bs.stop_on_base_loss = stop;
      DbwSupervisor sup(bs, 0.0);
      double t_red = -1.0;
      for (int k = 0; k <= 300; ++k) {
        const double t = k * dt;
        feed_reports(sup, t, t < 1.0 ? k % 16 : 7);  // frames keep coming, the heartbeat stops moving
        sup.on_command({0.0, 0.3, 0.0, 3}, t);
        (void)sup.step(t);
        if (sup.red_flag() && t_red < 0) t_red = t;
      }
      INFO("stop_on_base_loss " << stop);
      // The last change was at the last sample before 1.0 s (k = 99, or k = 100 when 1.0 is
      // not below 1.0 in floating point); red one base_timeout later, within a cycle.
      CHECK(t_red > 1.99 - 1e-9);
      CHECK(t_red <= 2.0 + dt + 1e-9);
      CHECK((sup.mode() == DbwMode::SafeStop) == stop);
    }
  }
  SECTION("non-finite commands are refused; the watchdog runs from the last good one") {
    DbwSupervisor sup(s, 0.0);
    sup.on_command({0.01, 0.2, 0.0, 2}, 0.0);
    feed_reports(sup, 0.05, 1);
    sup.on_command({std::nan(""), 0.2, 0.0, 2}, 0.05);
    CHECK(sup.rejected_commands() == 1);
    CHECK(sup.step(0.05).delta == 0.01);
    feed_reports(sup, 0.11, 2);
    (void)sup.step(0.11);
    CHECK(sup.reasons() == kLostController);
  }
  SupervisorSettings bad;
  bad.command_timeout = 5.0;
  CHECK_THROWS_WITH(DbwSupervisor(bad, 0.0), Catch::Contains("command_timeout"));
}

TEST_CASE("dbw: encoder -> socketpair -> emulated DBW applies the command; stale counters and a lost heartbeat stop it", "[can][dbw]") {
  REQUIRE_INDY(db);
  DbwSettings s;
  DbwCommandEncoder enc(*db, s);
  DbwEmulator emu(*db, s, EmulatorSettings{});
  auto [node_end, dbw_end] = FdTransport::pair();
  CommandFrames out;
  double t = 0.0;
  for (int k = 0; k < 10; ++k, t += 0.01) {
    REQUIRE(enc.encode({-0.1, 0.7, 3e5, 2}, {}, out));
    for (const auto& f : out.frames) REQUIRE(node_end.send(f) == IoStatus::Ok);
    CanFrame g;
    for (std::size_t i = 0; i < out.frames.size(); ++i) {
      REQUIRE(dbw_end.receive(g, 1.0) == IoStatus::Ok);
      CHECK(g == out.frames[i]);
      emu.receive(g, t);
    }
  }
  ActuatorCommand a = emu.applied(t);
  CHECK(a.delta == Approx(-0.1).margin(0.25 * kPi / 180 / 15));
  CHECK(a.throttle == Approx(0.7).margin(5e-5));
  CHECK(a.brake == 3e5);
  CHECK(a.gear == 2);
  CHECK(emu.stale_commands() == 0);
  // The same frames again: their counters have not moved, so nothing is applied.
  for (const auto& f : out.frames) emu.receive(f, t);
  CHECK(emu.stale_commands() == 4);  // steering, accelerator, brake, ct_report (gear has no counter)
  // No heartbeat for over 0.5 s: throttle cut, brake to the DBW's stop pressure.
  a = emu.applied(t + 0.6);
  CHECK(emu.heartbeat_lost());
  CHECK(a.throttle == 0.0);
  CHECK(a.brake == 3e6);
  // A malformed record on the socket is refused, not decoded.
  CanFrame bad;
  bad.id = 0x800;
  CHECK(node_end.send(bad) == IoStatus::Malformed);
}
