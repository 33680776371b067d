// The DDS adapter's conversions (adapters/dds/src/convert.hpp), its naming and QoS helpers
// (dds.hpp), the node config (node_common.hpp) and one live Cyclone DDS exchange on loopback.
// References are independent of the code under test: a published geodesy worked example (IOGP
// Guidance Note 7-2), the OEM7 log and type numbers of the NovAtel manual, unit definitions
// (1 km/h = 1/3.6 m/s, 1 kPa = 1000 Pa, 180 deg = pi rad), the Z-Y-X Euler-rate formula and a
// numerical derivative of the attitude, and sizes worked out by hand from the CDR rules.
//
// Tolerances, where a value crosses a float32 field: rounding a double to the nearest float
// moves it by at most 2^-24 of its magnitude (5.96e-8); kFloatRel = 1.2e-7 (one float ulp) is
// that bound with a factor 2 for the double arithmetic before and after the cast.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <array>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <dds/ddsi/ddsi_cdrstream.h>

#include "ars/core/error.hpp"
#include "ars/model/params.hpp"
#include "convert.hpp"
#include "dds.hpp"
#include "node_common.hpp"

using namespace ars;
using namespace ars::dds;

namespace {

constexpr double kPiRef = 3.14159265358979323846;
constexpr double kRad = kPiRef / 180.0;  // one degree [rad]
constexpr double kFloatRel = 1.2e-7;     // see the file comment
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr float kNaNf = std::numeric_limits<float>::quiet_NaN();

// Frame ids: the generated C types hold strings as char*.
char kImuFrame[] = "imu_0";
char kMapFrame[] = "map";
char kBaseFrame[] = "base_link";
char kGnssFrame[] = "gnss_top";
char kRadarFrame[] = "radar_front";
char kDbwFrame[] = "dbw";

double dms(double d, double m, double s) { return d + m / 60.0 + s / 3600.0; }

/// |actual - x| <= tol, absolute only (Catch's Approx alone would also allow a relative 1.2e-5).
Approx within(double x, double tol) { return Approx(x).epsilon(0.0).margin(tol); }

/// The difference of two angles, wrapped to [-pi, pi].
double angle_diff(double a, double b) { return std::remainder(a - b, 2.0 * kPiRef); }

/// R = Rz(yaw) Ry(pitch) Rx(roll), written out element by element (the aerospace Z-Y-X
/// convention), not through Eigen's or the adapter's code.
Eigen::Matrix3d rot_zyx(double roll, double pitch, double yaw) {
  const double cr = std::cos(roll), sr = std::sin(roll), cp = std::cos(pitch), sp = std::sin(pitch);
  const double cy = std::cos(yaw), sy = std::sin(yaw);
  Eigen::Matrix3d R;
  R << cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,  //
      sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,   //
      -sp, cp * sr, cp * cr;
  return R;
}

TimeMsg stamp(std::int32_t sec, std::uint32_t nsec) {
  TimeMsg t{};
  t.sec = sec;
  t.nanosec = nsec;
  return t;
}

template <typename F>
std::string message_of(F&& f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "(no exception)";
}

}  // namespace

// --- Time ------------------------------------------------------------------------------------

TEST_CASE("dds convert: builtin_interfaces/Time and the OEM7 GPS time", "[dds]") {
  const TimeMsg a = to_time(12.345678901);
  CHECK(a.sec == 12);
  CHECK(a.nanosec == 345678901u);
  // Rounding to the nanosecond carries into the seconds.
  const TimeMsg b = to_time(1.9999999999);
  CHECK(b.sec == 2);
  CHECK(b.nanosec == 0u);
  // Back: exact to the nanosecond (1e-9 s; a double holds 12.345678901 to 2e-15 s).
  const Converted<double> back = from_time(a);
  REQUIRE(back.ok());
  CHECK(back.value == within(12.345678901, 1e-9));
  CHECK(from_time(stamp(5, 999999999u)).ok());
  CHECK(from_time(stamp(5, 1000000000u)).refusal == Refusal::BadTime);
  CHECK(from_time(stamp(-1, 0)).refusal == Refusal::BadTime);
  CHECK_THROWS_AS(to_time(-0.5), InputError);
  CHECK_THROWS_AS(to_time(kNaN), InputError);
  CHECK_THROWS_AS(to_time(std::numeric_limits<double>::infinity()), InputError);
  CHECK_THROWS_AS(to_time(2147483648.0), InputError);

  // GPS week and milliseconds: 3 weeks (3 x 604800 s) and 45.678 s after the start of week 2400.
  const GpsTime g = to_gps_time(3.0 * 604800.0 + 45.678, 2400);
  CHECK(g.week == 2403);
  CHECK(g.milliseconds == 45678u);
  const Converted<double> gt = from_gps_time(2403, 45678u, 2400);
  REQUIRE(gt.ok());
  CHECK(gt.value == within(3.0 * 604800.0 + 45.678, 1e-9));
  CHECK(from_gps_time(2399, 0u, 2400).refusal == Refusal::BadTime);          // before the epoch
  CHECK(from_gps_time(2401, 604800000u, 2400).refusal == Refusal::BadTime);  // ms past a week
}

// --- IMU -------------------------------------------------------------------------------------

TEST_CASE("dds convert: IMU round trip, sensor_msgs/Imu conventions", "[dds]") {
  ImuSampleIn s;
  s.t = 100.25;
  s.gyro = {0.1, -0.2, 0.35};
  s.accel = {0.5, -0.3, 9.81};
  ImuMsg m{};
  to_imu(s, kImuFrame, m);
  // Doubles on the wire, no unit change: exact.
  CHECK(m.angular_velocity.x == 0.1);
  CHECK(m.angular_velocity.y == -0.2);
  CHECK(m.angular_velocity.z == 0.35);
  CHECK(m.linear_acceleration.z == 9.81);
  CHECK(m.header.stamp.sec == 100);
  CHECK(m.header.stamp.nanosec == 250000000u);
  CHECK(std::strcmp(m.header.frame_id, "imu_0") == 0);
  // sensor_msgs/Imu.msg: "-1 in the first element of orientation_covariance" = no orientation.
  CHECK(m.orientation_covariance[0] == -1.0);

  const Converted<ImuSampleIn> in = from_imu(m);
  REQUIRE(in.ok());
  CHECK(in.value.t == within(100.25, 1e-9));
  CHECK(in.value.gyro == s.gyro);
  CHECK(in.value.accel == s.accel);

  SECTION("a NaN in any rate or force is NonFinite") {
    void (*const spoil[])(ImuMsg&) = {
        [](ImuMsg& b) { b.angular_velocity.x = kNaN; },    [](ImuMsg& b) { b.angular_velocity.y = kNaN; },
        [](ImuMsg& b) { b.angular_velocity.z = kNaN; },    [](ImuMsg& b) { b.linear_acceleration.x = kNaN; },
        [](ImuMsg& b) { b.linear_acceleration.y = kNaN; }, [](ImuMsg& b) { b.linear_acceleration.z = kNaN; }};
    for (const auto f : spoil) {
      ImuMsg bad = m;
      f(bad);
      CHECK(from_imu(bad).refusal == Refusal::NonFinite);
    }
  }
  SECTION("beyond +-50 rad/s or +-500 m/s^2 is OutOfRange, within is kept") {
    ImuMsg r = m;
    r.angular_velocity.y = 49.9;
    CHECK(from_imu(r).ok());
    r.angular_velocity.y = -50.5;
    CHECK(from_imu(r).refusal == Refusal::OutOfRange);
    r = m;
    r.linear_acceleration.x = 499.0;
    CHECK(from_imu(r).ok());
    r.linear_acceleration.x = 501.0;
    CHECK(from_imu(r).refusal == Refusal::OutOfRange);
  }
  SECTION("nanosec >= 1e9 is BadTime") {
    ImuMsg r = m;
    r.header.stamp.nanosec = 1000000000u;
    CHECK(from_imu(r).refusal == Refusal::BadTime);
  }
  SECTION("a NaN sample never reaches the wire") {
    ImuSampleIn bad = s;
    bad.accel.y() = kNaN;
    CHECK_THROWS_AS(to_imu(bad, kImuFrame, m), InputError);
    bad = s;
    bad.gyro.x() = std::numeric_limits<double>::infinity();
    CHECK_THROWS_AS(to_imu(bad, kImuFrame, m), InputError);
  }
}

TEST_CASE("dds convert: Imu is 320 bytes of XCDR1, as sensor_msgs/Imu.msg lays it out", "[dds]") {
  // Worked by hand from the .msg and the XCDR1 rules (primitives aligned to their size, at most
  // 8): Time 4 + 4; frame_id "imu_0" as uint32 length 6 + 6 bytes = 18, padded to 24 for the
  // doubles; Quaternion 4 x 8 = 32; three 9-double covariances 3 x 72; two Vector3 2 x 24.
  // 24 + 32 + 72 + 24 + 72 + 24 + 72 = 320. (XCDR2 aligns doubles to 4 only: 316.)
  ImuMsg m{};
  to_imu(ImuSampleIn{}, kImuFrame, m);
  for (const std::uint32_t version : {1u, 2u}) {
    dds_ostream_t os;
    dds_ostream_init(&os, 0, version);
    REQUIRE(dds_stream_write(&os, reinterpret_cast<const char*>(&m), TypeSupport<ImuMsg>::descriptor()->m_ops) != nullptr);
    CHECK(os.m_index == (version == 1u ? 320u : 316u));
    dds_ostream_fini(&os);
  }
}

TEST_CASE("dds convert: race control in mph on the wire, uint8 fields range-checked", "[dds]") {
  RaceControlMsg m{};
  to_race_control({3.0, 7, 2, 4, 1, 12, 1234.5, 44.704}, m);  // 44.704 m/s is 100 mph exactly
  CHECK(m.round_target_speed == Approx(100.0f));
  CHECK(m.track_flag == 2);
  CHECK(m.veh_flag == 4);
  CHECK(m.base_to_car_heartbeat == 7);
  CHECK(m.lap_distance == Approx(1234.5f));
  CHECK(from_time(m.stamp).value == Approx(3.0));
  CHECK_THROWS_AS(to_race_control({0, 256, 0, 0, 0, 0, 0, 0}, m), ars::InputError);
  CHECK_THROWS_AS(to_race_control({0, 0, 0, 0, 0, 0, 0, std::nan("")}, m), ars::InputError);
}

TEST_CASE("dds convert: CtReport round trip, 13 bytes of XCDR1, uint8 fields range-checked", "[dds]") {
  const CtReportIn in{12.5, 7, 1, 4, 9, 255};
  CtReportMsg m{};
  to_ct_report(in, m);
  const Converted<CtReportIn> back = from_ct_report(m);
  REQUIRE(back.ok());
  CHECK(back.value.t == Approx(12.5).margin(1e-9));
  CHECK(back.value.ct_state == 7);
  CHECK(back.value.track_flag_ack == 1);
  CHECK(back.value.veh_flag_ack == 4);
  CHECK(back.value.veh_num == 9);
  CHECK(back.value.rolling_counter == 255);
  // Time (two 4-byte fields) then five uint8: 8 + 5 = 13 bytes, no padding at the end in XCDR1.
  dds_ostream_t os;
  dds_ostream_init(&os, 0, 1u);
  REQUIRE(dds_stream_write(&os, reinterpret_cast<const char*>(&m), TypeSupport<CtReportMsg>::descriptor()->m_ops) != nullptr);
  CHECK(os.m_index == 13u);
  dds_ostream_fini(&os);
  for (const CtReportIn bad : {CtReportIn{0, 256, 0, 0, 0, 0}, CtReportIn{0, 0, -1, 0, 0, 0}, CtReportIn{0, 0, 0, 0, 300, 0}})
    CHECK_THROWS_AS(to_ct_report(bad, m), ars::InputError);
}

// --- Odometry --------------------------------------------------------------------------------

TEST_CASE("dds convert: odometry round trip on a banked, pitched car", "[dds]") {
  // A car on a 0.3 rad (17 deg) bank, pitched 0.1 rad, heading 2.3 rad: the heading rate is not
  // the body z rate.
  const double roll = 0.3, pitch = 0.1, yaw = 2.3;
  const double vx_h = 60.0, vy_h = -1.5, vz = 0.7;  // heading frame (forward, left) and up [m/s]
  const Eigen::Vector3d w_body(0.02, 0.15, 0.35);   // [rad/s]
  const Eigen::Matrix3d R = rot_zyx(roll, pitch, yaw);

  estimation::LocalizerOutput e;
  e.p_map = {120.5, -33.25};
  e.p_raw = {120.4, -33.2, 1.75};
  e.q_map_body = Eigen::Quaterniond(R);
  // The map velocity of the heading-frame velocity (vx_h, vy_h) turned by the heading.
  const double c = std::cos(yaw), s = std::sin(yaw);
  e.v_map = {c * vx_h - s * vy_h, s * vx_h + c * vy_h, vz};
  e.omega_body = w_body;
  e.P_position = Eigen::Vector3d(0.01, 0.02, 0.03).asDiagonal();
  e.P_attitude = Eigen::Vector3d(1e-4, 2e-4, 3e-4).asDiagonal();

  OdometryMsg m{};
  to_odometry(e, 50.125, kMapFrame, kBaseFrame, m);
  CHECK(std::strcmp(m.header.frame_id, "map") == 0);
  CHECK(std::strcmp(m.child_frame_id, "base_link") == 0);
  CHECK(m.header.stamp.sec == 50);
  CHECK(m.header.stamp.nanosec == 125000000u);
  // Pose: the smoothed planar position and the filter's height, exact.
  CHECK(m.pose.pose.position.x == 120.5);
  CHECK(m.pose.pose.position.y == -33.25);
  CHECK(m.pose.pose.position.z == 1.75);
  // Orientation: the same rotation (q and -q are; |q . q_ref| = 1 to round-off, 1e-12).
  const Eigen::Quaterniond q_ref(R);
  const auto& o = m.pose.pose.orientation;
  CHECK(std::abs(o.w * q_ref.w() + o.x * q_ref.x() + o.y * q_ref.y() + o.z * q_ref.z()) == within(1.0, 1e-12));
  // REP-105: the twist in the child (body) frame, v_b = R^T v_map (round-off at 60 m/s: 1e-9).
  const Eigen::Vector3d v_b = R.transpose() * e.v_map;
  CHECK(m.twist.twist.linear.x == within(v_b.x(), 1e-9));
  CHECK(m.twist.twist.linear.y == within(v_b.y(), 1e-9));
  CHECK(m.twist.twist.linear.z == within(v_b.z(), 1e-9));
  CHECK(m.twist.twist.angular.x == w_body.x());
  CHECK(m.twist.twist.angular.y == w_body.y());
  CHECK(m.twist.twist.angular.z == w_body.z());
  // Row-major 6x6: the position variances on the first three diagonal entries.
  CHECK(m.pose.covariance[0] == 0.01);
  CHECK(m.pose.covariance[7] == 0.02);
  CHECK(m.pose.covariance[14] == 0.03);
  CHECK(m.pose.covariance[35] == 3e-4);

  const Converted<OdometryIn> in = from_odometry(m);
  REQUIRE(in.ok());
  const OdometryIn& r = in.value;
  CHECK(r.t == within(50.125, 1e-9));
  CHECK(r.x == 120.5);
  CHECK(r.y == -33.25);
  CHECK(r.z == 1.75);
  CHECK(angle_diff(r.yaw, yaw) == within(0.0, 1e-12));
  CHECK(r.vx == within(vx_h, 1e-9));
  CHECK(r.vy == within(vy_h, 1e-9));
  CHECK(std::abs(r.q_map_body.dot(q_ref)) == within(1.0, 1e-12));

  // Heading rate: the Z-Y-X Euler-rate relation psi_dot = (sin(roll) w_y + cos(roll) w_z) / cos(pitch).
  const double psi_dot = (std::sin(roll) * w_body.y() + std::cos(roll) * w_body.z()) / std::cos(pitch);
  CHECK(r.yaw_rate == within(psi_dot, 1e-12));
  // And against the attitude itself: the yaw of R exp([w] dt), differentiated numerically
  // (central difference, h = 1e-5 s: truncation ~h^2 |psi'''| < 1e-10, round-off ~1e-16 / h =
  // 1e-11; 1e-8 is above both and far below the 0.03 rad/s by which psi_dot differs from w_z).
  const auto yaw_at = [&](double dt) {
    const Eigen::Matrix3d Rt = R * Eigen::AngleAxisd(w_body.norm() * dt, w_body.normalized()).toRotationMatrix();
    return std::atan2(Rt(1, 0), Rt(0, 0));
  };
  const double h = 1e-5;
  CHECK(r.yaw_rate == within((yaw_at(h) - yaw_at(-h)) / (2.0 * h), 1e-8));
  CHECK(std::abs(r.yaw_rate - w_body.z()) > 0.02);  // the case discriminates

  SECTION("a NaN in the pose or the twist is NonFinite") {
    void (*const spoil[])(OdometryMsg&) = {
        [](OdometryMsg& b) { b.pose.pose.position.x = kNaN; },    [](OdometryMsg& b) { b.pose.pose.position.y = kNaN; },
        [](OdometryMsg& b) { b.pose.pose.position.z = kNaN; },    [](OdometryMsg& b) { b.pose.pose.orientation.x = kNaN; },
        [](OdometryMsg& b) { b.pose.pose.orientation.y = kNaN; }, [](OdometryMsg& b) { b.pose.pose.orientation.z = kNaN; },
        [](OdometryMsg& b) { b.pose.pose.orientation.w = kNaN; }, [](OdometryMsg& b) { b.twist.twist.linear.x = kNaN; },
        [](OdometryMsg& b) { b.twist.twist.linear.y = kNaN; },    [](OdometryMsg& b) { b.twist.twist.linear.z = kNaN; },
        [](OdometryMsg& b) { b.twist.twist.angular.x = kNaN; },   [](OdometryMsg& b) { b.twist.twist.angular.y = kNaN; },
        [](OdometryMsg& b) { b.twist.twist.angular.z = kNaN; }};
    for (const auto f : spoil) {
      OdometryMsg bad = m;
      f(bad);
      CHECK(from_odometry(bad).refusal == Refusal::NonFinite);
    }
  }
  SECTION("a quaternion that is not a rotation, or 200 m/s and more, is OutOfRange") {
    OdometryMsg bad = m;
    bad.pose.pose.orientation.w *= 1.01;  // |q| = 1 + ~0.01 * w^2, past the 1e-3 accepted
    bad.pose.pose.orientation.x *= 1.01;
    bad.pose.pose.orientation.y *= 1.01;
    bad.pose.pose.orientation.z *= 1.01;
    CHECK(from_odometry(bad).refusal == Refusal::OutOfRange);
    bad = m;
    bad.twist.twist.linear.x = 201.0;
    CHECK(from_odometry(bad).refusal == Refusal::OutOfRange);
  }
  SECTION("nanosec >= 1e9 is BadTime") {
    OdometryMsg bad = m;
    bad.header.stamp.nanosec = 1000000000u;
    CHECK(from_odometry(bad).refusal == Refusal::BadTime);
  }
}

// --- Drive-by-wire ---------------------------------------------------------------------------

TEST_CASE("dds convert: wheel speeds are km/h on the wire", "[dds]") {
  const std::array<double, 4> v = {25.0, 10.0, -2.5, 83.4};  // [m/s]
  WheelSpeedMsg m{};
  to_wheel_speed(7.5, v, kDbwFrame, m);
  // 25 m/s = 90 km/h, 10 m/s = 36 km/h, -2.5 m/s = -9 km/h: integers, exact in float.
  CHECK(m.front_left == 90.0f);
  CHECK(m.front_right == 36.0f);
  CHECK(m.rear_left == -9.0f);
  // 83.4 m/s = 300.24 km/h, not a float: to float rounding (kFloatRel).
  CHECK(static_cast<double>(m.rear_right) == Approx(83.4 * 3.6).epsilon(kFloatRel));

  const Converted<WheelSpeedIn> in = from_wheel_speed(m);
  REQUIRE(in.ok());
  CHECK(in.value.t == within(7.5, 1e-9));
  for (std::size_t i = 0; i < 4; ++i) CHECK(in.value.speed[i] == Approx(v[i]).epsilon(kFloatRel));

  WheelSpeedMsg bad = m;
  bad.rear_left = kNaNf;
  CHECK(from_wheel_speed(bad).refusal == Refusal::NonFinite);
  bad = m;
  bad.front_right = 501.0f;  // > 500 km/h
  CHECK(from_wheel_speed(bad).refusal == Refusal::OutOfRange);
  bad = m;
  bad.header.stamp.nanosec = 1000000000u;
  CHECK(from_wheel_speed(bad).refusal == Refusal::BadTime);
  const std::array<double, 4> nan_speed = {1.0, kNaN, 1.0, 1.0};
  CHECK_THROWS_AS(to_wheel_speed(7.5, nan_speed, kDbwFrame, m), InputError);
}

TEST_CASE("dds convert: steering report in steering-wheel degrees", "[dds]") {
  const double ratio = 15.0;
  SteeringReportMsg m{};
  to_steering_report(3.0, 0.1, ratio, kDbwFrame, m);
  // 0.1 rad of road wheel x 15 = 1.5 rad of steering wheel = 1.5 x 180 / pi = 85.9436692696 deg.
  CHECK(static_cast<double>(m.steering_wheel_angle) == Approx(85.9436692696).epsilon(kFloatRel));
  CHECK(m.enabled);
  const auto in = from_steering_report(m, ratio);
  REQUIRE(in.ok());
  CHECK(in.value.first == within(3.0, 1e-9));
  CHECK(in.value.second == Approx(0.1).epsilon(kFloatRel));

  SteeringReportMsg bad = m;
  bad.steering_wheel_angle = kNaNf;
  CHECK(from_steering_report(bad, ratio).refusal == Refusal::NonFinite);
  bad.steering_wheel_angle = -1001.0f;
  CHECK(from_steering_report(bad, ratio).refusal == Refusal::OutOfRange);
  bad = m;
  bad.header.stamp.nanosec = 1000000000u;
  CHECK(from_steering_report(bad, ratio).refusal == Refusal::BadTime);
  CHECK_THROWS_AS(to_steering_report(3.0, kNaN, ratio, kDbwFrame, m), InputError);
}

TEST_CASE("dds convert: DBW commands, degrees, percent and kPa", "[dds]") {
  const double ratio = 15.0;
  sim::Command c;
  c.delta = 0.05;      // [rad] road wheel
  c.throttle = 0.37;   // [0, 1]
  c.brake = 2.5e6;     // [Pa]
  c.gear = 4;
  DbwCommandMsgs m;
  to_dbw(c, ratio, 200, m);
  // 0.05 x 15 x 180 / pi = 42.9718346348 deg of steering wheel.
  CHECK(static_cast<double>(m.steering.angle_cmd) == Approx(42.9718346348).epsilon(kFloatRel));
  CHECK(static_cast<double>(m.accelerator.pedal_cmd) == Approx(37.0).epsilon(kFloatRel));  // [%]
  CHECK(static_cast<double>(m.brake.pedal_cmd) == Approx(2500.0).epsilon(kFloatRel));      // 2.5e6 Pa = 2500 kPa
  CHECK(m.gear.data == 4);
  CHECK(m.steering.rolling_counter == 200);
  CHECK(m.accelerator.rolling_counter == 200);
  CHECK(m.brake.rolling_counter == 200);
  CHECK(m.steering.enable);
  CHECK(m.accelerator.enable);
  CHECK(m.brake.enable);

  const Converted<sim::Command> in = from_dbw(m, ratio);
  REQUIRE(in.ok());
  CHECK(in.value.delta == Approx(0.05).epsilon(kFloatRel));
  CHECK(in.value.throttle == Approx(0.37).epsilon(kFloatRel));
  CHECK(in.value.brake == Approx(2.5e6).epsilon(kFloatRel));
  CHECK(in.value.gear == 4);

  SECTION("a NaN in any of the three set-points is NonFinite") {
    DbwCommandMsgs bad = m;
    bad.steering.angle_cmd = kNaNf;
    CHECK(from_dbw(bad, ratio).refusal == Refusal::NonFinite);
    bad = m;
    bad.accelerator.pedal_cmd = kNaNf;
    CHECK(from_dbw(bad, ratio).refusal == Refusal::NonFinite);
    bad = m;
    bad.brake.pedal_cmd = kNaNf;
    CHECK(from_dbw(bad, ratio).refusal == Refusal::NonFinite);
  }
  SECTION("pedal outside [0, 100] %, negative pressure, gear past 6, |angle| > 1000 deg: OutOfRange") {
    DbwCommandMsgs bad = m;
    bad.accelerator.pedal_cmd = 100.5f;
    CHECK(from_dbw(bad, ratio).refusal == Refusal::OutOfRange);
    bad.accelerator.pedal_cmd = -0.5f;
    CHECK(from_dbw(bad, ratio).refusal == Refusal::OutOfRange);
    bad = m;
    bad.brake.pedal_cmd = -1.0f;
    CHECK(from_dbw(bad, ratio).refusal == Refusal::OutOfRange);
    bad = m;
    bad.gear.data = 7;
    CHECK(from_dbw(bad, ratio).refusal == Refusal::OutOfRange);
    bad = m;
    bad.steering.angle_cmd = 1001.0f;
    CHECK(from_dbw(bad, ratio).refusal == Refusal::OutOfRange);
    bad = m;
    bad.gear.data = 6;
    bad.accelerator.pedal_cmd = 100.0f;
    CHECK(from_dbw(bad, ratio).ok());  // the limits themselves are valid
  }
  SECTION("an invalid command throws and leaves the messages as they were (no NaN on the wire)") {
    const auto refused = [&](const sim::Command& b) {
      DbwCommandMsgs out;
      out.steering.angle_cmd = 123.0f;
      out.accelerator.pedal_cmd = 45.0f;
      out.brake.pedal_cmd = 6.0f;
      bool threw = false;
      try {
        to_dbw(b, ratio, 1, out);
      } catch (const InputError&) {
        threw = true;
      }
      return threw && out.steering.angle_cmd == 123.0f && out.accelerator.pedal_cmd == 45.0f && out.brake.pedal_cmd == 6.0f;
    };
    sim::Command b = c;
    b.delta = kNaN;
    CHECK(refused(b));
    b = c;
    b.throttle = kNaN;
    CHECK(refused(b));
    b = c;
    b.brake = kNaN;
    CHECK(refused(b));
    b = c;
    b.delta = std::numeric_limits<double>::infinity();
    CHECK(refused(b));
    b = c;
    b.throttle = 1.01;
    CHECK(refused(b));
    b = c;
    b.throttle = -0.01;
    CHECK(refused(b));
    b = c;
    b.brake = -1.0;
    CHECK(refused(b));
    b = c;
    b.gear = 7;
    CHECK(refused(b));
    b = c;
    b.gear = -1;
    CHECK(refused(b));
  }
}

// --- GNSS ------------------------------------------------------------------------------------

namespace {

// IOGP Publication 373-7-2, Geomatics Guidance Note 7 part 2, section 4.1.2 (EPSG method 9837,
// geographic/topocentric conversions), worked example: topocentric origin 55 N, 5 E, 200 m
// ellipsoidal height on ETRS89 (GRS 1980); the point 53 48'33.820"N, 2 07'46.380"E, 73.0 m has
// U (east) = -189013.869 m, V (north) = -128642.040 m, W (up) = -4220.171 m.
const geo::LocalEnuFrame<double>& iogp_frame() {
  static const geo::LocalEnuFrame<double> f(55.0 * kRad, 5.0 * kRad, 200.0, geo::kGrs80);
  return f;
}
const double kIogpLatDeg = dms(53, 48, 33.820), kIogpLonDeg = dms(2, 7, 46.380), kIogpH = 73.0;
const Eigen::Vector3d kIogpEnu(-189013.869, -128642.040, -4220.171);

/// Metres on the ground per degree of latitude and of longitude at latitude `lat` on GRS 80:
/// the meridian radius M = a (1 - e^2) / (1 - e^2 sin^2)^1.5 and the parallel's radius N cos(lat).
std::pair<double, double> metres_per_degree(double lat) {
  const double a = 6378137.0, f = 1.0 / 298.257222101, e2 = f * (2.0 - f);
  const double w = 1.0 - e2 * std::sin(lat) * std::sin(lat);
  return {a * (1.0 - e2) / std::pow(w, 1.5) * kRad, a / std::sqrt(w) * std::cos(lat) * kRad};
}

GnssFixOut fix_at(double t, const Eigen::Vector3d& p, GnssSolutionType sol = GnssSolutionType::Fixed) {
  GnssFixOut f;
  f.t = t;
  f.solution = sol;
  f.p_map = p;
  f.p_std = {0.02, 0.03, 0.05};
  f.v_map = {30.0, -40.0, 0.5};
  f.heading = 0.7;
  f.heading_std = 0.004;
  return f;
}

}  // namespace

TEST_CASE("dds convert: BESTPOS against the IOGP topocentric worked example", "[dds]") {
  GnssWireSettings w;
  w.gps_week0 = 2400;
  w.undulation = 0.0;  // hgt is then the ellipsoidal height
  // The published ENU is rounded to 1 mm (+-0.5 mm per axis); an independent evaluation of the
  // example's formulas gives it to 0.3 mm. 1 mm on the ground is the tolerance both ways.
  const auto [m_per_deg_lat, m_per_deg_lon] = metres_per_degree(kIogpLatDeg * kRad);

  SECTION("ENU -> BESTPOS lat, lon, hgt") {
    BestPosMsg m{};
    to_bestpos(fix_at(10.0, kIogpEnu), 10.02, iogp_frame(), w, kGnssFrame, 7, m);
    CHECK(std::abs(m.lat - kIogpLatDeg) * m_per_deg_lat < 1e-3);
    CHECK(std::abs(m.lon - kIogpLonDeg) * m_per_deg_lon < 1e-3);
    CHECK(m.hgt == within(kIogpH, 1e-3));
    CHECK(m.undulation == 0.0f);
  }
  SECTION("BESTPOS lat, lon, hgt -> ENU") {
    BestPosMsg m{};
    to_bestpos(fix_at(10.0, Eigen::Vector3d::Zero()), 10.02, iogp_frame(), w, kGnssFrame, 7, m);
    m.lat = kIogpLatDeg;
    m.lon = kIogpLonDeg;
    m.hgt = kIogpH;
    const Converted<GnssPositionIn> in = from_bestpos(m, iogp_frame(), w);
    REQUIRE(in.ok());
    CHECK(in.value.p_map.x() == within(kIogpEnu.x(), 1e-3));
    CHECK(in.value.p_map.y() == within(kIogpEnu.y(), 1e-3));
    CHECK(in.value.p_map.z() == within(kIogpEnu.z(), 1e-3));
  }
  SECTION("with an undulation, hgt is above the geoid and the undulation is added back") {
    GnssWireSettings wu = w;
    wu.undulation = 47.5;  // exact in float
    BestPosMsg m{};
    to_bestpos(fix_at(10.0, kIogpEnu), 10.02, iogp_frame(), wu, kGnssFrame, 7, m);
    CHECK(m.hgt == within(kIogpH - 47.5, 1e-3));
    CHECK(m.undulation == 47.5f);
    const Converted<GnssPositionIn> in = from_bestpos(m, iogp_frame(), wu);
    REQUIRE(in.ok());
    CHECK(in.value.p_map.z() == within(kIogpEnu.z(), 1e-3));
  }
}

TEST_CASE("dds convert: the OEM7 headers, solution types and std devs", "[dds]") {
  GnssWireSettings w;
  const double t = 2.0 * 604800.0 + 3600.25;  // week 2402, 3600250 ms
  const GnssFixOut f = fix_at(t, {100.0, -50.0, 2.0});
  BestPosMsg p{};
  BestVelMsg v{};
  Heading2Msg h{};
  to_bestpos(f, t + 0.03, iogp_frame(), w, kGnssFrame, 11, p);
  to_bestvel(f, t + 0.03, w, kGnssFrame, 11, v);
  to_heading2(f, t + 0.03, w, kGnssFrame, 11, h);
  // OEM7 log ids (NovAtel OEM7 Commands and Logs Reference): BESTPOS 42, BESTVEL 99, HEADING2 1335.
  CHECK(p.nov_header.message_id == 42);
  CHECK(v.nov_header.message_id == 99);
  CHECK(h.nov_header.message_id == 1335);
  CHECK(std::strcmp(p.nov_header.message_name, "BESTPOS") == 0);
  for (const auto* hdr : {&p.nov_header, &v.nov_header, &h.nov_header}) {
    CHECK(hdr->gps_week_number == 2402);
    CHECK(hdr->gps_week_milliseconds == 3600250u);
    CHECK(hdr->sequence_number == 11u);
  }
  // The ROS header is the arrival time, not the time of validity.
  CHECK(p.header.stamp.sec == 2 * 604800 + 3600);
  CHECK(p.header.stamp.nanosec == 280000000u);
  // Solution status 0 = SOL_COMPUTED; type 50 = NARROW_INT (RTK fixed), 34 = NARROW_FLOAT,
  // 16 = SINGLE, 0 = NONE with status 1 = INSUFFICIENT_OBS (OEM7 manual, BESTPOS tables).
  CHECK(p.sol_status.status == 0u);
  CHECK(p.pos_type.type == 50u);
  CHECK(v.vel_type.type == 50u);
  CHECK(h.pos_type.type == 50u);
  BestPosMsg pf{};
  to_bestpos(fix_at(t, Eigen::Vector3d::Zero(), GnssSolutionType::Float), t, iogp_frame(), w, kGnssFrame, 1, pf);
  CHECK(pf.pos_type.type == 34u);
  to_bestpos(fix_at(t, Eigen::Vector3d::Zero(), GnssSolutionType::Single), t, iogp_frame(), w, kGnssFrame, 1, pf);
  CHECK(pf.pos_type.type == 16u);
  to_bestpos(fix_at(t, Eigen::Vector3d::Zero(), GnssSolutionType::None), t, iogp_frame(), w, kGnssFrame, 1, pf);
  CHECK(pf.pos_type.type == 0u);
  CHECK(pf.sol_status.status == 1u);
  // Std devs: lat_stdev is the north one, lon_stdev the east one.
  CHECK(static_cast<double>(p.lat_stdev) == Approx(0.03).epsilon(kFloatRel));
  CHECK(static_cast<double>(p.lon_stdev) == Approx(0.02).epsilon(kFloatRel));
  CHECK(static_cast<double>(p.hgt_stdev) == Approx(0.05).epsilon(kFloatRel));
  const auto pin = from_bestpos(p, iogp_frame(), w);
  REQUIRE(pin.ok());
  CHECK(pin.value.t == within(t, 1e-9));
  CHECK(pin.value.solution == GnssSolutionType::Fixed);
  CHECK(pin.value.p_std.x() == Approx(0.02).epsilon(kFloatRel));
  CHECK(pin.value.p_std.y() == Approx(0.03).epsilon(kFloatRel));
  // Incoming types by what they are: INS_RTKFIXED 56 is fixed, INS_RTKFLOAT 55 float, PSRDIFF 17
  // code-only; anything with a status other than SOL_COMPUTED is no solution.
  BestPosMsg q = p;
  q.pos_type.type = 56;
  CHECK(from_bestpos(q, iogp_frame(), w).value.solution == GnssSolutionType::Fixed);
  q.pos_type.type = 55;
  CHECK(from_bestpos(q, iogp_frame(), w).value.solution == GnssSolutionType::Float);
  q.pos_type.type = 17;
  CHECK(from_bestpos(q, iogp_frame(), w).value.solution == GnssSolutionType::Single);
  q.pos_type.type = 50;
  q.sol_status.status = 1;
  CHECK(from_bestpos(q, iogp_frame(), w).value.solution == GnssSolutionType::None);
}

TEST_CASE("dds convert: BESTVEL track over ground and HEADING2 azimuth", "[dds]") {
  GnssWireSettings w;
  SECTION("to_bestvel: trk_gnd from north, clockwise") {
    struct Case {
      Eigen::Vector3d v;
      double speed, trk;
    };
    // 3 east, -4 north: 180 - atan(3/4) = 143.130102354 deg.
    const Case cases[] = {{{0, 12, 0.5}, 12, 0},   {{12, 0, 0}, 12, 90},   {{0, -7, 0}, 7, 180},
                          {{-7, 0, 0}, 7, 270},    {{3, -4, 0}, 5, 143.130102354}};
    for (const Case& c : cases) {
      GnssFixOut f = fix_at(1.0, Eigen::Vector3d::Zero());
      f.v_map = c.v;
      BestVelMsg m{};
      to_bestvel(f, 1.0, w, kGnssFrame, 0, m);
      CHECK(m.hor_speed == within(c.speed, 1e-12));
      CHECK(m.trk_gnd == within(c.trk, 1e-9));
      CHECK(m.ver_speed == c.v.z());
    }
  }
  SECTION("from_bestvel: trk_gnd 0 is +north, 90 is +east") {
    BestVelMsg m{};
    to_bestvel(fix_at(1.0, Eigen::Vector3d::Zero()), 1.0, w, kGnssFrame, 0, m);
    m.hor_speed = 10.0;
    m.ver_speed = -0.25;
    m.trk_gnd = 0.0;
    auto in = from_bestvel(m, w);
    REQUIRE(in.ok());
    CHECK(in.value.v_map.x() == within(0.0, 1e-12));
    CHECK(in.value.v_map.y() == within(10.0, 1e-12));
    CHECK(in.value.v_map.z() == -0.25);
    m.trk_gnd = 90.0;
    in = from_bestvel(m, w);
    REQUIRE(in.ok());
    CHECK(in.value.v_map.x() == within(10.0, 1e-12));
    CHECK(in.value.v_map.y() == within(0.0, 1e-12));
    // BESTVEL has no std dev: the settings' per solution type, vertical twice the horizontal.
    CHECK(in.value.v_std.x() == w.v_std_fixed);
    CHECK(in.value.v_std.z() == 2.0 * w.v_std_fixed);
  }
  SECTION("HEADING2: azimuth 0 (north) is ENU yaw +pi/2, 90 (east) is 0") {
    struct Case {
      double yaw, az;
    };
    const Case cases[] = {{kPiRef / 2, 0}, {0, 90}, {-kPiRef / 2, 180}, {kPiRef, 270}, {kPiRef / 3, 30}};
    for (const Case& c : cases) {
      GnssFixOut f = fix_at(1.0, Eigen::Vector3d::Zero());
      f.heading = c.yaw;
      Heading2Msg m{};
      to_heading2(f, 1.0, w, kGnssFrame, 0, m);
      // Float degrees: one ulp at 270 deg is 3e-5 deg.
      CHECK(static_cast<double>(m.heading) == within(c.az, 1e-4));
      // And back from the exact azimuth (integers are exact in float): round-off only.
      m.heading = static_cast<float>(c.az);
      const auto in = from_heading2(m, w);
      REQUIRE(in.ok());
      CHECK(angle_diff(in.value.heading, c.yaw) == within(0.0, 1e-12));
    }
    GnssFixOut f = fix_at(1.0, Eigen::Vector3d::Zero());
    f.heading_std = 0.01;  // rad -> 0.572957795 deg
    Heading2Msg m{};
    to_heading2(f, 1.0, w, kGnssFrame, 0, m);
    CHECK(static_cast<double>(m.heading_stdev) == Approx(0.572957795).epsilon(kFloatRel));
  }
}

TEST_CASE("dds convert: GNSS refusals", "[dds]") {
  GnssWireSettings w;
  const GnssFixOut f = fix_at(100.0, {10.0, 20.0, 1.0});
  BestPosMsg p{};
  BestVelMsg v{};
  Heading2Msg h{};
  to_bestpos(f, 100.0, iogp_frame(), w, kGnssFrame, 0, p);
  to_bestvel(f, 100.0, w, kGnssFrame, 0, v);
  to_heading2(f, 100.0, w, kGnssFrame, 0, h);
  REQUIRE(from_bestpos(p, iogp_frame(), w).ok());
  REQUIRE(from_bestvel(v, w).ok());
  REQUIRE(from_heading2(h, w).ok());

  SECTION("NonFinite") {
    for (int i = 0; i < 7; ++i) {
      BestPosMsg b = p;
      switch (i) {
        case 0: b.lat = kNaN; break;
        case 1: b.lon = kNaN; break;
        case 2: b.hgt = kNaN; break;
        case 3: b.undulation = kNaNf; break;
        case 4: b.lat_stdev = kNaNf; break;
        case 5: b.lon_stdev = kNaNf; break;
        default: b.hgt_stdev = kNaNf; break;
      }
      CHECK(from_bestpos(b, iogp_frame(), w).refusal == Refusal::NonFinite);
    }
    for (int i = 0; i < 3; ++i) {
      BestVelMsg b = v;
      (i == 0 ? b.hor_speed : i == 1 ? b.trk_gnd : b.ver_speed) = kNaN;
      CHECK(from_bestvel(b, w).refusal == Refusal::NonFinite);
    }
    Heading2Msg b = h;
    b.heading = kNaNf;
    CHECK(from_heading2(b, w).refusal == Refusal::NonFinite);
    b = h;
    b.heading_stdev = kNaNf;
    CHECK(from_heading2(b, w).refusal == Refusal::NonFinite);
  }
  SECTION("OutOfRange") {
    BestPosMsg b = p;
    b.lat = 90.5;
    CHECK(from_bestpos(b, iogp_frame(), w).refusal == Refusal::OutOfRange);
    b = p;
    b.lon = -180.5;
    CHECK(from_bestpos(b, iogp_frame(), w).refusal == Refusal::OutOfRange);
    b = p;
    b.hgt = 1.5e5;
    CHECK(from_bestpos(b, iogp_frame(), w).refusal == Refusal::OutOfRange);
    b = p;
    b.lat_stdev = -0.1f;
    CHECK(from_bestpos(b, iogp_frame(), w).refusal == Refusal::OutOfRange);
    b = p;
    b.lon_stdev = -0.1f;
    CHECK(from_bestpos(b, iogp_frame(), w).refusal == Refusal::OutOfRange);
    b = p;
    b.hgt_stdev = -0.1f;
    CHECK(from_bestpos(b, iogp_frame(), w).refusal == Refusal::OutOfRange);
    BestVelMsg bv = v;
    bv.hor_speed = -1.0;
    CHECK(from_bestvel(bv, w).refusal == Refusal::OutOfRange);
    bv.hor_speed = 201.0;
    CHECK(from_bestvel(bv, w).refusal == Refusal::OutOfRange);
    bv = v;
    bv.ver_speed = 101.0;
    CHECK(from_bestvel(bv, w).refusal == Refusal::OutOfRange);
    bv = v;
    bv.trk_gnd = 361.0;
    CHECK(from_bestvel(bv, w).refusal == Refusal::OutOfRange);
    Heading2Msg bh = h;
    bh.heading = -1.0f;
    CHECK(from_heading2(bh, w).refusal == Refusal::OutOfRange);
    bh.heading = 361.0f;
    CHECK(from_heading2(bh, w).refusal == Refusal::OutOfRange);
    bh = h;
    bh.heading_stdev = -0.1f;
    CHECK(from_heading2(bh, w).refusal == Refusal::OutOfRange);
  }
  SECTION("BadTime: a week before the configured epoch, or milliseconds past a week") {
    BestPosMsg b = p;
    b.nov_header.gps_week_number = 2399;
    CHECK(from_bestpos(b, iogp_frame(), w).refusal == Refusal::BadTime);
    BestVelMsg bv = v;
    bv.nov_header.gps_week_milliseconds = 604800000u;
    CHECK(from_bestvel(bv, w).refusal == Refusal::BadTime);
    Heading2Msg bh = h;
    bh.nov_header.gps_week_milliseconds = 604800000u;
    CHECK(from_heading2(bh, w).refusal == Refusal::BadTime);
  }
  SECTION("outgoing NaNs throw") {
    BestPosMsg mp{};
    BestVelMsg mv{};
    Heading2Msg mh{};
    GnssFixOut b = f;
    b.p_map.y() = kNaN;
    CHECK_THROWS_AS(to_bestpos(b, 1.0, iogp_frame(), w, kGnssFrame, 0, mp), InputError);
    b = f;
    b.v_map.x() = kNaN;
    CHECK_THROWS_AS(to_bestvel(b, 1.0, w, kGnssFrame, 0, mv), InputError);
    b = f;
    b.heading = kNaN;
    CHECK_THROWS_AS(to_heading2(b, 1.0, w, kGnssFrame, 0, mh), InputError);
  }
}

TEST_CASE("dds convert: GnssEpochAssembler joins BESTPOS, BESTVEL and HEADING2 of one GPS time", "[dds]") {
  GnssWireSettings w;
  // A fix 1.2 km from the origin of a frame at LVMS (36.272 N, -115.010 E, 600 m).
  const geo::LocalEnuFrame<double> frame(36.272 * kRad, -115.010 * kRad, 600.0);
  const auto wire = [&](const GnssFixOut& f, BestPosMsg& p, BestVelMsg& v, Heading2Msg& h) {
    to_bestpos(f, f.t + 0.02, frame, w, kGnssFrame, 0, p);
    to_bestvel(f, f.t + 0.02, w, kGnssFrame, 0, v);
    to_heading2(f, f.t + 0.02, w, kGnssFrame, 0, h);
  };
  GnssFixOut f1 = fix_at(10.05, {-950.0, 730.0, 2.5});
  GnssFixOut f2 = fix_at(10.10, {-948.0, 731.0, 2.5});
  BestPosMsg p1{}, p2{};
  BestVelMsg v1{}, v2{};
  Heading2Msg h1{}, h2{};
  wire(f1, p1, v1, h1);
  wire(f2, p2, v2, h2);
  const auto P = [&](const BestPosMsg& m) { return from_bestpos(m, frame, w).value; };
  const auto V = [&](const BestVelMsg& m) { return from_bestvel(m, w).value; };
  const auto H = [&](const Heading2Msg& m) { return from_heading2(m, w).value; };

  GnssEpochAssembler a(estimation::GnssSource::Side);
  SECTION("only the last part of an epoch completes it, in any order") {
    CHECK_FALSE(a.add(H(h1)).has_value());
    CHECK_FALSE(a.add(P(p1)).has_value());
    const auto m = a.add(V(v1));
    REQUIRE(m.has_value());
    CHECK(m->t == within(10.05, 1e-9));  // GPS ms: exact to 1 ms, 10.05 s is a whole ms
    CHECK(m->source == estimation::GnssSource::Side);
    CHECK(m->valid);
    // Doubles all the way for the position (ENU -> geodetic -> ENU): round-off, ~1e-9 m.
    CHECK((m->p_map - f1.p_map).norm() < 1e-6);
    CHECK(m->p_std.x() == Approx(f1.p_std.x()).epsilon(kFloatRel));
    CHECK((m->v_map - f1.v_map).norm() < 1e-9);
    // Heading through float degrees: an ulp at ~50 deg is 4e-6 deg = 7e-8 rad.
    CHECK(angle_diff(m->heading, f1.heading) == within(0.0, 2e-7));
    CHECK(m->heading_std == Approx(f1.heading_std).epsilon(kFloatRel));
    CHECK(a.incomplete() == 0u);
    // The next epoch starts clean: a completed one is not counted.
    CHECK_FALSE(a.add(P(p2)).has_value());
    CHECK_FALSE(a.add(V(v2)).has_value());
    CHECK(a.add(H(h2)).has_value());
    CHECK(a.incomplete() == 0u);
  }
  SECTION("an epoch missing a part is counted when the next starts, and never joins it") {
    CHECK_FALSE(a.add(P(p1)).has_value());
    CHECK_FALSE(a.add(V(v1)).has_value());
    CHECK(a.incomplete() == 0u);
    CHECK_FALSE(a.add(P(p2)).has_value());  // epoch 2 begins: epoch 1 had no HEADING2
    CHECK(a.incomplete() == 1u);
    CHECK_FALSE(a.add(V(v2)).has_value());
    const auto m = a.add(H(h2));
    REQUIRE(m.has_value());
    CHECK(m->t == within(10.10, 1e-9));
    CHECK((m->p_map - f2.p_map).norm() < 1e-6);  // epoch 2's own parts, not epoch 1's
    CHECK((m->v_map - f2.v_map).norm() < 1e-9);
    CHECK(a.incomplete() == 1u);
  }
  SECTION("a code solution in any part makes the measurement invalid (RTK only)") {
    BestVelMsg vs = v1;
    vs.vel_type.type = 16;  // SINGLE
    CHECK_FALSE(a.add(P(p1)).has_value());
    CHECK_FALSE(a.add(V(vs)).has_value());
    const auto m = a.add(H(h1));
    REQUIRE(m.has_value());
    CHECK_FALSE(m->valid);
  }
}

// --- Radar -----------------------------------------------------------------------------------

namespace {
perception::RadarFrame radar_frame(std::size_t n, double t) {
  perception::RadarFrame f;
  f.t = t;
  f.detections.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    perception::RadarDetection& d = f.detections[i];
    const double k = static_cast<double>(i);
    d.range = 0.5 + 0.37 * k;
    d.azimuth = -1.0 + 0.0025 * k;
    d.elevation = 0.2 * std::sin(k);
    d.range_rate = -80.0 + 0.2 * k;
    d.range_std = 0.1 + 1e-4 * k;
    d.azimuth_std = 1.7e-3;
    d.elevation_std = 2.1e-3;
    d.range_rate_std = 0.1;
    d.rcs = -20.0 + 0.073 * k;  // -20 .. 38.3 dBsm
    d.existence_probability = std::fmod(0.013 * k, 1.0);
    d.multi_target_probability = std::fmod(0.007 * k, 1.0);
    d.ambiguous = i % 7 == 0;
  }
  return f;
}
}  // namespace

TEST_CASE("dds convert: ARS548 detection list, 800 at most", "[dds]") {
  // The message is 35 KB: on the heap.
  auto m = std::make_unique<DetectionListMsg>();
  const perception::RadarMount mount = perception::front_radar();
  const perception::RadarFrame f = radar_frame(800, 42.5);
  REQUIRE(to_detection_list(f, mount, kRadarFrame, *m) == Refusal::None);
  CHECK(m->list_numofdetections == 800u);
  CHECK(m->origin_xpos == 2.0f);
  CHECK(static_cast<double>(m->origin_zpos) == Approx(0.6).epsilon(kFloatRel));

  perception::RadarFrame back;
  back.detections.reserve(800);
  REQUIRE(from_detection_list(*m, 1, back) == Refusal::None);
  CHECK(back.t == within(42.5, 1e-9));
  CHECK(back.sensor == 1);
  REQUIRE(back.detections.size() == 800u);
  // Float32 on the wire: every measured value to float rounding (kFloatRel, relative).
  int mismatches = 0;
  for (std::size_t i = 0; i < 800; ++i) {
    const perception::RadarDetection& a = f.detections[i];
    const perception::RadarDetection& b = back.detections[i];
    const auto near = [](double x, double y) { return std::abs(x - y) <= kFloatRel * std::abs(x); };
    const bool ok = near(a.range, b.range) && near(a.azimuth, b.azimuth) && near(a.elevation, b.elevation) &&
                    near(a.range_rate, b.range_rate) && near(a.range_std, b.range_std) && near(a.azimuth_std, b.azimuth_std) &&
                    near(a.elevation_std, b.elevation_std) && near(a.range_rate_std, b.range_rate_std) &&
                    // int8 dBsm: the nearest whole dB
                    b.rcs == std::round(a.rcs) &&
                    // uint8 percent: within half a percent
                    std::abs(b.existence_probability - a.existence_probability) <= 0.005 + 1e-12 &&
                    std::abs(b.multi_target_probability - a.multi_target_probability) <= 0.005 + 1e-12 &&
                    b.ambiguous == a.ambiguous;
    if (!ok) {
      ++mismatches;
      UNSCOPED_INFO("detection " << i << " differs after the round trip");
    }
  }
  CHECK(mismatches == 0);

  SECTION("801 detections are TooMany, and the message is not touched") {
    m->list_numofdetections = 123;
    CHECK(to_detection_list(radar_frame(801, 1.0), mount, kRadarFrame, *m) == Refusal::TooMany);
    CHECK(m->list_numofdetections == 123u);
  }
  SECTION("a count past 800 in an incoming list is TooMany, a bad stamp BadTime") {
    perception::RadarFrame out;
    m->list_numofdetections = 801;
    CHECK(from_detection_list(*m, 0, out) == Refusal::TooMany);
    CHECK(out.detections.empty());
    m->list_numofdetections = 800;
    m->header.stamp.nanosec = 1000000000u;
    CHECK(from_detection_list(*m, 0, out) == Refusal::BadTime);
  }
}

// --- Names, QoS, domain ----------------------------------------------------------------------

TEST_CASE("dds: ROS topic names to DDS topic names", "[dds]") {
  CHECK(dds_topic_name("/a/b") == "rt/a/b");
  CHECK(dds_topic_name("/ars/odometry") == "rt/ars/odometry");
  CHECK(dds_topic_name("/x") == "rt/x");
  CHECK(dds_topic_name("/" + std::string(199, 'a')).size() == 202u);  // 200 characters: accepted
  for (const std::string bad : {"", "/", "a/b", "ars", "/a//b", "/a/", "/a-b", "/a b", "/a.b", "/a\xc3\xa4", "/a/b\n"})
    CHECK_THROWS_AS(dds_topic_name(bad), std::invalid_argument);
  CHECK_THROWS_AS(dds_topic_name("/" + std::string(200, 'a')), std::invalid_argument);  // 201
}

TEST_CASE("dds: QoS names", "[dds]") {
  CHECK(qos_from_string("sensor_data") == Qos::SensorData);
  CHECK(qos_from_string("reliable") == Qos::Reliable);
  CHECK(std::string(to_string(Qos::SensorData)) == "sensor_data");
  CHECK(std::string(to_string(Qos::Reliable)) == "reliable");
  CHECK_THROWS_WITH(qos_from_string("Reliable"), Catch::Contains("'Reliable'"));
  CHECK_THROWS_AS(qos_from_string(""), std::invalid_argument);
  CHECK_THROWS_AS(qos_from_string("best_effort"), std::invalid_argument);
}

namespace {
struct QosSeen {
  dds_reliability_kind_t reliability = DDS_RELIABILITY_BEST_EFFORT;
  dds_history_kind_t history = DDS_HISTORY_KEEP_LAST;
  std::int32_t depth = -1;
  dds_durability_kind_t durability = DDS_DURABILITY_TRANSIENT_LOCAL;
  std::vector<dds_data_representation_id_t> representations;
};
QosSeen seen(const dds_qos_t* q) {
  QosSeen s;
  REQUIRE(dds_qget_reliability(q, &s.reliability, nullptr));
  REQUIRE(dds_qget_history(q, &s.history, &s.depth));
  REQUIRE(dds_qget_durability(q, &s.durability));
  std::uint32_t n = 0;
  dds_data_representation_id_t* reps = nullptr;
  REQUIRE(dds_qget_data_representation(q, &n, &reps));
  s.representations.assign(reps, reps + n);
  dds_free(reps);
  return s;
}
}  // namespace

TEST_CASE("dds: the QoS profiles are rmw's sensor_data and default, XCDR1 only", "[dds]") {
  // ROS 2 Humble rmw/qos_profiles.h: rmw_qos_profile_sensor_data is best effort, keep last 5,
  // volatile; rmw_qos_profile_default reliable, keep last 10, volatile. Humble's rmw_cyclonedds
  // speaks XCDR1 (DDS_DATA_REPRESENTATION_XCDR1).
  const QosSeen sd = seen(make_qos(Qos::SensorData).get());
  CHECK(sd.reliability == DDS_RELIABILITY_BEST_EFFORT);
  CHECK(sd.history == DDS_HISTORY_KEEP_LAST);
  CHECK(sd.depth == 5);
  CHECK(sd.durability == DDS_DURABILITY_VOLATILE);
  CHECK(sd.representations == std::vector<dds_data_representation_id_t>{DDS_DATA_REPRESENTATION_XCDR1});
  const QosSeen rel = seen(make_qos(Qos::Reliable).get());
  CHECK(rel.reliability == DDS_RELIABILITY_RELIABLE);
  CHECK(rel.history == DDS_HISTORY_KEEP_LAST);
  CHECK(rel.depth == 10);
  CHECK(rel.durability == DDS_DURABILITY_VOLATILE);
  CHECK(rel.representations == std::vector<dds_data_representation_id_t>{DDS_DATA_REPRESENTATION_XCDR1});
  // Lock-step: nothing lost or overwritten.
  const QosSeen ls = seen(make_qos(Qos::LockStep).get());
  CHECK(ls.reliability == DDS_RELIABILITY_RELIABLE);
  CHECK(ls.history == DDS_HISTORY_KEEP_ALL);
}

TEST_CASE("dds: ROS_DOMAIN_ID", "[dds]") {
  const char* old = std::getenv("ROS_DOMAIN_ID");
  const std::optional<std::string> saved = old ? std::optional<std::string>(old) : std::nullopt;
  ::unsetenv("ROS_DOMAIN_ID");
  CHECK(domain_from_env(7) == 7);
  CHECK(domain_from_env() == 0);
  ::setenv("ROS_DOMAIN_ID", "", 1);
  CHECK(domain_from_env(7) == 7);
  ::setenv("ROS_DOMAIN_ID", "42", 1);
  CHECK(domain_from_env(7) == 42);
  ::setenv("ROS_DOMAIN_ID", "0", 1);
  CHECK(domain_from_env(7) == 0);
  ::setenv("ROS_DOMAIN_ID", "232", 1);
  CHECK(domain_from_env() == 232);
  for (const char* bad : {"233", "x", "-1", "4x", "1e2", "99999999999999999999"}) {
    ::setenv("ROS_DOMAIN_ID", bad, 1);
    CHECK_THROWS_AS(domain_from_env(), std::invalid_argument);
  }
  ::setenv("ROS_DOMAIN_ID", "233", 1);
  CHECK_THROWS_WITH(domain_from_env(), Catch::Contains("'233'"));
  if (saved)
    ::setenv("ROS_DOMAIN_ID", saved->c_str(), 1);
  else
    ::unsetenv("ROS_DOMAIN_ID");
}

// --- Config ----------------------------------------------------------------------------------

namespace {
/// A scratch folder of YAML files, removed at the end of the test.
struct TempDir {
  std::filesystem::path dir = std::filesystem::temp_directory_path() / ("ars_dds_config_" + std::to_string(::getpid()));
  TempDir() { std::filesystem::create_directories(dir); }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(dir, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  [[nodiscard]] std::string write(const std::string& name, const std::string& text) const {
    const std::filesystem::path p = dir / name;
    std::ofstream(p) << text;
    return p.string();
  }
};
}  // namespace

TEST_CASE("dds: node config, ranges, unknown keys and topics", "[dds]") {
  const TempDir tmp;
  const std::string file = tmp.write("node.yaml",
                                     "rate_hz: 100\n"
                                     "gnss:\n"
                                     "  week0: 2400\n"
                                     "  undulation: -33.5\n"
                                     "  name: top\n"
                                     "topics:\n"
                                     "  odometry: /ars/odometry\n"
                                     "  bad: ars/relative\n"
                                     "typo_key: 1\n"
                                     "nested:\n"
                                     "  misspelt: true\n"
                                     "word: fast\n"
                                     "half: 2.5\n");
  Config c = Config::load(file);
  CHECK(c.file() == file);
  CHECK(c.number("rate_hz", 50, 1, 1000) == 100.0);
  CHECK(c.integer("gnss.week0", 0, 0, 65535) == 2400);
  CHECK(c.number("gnss.undulation", 0, -200, 200) == -33.5);
  CHECK(c.number("absent", 3.5, 0, 10) == 3.5);  // a missing key takes the default
  CHECK(c.text("gnss.name", "x") == "top");
  CHECK(c.topic("topics.odometry", "/odom") == "/ars/odometry");
  CHECK(c.has("typo_key"));
  CHECK_FALSE(c.has("gnss"));  // a map is not a leaf

  SECTION("a value outside its range names the file, the key and the range") {
    const std::string e = message_of([&] { (void)c.number("rate_hz", 50, 1, 99); });
    CHECK_THAT(e, Catch::Contains(file) && Catch::Contains("rate_hz") && Catch::Contains("100") && Catch::Contains("99"));
    const std::string e2 = message_of([&] { (void)c.number("gnss.undulation", 0, 0, 200); });
    CHECK_THAT(e2, Catch::Contains(file) && Catch::Contains("gnss.undulation"));
    CHECK_THROWS_AS(c.number("rate_hz", 50, 1, 99), ConfigError);
    // The default is held to the range too.
    CHECK_THROWS_AS(c.number("absent", 20, 0, 10), ConfigError);
  }
  SECTION("a value that is not a number, or not an integer, is an error naming the key") {
    const std::string e = message_of([&] { (void)c.number("word", 0, 0, 10); });
    CHECK_THAT(e, Catch::Contains(file) && Catch::Contains("word") && Catch::Contains("not a number"));
    CHECK_THROWS_AS(c.number("word", 0, 0, 10), ConfigError);
    CHECK_THROWS_WITH(c.integer("half", 0, 0, 10), Catch::Contains("half") && Catch::Contains("integer"));
    CHECK_THROWS_AS(c.flag("word", false), ConfigError);
  }
  SECTION("topic() refuses a name dds_topic_name refuses, naming the key") {
    const std::string e = message_of([&] { (void)c.topic("topics.bad", "/x"); });
    CHECK_THAT(e, Catch::Contains(file) && Catch::Contains("topics.bad"));
    CHECK_THROWS_AS(c.topic("topics.bad", "/x"), ConfigError);
    CHECK_THROWS_AS(c.topic("topics.absent", "/a//b"), ConfigError);  // the default too
  }
  SECTION("finish() names every key no getter read, and only those") {
    // A getter that threw has still read its key.
    REQUIRE_THROWS_AS(c.topic("topics.bad", "/x"), ConfigError);
    const std::string e = message_of([&] { c.finish(); });
    CHECK_THAT(e, Catch::Contains(file) && Catch::Contains("typo_key") && Catch::Contains("nested.misspelt") &&
                      Catch::Contains("word") && Catch::Contains("half"));
    CHECK_THAT(e, !Catch::Contains("rate_hz") && !Catch::Contains("gnss.week0") && !Catch::Contains("topics.odometry"));
    CHECK_THROWS_AS(c.finish(), ConfigError);
    (void)c.number("typo_key", 0, 0, 10);
    (void)c.flag("nested.misspelt", false);
    (void)c.text("word", "");
    (void)c.number("half", 0, 0, 10);
    CHECK_NOTHROW(c.finish());
  }
}

TEST_CASE("dds: node config files that are refused", "[dds]") {
  const TempDir tmp;
  const std::string missing = (tmp.dir / "no_such.yaml").string();
  CHECK_THROWS_WITH(Config::load(missing), Catch::Contains(missing) && Catch::Contains("no such file"));
  CHECK_THROWS_AS(Config::load(missing), ConfigError);
  CHECK_THROWS_WITH(Config::load(tmp.dir.string()), Catch::Contains("not a regular file"));  // a folder
  CHECK_THROWS_WITH(Config::load("/dev/null"), Catch::Contains("not a regular file"));       // a device
  const std::string list = tmp.write("list.yaml", "- a\n- b\n");
  CHECK_THROWS_WITH(Config::load(list), Catch::Contains(list) && Catch::Contains("map"));
  const std::string broken = tmp.write("broken.yaml", "a: [1, 2\n");
  CHECK_THROWS_WITH(Config::load(broken), Catch::Contains(broken));
  CHECK_THROWS_AS(Config::load(broken), ConfigError);
  // The library loaders' budget (issue 18): nested aliases and deep nesting are refused by name,
  // before the walk could expand them, and so is a file over 1 MiB.
  // (Maps of maps: the walk descends into maps; a sequence is one leaf and never expanded.)
  std::string laughs = "a: &a {k0: 1, k1: 1, k2: 1, k3: 1, k4: 1, k5: 1, k6: 1, k7: 1, k8: 1, k9: 1}\n";
  for (char c = 'b'; c <= 'j'; ++c) {
    laughs += std::string(1, c) + ": &" + c + " {";
    for (int k = 0; k < 10; ++k) laughs += std::string(k ? ", k" : "k") + std::to_string(k) + ": *" + static_cast<char>(c - 1);
    laughs += "}\n";
  }
  CHECK_THROWS_WITH(Config::load(tmp.write("laughs.yaml", laughs)), Catch::Contains("more than 100000 nodes"));
  std::string deep = "a: ";
  for (int i = 0; i < 20; ++i) deep += "{k: ";
  deep += "1" + std::string(20, '}') + "\n";
  CHECK_THROWS_WITH(Config::load(tmp.write("deep.yaml", deep)), Catch::Contains("nested deeper than 16"));
  CHECK_THROWS_WITH(Config::load(tmp.write("key.yaml", "? [a, b]\n: 1\n")), Catch::Contains("not a plain name"));
  const std::string big = tmp.write("big.yaml", "a: 1\n");
  std::filesystem::resize_file(big, (1u << 20) + 1);
  CHECK_THROWS_WITH(Config::load(big), Catch::Contains(big) && Catch::Contains("1048577"));
  // A key that sets a library setting has that setting's range, and says whose.
  Config r = Config::load(tmp.write("ratio.yaml", "steering_ratio: 60\n"));
  const ars::RangeEntry ratio = ars::find_range(ars::range_table(ars::model::av24()), "steering.ratio");
  CHECK_THROWS_WITH(r.number("steering_ratio", 15.0, ratio), Catch::Contains("ratio.yaml: steering_ratio: 60 is outside [1, 50]") &&
                                                                 Catch::Contains("(the range of steering.ratio)"));
  // An empty file is an empty map: every value at its default, nothing unknown.
  Config e = Config::load(tmp.write("empty.yaml", ""));
  CHECK(e.number("x", 1.5, 0, 2) == 1.5);
  CHECK_NOTHROW(e.finish());
}

// --- Live Cyclone DDS on loopback ------------------------------------------------------------

namespace {
/// Cyclone reads its config when a domain is first created: set it before any participant.
int live_domain() {
  ::setenv("CYCLONEDDS_URI", "file://" ARS_SOURCE_DIR "/adapters/dds/config/cyclonedds-loopback.xml", 1);
  return 200 + static_cast<int>(::getpid() % 30);  // 200..229: away from the ROS default 0 and parallel runs
}
}  // namespace

TEST_CASE("dds live: ImuMsg written reliably on loopback arrives exactly, 10 of 10", "[dds][live]") {
  const int domain = live_domain();
  Participant pw(domain), pr(domain);
  const std::string topic = "/ars/test/imu_" + std::to_string(::getpid());
  Writer<ImuMsg> w(pw, topic, Qos::Reliable);
  Reader<ImuMsg> r(pr, topic, Qos::Reliable);
  REQUIRE(wait_until([&] { return w.matched() == 1 && r.matched() == 1; }, std::chrono::milliseconds(5000)));
  // The writer entity carries the profile asked for.
  {
    const QosPtr q(dds_create_qos());
    REQUIRE(dds_get_qos(w.get(), q.get()) == DDS_RETCODE_OK);
    const QosSeen ws = seen(q.get());
    CHECK(ws.reliability == DDS_RELIABILITY_RELIABLE);
    CHECK(ws.depth == 10);
  }

  std::vector<ImuSampleIn> sent;
  for (int i = 0; i < 10; ++i) {
    ImuSampleIn s;
    s.t = 1000.0 + 0.01 * i;
    s.gyro = {0.001 * i, -0.5 + 0.1 * i, 1.0 / (i + 3)};
    s.accel = {std::sqrt(2.0) * i, -9.81, 1e-300 * i};
    ImuMsg m{};
    to_imu(s, kImuFrame, m);
    w.write(m);
    sent.push_back(s);
  }
  CHECK(w.sent() == 10u);

  std::vector<ImuSampleIn> got;
  bool frames_ok = true;
  const bool all = wait_until(
      [&] {
        (void)r.take([&](const ImuMsg& m, const dds_sample_info_t&) {
          frames_ok = frames_ok && std::strcmp(m.header.frame_id, "imu_0") == 0 && m.orientation_covariance[0] == -1.0;
          const Converted<ImuSampleIn> c = from_imu(m);
          if (c.ok()) got.push_back(c.value);
        });
        return got.size() >= 10;
      },
      std::chrono::milliseconds(5000));
  REQUIRE(all);
  CHECK(r.received() == 10u);
  CHECK(frames_ok);
  REQUIRE(got.size() == 10u);
  for (std::size_t i = 0; i < 10; ++i) {
    // CDR carries the doubles bit for bit; the stamp is exact to the nanosecond.
    CHECK(got[i].gyro == sent[i].gyro);
    CHECK(got[i].accel == sent[i].accel);
    CHECK(got[i].t == within(sent[i].t, 1e-9));
  }
}

TEST_CASE("dds live: a reader of another type on the same topic name never matches", "[dds][live]") {
  const int domain = live_domain();
  Participant p(domain), p2(domain);
  const std::string topic = "/ars/test/mixed_" + std::to_string(::getpid());
  Writer<ImuMsg> w(p, topic, Qos::Reliable);
  Reader<ImuMsg> same(p2, topic, Qos::Reliable);
  // Cyclone 0.10 lets a topic name carry several types, in one participant as in another:
  // creating the WheelSpeedReport topics succeeds, and the type names keep them apart.
  std::optional<Reader<WheelSpeedMsg>> other_here, other_there;
  REQUIRE_NOTHROW(other_here.emplace(p, topic, Qos::Reliable));
  REQUIRE_NOTHROW(other_there.emplace(p2, topic, Qos::Reliable));
  // The control: the ImuMsg reader does match, so discovery works.
  REQUIRE(wait_until([&] { return w.matched() == 1 && same.matched() == 1; }, std::chrono::milliseconds(5000)));
  // Then a second for the other readers to (not) match.
  dds_sleepfor(DDS_MSECS(1000));
  CHECK(other_here->matched() == 0u);
  CHECK(other_there->matched() == 0u);
  CHECK(w.matched() == 1u);
  ImuMsg m{};
  to_imu(ImuSampleIn{}, kImuFrame, m);
  w.write(m);
  int n_same = 0;
  (void)wait_until([&] { return (n_same += same.take([](const ImuMsg&, const dds_sample_info_t&) {})) >= 1; },
                   std::chrono::milliseconds(2000));
  CHECK(n_same == 1);
  CHECK(other_here->take([](const WheelSpeedMsg&, const dds_sample_info_t&) {}) == 0);
  CHECK(other_there->take([](const WheelSpeedMsg&, const dds_sample_info_t&) {}) == 0);
}
