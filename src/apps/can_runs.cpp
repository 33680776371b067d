// The race through the IAC car's CAN bus (issue 16, "the whole chain in the loop", without DDS):
// every command of the race driver is encoded with the car's DBC, sent over a socketpair (the
// same 16-byte can_frame records a SocketCAN socket carries) to the emulated DBW, and what the DBW
// applies is what drives the plant. The DBW's reports come back over the socket every cycle and
// are decoded and checked against the simulator's truth.
#include "scenario_runner.hpp"

#ifdef ARS_HAVE_CAN
#include <cmath>
#include <cstdlib>
#include <filesystem>

#include "ars/can/dbw.hpp"
#include "ars/can/transport.hpp"
#include "ars/core/error.hpp"
#endif

namespace ars::apps {

#ifdef ARS_HAVE_CAN
namespace {

/// The DBC: $ARS_CAN_DBC, else the public CAN1-INDY-V14 beside the source tree.
std::string dbc_path() {
  if (const char* p = std::getenv("ARS_CAN_DBC")) return p;
  return std::string(ARS_APPS_SOURCE_DIR) + "/../shared/data/can/CAN1-INDY-V14.dbc";
}

RunResult run_dbw_can(const sim::Scenario& sc) {
  const std::string path = dbc_path();
  if (!std::filesystem::exists(path))
    throw InputError("scenario " + sc.name + ": no DBC at " + path + " (set ARS_CAN_DBC to the car's CAN1 database)");
  const can::Database db = can::load_dbc(path);
  const model::VehicleParams vp = load_vehicle(sc.vehicle);
  can::DbwSettings ds;
  ds.steering_ratio = vp.steering.ratio;
  ds.delta_max = vp.steering.delta_max;
  ds.brake_max = std::min(vp.brakes.pressure_max, 8.191e6);
  ds.cycle = 1.0 / sc.control_rate_hz;
  can::DbwCommandEncoder enc(db, ds);
  can::DbwEmulator dbw(db, ds, can::EmulatorSettings{});
  can::ReportDecoder dec(db, ds);
  auto ends = can::FdTransport::pair();  // not a structured binding: the lambda captures them
  can::FdTransport& stack_end = ends.first;
  can::FdTransport& dbw_end = ends.second;
  can::CommandFrames out;
  std::array<can::CanFrame, can::DbwEmulator::kReports> reports;
  long frames = 0, io_faults = 0, refused = 0;
  double max_cmd_err_delta = 0, max_cmd_err_throttle = 0, max_cmd_err_brake = 0, max_wheel_err = 0;
  double t_last = 0;
  auto through_can = [&](const sim::Command& c, const sim::EgoObservation& o) -> sim::Command {
    t_last = o.t;
    // The stack's side: encode and send; the DBW's side: receive, apply, report back.
    if (!enc.encode({c.delta, c.throttle, c.brake, c.gear}, {}, out)) {
      ++refused;
      return c;  // cannot happen for a valid command; the plant then sees the DBW's last value
    }
    for (const auto& f : out.frames) io_faults += stack_end.send(f) != can::IoStatus::Ok;
    can::CanFrame g;
    while (dbw_end.receive(g, 0.0) == can::IoStatus::Ok) {
      dbw.receive(g, o.t);
      ++frames;
    }
    const can::ActuatorCommand a = dbw.applied(o.t);
    max_cmd_err_delta = std::max(max_cmd_err_delta, std::abs(a.delta - std::clamp(c.delta, -ds.delta_max, ds.delta_max)));
    max_cmd_err_throttle = std::max(max_cmd_err_throttle, std::abs(a.throttle - std::clamp(c.throttle, 0.0, 1.0)));
    max_cmd_err_brake = std::max(max_cmd_err_brake, std::abs(a.brake - std::clamp(c.brake, 0.0, ds.brake_max)));
    can::VehicleFeedback fb;
    const double wf = o.x[model::DynState::omega_f] * vp.wheel_radius, wr = o.x[model::DynState::omega_r] * vp.wheel_radius;
    fb.wheels = {wf, wf, wr, wr};
    fb.speed = o.x[model::DynState::vx];
    fb.gear = o.gear;
    fb.delta = o.x[model::DynState::delta];
    fb.throttle = a.throttle;
    fb.brake_front = fb.brake_rear = a.brake;
    dbw.reports(fb, reports);
    for (const auto& f : reports) io_faults += dbw_end.send(f) != can::IoStatus::Ok;
    while (stack_end.receive(g, 0.0) == can::IoStatus::Ok) {
      ++frames;
      if (dec.decode(g, o.t) == can::ReportKind::WheelSpeed) {
        const auto& w = dec.reports().wheel_speed.value;
        max_wheel_err = std::max({max_wheel_err, std::abs(w.fl - wf), std::abs(w.rr - wr)});
      }
    }
    sim::Command applied = c;
    applied.delta = a.delta;
    applied.throttle = a.throttle;
    applied.brake = a.brake;
    applied.gear = a.gear;
    return applied;
  };
  // The same run without the bus, as the reference the CAN chain must reproduce.
  const RunResult ref = run_race(sc);
  RunResult r = run_race(sc, {}, through_can);
  const auto& a = r.summary.lap_times_s;
  const auto& b = ref.summary.lap_times_s;
  double lap_diff = a.size() == b.size() ? 0.0 : 1e9;
  for (std::size_t i = 0; i < std::min(a.size(), b.size()); ++i) lap_diff = std::max(lap_diff, std::abs(a[i] - b[i]));
  r.summary.set("max_lap_time_diff_s", lap_diff);
  r.summary.set("can_frames", double(frames));
  r.summary.set("can_io_faults", double(io_faults));
  r.summary.set("can_refused_commands", double(refused));
  r.summary.set("can_clamped_signals", double(enc.counts().clamped));
  r.summary.set("dbw_stale_commands", double(dbw.stale_commands()));
  r.summary.set("dbw_heartbeat_lost", dbw.heartbeat_lost() ? 1.0 : 0.0);
  r.summary.set("report_counter_gaps", double(dec.faults(can::FrameFault::CounterGap)));
  r.summary.set("max_steer_err_rad", max_cmd_err_delta);
  r.summary.set("max_throttle_err", max_cmd_err_throttle);
  r.summary.set("max_brake_err_pa", max_cmd_err_brake);
  r.summary.set("max_wheel_speed_err_mps", max_wheel_err);
  (void)t_last;
  return r;
}

}  // namespace

std::vector<ScenarioModule> can_modules() {
  ScenarioModule m;
  m.kind = "dbw_can";
  sim::Scenario s = make_scenario("dbw_can_lvms",
                                  "demo_lvms with every command through the CAN1-INDY DBC, a socketpair and the emulated DBW", "lvms", 2, 250.0);
  s.kind = "dbw_can";
  s.line = "centre";  // as demo_lvms
  m.scenarios.push_back(s);
  m.run = run_dbw_can;
  m.params = driver_params(estimation_params());
  return {m};
}
#else
std::vector<ScenarioModule> can_modules() { return {}; }
#endif

}  // namespace ars::apps
