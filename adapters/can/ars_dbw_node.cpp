// ars-dbw-node: the drive-by-wire adapter between the stack and the IAC car's CAN1 bus.
//
//   ars-dbw-node replay --dbc FILE --log CANDUMP [--out CSV]
//       decodes a candump -L log with the DBC into CSV (t,iface,id,message,signal,value,unit)
//       and prints a JSON summary with every frame it could not use, by reason.
//   ars-dbw-node run --dbc FILE (--can IFACE | --fd N) [--commands CSV] [options]
//       sends the command frames at --rate with rolling counters, decodes the reports, and
//       runs the watchdogs: a lost controller, a lost DBW or a lost base station starts the
//       safe stop. The controller's commands come from DDS (--dds [--domain N], when the DDS
//       component is built: the raptor_dbw_interface command topics in, the reports and the
//       mode out; adapters/dds/dbw_dds.hpp) or from a CSV (--commands: t,delta,throttle,brake,
//       gear in s, rad, [0,1], Pa, -), replayed on the node's clock; when it ends, the
//       controller is lost. On SIGINT/SIGTERM or at --duration the node sends a last safe-stop
//       frame set and exits.
#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "ars/can/dbc.hpp"
#include "ars/can/dbw.hpp"
#include "ars/can/frame.hpp"
#include "ars/can/transport.hpp"
#include "cli.hpp"
#ifdef ARS_HAVE_DDS
#include "dbw_dds.hpp"
#endif

using namespace ars::can;

namespace {

std::atomic<bool> g_stop{false};
extern "C" void ars_dbw_node_on_signal(int) { g_stop.store(true); }

[[noreturn]] void usage(const std::string& why) {
  std::cerr << "ars-dbw-node: " << why << "\n"
            << "usage: ars-dbw-node replay --dbc FILE --log CANDUMP [--out CSV]\n"
            << "       ars-dbw-node run --dbc FILE (--can IFACE | --fd N) [--commands CSV] [--duration S] [--rate HZ]\n"
            << "                    [--cmd-timeout S] [--dbw-timeout S] [--base-timeout S] [--no-base-stop]\n"
            << "                    [--stop-brake-kpa P] [--stop-brake-rate KPA_PER_S] [--steering-ratio R]\n"
            << "                    [--ct-state N] [--veh-num N] [--record CANDUMP] [--dds [--domain N] [--sim-time]]\n";
  std::exit(2);
}

double ranged(ars::apps::Args& a, const std::string& opt, double lo, double hi, const char* unit = "") {
  return a.number(ars::apps::OptionSpec{opt.c_str(), lo, hi, unit, ""});
}

/// An option that sets a settings field: the field's range from its struct's table (the same
/// check validate() makes), shown in the option's unit (`scale` option units per field unit).
double field(ars::apps::Args& a, const std::string& opt, const std::vector<ars::RangeEntry>& table, const char* name,
             double scale = 1.0, const char* unit = nullptr) {
  const ars::RangeEntry r = ars::find_range(table, name);
  return ranged(a, opt, r.lo * scale, r.hi * scale, unit != nullptr ? unit : r.unit.c_str()) / scale;
}

// ---- replay ----------------------------------------------------------------------------------

int replay(ars::apps::Args& a) {
  std::string dbc, log, out;
  while (!a.empty()) {
    const std::string o = a.next();
    if (o == "--dbc") dbc = a.value(o);
    else if (o == "--log") log = a.value(o);
    else if (o == "--out") out = a.value(o);
    else throw std::invalid_argument("unknown option " + o + " for replay");
  }
  if (dbc.empty() || log.empty()) usage("replay needs --dbc and --log");
  const Database db = load_dbc(dbc);
  const auto frames = read_log_file(log);
  std::map<std::pair<std::uint32_t, bool>, MessageCodec> codecs;
  for (const Message& m : db.messages)
    if (!m.pseudo) codecs.emplace(std::pair{m.id, m.extended}, MessageCodec(m));
  ReportDecoder reports(db, DbwSettings{});
  std::ofstream csv;
  if (!out.empty()) {
    csv.open(out);
    if (!csv) throw std::runtime_error("cannot write " + out);
    csv << "t,iface,id,message,signal,value,unit\n";
    csv.precision(10);
  }
  std::map<std::string, std::uint64_t> faults;
  std::uint64_t decoded = 0, values = 0;
  std::vector<double> v(64);
  for (const LoggedFrame& lf : frames) {
    (void)reports.decode(lf.frame, lf.t);
    const auto it = codecs.find({lf.frame.id, lf.frame.extended});
    if (it == codecs.end()) {
      ++faults[lf.frame.error ? "error_frame" : "unknown_id"];
      continue;
    }
    std::uint64_t active = 0;
    const DecodeStatus st = it->second.decode(lf.frame, v, &active);
    if (st != DecodeStatus::Ok) {
      ++faults[st == DecodeStatus::WrongLength ? "wrong_length" : "remote_or_error"];
      continue;
    }
    ++decoded;
    if (!csv.is_open()) continue;
    const Message& m = it->second.message();
    for (std::size_t i = 0; i < m.signals.size(); ++i) {
      if (!(active >> i & 1u)) continue;
      char id[16];
      std::snprintf(id, sizeof id, "0x%X", unsigned(m.id));
      csv << lf.t << ',' << lf.iface << ',' << id << ',' << m.name << ',' << m.signals[i].name << ',' << v[i] << ',' << m.signals[i].unit << '\n';
      ++values;
    }
  }
  std::cout << "{\"mode\":\"replay\",\"frames\":" << frames.size() << ",\"decoded\":" << decoded << ",\"values\":" << values
            << ",\"counter_gaps\":" << reports.faults(FrameFault::CounterGap) << ",\"faults\":{";
  bool first = true;
  for (const auto& [k, n] : faults) {
    std::cout << (first ? "" : ",") << '"' << k << "\":" << n;
    first = false;
  }
  std::cout << "}}\n";
  return 0;
}

// ---- run -------------------------------------------------------------------------------------

struct TimedCommand {
  double t;
  ActuatorCommand c;
};

std::vector<TimedCommand> read_commands(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot open commands " + path);
  std::vector<TimedCommand> out;
  std::string line;
  std::size_t n = 0;
  while (std::getline(in, line)) {
    ++n;
    if (line.size() > 1024) throw std::runtime_error(path + ":" + std::to_string(n) + ": line over 1024 characters");
    if (line.empty() || line[0] == '#' || line.rfind("t,", 0) == 0) continue;
    std::stringstream ss(line);
    std::string f[5];
    for (auto& x : f)
      if (!std::getline(ss, x, ',')) throw std::runtime_error(path + ":" + std::to_string(n) + ": expected t,delta,throttle,brake,gear");
    double d[5];
    for (int i = 0; i < 5; ++i) {
      const auto p = ars::apps::parse_finite(f[i]);
      if (!p) throw std::runtime_error(path + ":" + std::to_string(n) + ": column " + std::to_string(i + 1) + " '" + f[i] + "' is not a finite number");
      d[i] = *p;
    }
    if (!out.empty() && d[0] < out.back().t) throw std::runtime_error(path + ":" + std::to_string(n) + ": time goes backwards");
    if (out.size() >= 10'000'000) throw std::runtime_error(path + ": over 1e7 commands");
    out.push_back({d[0], {d[1], d[2], d[3], int(d[4])}});
  }
  return out;
}

int run(ars::apps::Args& a) {
  std::string dbc, iface, commands, record;
  int fd = -1, domain = -1;
  bool dds = false, sim_time = false;
  double duration = 0.0, rate = 100.0;
  DbwSettings ds;
  SupervisorSettings ss;
  CtStatus ct;
  const std::vector<ars::RangeEntry> ds_ranges = ars::range_table(ds), ss_ranges = ars::range_table(ss);
  while (!a.empty()) {
    const std::string o = a.next();
    if (o == "--dbc") dbc = a.value(o);
    else if (o == "--can") iface = a.value(o);
    else if (o == "--fd") fd = int(ranged(a, o, 0, 1 << 20));
    else if (o == "--commands") commands = a.value(o);
    else if (o == "--record") record = a.value(o);
    else if (o == "--duration") duration = ranged(a, o, 0.0, 1e6);
    else if (o == "--rate") rate = ranged(a, o, 10.0, 500.0);
    else if (o == "--cmd-timeout") ss.command_timeout = field(a, o, ss_ranges, "command_timeout");
    else if (o == "--dbw-timeout") ss.dbw_timeout = field(a, o, ss_ranges, "dbw_timeout");
    else if (o == "--base-timeout") ss.base_timeout = field(a, o, ss_ranges, "base_timeout");
    else if (o == "--no-base-stop") ss.stop_on_base_loss = false;
    else if (o == "--stop-brake-kpa") ss.safe_stop_brake = field(a, o, ss_ranges, "safe_stop_brake", 1e-3, "kPa");
    else if (o == "--stop-brake-rate") ss.safe_stop_brake_rate = field(a, o, ss_ranges, "safe_stop_brake_rate", 1e-3, "kPa/s");
    else if (o == "--steering-ratio") ds.steering_ratio = field(a, o, ds_ranges, "steering_ratio");
    else if (o == "--ct-state") ct.ct_state = int(ranged(a, o, 0, 65535));
    else if (o == "--veh-num") ds.veh_num = int(field(a, o, ds_ranges, "veh_num"));
    else if (o == "--dds") dds = true;
    else if (o == "--sim-time") sim_time = true;
    else if (o == "--domain") domain = int(ranged(a, o, 0, 232));  // the DDS domain ids ROS allows
    else throw std::invalid_argument("unknown option " + o + " for run");
  }
  if (dbc.empty()) usage("run needs --dbc");
  if (iface.empty() == (fd < 0)) usage("run needs exactly one of --can IFACE and --fd N");
  if (dds && !commands.empty()) usage("--dds and --commands are two command sources: give one");
  if ((domain >= 0 || sim_time) && !dds) usage("--domain and --sim-time need --dds");
#ifdef ARS_HAVE_DDS
  std::unique_ptr<ars::dds::DbwDdsSide> side;
  if (dds) {
    ars::dds::DbwDdsSettings dd;
    dd.domain = domain >= 0 ? domain : 0;
    dd.steering_ratio = ds.steering_ratio;
    dd.sim_time = sim_time;
    side = std::make_unique<ars::dds::DbwDdsSide>(dd);
  }
#else
  if (dds) usage("--dds: this ars-dbw-node was built without the DDS component");
#endif
  ds.cycle = 1.0 / rate;
  const Database db = load_dbc(dbc);
  DbwCommandEncoder enc(db, ds);
  ReportDecoder dec(db, ds);
  const std::vector<TimedCommand> cmds = commands.empty() ? std::vector<TimedCommand>{} : read_commands(commands);
  FdTransport bus = iface.empty() ? FdTransport(fd) : FdTransport::open_socketcan(iface);
  const std::string name = iface.empty() ? "fd" + std::to_string(fd) : iface;
  std::ofstream rec;
  if (!record.empty()) {
    rec.open(record);
    if (!rec) throw std::runtime_error("cannot write " + record);
  }
  std::signal(SIGINT, ars_dbw_node_on_signal);
  std::signal(SIGTERM, ars_dbw_node_on_signal);

  using clock = std::chrono::steady_clock;
  const auto t0 = clock::now();
  auto now = [&] { return std::chrono::duration<double>(clock::now() - t0).count(); };
  const auto wall0 = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
  DbwSupervisor sup(ss, 0.0);
  [[maybe_unused]] bool armed = false;
  std::size_t next_cmd = 0;
  std::uint64_t cycles = 0, tx = 0, rx = 0, tx_fail = 0, io_malformed = 0;
  double next_cycle = 0.0, next_log = 1.0;
  std::uint32_t last_reasons = 0;
  CommandFrames out;
  bool bus_closed = false;
  auto send_all = [&](const ActuatorCommand& c, double t) {
    if (!enc.encode(c, ct, out)) return;
    for (const CanFrame& f : out.frames) {
      if (bus.send(f) == IoStatus::Ok) ++tx;
      else ++tx_fail;
      if (rec.is_open()) rec << format_log_line({wall0 + t, name, f}) << '\n';
    }
  };
  // One frame off the bus, waiting up to `wait` s, into the recording, the decoder (at the
  // node's time t), the watchdogs and DDS. False when none came or the bus closed.
  auto take_frame = [&](double wait, double t) {
    CanFrame f;
    const IoStatus st = bus.receive(f, wait);
    if (st == IoStatus::Timeout) return false;
    if (st == IoStatus::Closed) {
      bus_closed = true;
      return false;
    }
    if (st != IoStatus::Ok) {
      ++io_malformed;
      return true;
    }
    ++rx;
    if (rec.is_open()) rec << format_log_line({wall0 + now(), name, f}) << '\n';
    const ReportKind kind = dec.decode(f, t);
    if (kind == ReportKind::None) return true;
    sup.on_reports(dec.reports(), t);
#ifdef ARS_HAVE_DDS
    if (side) side->publish(dec.reports(), kind, wall0 + now());
#endif
    return true;
  };
  auto log_transition = [&](double t) {
    if (sup.reasons() == last_reasons) return;
    std::cerr << "ars-dbw-node: t=" << t << " s mode " << (sup.mode() == DbwMode::SafeStop ? "safe_stop" : "nominal") << " ("
              << stop_reasons_string(sup.reasons()) << ")\n";
    last_reasons = sup.reasons();
  };
#ifdef ARS_HAVE_DDS
  // On a simulator's clock (--sim-time): no cycle of its own. Each command the stack sends goes
  // out at once as one frame set, and the watchdogs step on /clock: a simulator that runs
  // slower or faster than real time (or lock-stepped) sees the car's timeouts in its own time.
  // In the safe stop the frame set goes out at every clock tick.
  if (sim_time) {
    double t_sim = 0.0, t_tick = -1.0;
    while (!g_stop.load() && !(duration > 0.0 && now() >= duration)) {
      for (double wait = 0.001; take_frame(wait, t_sim); wait = 0.0) {  // frames for up to 1 ms, then DDS
      }
      if (bus_closed) break;
      const std::optional<double> clk = side->clock();
      if (!clk) continue;
      t_sim = *clk;
      if (const auto s = side->ct_state()) ct.ct_state = *s;
      const auto& base = dec.reports().base_summary;
      if (base.seen()) {
        ct.track_flag_ack = base.value.track_flag;
        ct.veh_flag_ack = base.value.veh_flag;
      }
      const auto c = side->take_command();
      if (c) {
        if (!armed) sup.reset(t_sim);
        armed = true;
        sup.on_command(*c, t_sim);
      }
      if (!armed || (!c && t_sim <= t_tick)) continue;
      t_tick = t_sim;
      const ActuatorCommand cmd_out = sup.step(t_sim);
      if (c || sup.mode() == DbwMode::SafeStop) {
        send_all(cmd_out, t_sim);
        ++cycles;
      }
      side->publish_mode(sup.mode() == DbwMode::SafeStop, t_sim);
      log_transition(t_sim);
    }
  }
#endif
  while (!sim_time && !g_stop.load() && !(duration > 0.0 && now() >= duration)) {
    // Receive until the next cycle is due.
    for (double wait = next_cycle - now(); wait > 0.0 && take_frame(wait, now()); wait = next_cycle - now()) {
    }
    if (bus_closed) break;
    const double t = now();
    while (next_cmd < cmds.size() && cmds[next_cmd].t <= t) sup.on_command(cmds[next_cmd++].c, t);
#ifdef ARS_HAVE_DDS
    if (side)
      if (const auto c = side->take_command()) {
        // The watchdogs arm at the controller's first command: the node starts before the
        // stack does, and until then it holds the car in the safe stop (the stop latches).
        if (!armed) sup.reset(t);
        armed = true;
        sup.on_command(*c, t);
      }
    if (side)
      if (const auto s = side->ct_state()) ct.ct_state = *s;  // the stack's state, over --ct-state
#endif
    const auto& base = dec.reports().base_summary;
    if (base.seen()) {
      ct.track_flag_ack = base.value.track_flag;
      ct.veh_flag_ack = base.value.veh_flag;
    }
    send_all(sup.step(t), t);
    ++cycles;
#ifdef ARS_HAVE_DDS
    if (side) side->publish_mode(sup.mode() == DbwMode::SafeStop, t);
#endif
    log_transition(t);
    if (t >= next_log) {
      std::cerr << "ars-dbw-node: t=" << int(t) << " s cycles " << cycles << " tx " << tx << " rx " << rx << " decoded " << dec.decoded()
                << " unknown " << dec.faults(FrameFault::UnknownId) << " wrong_dlc " << dec.faults(FrameFault::WrongLength)
                << " counter_gaps " << dec.faults(FrameFault::CounterGap) << " rejected_cmds " << sup.rejected_commands() << "\n";
      next_log += 1.0;
    }
    next_cycle += ds.cycle;
    if (next_cycle < t) next_cycle = t;  // a stall is not caught up with a burst
  }
  // The last act: a safe-stop frame set, whatever ended the run.
  const double t_end = now();
  sup.shutdown(t_end);
  if (!bus_closed) send_all(sup.final_command(), t_end);
  std::cout << "{\"mode\":\"run\",\"t_end_s\":" << t_end << ",\"cycles\":" << cycles << ",\"tx\":" << tx << ",\"tx_failed\":" << tx_fail
            << ",\"rx\":" << rx << ",\"decoded\":" << dec.decoded() << ",\"faults\":{\"unknown_id\":" << dec.faults(FrameFault::UnknownId)
            << ",\"unused\":" << dec.faults(FrameFault::Unused) << ",\"wrong_length\":" << dec.faults(FrameFault::WrongLength)
            << ",\"remote_or_error\":" << dec.faults(FrameFault::RemoteOrError) << ",\"counter_gap\":" << dec.faults(FrameFault::CounterGap)
            << ",\"malformed\":" << io_malformed << "},\"rejected_commands\":" << sup.rejected_commands()
            << ",\"clamped\":" << enc.counts().clamped << ",\"safe_stop_s\":" << sup.safe_stop_since() << ",\"reasons\":\""
            << stop_reasons_string(sup.reasons()) << "\",\"bus_closed\":" << (bus_closed ? "true" : "false") << "}\n";
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    ars::apps::Args a(argc, argv);
    if (a.empty()) usage("no command");
    const std::string cmd = a.next();
    if (cmd == "replay") return replay(a);
    if (cmd == "run") return run(a);
    if (cmd == "--help" || cmd == "-h") usage("help");
    usage("unknown command '" + cmd + "'");
  } catch (const std::exception& e) {
    std::cerr << "ars-dbw-node: " << e.what() << "\n";
    return 1;
  }
}
