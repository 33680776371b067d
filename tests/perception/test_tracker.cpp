// The opponent tracker on synthetic cluster streams with known truth, and its Singer model.
#include <catch2/catch.hpp>

#include <cmath>
#include <limits>
#include <vector>

#include "ars/core/rng.hpp"
#include "ars/core/scalar.hpp"
#include "ars/estimation/ukf.hpp"
#include "ars/perception/tracker.hpp"

using namespace ars;
using perception::ClusterMeasurement;

TEST_CASE("Singer model mean propagation equals the integrated ODE", "[perception][tracker][ukf]") {
  // p' = v, v' = a, a' = -a / tau, integrated by RK4 at 1e-4 s (error ~1e-14) against the
  // closed form; and for tau -> inf the constant-acceleration model.
  const estimation::SingerAcceleration m(5.0, 1.5);
  estimation::SingerAcceleration::State x0;
  x0 << 1.0, -2.0, 30.0, 4.0, -6.0, 3.0;
  const double T = 0.7;
  Eigen::Matrix<double, 6, 1> x = x0;
  const auto f = [&](const Eigen::Matrix<double, 6, 1>& y) {
    Eigen::Matrix<double, 6, 1> d;
    d << y.segment<2>(2), y.segment<2>(4), -y.segment<2>(4) / m.tau;
    return d;
  };
  const double h = 1e-4;
  for (int i = 0; i < static_cast<int>(std::lround(T / h)); ++i) {
    const auto k1 = f(x), k2 = f(x + 0.5 * h * k1), k3 = f(x + 0.5 * h * k2), k4 = f(x + h * k3);
    x += h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4);
  }
  CHECK((m.predict(x0, T) - x).norm() < 1e-9);
  const estimation::SingerAcceleration slow(5.0, 1e7);
  const estimation::ConstantAcceleration ca(5.0);
  // tau = 1e7 s: the decay terms differ from CA's at O(T / tau) ~ 1e-7 relative.
  CHECK((slow.predict(x0, T) - ca.predict(x0, T)).norm() < 1e-5);
  CHECK((m.Q(T) - ca.Q(T)).norm() == 0.0);
  CHECK_THROWS_AS(estimation::SingerAcceleration(1.0, 0.0), InputError);
}

namespace {

/// A car (centre p, velocity v) seen by a sensor at the origin: the cluster a perfect pipeline
/// would report, the centroid on the visible faces plus noise.
ClusterMeasurement cluster(const Eigen::Vector2d& p, const Eigen::Vector2d& v, Rng& rng, double pos_noise = 0.1) {
  ClusterMeasurement z;
  const double h = std::atan2(v.y(), v.x());
  const double c = std::cos(h), s = std::sin(h);
  const Eigen::Vector2d rel = -p;
  const Eigen::Vector2d q(c * rel.x() + s * rel.y(), -s * rel.x() + c * rel.y());
  const Eigen::Vector2d off = perception::visible_face_centroid(q, 2.45, 0.965);
  z.p_map = p + Eigen::Vector2d(c * off.x() - s * off.y(), s * off.x() + c * off.y()) +
            Eigen::Vector2d(rng.normal(0, pos_noise), rng.normal(0, pos_noise));
  z.u_map = z.p_map.normalized();
  z.radial_velocity = z.u_map.dot(v) + rng.normal(0, 0.05);
  z.sensor_map = Eigen::Vector2d::Zero();
  z.range = z.p_map.norm();
  z.points = 10;
  z.sensor = 0;
  return z;
}

perception::RadarMount wide_front() {
  perception::RadarMount m;
  m.t_vehicle_radar.setZero();
  return m;
}

}  // namespace

TEST_CASE("a constant-velocity car is confirmed, tracked and keeps its id", "[perception][tracker]") {
  perception::OpponentTracker trk({wide_front()});
  Rng rng(5);
  const Eigen::Vector2d v(25.0, 0.0);
  perception::EgoKinematics ego;  // still, at the origin, heading east
  int id = -1;
  for (int k = 0; k < 60; ++k) {
    const double t = 0.05 * k;
    const Eigen::Vector2d p = Eigen::Vector2d(40.0, 3.0) + t * v;
    const ClusterMeasurement z = cluster(p, v, rng);
    trk.step(t, std::span<const ClusterMeasurement>(&z, 1), 0, ego);
    int n_conf = 0;
    for (const auto& tr : trk.tracks())
      if (tr.confirmed()) {
        ++n_conf;
        if (id < 0) id = tr.id;
        CHECK(tr.id == id);
        // confirm_hits = 4 updates.
        CHECK(k >= 3);
        if (k > 30) {
          // After 1.5 s: the position within 0.3 m (cluster noise 0.1 m per frame, filtered),
          // the velocity within the 0.5 m/s (the filter is tuned loose, for maneuvers).
          CHECK((tr.position() - p).norm() < 0.3);
          CHECK((tr.velocity() - v).norm() < 0.5);
          CHECK(!tr.stopping);
        }
      }
    if (k >= 3) CHECK(n_conf == 1);
  }
  CHECK(trk.counts().births == 1);
}

TEST_CASE("the minimum-cost cluster J = alpha |dx| + beta |dv| goes to the filter", "[perception][tracker]") {
  perception::TrackerSettings s;
  s.birth_clearance = 20.0;  // keep the decoy from being born: only the association is tested
  perception::OpponentTracker trk({wide_front()}, s);
  Rng rng(9);
  const Eigen::Vector2d v(20.0, 0.0);
  perception::EgoKinematics ego;
  for (int k = 0; k < 20; ++k) {
    const ClusterMeasurement z = cluster(Eigen::Vector2d(50.0, 0.0) + 0.05 * k * v, v, rng, 0.02);
    trk.step(0.05 * k, std::span<const ClusterMeasurement>(&z, 1), 0, ego);
  }
  const double t = 0.05 * 20;
  const Eigen::Vector2d p_true = Eigen::Vector2d(50.0, 0.0) + t * v;
  // A: 1.0 m off the car with the right radial velocity, J = 1.0 + 0.5 * 0 = 1.0.
  // B: 0.6 m off with 4 m/s radial error, J = 0.6 + 0.5 * 4 = 2.6. A must win although B is closer.
  ClusterMeasurement a = cluster(p_true + Eigen::Vector2d(0.0, 1.0), v, rng, 0.0);
  ClusterMeasurement b = cluster(p_true + Eigen::Vector2d(0.0, -0.6), v, rng, 0.0);
  b.radial_velocity -= 4.0;
  const std::vector<ClusterMeasurement> zs{b, a};
  const auto* before = &trk.tracks()[0];
  for (const auto& tr : trk.tracks())
    if (tr.confirmed()) before = &tr;
  const double y0 = before->position().y();
  trk.step(t, zs, 0, ego);
  // The update pulled the track towards A (+y) and not towards B (-y).
  CHECK(before->position().y() > y0);
}

TEST_CASE("a track survives a 2 s gap out of view and re-associates", "[perception][tracker]") {
  // Front sensor only; during the gap the frames come from a rear-facing sensor that cannot see
  // the car, so no misses count and the track coasts on its prediction.
  perception::RadarMount rear = wide_front();
  rear.yaw = kPi;
  perception::OpponentTracker trk({wide_front(), rear});
  Rng rng(11);
  const Eigen::Vector2d v(18.0, 2.0);
  perception::EgoKinematics ego;
  const auto truth = [&](double t) -> Eigen::Vector2d { return Eigen::Vector2d(30.0, -10.0) + t * v; };
  int id = -1;
  for (int k = 0; k <= 120; ++k) {
    const double t = 0.05 * k;
    const bool gap = t > 2.0 && t <= 4.0;
    if (gap) {
      trk.step(t, {}, 1, ego);
    } else {
      const ClusterMeasurement z = cluster(truth(t), v, rng);
      trk.step(t, std::span<const ClusterMeasurement>(&z, 1), 0, ego);
    }
    for (const auto& tr : trk.tracks())
      if (tr.confirmed()) {
        if (id < 0) id = tr.id;
        CHECK(tr.id == id);
        // At the end of the gap a CV target's prediction error is the filtered velocity error
        // times 2 s (~0.1 m/s -> 0.2 m); 1.5 m is loose for that and tight for a lost track.
        if (gap) CHECK((tr.position() - truth(t)).norm() < 1.5);
      }
  }
  CHECK(trk.counts().births == 1);
  CHECK(trk.counts().deletions == 0);
}

TEST_CASE("a car that brakes to a stop is flagged within 0.5 s", "[perception][tracker]") {
  perception::OpponentTracker trk({wide_front()});
  Rng rng(13);
  perception::EgoKinematics ego;
  const double t_brake = 3.0, v0 = 25.0, decel = 8.0;
  const auto state = [&](double t) {
    const double tb = std::clamp(t - t_brake, 0.0, v0 / decel);
    const double x = 40.0 + v0 * t - 0.5 * decel * tb * tb;
    return std::pair<Eigen::Vector2d, Eigen::Vector2d>{{x, 2.0}, {std::max(0.0, v0 - decel * tb), 0.0}};
  };
  double t_flag = -1.0;
  for (int k = 0; k <= 100; ++k) {
    const double t = 0.05 * k;
    const auto [p, v] = state(t);
    // A moving car; once nearly still the pipeline's static removal would drop it.
    if (v.norm() > 1.0) {
      const ClusterMeasurement z = cluster(p, v.norm() > 0 ? v : Eigen::Vector2d(1e-3, 0), rng);
      trk.step(t, std::span<const ClusterMeasurement>(&z, 1), 0, ego);
    } else {
      trk.step(t, {}, 0, ego);
    }
    for (const auto& tr : trk.tracks()) {
      if (!tr.confirmed()) continue;
      if (t < t_brake) CHECK(!tr.stopping);
      if (tr.stopping && t_flag < 0) t_flag = t;
    }
  }
  REQUIRE(t_flag >= t_brake);
  CHECK(t_flag - t_brake <= 0.5);
}

TEST_CASE("published velocity is the moving average of the filter's velocity", "[perception][tracker]") {
  perception::TrackerSettings s;
  s.velocity_window = 5;
  perception::OpponentTracker trk({wide_front()}, s);
  Rng rng(17);
  perception::EgoKinematics ego;
  std::vector<Eigen::Vector2d> hist;
  for (int k = 0; k < 30; ++k) {
    const double t = 0.05 * k;
    const Eigen::Vector2d v(20.0 + 4.0 * t, 0.0);  // accelerating: the average lags
    const ClusterMeasurement z = cluster(Eigen::Vector2d(40.0 + 20.0 * t + 2.0 * t * t, 1.0), v, rng);
    trk.step(t, std::span<const ClusterMeasurement>(&z, 1), 0, ego);
    const auto& tr = trk.tracks()[0];
    REQUIRE(tr.state != perception::TrackState::Free);
    hist.push_back(tr.velocity());
    Eigen::Vector2d mean = Eigen::Vector2d::Zero();
    const std::size_t n = std::min<std::size_t>(5, hist.size());
    for (std::size_t i = hist.size() - n; i < hist.size(); ++i) mean += hist[i];
    mean /= static_cast<double>(n);
    CHECK((tr.v_smooth - mean).norm() < 1e-9);
  }
}

TEST_CASE("one-off clusters stay tentative and are deleted", "[perception][tracker]") {
  perception::OpponentTracker trk({wide_front()});
  Rng rng(19);
  perception::EgoKinematics ego;
  for (int k = 0; k < 40; ++k) {
    const double t = 0.05 * k;
    // Every 8th frame a spurious cluster somewhere new (never twice in one place).
    if (k % 8 == 0) {
      const ClusterMeasurement z = cluster({30.0 + 7.0 * k, 20.0 * std::sin(k)}, {15.0, 0.0}, rng);
      trk.step(t, std::span<const ClusterMeasurement>(&z, 1), 0, ego);
    } else {
      trk.step(t, {}, 0, ego);
    }
    for (const auto& tr : trk.tracks()) CHECK(!tr.confirmed());
  }
  CHECK(trk.counts().births == 5);
  CHECK(trk.counts().confirmations == 0);
  CHECK(trk.counts().deletions == 5);
}

TEST_CASE("tracker settings are validated", "[perception][tracker]") {
  perception::TrackerSettings s;
  s.velocity_window = 0;
  CHECK_THROWS_AS(perception::OpponentTracker({wide_front()}, s), InputError);
  s = {};
  s.gate_distance = 0.0;
  CHECK_THROWS_AS(perception::OpponentTracker({wide_front()}, s), InputError);
  CHECK_THROWS_AS(perception::OpponentTracker({}, perception::TrackerSettings{}), InputError);
  perception::OpponentTracker ok({wide_front()});
  CHECK_THROWS_AS(ok.step(0.0, {}, 2, perception::EgoKinematics{}), InputError);
}

// The same hard braking (8 m/s^2 from 25 m/s, the stop above) is a corner's braking when the road
// ahead demands it: with the expected-braking hook saying so the flag must stay down, without it
// the flag must rise (issue: "an opponent that brakes to a stop is flagged"; the corner case is
// radar_fov_gap's false flag).
TEST_CASE("braking the road ahead demands is not a stop", "[perception][tracker]") {
  const double t_brake = 3.0, v0 = 25.0, decel = 8.0, t_end = 5.0;  // slows to 9 m/s, no stop
  for (const bool hook : {false, true}) {
    perception::OpponentTracker trk({wide_front()});
    if (hook) trk.set_expected_braking([&](const Eigen::Vector2d&, const Eigen::Vector2d&) { return decel; });
    Rng rng(17);
    perception::EgoKinematics ego;
    bool flagged = false;
    for (int k = 0; k <= static_cast<int>(t_end / 0.05); ++k) {
      const double t = 0.05 * k;
      const double tb = std::clamp(t - t_brake, 0.0, t_end);
      const Eigen::Vector2d p(40.0 + v0 * t - 0.5 * decel * tb * tb, 2.0), v(v0 - decel * tb, 0.0);
      const ClusterMeasurement z = cluster(p, v, rng);
      trk.step(t, std::span<const ClusterMeasurement>(&z, 1), 0, ego);
      for (const auto& tr : trk.tracks())
        if (tr.confirmed() && tr.stopping) flagged = true;
    }
    INFO("expected-braking hook " << hook);
    CHECK(flagged == !hook);
  }
}

TEST_CASE("a just-born track's acceleration guess does not flag a stop", "[perception][tracker]") {
  // Constant 20 m/s: whatever the filter's early acceleration does, it is not significant.
  perception::OpponentTracker trk({wide_front()});
  Rng rng(19);
  perception::EgoKinematics ego;
  for (int k = 0; k <= 40; ++k) {
    const double t = 0.05 * k;
    const ClusterMeasurement z = cluster({40.0 + 20.0 * t, 2.0}, {20.0, 0.0}, rng, 0.3);
    trk.step(t, std::span<const ClusterMeasurement>(&z, 1), 0, ego);
    for (const auto& tr : trk.tracks()) CHECK(!tr.stopping);
  }
}

TEST_CASE("stopping settings are validated", "[perception][tracker]") {
  perception::TrackerSettings s;
  s.stop_accel_sigmas = -1.0;
  CHECK_THROWS_AS(perception::OpponentTracker({wide_front()}, s), InputError);
  s = {};
  s.stop_decel = 0.0;
  CHECK_THROWS_AS(perception::OpponentTracker({wide_front()}, s), InputError);
  s = {};
  s.stop_min_age = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_AS(perception::OpponentTracker({wide_front()}, s), InputError);
}
