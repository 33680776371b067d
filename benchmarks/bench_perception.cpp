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
std::vector<std::vector<perception::RadarPoint>> radar_model_dbscan_frames(const char* track_name) {
  const track::Track trk = track::embedded(track_name);
  const model::DynamicSingleTrack mdl{model::av24()};
  planning::SpeedProfileSettings ps;
  ps.v_max = 60.0;
  const auto profile = sim::centreline_speed_profile(trk, mdl.params(), ps);
  sim::Simulator sm(trk, mdl);
  const double s_ego = 750.0;
  sim::OpponentSpec o;
  o.s0 = s_ego + 20.0;
  o.lateral_offset = 2.0;
  sm.add_opponent(o, profile);
  const Eigen::Vector2d p = trk.position(s_ego);
  sm.set_ego(mdl.rolling_state(p.x(), p.y(), trk.heading(s_ego), 45.0), 3);
  sim::RadarModelSettings rs;
  rs.wall_points = 2000;
  sim::RadarModel radar({perception::front_radar()}, rs);
  const auto& x = sm.ego();
  const perception::EgoKinematics ego{x[S::X], x[S::Y], x[S::psi], x[S::vx], x[S::vy], x[S::r]};
  const perception::RadarMount& m = radar.mounts()[0];
  const Eigen::Vector3d v_radar =
      perception::R_vehicle_radar(m).transpose() * perception::radar_velocity_vehicle(m, ego);
  const double cm = std::cos(ego.psi + m.yaw), sn = std::sin(ego.psi + m.yaw);
  const Eigen::Vector3d p_sensor = perception::vehicle_to_map(ego, m.t_vehicle_radar);
  std::vector<std::vector<perception::RadarPoint>> frames(8);
  perception::RadarFrame f;
  for (auto& pts : frames) {
    radar.measure(sm, 0, f);
    for (const auto& d : f.detections) {
      const Eigen::Vector3d u = perception::spherical_to_cartesian(1.0, d.azimuth, d.elevation);
      const Eigen::Vector2d um(cm * u.x() - sn * u.y(), sn * u.x() + cm * u.y());
      const Eigen::Vector2d pm = p_sensor.head<2>() + d.range * um;
      pts.push_back({pm.x(), pm.y(), p_sensor.z() + d.range * u.z(),
                     d.range_rate - perception::static_range_rate(u, v_radar)});
    }
  }
  return frames;
}

void BM_DbscanRadarModelFrame(benchmark::State& st, const char* track_name) {
  const auto frames = radar_model_dbscan_frames(track_name);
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
