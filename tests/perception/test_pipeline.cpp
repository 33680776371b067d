// The radar detection pipeline stage by stage on hand-built frames with known answers.
#include <catch2/catch.hpp>

#include <cmath>
#include <limits>

#include "ars/core/rng.hpp"
#include "ars/core/scalar.hpp"
#include "ars/perception/pipeline.hpp"

using namespace ars;
using perception::RadarDetection;

namespace {

/// A detection of a point at p_radar moving at v_radar_frame relative to a sensor moving at
/// v_sensor (all radar frame): the exact range rate.
RadarDetection det(const Eigen::Vector3d& p, const Eigen::Vector3d& v_target, const Eigen::Vector3d& v_sensor) {
  const Eigen::Vector3d rae = perception::cartesian_to_spherical(p);
  RadarDetection d;
  d.range = rae[0];
  d.azimuth = rae[1];
  d.elevation = rae[2];
  d.range_rate = (p / rae[0]).dot(v_target - v_sensor);
  return d;
}

/// Half-plane y < y_max in the map frame: a stand-in for the track with an obvious inside.
struct BelowY {
  double y_max = 10.0;
  [[nodiscard]] bool contains(const Eigen::Vector2d& p) const { return p.y() < y_max; }
};

}  // namespace

TEST_CASE("quality filters reject by reason and count every rejection", "[perception][pipeline]") {
  perception::PipelineSettings s;
  s.quality.min_rcs = -5.0;
  s.quality.min_snr = 10.0;
  s.dbscan.min_points = 1;
  s.min_cluster_points = 1;
  perception::RadarPipeline<> pipe({perception::front_radar()}, s);
  perception::RadarFrame f;
  const Eigen::Vector3d v_target(-20.0, 0.0, 0.0);  // closing: never static for a still ego
  const Eigen::Vector3d zero = Eigen::Vector3d::Zero();
  const auto good = [&](double x) { return det({x, 0.0, 0.0}, v_target, zero); };
  f.detections.push_back(good(20));  // kept (snr not reported: NaN never rejects)
  auto d = good(30);
  d.existence_probability = 0.2;
  f.detections.push_back(d);
  d = good(40);
  d.multi_target_probability = 0.95;
  f.detections.push_back(d);
  d = good(50);
  d.ambiguous = true;
  f.detections.push_back(d);
  d = good(60);
  d.rcs = -20.0;
  f.detections.push_back(d);
  d = good(70);
  d.snr = 3.0;
  f.detections.push_back(d);
  d = good(80);
  d.snr = 15.0;  // reported and above the threshold: kept
  f.detections.push_back(d);
  d = good(90);
  d.range = std::numeric_limits<double>::quiet_NaN();
  f.detections.push_back(d);
  d = good(95);
  d.range = 400.0;  // beyond the mount's 300 m
  f.detections.push_back(d);
  const auto& m = pipe.process(f, perception::EgoKinematics{});
  const auto& c = pipe.counts();
  CHECK(c.input == 9);
  CHECK(c.existence == 1);
  CHECK(c.multi_target == 1);
  CHECK(c.ambiguous == 1);
  CHECK(c.rcs == 1);
  CHECK(c.snr == 1);
  CHECK(c.non_finite == 1);
  CHECK(c.out_of_view == 1);
  CHECK(c.clustered == 2);
  CHECK(pipe.kept_inputs() == std::vector<int>{0, 6});
  CHECK(m.size() == 2);  // min_points 1: every kept point its own cluster (20 m and 80 m apart)
}

TEST_CASE("static removal compares with -u.v_sensor including yaw rate", "[perception][pipeline]") {
  perception::PipelineSettings s;
  s.static_threshold = 0.5;
  perception::RadarPipeline<> pipe({perception::front_radar()}, s);
  perception::EgoKinematics ego;
  ego.vx = 40.0;
  ego.yaw_rate = 0.4;  // the front radar (x = 2 m) moves sideways at 0.8 m/s
  const perception::RadarMount m = perception::front_radar();
  const Eigen::Vector3d v_sensor = perception::radar_velocity_vehicle(m, ego);  // (40, 0.8, 0)
  REQUIRE(v_sensor.y() == Approx(0.8));
  perception::RadarFrame f;
  Rng rng(3);
  // 40 static points over the field of view: all removed. Ignoring the yaw-rate term would
  // leave an error of 0.8 sin(az), over the 0.5 m/s threshold beyond 39 deg.
  for (int i = 0; i < 40; ++i) {
    const double az = rng.uniform(-1.0, 1.0), r = rng.uniform(5, 150);
    f.detections.push_back(det(r * Eigen::Vector3d(std::cos(az), std::sin(az), 0.0), Eigen::Vector3d::Zero(), v_sensor));
  }
  // A car 30 m ahead at 35 m/s: it closes at 5 m/s, far from static. Three returns.
  for (double y : {-0.5, 0.0, 0.5}) f.detections.push_back(det({30.0, y, 0.0}, {35.0, 0.0, 0.0}, v_sensor));
  const auto& meas = pipe.process(f, ego);
  CHECK(pipe.counts().static_points == 40);
  REQUIRE(meas.size() == 1);
  // Cluster features: centroid in the map frame (ego at the origin heading east: radar at x = 2,
  // z = 0.6), mean compensated radial velocity = u . v_target, points.
  CHECK(meas[0].points == 3);
  CHECK(meas[0].p_map.x() == Approx(32.0).margin(1e-9));
  CHECK(meas[0].p_map.y() == Approx(0.0).margin(1e-9));
  CHECK(meas[0].z == Approx(0.6).margin(1e-9));
  // The pipeline computes the rays in float (see pipeline.hpp): u is good to ~6e-8 relative,
  // so u . v at 35 m/s to ~2e-6 m/s; 1e-5 m/s is that with margin, 1e-4 of the sensor's noise.
  CHECK(meas[0].radial_velocity == Approx(meas[0].u_map.dot(Eigen::Vector2d(35.0, 0.0))).margin(1e-5));
  CHECK(meas[0].extent.y() == Approx(1.0).margin(1e-9));
  CHECK(meas[0].range == Approx(30.0).margin(1e-9));
}

TEST_CASE("boundary gate drops every point outside the region; N_min drops small clusters", "[perception][pipeline]") {
  perception::PipelineSettings s;
  s.min_cluster_points = 4;
  const BelowY gate{10.0};
  perception::RadarPipeline<BelowY> pipe({perception::front_radar()}, s, &gate);
  perception::RadarFrame f;
  const Eigen::Vector3d zero = Eigen::Vector3d::Zero();
  // A car inside (y ~ 0, 5 returns), its mirror image outside (y ~ 20, 5 returns), and a pair
  // of three returns inside: a DBSCAN cluster (min_points 3) below N_min = 4.
  for (int i = 0; i < 5; ++i) {
    f.detections.push_back(det({40.0 + 0.4 * i, 0.0, 0.0}, {-10.0, 0.0, 0.0}, zero));
    f.detections.push_back(det({40.0 + 0.4 * i, 20.0, 0.0}, {-10.0, 0.0, 0.0}, zero));
  }
  for (int i = 0; i < 3; ++i) f.detections.push_back(det({80.0 + 0.4 * i, 0.0, 0.0}, {-10.0, 0.0, 0.0}, zero));
  const auto& meas = pipe.process(f, perception::EgoKinematics{});
  CHECK(pipe.counts().outside_track == 5);
  for (int i : pipe.kept_inputs()) CHECK(f.detections[static_cast<std::size_t>(i)].range * std::sin(f.detections[static_cast<std::size_t>(i)].azimuth) < 10.0);
  CHECK(pipe.counts().small_cluster_points == 3);
  REQUIRE(meas.size() == 1);
  CHECK(meas[0].points == 5);
  CHECK(meas[0].p_map.y() == Approx(0.0).margin(1e-9));
  CHECK(pipe.measurement_inputs(0).size() == 5);
}

TEST_CASE("pipeline rejects bad settings and unknown sensors", "[perception][pipeline]") {
  perception::PipelineSettings s;
  s.min_cluster_points = 0;
  CHECK_THROWS_AS(perception::RadarPipeline<>({perception::front_radar()}, s), InputError);
  s = {};
  s.dbscan.eps = -1.0;
  CHECK_THROWS_AS(perception::RadarPipeline<>({perception::front_radar()}, s), InputError);
  CHECK_THROWS_AS(perception::RadarPipeline<>({}, perception::PipelineSettings{}), InputError);
  perception::RadarPipeline<> ok({perception::front_radar()});
  perception::RadarFrame f;
  f.sensor = 3;
  CHECK_THROWS_AS(ok.process(f, perception::EgoKinematics{}), InputError);
}
