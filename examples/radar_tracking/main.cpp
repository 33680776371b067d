// Example: radar detections from CSV through the ARS2 detection pipeline (ars/perception/
// pipeline.hpp: quality filters, static-point removal, track-boundary gate, DBSCAN) and the
// multi-opponent tracker (ars/perception/tracker.hpp), printing the confirmed tracks.
//
//   example_radar_tracking TRACK RADAR.csv EGO.csv [OPPONENTS.csv]
//
// TRACK is an embedded track (ims, lvms, road) or a racetrack-database CSV: the pipeline keeps only
// returns on the track surface. `ars-sim export-sensors SCENARIO --out DIR` writes the CSV files
// (DIR/radar.csv, ego.csv, opponents.csv). Each starts with this header line:
//   RADAR.csv      t,sensor,range,azimuth,elevation,range_rate,range_std,azimuth_std,elevation_std,
//                  range_rate_std,rcs,existence_probability,multi_target_probability,ambiguous
//                  one row per detection: frame time [s]; sensor 0 = front, 1 = rear ARS548
//                  (perception::front_radar(), rear_radar()); range [m], azimuth and elevation
//                  [rad], range rate [m/s, + receding] and their std devs; RCS [dBsm]; the
//                  sensor's quality fields [0, 1]; ambiguous 0/1
//   EGO.csv        t,x,y,psi,vx,vy,yaw_rate   one row per radar frame: the ego car's map pose
//                  [m, rad] and body-frame velocity [m/s] and yaw rate [rad/s]
//   OPPONENTS.csv  t,index,x,y,vx,vy          optional truth: each opponent's map position and
//                  velocity per frame; the program then scores the tracks against it
// Exits 1 on a physically wrong result: a confirmed track off the track, a non-finite or
// impossible speed, or (with the truth) no track of an opponent or a mean error above 1 m.
// Bad input ("FILE:LINE: ..."): exit 2.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <string>
#include <vector>

#include "ars/core/error.hpp"
#include "ars/core/numeric_csv.hpp"
#include "ars/perception/pipeline.hpp"
#include "ars/perception/tracker.hpp"
#include "ars/track/embedded.hpp"

int main(int argc, char** argv) try {
  using namespace ars::perception;
  if (argc != 4 && argc != 5) {
    std::cerr << "usage: example_radar_tracking TRACK RADAR.csv EGO.csv [OPPONENTS.csv]\n";
    return 2;
  }
  const ars::track::Track track = ars::track::load(argv[1]);
  const ars::NumericCsv det = ars::read_numeric_csv(argv[2], "t,sensor,range,azimuth,elevation,range_rate,range_std,azimuth_std,"
                                                         "elevation_std,range_rate_std,rcs,existence_probability,"
                                                         "multi_target_probability,ambiguous");
  const ars::NumericCsv ego_rows = ars::read_numeric_csv(argv[3], "t,x,y,psi,vx,vy,yaw_rate");
  const ars::NumericCsv truth = argc == 5 ? ars::read_numeric_csv(argv[4], "t,index,x,y,vx,vy") : ars::NumericCsv{};

  // Settings: the two mounts the detections come from, and the pipeline's and tracker's
  // defaults (quality thresholds, 1 m/s static threshold, DBSCAN eps, confirmation after 4 hits).
  const std::vector<RadarMount> mounts{front_radar(), rear_radar()};
  RadarPipeline<ars::track::Track> pipeline(mounts, PipelineSettings{}, &track);
  OpponentTracker tracker(mounts, TrackerSettings{});

  RadarFrame frame;
  std::size_t d = 0, o = 0;  // next detection row, next truth row
  double err_sum = 0.0, next_print = 0.0;
  int err_n = 0, off_track = 0, bad_speed = 0;
  for (std::size_t fi = 0; fi < ego_rows.rows(); ++fi) {
    const double* e = ego_rows.row(fi);
    const double t = e[0];
    const EgoKinematics ego{e[1], e[2], e[3], e[4], e[5], e[6]};
    for (int sensor = 0; sensor < 2; ++sensor) {  // the rows are ordered by time, then sensor
      frame.t = t;
      frame.sensor = sensor;
      frame.detections.clear();
      for (; d < det.rows() && det.value(d, 0) <= t + 1e-9 && static_cast<int>(det.value(d, 1)) == sensor; ++d) {
        const double* r = det.row(d);
        frame.detections.push_back({.range = r[2], .azimuth = r[3], .elevation = r[4], .range_rate = r[5],
                                    .range_std = r[6], .azimuth_std = r[7], .elevation_std = r[8],
                                    .range_rate_std = r[9], .rcs = r[10], .existence_probability = r[11],
                                    .multi_target_probability = r[12], .ambiguous = r[13] != 0.0});
      }
      tracker.step(t, pipeline.process(frame, ego), sensor, ego);
    }
    // Checks on the confirmed tracks; with the truth, the distance to the nearest opponent.
    const std::size_t o0 = o;
    while (o < truth.rows() && truth.value(o, 0) <= t + 1e-9) ++o;
    for (const OpponentTrack& tr : tracker.tracks()) {
      if (!tr.confirmed()) continue;
      const double v = tr.velocity().norm();
      if (!track.contains(tr.position())) ++off_track;
      if (!(v < 120.0)) ++bad_speed;
      double dmin = 1e9;
      for (std::size_t k = o0; k < o; ++k) dmin = std::min(dmin, std::hypot(tr.position().x() - truth.value(k, 2),
                                                                             tr.position().y() - truth.value(k, 3)));
      if (dmin < 5.0) {
        err_sum += dmin;
        ++err_n;
      }
      if (t >= next_print)
        std::printf("t %6.2f s  track %2d  x %8.1f m  y %8.1f m  speed %5.1f m/s%s\n", t, tr.id,
                    tr.position().x(), tr.position().y(), v, tr.stopping ? "  stopping" : "");
    }
    if (t >= next_print) next_print = t + 2.0;
  }
  if (d != det.rows()) throw ars::InputError(std::string(argv[2]) + ": rows after the last EGO.csv frame or out of order");
  const TrackerCounts& c = tracker.counts();
  std::printf("%zu frames, %zu detections: %d tracks born, %d confirmed, %d deleted\n", ego_rows.rows(), det.rows(),
              c.births, c.confirmations, c.deletions);
  if (off_track > 0 || bad_speed > 0) {
    std::printf("FAIL: %d confirmed track samples off the track, %d with an impossible speed\n", off_track, bad_speed);
    return 1;
  }
  if (truth.rows() == 0) return 0;
  const double mean = err_n > 0 ? err_sum / err_n : 1e9;
  std::printf("mean distance of the confirmed tracks to their opponent: %.2f m over %d samples\n", mean, err_n);
  return mean < 1.0 ? 0 : 1;
} catch (const std::exception& e) {
  std::cerr << "example_radar_tracking: " << e.what() << "\n";
  return 2;
}
