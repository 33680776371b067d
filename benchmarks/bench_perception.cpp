// The radar opponent pipeline on full 800-detection ARS548 frames from the radar model (LVMS,
// three opponents ahead, wall clutter filling the frame, multipath ghosts, false alarms): the
// whole frame (quality -> static removal -> transform -> boundary gate -> DBSCAN -> features ->
// tracker) and its stages. "Worst case": every detection passes the filters and DBSCAN sees all
// 800 (no static or off-track points to drop). BM_DbscanRadarModelFrame: DBSCAN alone on the
// radar model's frames with their walls kept (issue 11).
#include <benchmark/benchmark.h>

#include <cmath>
#include <vector>

#include "ars/core/rng.hpp"
#include "ars/perception/pipeline.hpp"
#include "ars/perception/tracker.hpp"
#include "ars/sim/race_driver.hpp"
#include "ars/sim/radar.hpp"
#include "ars/track/embedded.hpp"
#include "radar_model_frames.hpp"  // tests/: the frames the DBSCAN tests use

namespace {

using namespace ars;
using S = model::DynState;

struct Bench {
  track::Track trk = track::embedded("lvms");
  model::DynamicSingleTrack model{model::av24()};
  std::unique_ptr<sim::Simulator> sim;
  std::unique_ptr<sim::RadarModel> radar;
  perception::EgoKinematics ego;
  std::vector<perception::RadarFrame> frames;

  Bench() {
    planning::SpeedProfileSettings ps;
    ps.v_max = 60.0;
    const auto profile = sim::centreline_speed_profile(trk, model.params(), ps);
    sim = std::make_unique<sim::Simulator>(trk, model);
    for (double s0 : {130.0, 180.0, 260.0}) {
      sim::OpponentSpec o;
      o.s0 = s0;
      o.lateral_offset = s0 > 200 ? -3.0 : 3.0;
      sim->add_opponent(o, profile);
    }
    const Eigen::Vector2d p = trk.position(100.0);
    sim->set_ego(model.rolling_state(p.x(), p.y(), trk.heading(100.0), 45.0), 3);
    sim::RadarModelSettings rs;
    rs.wall_points = 2000;
    rs.false_alarm_mean = 60.0;
    radar = std::make_unique<sim::RadarModel>(std::vector{perception::front_radar()}, rs);
    const auto& x = sim->ego();
    ego = {x[S::X], x[S::Y], x[S::psi], x[S::vx], x[S::vy], x[S::r]};
    frames.resize(8);
    for (auto& f : frames) radar->measure(*sim, 0, f);
  }
  // Every detection moving, valid and on the track side: DBSCAN gets all 800.
  std::vector<perception::RadarFrame> worst() const {
    auto w = frames;
    Rng rng(4);
    for (auto& f : w)
      for (auto& d : f.detections) {
        d.range_rate = rng.uniform(-60.0, -5.0);
        d.existence_probability = 1.0;
        d.multi_target_probability = 0.0;
        d.ambiguous = false;
      }
    return w;
  }
};

const Bench& bench() {
  static const Bench b;
  return b;
}

void BM_RadarFrame800_Pipeline(benchmark::State& st) {
  const Bench& b = bench();
  perception::RadarPipeline<track::Track> pipe(b.radar->mounts(), {}, &b.trk);
  std::size_t k = 0, clustered = 0, clusters = 0;
  for (auto _ : st) {
    const auto& m = pipe.process(b.frames[k++ % b.frames.size()], b.ego);
    clustered += static_cast<std::size_t>(pipe.counts().clustered);
    clusters += m.size();
    benchmark::DoNotOptimize(m.data());
  }
  st.counters["to_dbscan"] = double(clustered) / double(st.iterations());
  st.counters["clusters"] = double(clusters) / double(st.iterations());
}
BENCHMARK(BM_RadarFrame800_Pipeline)->Unit(benchmark::kMicrosecond);

void BM_RadarFrame800_PipelineAndTracker(benchmark::State& st) {
  const Bench& b = bench();
  perception::RadarPipeline<track::Track> pipe(b.radar->mounts(), {}, &b.trk);
  perception::OpponentTracker tracker(b.radar->mounts());
  std::size_t k = 0;
  double t = 0.0;
  for (auto _ : st) {
    const auto& m = pipe.process(b.frames[k++ % b.frames.size()], b.ego);
    tracker.step(t, m, 0, b.ego);
    t += 0.05;
    benchmark::DoNotOptimize(tracker.tracks().data());
  }
}
BENCHMARK(BM_RadarFrame800_PipelineAndTracker)->Unit(benchmark::kMicrosecond);

void BM_RadarFrame800_NoGate(benchmark::State& st) {
  const Bench& b = bench();
  perception::PipelineSettings s;
  s.gate_track_boundary = false;
  perception::RadarPipeline<track::Track> pipe(b.radar->mounts(), s, &b.trk);
  std::size_t k = 0;
  for (auto _ : st) benchmark::DoNotOptimize(pipe.process(b.frames[k++ % b.frames.size()], b.ego).data());
}
BENCHMARK(BM_RadarFrame800_NoGate)->Unit(benchmark::kMicrosecond);

void BM_RadarFrame800_FiltersOnly(benchmark::State& st) {
  // Quality + static removal + transform, nothing left to cluster: static threshold huge.
  const Bench& b = bench();
  perception::PipelineSettings s;
  s.static_threshold = 1e9;
  perception::RadarPipeline<track::Track> pipe(b.radar->mounts(), s, &b.trk);
  std::size_t k = 0;
  for (auto _ : st) benchmark::DoNotOptimize(pipe.process(b.frames[k++ % b.frames.size()], b.ego).data());
}
BENCHMARK(BM_RadarFrame800_FiltersOnly)->Unit(benchmark::kMicrosecond);

void BM_RadarFrame800_WorstCaseAllMoving(benchmark::State& st) {
  const Bench& b = bench();
  const auto w = b.worst();
  perception::PipelineSettings s;
  s.gate_track_boundary = false;
  perception::RadarPipeline<track::Track> pipe(b.radar->mounts(), s, &b.trk);
  perception::OpponentTracker tracker(b.radar->mounts());
  std::size_t k = 0, clustered = 0;
  double t = 0.0;
  for (auto _ : st) {
    const auto& m = pipe.process(w[k++ % w.size()], b.ego);
    clustered += static_cast<std::size_t>(pipe.counts().clustered);
    tracker.step(t, m, 0, b.ego);
    t += 0.05;
  }
  st.counters["to_dbscan"] = double(clustered) / double(st.iterations());
}
BENCHMARK(BM_RadarFrame800_WorstCaseAllMoving)->Unit(benchmark::kMicrosecond);

void BM_TrackerStep(benchmark::State& st) {
  const Bench& b = bench();
  perception::RadarPipeline<track::Track> pipe(b.radar->mounts(), {}, &b.trk);
  const std::vector<perception::ClusterMeasurement> m = pipe.process(b.frames[0], b.ego);
  perception::OpponentTracker tracker(b.radar->mounts());
  double t = 0.0;
  for (auto _ : st) {
    tracker.step(t, m, 0, b.ego);
    t += 0.05;
    benchmark::DoNotOptimize(tracker.tracks().data());
  }
  st.counters["clusters"] = double(m.size());
}
BENCHMARK(BM_TrackerStep)->Unit(benchmark::kMicrosecond);

void BM_RadarModelFrame800(benchmark::State& st) {
  // The simulator side, for scale: generating one full frame.
  const Bench& b = bench();
  sim::RadarModelSettings rs;
  rs.wall_points = 2000;
  rs.false_alarm_mean = 60.0;
  sim::RadarModel radar({perception::front_radar()}, rs);
  perception::RadarFrame f;
  for (auto _ : st) {
    radar.measure(*b.sim, 0, f);
    benchmark::DoNotOptimize(f.detections.data());
  }
}
BENCHMARK(BM_RadarModelFrame800)->Unit(benchmark::kMicrosecond);

// DBSCAN alone on the radar model's frames with their walls (issue 11): the front radar on LVMS
// or the road course, ego at 45 m/s at s = 750 m, one opponent 20 m ahead, walls filling the
// 800 detections, multipath ghosts, false alarms. Every detection goes to DBSCAN in the map
// frame with its ego-compensated radial velocity and the pipeline's settings, i.e. the input
// of a pipeline whose static filter lets the walls through: the walls make dense chains,
// ~2,100-2,900 pairs within eps and ~60 clusters per frame, against ~3 clusters of mostly
// isolated clutter in bench_dbscan's synthetic frame. Goal <= 30 us like the synthetic frame.
void BM_DbscanRadarModelFrame(benchmark::State& st, const char* track_name) {
  const auto frames = test::radar_model_frames<perception::RadarPoint>(track_name, 8);
  perception::Dbscan db(perception::PipelineSettings{}.dbscan);
  db.reserve(800);
  for (const auto& f : frames) db.run(f);  // warm-up: buffers at their final size
  std::size_t k = 0;
  int clusters = 0;
  for (auto _ : st) {
    const auto& r = db.run(frames[k++ % frames.size()]);
    clusters += r.num_clusters();
    benchmark::DoNotOptimize(r.labels.data());
  }
  st.counters["clusters/frame"] = double(clusters) / double(st.iterations());
  st.counters["grid_dims"] = db.grid_dimensions();
}
BENCHMARK_CAPTURE(BM_DbscanRadarModelFrame, lvms, "lvms")->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_DbscanRadarModelFrame, road, "road")->Unit(benchmark::kMicrosecond);

}  // namespace
