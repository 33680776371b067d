// Frame transforms and the radar model's measurement geometry against analytic values.
#include <catch2/catch.hpp>

#include <cmath>

#include "ars/perception/radar_types.hpp"
#include "ars/perception/tracker.hpp"
#include "ars/sim/race_driver.hpp"
#include "ars/sim/radar.hpp"
#include "ars/track/embedded.hpp"

using namespace ars;
using perception::DetectionSource;
using S = model::DynState;

TEMPLATE_TEST_CASE("spherical <-> Cartesian round trip and Jacobian", "[perception][transforms]", double, float) {
  using T = TestType;
  // float keeps ~7 digits: 1e-5 relative on ranges of ~100 m; double round trip is exact to 1e-12.
  const T tol = std::is_same_v<T, float> ? T(1e-4) : T(1e-12);
  for (const auto& rae : {Eigen::Vector3d(100.0, 0.3, -0.05), Eigen::Vector3d(5.0, -1.0, 0.2),
                          Eigen::Vector3d(250.0, 0.0, 0.0)}) {
    const T r = T(rae[0]), az = T(rae[1]), el = T(rae[2]);
    Eigen::Matrix<T, 3, 3> J;
    const Eigen::Matrix<T, 3, 1> p = perception::spherical_to_cartesian(r, az, el, &J);
    CHECK(p.norm() == Approx(double(r)).epsilon(double(tol)));
    const Eigen::Matrix<T, 3, 1> back = perception::cartesian_to_spherical(p);
    CHECK(double(std::abs(back[0] - r)) <= double(tol) * double(r));
    CHECK(double(std::abs(back[1] - az)) <= double(tol) * 10);
    CHECK(double(std::abs(back[2] - el)) <= double(tol) * 10);
    if constexpr (std::is_same_v<T, double>) {
      // Central differences, step 1e-6: truncation O(h^2 r) ~ 1e-10 m, rounding ~1e-10.
      const double h = 1e-6;
      for (int k = 0; k < 3; ++k) {
        Eigen::Vector3d a = rae, b = rae;
        a[k] += h;
        b[k] -= h;
        const Eigen::Vector3d d = (perception::spherical_to_cartesian(a[0], a[1], a[2]) -
                                   perception::spherical_to_cartesian(b[0], b[1], b[2])) / (2 * h);
        CHECK((d - J.col(k)).norm() < 1e-6 * std::max(1.0, rae[0]));
      }
    }
  }
}

TEST_CASE("radar -> vehicle -> map transforms match hand-computed poses", "[perception][transforms]") {
  // Rear radar (yaw pi at x = -2.4 m, z = 0.7 m): a point 10 m along its boresight is 12.4 m
  // behind the CG. With the car at (100, 50) heading +90 deg, "behind" is -y in the map.
  const perception::RadarMount rear = perception::rear_radar();
  const Eigen::Vector3d pv = perception::radar_to_vehicle(rear, Eigen::Vector3d(10.0, 0.0, 0.0));
  CHECK(pv.x() == Approx(-12.4).margin(1e-12));
  CHECK(pv.y() == Approx(0.0).margin(1e-12));
  CHECK(pv.z() == Approx(0.7).margin(1e-12));
  // Radar-frame left (+y) is vehicle right for a rear-facing sensor.
  CHECK(perception::radar_to_vehicle(rear, Eigen::Vector3d(0.0, 1.0, 0.0)).y() == Approx(-1.0).margin(1e-12));
  perception::EgoKinematics ego;
  ego.x = 100.0;
  ego.y = 50.0;
  ego.psi = kPi / 2;
  const Eigen::Vector3d pm = perception::vehicle_to_map(ego, pv);
  CHECK(pm.x() == Approx(100.0).margin(1e-9));
  CHECK(pm.y() == Approx(50.0 - 12.4).margin(1e-9));
  const Eigen::Vector3d back = perception::map_to_vehicle(ego, pm);
  CHECK((back - pv).norm() < 1e-9);
}

TEST_CASE("sensor velocity is rigid-body motion and static range rate is -u.v", "[perception][transforms]") {
  perception::EgoKinematics ego;
  ego.vx = 50.0;
  ego.vy = 1.0;
  ego.yaw_rate = 0.2;
  const perception::RadarMount front = perception::front_radar();  // at x = 2.0 m, y = 0
  const Eigen::Vector3d v = perception::radar_velocity_vehicle(front, ego);
  // omega x r = (0, 0, 0.2) x (2, 0, 0.6) = (0, 0.4, 0)
  CHECK(v.x() == Approx(50.0));
  CHECK(v.y() == Approx(1.4));
  // A static point 30 deg left of the boresight: range rate = -(50 cos 30 + 1.4 sin 30).
  const Eigen::Vector3d u(std::cos(kPi / 6), std::sin(kPi / 6), 0.0);
  CHECK(perception::static_range_rate(u, v) == Approx(-(50.0 * std::cos(kPi / 6) + 1.4 * 0.5)));
}

TEST_CASE("visible-face centroid of a box", "[perception][tracker]") {
  const double a = 2.45, b = 0.965;
  // Straight behind: only the rear face, centroid at (-a, 0).
  CHECK((perception::visible_face_centroid({-50.0, 0.0}, a, b) - Eigen::Vector2d(-a, 0.0)).norm() < 1e-12);
  // Abeam on the left: only the left face, (0, b).
  CHECK((perception::visible_face_centroid({0.0, 20.0}, a, b) - Eigen::Vector2d(0.0, b)).norm() < 1e-12);
  // On the diagonal behind-left, q = (-d, d): weights 2b/sqrt2 (rear) and 2a/sqrt2 (side).
  const Eigen::Vector2d c = perception::visible_face_centroid({-30.0, 30.0}, a, b);
  CHECK(c.x() == Approx(-a * b / (a + b)));
  CHECK(c.y() == Approx(b * a / (a + b)));
  CHECK(perception::visible_face_centroid({0.5, 0.2}, a, b).norm() == 0.0);  // inside the footprint
}

TEST_CASE("visible-face centroid clipped to the field of view", "[perception][tracker]") {
  const double a = 2.45, b = 0.965;
  // Abeam on the left at 5 m: only the left face (y = b). A 45 deg half-angle wedge looking
  // back and down from there has its edges along -x and -y: it sees the face's rear half
  // x in [-a, 0], whose midpoint is the centroid; without the wedge the whole face counts.
  const Eigen::Vector2d q(0.0, 5.0);
  perception::FovWedge w;
  w.apex = q;
  w.boresight = Eigen::Vector2d(-1.0, -1.0).normalized();
  w.half_angle = 0.25 * 3.14159265358979323846;
  CHECK((perception::visible_face_centroid(q, a, b, &w) - Eigen::Vector2d(-0.5 * a, b)).norm() < 1e-12);
  CHECK((perception::visible_face_centroid(q, a, b) - Eigen::Vector2d(0.0, b)).norm() < 1e-12);
  // A wedge that holds the whole car changes nothing.
  const Eigen::Vector2d far(-60.0, 20.0);
  perception::FovWedge all{far, (-far).normalized(), 1.0};
  CHECK((perception::visible_face_centroid(far, a, b, &all) - perception::visible_face_centroid(far, a, b)).norm() <
        1e-12);
  // Nothing in view (a prediction just outside the FOV): the whole-face model, not NaN.
  perception::FovWedge away{far, far.normalized(), 0.5};
  CHECK((perception::visible_face_centroid(far, a, b, &away) - perception::visible_face_centroid(far, a, b)).norm() <
        1e-12);
}

namespace {

struct RadarSetup {
  track::Track track = track::embedded("lvms");
  model::DynamicSingleTrack model{model::av24()};
  planning::SpeedProfile profile;
  RadarSetup() {
    planning::SpeedProfileSettings ps;
    ps.v_max = 60.0;
    profile = sim::centreline_speed_profile(track, model.params(), ps);
  }
  sim::Simulator make(double v0, double s_ego = 100.0) const {
    sim::SimSettings ss;
    ss.laps = 0;
    ss.t_max = 10.0;
    sim::Simulator s(track, model, ss);
    const Eigen::Vector2d p = track.position(s_ego);
    s.set_ego(model.rolling_state(p.x(), p.y(), track.heading(s_ego), v0), 3);
    return s;
  }
};

}  // namespace

TEST_CASE("radar model: wall and target range rates follow the ray geometry", "[perception][radar]") {
  RadarSetup st;
  sim::Simulator s = st.make(40.0);
  sim::OpponentSpec o;
  o.s0 = 160.0;  // 60 m ahead
  o.lateral_offset = 3.0;
  o.speed_scale = 0.5;
  s.add_opponent(o, st.profile);
  sim::RadarModelSettings rs;
  rs.false_alarm_mean = 0.0;
  sim::RadarModel radar({perception::front_radar(), perception::rear_radar()}, rs);
  perception::RadarFrame f;
  radar.measure(s, 0, f);
  const auto& x = s.ego();
  perception::EgoKinematics ego{x[S::X], x[S::Y], x[S::psi], x[S::vx], x[S::vy], x[S::r]};
  const perception::RadarMount& m = radar.mounts()[0];
  const Eigen::Matrix3d Rvr = perception::R_vehicle_radar(m);
  const Eigen::Vector3d v_radar = Rvr.transpose() * perception::radar_velocity_vehicle(m, ego);
  const Eigen::Vector2d v_opp = sim::RadarModel::opponent_velocity(st.track, s.opponents()[0], o);
  const double c = std::cos(ego.psi + m.yaw), sn = std::sin(ego.psi + m.yaw);
  int walls = 0, targets = 0;
  for (const auto& d : f.detections) {
    // The detection's own (noisy) ray: noise enters through the angles (sigma ~2e-3 rad, so
    // |dv| <= ~40 m/s * 4 sigma * 2e-3 = 0.3 m/s) and the range rate (sigma 0.1 m/s). A 1 m/s
    // bound is > 5 sigma of both together.
    const Eigen::Vector3d u = perception::spherical_to_cartesian(1.0, d.azimuth, d.elevation);
    CHECK(std::abs(d.azimuth) <= m.half_fov_azimuth + 0.02);
    CHECK(d.range <= m.max_range + 1.0);
    if (d.source == DetectionSource::Clutter) {
      ++walls;
      CHECK(d.range_rate == Approx(-u.dot(v_radar)).margin(1.0));
    } else if (d.source == DetectionSource::Target) {
      ++targets;
      const Eigen::Vector3d v_rel_radar =
          Eigen::Vector3d(c * v_opp.x() + sn * v_opp.y(), -sn * v_opp.x() + c * v_opp.y(), 0.0) - v_radar;
      CHECK(d.range_rate == Approx(u.dot(v_rel_radar)).margin(1.0));
    }
  }
  CHECK(walls > 50);
  // Returns on the car: round(k / range) with range from the sensor to the car's centre.
  const Eigen::Vector2d sensor = perception::vehicle_to_map(ego, m.t_vehicle_radar).head<2>();
  const double range = (sensor - s.opponents()[0].p).norm();
  CHECK(targets == static_cast<int>(std::lround(rs.target_points_k / range)));
}

TEST_CASE("radar model: straight-line closing speed, analytic", "[perception][radar]") {
  // The LVMS back straight: ego at 40 m/s on the centreline, an opponent at 20 m/s straight
  // ahead: every return's range rate is -(40 - 20) cos(angle) within noise.
  RadarSetup st;
  // Find the back straight: |kappa| < 1e-5 (R > 100 km) over 200 m.
  double s_str = -1.0;
  for (double s = 0.0; s < st.track.length() && s_str < 0; s += 5.0) {
    bool flat = true;
    for (double q = 0.0; q < 200.0; q += 5.0) flat &= std::abs(st.track.curvature(s + q)) < 1e-5;
    if (flat) s_str = s;
  }
  REQUIRE(s_str >= 0.0);
  sim::Simulator s = st.make(40.0, s_str);
  sim::OpponentSpec o;
  o.s0 = s_str + 80.0;
  o.speed_scale = 20.0 / st.profile.speed_at(o.s0, st.track.length());
  s.add_opponent(o, st.profile);
  sim::RadarModelSettings rs;
  rs.false_alarm_mean = 0.0;
  rs.wall_points = 0;
  rs.ghost_probability = 0.0;
  sim::RadarModel radar({perception::front_radar()}, rs);
  perception::RadarFrame f;
  radar.measure(s, 0, f);
  REQUIRE(!f.detections.empty());
  const double v_ego = s.ego()[S::vx];
  for (const auto& d : f.detections) {
    CHECK(d.source == DetectionSource::Target);
    // Rear face at 80 - 2.45 - 2.0 m from the radar: range within 1 m (face width, noise).
    CHECK(d.range == Approx(80.0 - 2.45 - 2.0).margin(1.0));
    CHECK(d.range_rate == Approx(-(v_ego - 20.0) * std::cos(d.azimuth)).margin(0.5));
  }
}

TEST_CASE("radar model: ghosts are mirror images outside the track; seeded replay", "[perception][radar]") {
  RadarSetup st;
  sim::Simulator s = st.make(40.0);
  sim::OpponentSpec o;
  o.s0 = 150.0;
  o.lateral_offset = 4.0;
  s.add_opponent(o, st.profile);
  sim::RadarModelSettings rs;
  rs.ghost_probability = 1.0;
  sim::RadarModel a({perception::front_radar()}, rs), b({perception::front_radar()}, rs);
  rs.seed = 99;
  sim::RadarModel c({perception::front_radar()}, rs);
  perception::RadarFrame fa, fb, fc;
  a.measure(s, 0, fa);
  b.measure(s, 0, fb);
  c.measure(s, 0, fc);
  REQUIRE(fa.detections.size() == fb.detections.size());
  bool differs = fa.detections.size() != fc.detections.size();
  for (std::size_t i = 0; i < fa.detections.size(); ++i) {
    CHECK(fa.detections[i].range == fb.detections[i].range);
    CHECK(fa.detections[i].range_rate == fb.detections[i].range_rate);
    if (!differs && i < fc.detections.size()) differs |= fa.detections[i].range != fc.detections[i].range;
  }
  CHECK(differs);
  const auto& x = s.ego();
  perception::EgoKinematics ego{x[S::X], x[S::Y], x[S::psi], x[S::vx], x[S::vy], x[S::r]};
  int ghosts = 0;
  for (const auto& d : fa.detections) {
    if (d.source != DetectionSource::Multipath) continue;
    ++ghosts;
    const Eigen::Vector3d pm = perception::vehicle_to_map(
        ego, perception::radar_to_vehicle(a.mounts()[0], perception::spherical_to_cartesian(d.range, d.azimuth, d.elevation)));
    // Mirrored about the wall 0.5 m beyond the left edge (8.4 m): the opponent at d = 4 +- 1 m
    // appears at d = 2 * 8.9 - (4 +- 1) ~ 13.8 m, ~5 m beyond the edge.
    const auto fr = st.track.project(pm.head<2>(), 0.0, o.s0);
    CHECK(fr.d > st.track.width_left(fr.s));
    CHECK(!st.track.contains(pm.head<2>()));
  }
  CHECK(ghosts > 5);
}

TEST_CASE("radar model: the returns' mean matches the visible-face model", "[perception][radar]") {
  // Monte Carlo over 200 frames: the sample centroid of the opponent's returns against the
  // analytic expectation used by the tracker. Per-return spread ~ 1.4 m, 200 x 16 returns:
  // standard error ~0.025 m; 0.1 m bound.
  RadarSetup st;
  sim::Simulator s = st.make(40.0);
  sim::OpponentSpec o;
  o.s0 = 140.0;
  o.lateral_offset = -5.0;
  s.add_opponent(o, st.profile);
  sim::RadarModelSettings rs;
  rs.false_alarm_mean = 0.0;
  rs.wall_points = 0;
  rs.ghost_probability = 0.0;
  sim::RadarModel radar({perception::front_radar()}, rs);
  const auto& x = s.ego();
  perception::EgoKinematics ego{x[S::X], x[S::Y], x[S::psi], x[S::vx], x[S::vy], x[S::r]};
  Eigen::Vector2d sum = Eigen::Vector2d::Zero();
  int n = 0;
  perception::RadarFrame f;
  for (int k = 0; k < 200; ++k) {
    radar.measure(s, 0, f);
    for (const auto& d : f.detections) {
      const Eigen::Vector3d pm = perception::vehicle_to_map(
          ego, perception::radar_to_vehicle(radar.mounts()[0], perception::spherical_to_cartesian(d.range, d.azimuth, d.elevation)));
      sum += pm.head<2>();
      ++n;
    }
  }
  REQUIRE(n > 1000);
  const Eigen::Vector2d mean = sum / n;
  const auto& op = s.opponents()[0];
  const Eigen::Vector2d sensor = perception::vehicle_to_map(ego, radar.mounts()[0].t_vehicle_radar).head<2>();
  const double c = std::cos(op.psi), sn = std::sin(op.psi);
  const Eigen::Vector2d rel = sensor - op.p;
  const Eigen::Vector2d q(c * rel.x() + sn * rel.y(), -sn * rel.x() + c * rel.y());
  const Eigen::Vector2d off = perception::visible_face_centroid(q, 2.45, 0.965);
  const Eigen::Vector2d expect = op.p + Eigen::Vector2d(c * off.x() - sn * off.y(), sn * off.x() + c * off.y());
  CHECK((mean - expect).norm() < 0.1);
}

TEST_CASE("predict_ego follows a constant turn", "[perception][transforms]") {
  // Exact constant-turn motion from (0, 0, psi0) at v along the body x axis: the mid-heading
  // step is second order, its error ~ v r^2 dt^3 / 24 (~1e-6 m here).
  const double v = 70.0, r = 0.5, psi0 = 0.3, dt = 0.01;
  const perception::EgoKinematics e{0.0, 0.0, psi0, v, 0.0, r};
  const perception::EgoKinematics p = perception::predict_ego(e, dt);
  CHECK(p.x == Approx(v / r * (std::sin(psi0 + r * dt) - std::sin(psi0))).margin(1e-5));
  CHECK(p.y == Approx(-v / r * (std::cos(psi0 + r * dt) - std::cos(psi0))).margin(1e-5));
  CHECK(p.psi == Approx(psi0 + r * dt));
  CHECK(p.vx == v);
  CHECK(p.yaw_rate == r);
  const perception::EgoKinematics same = perception::predict_ego(e, 0.0);
  CHECK(same.x == 0.0);
  CHECK(same.psi == psi0);
}

TEST_CASE("profile_braking: the constant deceleration that meets the profile ahead", "[perception][tracker]") {
  const track::Track trk = track::embedded("lvms");
  planning::SpeedProfile prof;
  const int n = static_cast<int>(std::lround(trk.length()));
  const double ds = trk.length() / n;
  for (int i = 0; i < n; ++i) {
    prof.s.push_back(ds * i);
    prof.kappa.push_back(0.0);
    prof.v.push_back(50.0);
    prof.ax.push_back(0.0);
  }
  const int ic = 700;
  prof.v[static_cast<std::size_t>(ic)] = 30.0;  // one slow station
  const auto braking = sim::profile_braking(trk, prof, 300.0, ds);
  const double s0 = ds * (ic - 100);  // 100 stations before it, on the centreline (d = 0)
  const Eigen::Vector2d p = trk.position(s0), t = trk.tangent(s0);
  // (v^2 - v_p^2) / (2 ds): 50 -> 30 m/s over 100 stations of ~1 m: ~8 m/s^2.
  CHECK(braking(p, 50.0 * t) == Approx((50.0 * 50.0 - 30.0 * 30.0) / (2.0 * 100.0 * ds)).epsilon(1e-2));
  // At or below the profile everywhere ahead: nothing to brake for.
  CHECK(braking(p, 30.0 * t) == Approx(0.0).margin(1e-6));
  const double s_far = ds * (ic + 10);
  CHECK(braking(trk.position(s_far), 50.0 * trk.tangent(s_far)) == Approx(0.0).margin(1e-6));
  CHECK_THROWS_AS(sim::profile_braking(trk, planning::SpeedProfile{}), InputError);
}
