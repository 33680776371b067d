#pragma once
/// Realistic DBSCAN inputs from the simulator's radar model, shared by the DBSCAN tests and
/// benchmarks/bench_perception.cpp: the front ARS548 on an embedded track, ego at 45 m/s at
/// s = 750 m, one opponent 20 m ahead, walls filling the 800 detections, multipath ghosts and
/// false alarms. Every detection goes to DBSCAN in the map frame with its ego-compensated radial
/// velocity (the pipeline's input with its static filter off, i.e. the walls kept): long dense
/// chains, thousands of pairs within eps and ~60 clusters per frame.
#include <Eigen/Core>
#include <cmath>
#include <vector>

#include "ars/perception/pipeline.hpp"
#include "ars/sim/race_driver.hpp"
#include "ars/sim/radar.hpp"
#include "ars/track/embedded.hpp"

namespace ars::test {

/// `frames` consecutive radar-model frames on `track_name`; Point is built from (x, y, z, v_r).
template <class Point>
std::vector<std::vector<Point>> radar_model_frames(const char* track_name, int frames) {
  using S = model::DynState;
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
  std::vector<std::vector<Point>> out(static_cast<std::size_t>(frames));
  perception::RadarFrame f;
  for (auto& pts : out) {
    radar.measure(sm, 0, f);
    for (const auto& d : f.detections) {
      const Eigen::Vector3d u = perception::spherical_to_cartesian(1.0, d.azimuth, d.elevation);
      const Eigen::Vector2d um(cm * u.x() - sn * u.y(), sn * u.x() + cm * u.y());
      const Eigen::Vector2d pm = p_sensor.head<2>() + d.range * um;
      pts.push_back(Point{pm.x(), pm.y(), p_sensor.z() + d.range * u.z(),
                          d.range_rate - perception::static_range_rate(u, v_radar)});
    }
  }
  return out;
}

}  // namespace ars::test
