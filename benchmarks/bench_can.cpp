// ars::can per-frame costs on the IAC car's CAN1-INDY-V14 database: one command cycle (five
// frames with counters), one report decoded into the typed reports, a single Intel and a single
// Motorola signal, a candump -L line, and the whole DBC parse.
#include <benchmark/benchmark.h>

#include <filesystem>
#include <string>

#include "ars/can/dbc.hpp"
#include "ars/can/dbw.hpp"
#include "ars/can/frame.hpp"

using namespace ars::can;

namespace {
const std::string kIndy = std::string(ARS_SHARED_DATA_DIR) + "/can/CAN1-INDY-V14.dbc";

const Database* indy(benchmark::State& st) {
  static const std::optional<Database> db = []() -> std::optional<Database> {
    if (!std::filesystem::exists(kIndy)) return std::nullopt;
    return load_dbc(kIndy);
  }();
  if (!db) st.SkipWithError("../shared/data/can/CAN1-INDY-V14.dbc absent");
  return db ? &*db : nullptr;
}
}  // namespace

static void BM_CanEncodeCommandCycle(benchmark::State& st) {
  const Database* db = indy(st);
  if (!db) return;
  DbwCommandEncoder enc(*db, DbwSettings{});
  CommandFrames out;
  ActuatorCommand c{0.05, 0.4, 2e5, 4};
  for (auto _ : st) {
    c.delta = -c.delta;
    benchmark::DoNotOptimize(enc.encode(c, {}, out));
    benchmark::DoNotOptimize(out);
  }
  st.counters["frames/s"] = benchmark::Counter(double(st.iterations()) * CommandFrames::kCount, benchmark::Counter::kIsRate);
}
BENCHMARK(BM_CanEncodeCommandCycle);

static void BM_CanDecodeReport(benchmark::State& st) {
  const Database* db = indy(st);
  if (!db) return;
  DbwEmulator emu(*db, DbwSettings{}, EmulatorSettings{});
  ReportDecoder dec(*db, DbwSettings{});
  std::array<CanFrame, DbwEmulator::kReports> frames;
  VehicleFeedback fb;
  fb.speed = 70;
  fb.engine_rpm = 6000;
  emu.reports(fb, frames);
  const CanFrame f = frames[std::size_t(st.range(0))];
  double t = 0;
  for (auto _ : st) benchmark::DoNotOptimize(dec.decode(f, t += 0.01));
  st.SetLabel(db->find(f.id)->name);
}
BENCHMARK(BM_CanDecodeReport)->Arg(0)->Arg(4);  // wheel_speed_report (Intel), pt_report_1 (Motorola)

static void BM_CanSignalDecode(benchmark::State& st) {
  Signal s;
  s.length = 16;
  s.start_bit = st.range(0) ? 29 : 16;
  s.order = st.range(0) ? ByteOrder::Motorola : ByteOrder::Intel;
  s.factor = 0.1;
  const SignalCodec c(s);
  std::uint8_t d[8] = {1, 2, 3, 4, 5, 6, 7, 8};
  for (auto _ : st) {
    benchmark::DoNotOptimize(c.decode(d));
    benchmark::ClobberMemory();
  }
  st.SetLabel(st.range(0) ? "motorola" : "intel");
}
BENCHMARK(BM_CanSignalDecode)->Arg(0)->Arg(1);

static void BM_CanParseLogLine(benchmark::State& st) {
  const std::string line = "(1436509052.249713) can0 57A#F401070000000000";
  for (auto _ : st) benchmark::DoNotOptimize(parse_log_line(line));
}
BENCHMARK(BM_CanParseLogLine);

static void BM_CanLoadIndyDbc(benchmark::State& st) {
  if (!indy(st)) return;
  for (auto _ : st) benchmark::DoNotOptimize(load_dbc(kIndy));
}
BENCHMARK(BM_CanLoadIndyDbc)->Unit(benchmark::kMicrosecond);
