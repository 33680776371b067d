#include "convert.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "ars/core/error.hpp"
#include "ars/core/scalar.hpp"
#include "ars/model/params.hpp"
#include "node_common.hpp"

namespace ars::dds {

namespace {

constexpr double kDeg = kPi / 180.0;
constexpr double kKph = 1.0 / 3.6;
constexpr double kMph = 0.44704;  // [m/s] per mph (exact, NIST)
constexpr std::uint32_t kSolComputed = 0, kSolInsufficientObs = 1;  // OEM7 SolutionStatus
constexpr std::uint32_t kTypeNone = 0, kTypeSingle = 16, kTypeNarrowFloat = 34, kTypeNarrowInt = 50;

bool finite3(const geometry_msgs_msg_dds__Vector3_& v) { return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z); }

std::uint32_t pos_type(GnssSolutionType s) {
  switch (s) {
    case GnssSolutionType::None: return kTypeNone;
    case GnssSolutionType::Single: return kTypeSingle;
    case GnssSolutionType::Float: return kTypeNarrowFloat;
    case GnssSolutionType::Fixed: return kTypeNarrowInt;
  }
  return kTypeNone;
}

/// The OEM7 position/velocity types by what they are good for: integer ambiguities (RTK fixed,
/// also the INS-aided ones), float ambiguities, code-only solutions; anything else is None.
GnssSolutionType solution_of(std::uint32_t sol_status, std::uint32_t type) {
  if (sol_status != kSolComputed) return GnssSolutionType::None;
  switch (type) {
    case 48: case 49: case 50: case 56: return GnssSolutionType::Fixed;    // L1_INT, WIDE_INT, NARROW_INT, INS_RTKFIXED
    case 32: case 33: case 34: case 55: return GnssSolutionType::Float;    // L1_FLOAT, IONOFREE_FLOAT, NARROW_FLOAT, INS_RTKFLOAT
    case 8: case 16: case 17: case 18: case 53: case 54: case 68: case 69:  // DOPPLER .. PPP
      return GnssSolutionType::Single;
    default: return GnssSolutionType::None;
  }
}

void fill_oem7(novatel_oem7_msgs_msg_dds__Oem7Header_& h, const char* name, std::uint16_t id, double t,
               const GnssWireSettings& w, std::uint32_t seq) {
  h.message_name = const_cast<char*>(name);  // the C binding's char*; never written through
  h.message_id = id;
  h.message_type = 0;  // binary
  h.sequence_number = seq;
  h.time_status = 180;  // FINESTEERING
  const GpsTime g = to_gps_time(t, w.gps_week0);
  h.gps_week_number = g.week;
  h.gps_week_milliseconds = g.milliseconds;
  h.receiver_status = 0;
  h.idle_time = 50.0f;
}

double heading_std_deg_floor(double s) { return std::max(s, 1e-6); }

}  // namespace

const char* to_string(Refusal r) {
  switch (r) {
    case Refusal::None: return "none";
    case Refusal::BadTime: return "bad_time";
    case Refusal::NonFinite: return "non_finite";
    case Refusal::OutOfRange: return "out_of_range";
    case Refusal::BadSolution: return "bad_solution";
    case Refusal::TooMany: return "too_many";
    case Refusal::Count: break;
  }
  return "unknown";
}

// --- Time ------------------------------------------------------------------------------------

TimeMsg to_time(double t) {
  if (!(t >= 0.0) || !(t < 2147483647.0)) throw InputError("to_time: stamp " + std::to_string(t) + " s is not in [0, 2^31) s");
  TimeMsg m{};
  double sec = std::floor(t);
  long long ns = std::llround((t - sec) * 1e9);
  if (ns >= 1000000000LL) {
    sec += 1.0;
    ns -= 1000000000LL;
  }
  m.sec = static_cast<std::int32_t>(sec);
  m.nanosec = static_cast<std::uint32_t>(ns);
  return m;
}

Converted<double> from_time(const TimeMsg& m) {
  if (m.sec < 0 || m.nanosec >= 1000000000u) return {0.0, Refusal::BadTime};
  return {static_cast<double>(m.sec) + 1e-9 * static_cast<double>(m.nanosec), Refusal::None};
}

void send_ack(Writer<StepAckMsg>& w, const TimeMsg& stamp, std::uint64_t sequence, const char* node, std::uint64_t sent) {
  StepAckMsg a{};
  a.stamp = stamp;
  a.sequence = sequence;
  a.node = const_cast<char*>(node);  // the C binding's char*; never written through
  a.sent = sent;
  w.write(a);
}

void take_odometry(Reader<OdometryMsg>& r, NodeStats& stats, OdometryIn& odom, bool& have_odom) {
  (void)r.take([&](const OdometryMsg& m, const dds_sample_info_t& info) {
    stats.received("odometry", info.source_timestamp);
    const Converted<OdometryIn> o = from_odometry(m);
    if (!o.ok()) return stats.rejected(std::string("odometry_") + to_string(o.refusal));
    if (have_odom && o.value.t < odom.t) return stats.rejected("odometry_out_of_order");
    odom = o.value;
    have_odom = true;
  });
}

void set_header(std_msgs_msg_dds__Header_& h, double t, const char* frame_id) {
  h.stamp = to_time(t);
  h.frame_id = const_cast<char*>(frame_id);
}

GpsTime to_gps_time(double t, std::uint16_t week0) {
  if (!(t >= 0.0) || !(t < 1e9)) throw InputError("to_gps_time: t must be in [0, 1e9) s");
  const long long ms = std::llround(t * 1000.0);
  constexpr long long kWeekMs = 604800000LL;
  const long long week = week0 + ms / kWeekMs;
  if (week > 65535) throw InputError("to_gps_time: GPS week past 65535");
  return {static_cast<std::uint16_t>(week), static_cast<std::uint32_t>(ms % kWeekMs)};
}

Converted<double> from_gps_time(std::uint16_t week, std::uint32_t ms, std::uint16_t week0) {
  if (week < week0 || ms >= 604800000u) return {0.0, Refusal::BadTime};
  return {static_cast<double>(week - week0) * 604800.0 + 1e-3 * static_cast<double>(ms), Refusal::None};
}

// --- IMU -------------------------------------------------------------------------------------

void to_imu(const ImuSampleIn& s, const char* frame_id, ImuMsg& m) {
  if (!s.gyro.allFinite() || !s.accel.allFinite()) throw InputError("to_imu: non-finite sample");
  m = ImuMsg{};
  set_header(m.header, s.t, frame_id);
  m.orientation.w = 1.0;
  m.orientation_covariance[0] = -1.0;  // sensor_msgs/Imu: orientation not provided
  m.angular_velocity = {s.gyro.x(), s.gyro.y(), s.gyro.z()};
  m.linear_acceleration = {s.accel.x(), s.accel.y(), s.accel.z()};
}

Converted<ImuSampleIn> from_imu(const ImuMsg& m) {
  Converted<ImuSampleIn> out;
  const Converted<double> t = from_time(m.header.stamp);
  if (!t.ok()) return {{}, t.refusal};
  if (!finite3(m.angular_velocity) || !finite3(m.linear_acceleration)) return {{}, Refusal::NonFinite};
  out.value.t = t.value;
  out.value.gyro = {m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z};
  out.value.accel = {m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z};
  if (out.value.gyro.cwiseAbs().maxCoeff() > 50.0 || out.value.accel.cwiseAbs().maxCoeff() > 500.0)
    return {{}, Refusal::OutOfRange};
  return out;
}

// --- GNSS ------------------------------------------------------------------------------------

void to_bestpos(const GnssFixOut& f, double t_arrival, const geo::LocalEnuFrame<double>& frame, const GnssWireSettings& w,
                const char* frame_id, std::uint32_t seq, BestPosMsg& m) {
  if (!f.p_map.allFinite() || !f.p_std.allFinite()) throw InputError("to_bestpos: non-finite fix");
  m = BestPosMsg{};
  set_header(m.header, t_arrival, frame_id);
  fill_oem7(m.nov_header, "BESTPOS", 42, f.t, w, seq);
  m.sol_status.status = f.solution == GnssSolutionType::None ? kSolInsufficientObs : kSolComputed;
  m.pos_type.type = pos_type(f.solution);
  const geo::Geodetic<double> g = frame.to_geodetic(f.p_map);
  m.lat = g.lat / kDeg;
  m.lon = g.lon / kDeg;
  m.hgt = g.height - w.undulation;  // BESTPOS: height above mean sea level
  m.undulation = static_cast<float>(w.undulation);
  m.datum_id = 61;  // WGS84
  m.lat_stdev = static_cast<float>(f.p_std.y());
  m.lon_stdev = static_cast<float>(f.p_std.x());
  m.hgt_stdev = static_cast<float>(f.p_std.z());
  m.num_svs = m.num_sol_svs = 20;
}

void to_bestvel(const GnssFixOut& f, double t_arrival, const GnssWireSettings& w, const char* frame_id, std::uint32_t seq,
                BestVelMsg& m) {
  if (!f.v_map.allFinite()) throw InputError("to_bestvel: non-finite velocity");
  m = BestVelMsg{};
  set_header(m.header, t_arrival, frame_id);
  fill_oem7(m.nov_header, "BESTVEL", 99, f.t, w, seq);
  m.sol_status.status = f.solution == GnssSolutionType::None ? kSolInsufficientObs : kSolComputed;
  m.vel_type.type = pos_type(f.solution);
  m.hor_speed = std::hypot(f.v_map.x(), f.v_map.y());
  double trk = std::atan2(f.v_map.x(), f.v_map.y()) / kDeg;  // from north, clockwise
  if (trk < 0) trk += 360.0;
  m.trk_gnd = trk;
  m.ver_speed = f.v_map.z();
}

void to_heading2(const GnssFixOut& f, double t_arrival, const GnssWireSettings& w, const char* frame_id, std::uint32_t seq,
                 Heading2Msg& m) {
  if (!std::isfinite(f.heading) || !std::isfinite(f.heading_std)) throw InputError("to_heading2: non-finite heading");
  m = Heading2Msg{};
  set_header(m.header, t_arrival, frame_id);
  fill_oem7(m.nov_header, "HEADING2", 1335, f.t, w, seq);
  m.sol_status.status = f.solution == GnssSolutionType::None ? kSolInsufficientObs : kSolComputed;
  m.pos_type.type = pos_type(f.solution);
  double az = (kPi / 2.0 - f.heading) / kDeg;  // the baseline along the car's x axis
  az = std::fmod(az, 360.0);
  if (az < 0) az += 360.0;
  m.length = 1.0f;
  m.heading = static_cast<float>(az);
  m.heading_stdev = static_cast<float>(f.heading_std / kDeg);
  m.num_sv_tracked = m.num_sv_in_sol = 20;
}

Converted<GnssPositionIn> from_bestpos(const BestPosMsg& m, const geo::LocalEnuFrame<double>& frame, const GnssWireSettings& w) {
  const Converted<double> t = from_gps_time(m.nov_header.gps_week_number, m.nov_header.gps_week_milliseconds, w.gps_week0);
  if (!t.ok()) return {{}, t.refusal};
  if (!std::isfinite(m.lat) || !std::isfinite(m.lon) || !std::isfinite(m.hgt) || !std::isfinite(m.undulation) ||
      !std::isfinite(m.lat_stdev) || !std::isfinite(m.lon_stdev) || !std::isfinite(m.hgt_stdev))
    return {{}, Refusal::NonFinite};
  if (std::abs(m.lat) > 90.0 || std::abs(m.lon) > 180.0 || std::abs(m.hgt) > 1e5 || m.lat_stdev < 0 || m.lon_stdev < 0 ||
      m.hgt_stdev < 0)
    return {{}, Refusal::OutOfRange};
  Converted<GnssPositionIn> out;
  out.value.t = t.value;
  out.value.solution = solution_of(m.sol_status.status, m.pos_type.type);
  out.value.p_map = frame.to_enu(m.lat * kDeg, m.lon * kDeg, m.hgt + static_cast<double>(m.undulation));
  out.value.p_std = Eigen::Vector3d(m.lon_stdev, m.lat_stdev, m.hgt_stdev);
  return out;
}

Converted<GnssVelocityIn> from_bestvel(const BestVelMsg& m, const GnssWireSettings& w) {
  const Converted<double> t = from_gps_time(m.nov_header.gps_week_number, m.nov_header.gps_week_milliseconds, w.gps_week0);
  if (!t.ok()) return {{}, t.refusal};
  if (!std::isfinite(m.hor_speed) || !std::isfinite(m.trk_gnd) || !std::isfinite(m.ver_speed)) return {{}, Refusal::NonFinite};
  if (m.hor_speed < 0 || m.hor_speed > 200.0 || std::abs(m.ver_speed) > 100.0 || m.trk_gnd < -360.0 || m.trk_gnd > 360.0)
    return {{}, Refusal::OutOfRange};
  Converted<GnssVelocityIn> out;
  out.value.t = t.value;
  out.value.solution = solution_of(m.sol_status.status, m.vel_type.type);
  out.value.v_map = geo::velocity_local_level(m.hor_speed, m.trk_gnd * kDeg, m.ver_speed);
  const double s = out.value.solution == GnssSolutionType::Fixed   ? w.v_std_fixed
                   : out.value.solution == GnssSolutionType::Float ? w.v_std_float
                                                                   : w.v_std_single;
  out.value.v_std = Eigen::Vector3d(s, s, 2.0 * s);
  return out;
}

Converted<GnssHeadingIn> from_heading2(const Heading2Msg& m, const GnssWireSettings& w) {
  const Converted<double> t = from_gps_time(m.nov_header.gps_week_number, m.nov_header.gps_week_milliseconds, w.gps_week0);
  if (!t.ok()) return {{}, t.refusal};
  if (!std::isfinite(m.heading) || !std::isfinite(m.heading_stdev)) return {{}, Refusal::NonFinite};
  if (m.heading < 0.0f || m.heading > 360.0f || m.heading_stdev < 0.0f) return {{}, Refusal::OutOfRange};
  Converted<GnssHeadingIn> out;
  out.value.t = t.value;
  out.value.solution = solution_of(m.sol_status.status, m.pos_type.type);
  out.value.heading = geo::heading_to_yaw(static_cast<double>(m.heading) * kDeg);
  out.value.heading_std = heading_std_deg_floor(static_cast<double>(m.heading_stdev)) * kDeg;
  return out;
}

void GnssEpochAssembler::start(double t) {
  if (t == t_) return;
  if (t_ >= 0 && (have_p_ || have_v_ || have_h_)) ++incomplete_;  // the previous epoch never completed
  t_ = t;
  have_p_ = have_v_ = have_h_ = false;
}

std::optional<estimation::GnssMeasurement> GnssEpochAssembler::complete(double t) {
  if (!(have_p_ && have_v_ && have_h_) || t != t_) return std::nullopt;
  estimation::GnssMeasurement m;
  m.t = t;
  m.source = src_;
  // RTK only, as on the car: a code solution is reported to the failover as invalid.
  const auto rtk = [](GnssSolutionType s) { return s == GnssSolutionType::Fixed || s == GnssSolutionType::Float; };
  m.valid = rtk(p_.solution) && rtk(v_.solution) && rtk(h_.solution);
  m.p_map = p_.p_map;
  m.p_std = p_.p_std;
  m.v_map = v_.v_map;
  m.v_std = v_.v_std;
  m.heading = h_.heading;
  m.heading_std = h_.heading_std;
  have_p_ = have_v_ = have_h_ = false;
  t_ = -1.0;
  return m;
}

std::optional<estimation::GnssMeasurement> GnssEpochAssembler::add(const GnssPositionIn& p) {
  start(p.t);
  p_ = p;
  have_p_ = true;
  return complete(p.t);
}
std::optional<estimation::GnssMeasurement> GnssEpochAssembler::add(const GnssVelocityIn& v) {
  start(v.t);
  v_ = v;
  have_v_ = true;
  return complete(v.t);
}
std::optional<estimation::GnssMeasurement> GnssEpochAssembler::add(const GnssHeadingIn& h) {
  start(h.t);
  h_ = h;
  have_h_ = true;
  return complete(h.t);
}

// --- Odometry --------------------------------------------------------------------------------

void to_odometry(const estimation::LocalizerOutput& e, double stamp, const char* map_frame, const char* child_frame,
                 OdometryMsg& m) {
  if (!e.p_map.allFinite() || !e.p_raw.allFinite() || !e.v_map.allFinite() || !e.omega_body.allFinite() ||
      !e.q_map_body.coeffs().allFinite() || !e.P_position.allFinite() || !e.P_velocity.allFinite() || !e.P_attitude.allFinite())
    throw InputError("to_odometry: non-finite estimate");
  m = OdometryMsg{};
  set_header(m.header, stamp, map_frame);
  m.child_frame_id = const_cast<char*>(child_frame);
  const Eigen::Quaterniond q = e.q_map_body.normalized();
  m.pose.pose.position = {e.p_map.x(), e.p_map.y(), e.p_raw.z()};
  m.pose.pose.orientation = {q.x(), q.y(), q.z(), q.w()};
  // Twist in the vehicle frame (REP-105): the map velocity rotated by the published attitude.
  const Eigen::Vector3d v_b = q.toRotationMatrix().transpose() * e.v_map;
  m.twist.twist.linear = {v_b.x(), v_b.y(), v_b.z()};
  m.twist.twist.angular = {e.omega_body.x(), e.omega_body.y(), e.omega_body.z()};
  // Row-major 6x6 (x, y, z, rot x, rot y, rot z); the filter's attitude error is global, which
  // the pose covariance's rotation block is meant to be for small angles.
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      m.pose.covariance[i * 6 + j] = e.P_position(i, j);
      m.pose.covariance[(i + 3) * 6 + (j + 3)] = e.P_attitude(i, j);
    }
  const Eigen::Matrix3d R = q.toRotationMatrix();
  const Eigen::Matrix3d Pv_b = R.transpose() * e.P_velocity * R;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) m.twist.covariance[i * 6 + j] = Pv_b(i, j);
  // Rates: the bias-corrected gyro, whose noise (~1e-3 rad/s) the filter does not carry as a state.
  for (int i = 3; i < 6; ++i) m.twist.covariance[i * 6 + i] = 1e-6;
}

Converted<OdometryIn> from_odometry(const OdometryMsg& m) {
  const Converted<double> t = from_time(m.header.stamp);
  if (!t.ok()) return {{}, t.refusal};
  const auto& p = m.pose.pose.position;
  const auto& o = m.pose.pose.orientation;
  if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z) || !std::isfinite(o.x) || !std::isfinite(o.y) ||
      !std::isfinite(o.z) || !std::isfinite(o.w) || !finite3(m.twist.twist.linear) || !finite3(m.twist.twist.angular))
    return {{}, Refusal::NonFinite};
  const Eigen::Quaterniond q(o.w, o.x, o.y, o.z);
  if (std::abs(q.norm() - 1.0) > 1e-3) return {{}, Refusal::OutOfRange};  // not a rotation
  Converted<OdometryIn> out;
  OdometryIn& r = out.value;
  r.t = t.value;
  r.x = p.x;
  r.y = p.y;
  r.z = p.z;
  r.q_map_body = q.normalized();
  const Eigen::Matrix3d R = r.q_map_body.toRotationMatrix();
  // Z-Y-X Euler angles of the attitude: the heading, and the roll and pitch the heading rate needs.
  const double yaw = std::atan2(R(1, 0), R(0, 0));
  const double pitch = std::asin(std::clamp(-R(2, 0), -1.0, 1.0));
  const double roll = std::atan2(R(2, 1), R(2, 2));
  r.yaw = yaw;
  const Eigen::Vector3d v_b(m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.linear.z);
  const Eigen::Vector3d v_map = R * v_b;
  const double c = std::cos(yaw), s = std::sin(yaw);
  r.vx = c * v_map.x() + s * v_map.y();
  r.vy = -s * v_map.x() + c * v_map.y();
  const auto& w = m.twist.twist.angular;
  // The planar models' yaw rate is the heading's rate (as the localizer computes it).
  r.yaw_rate = (std::sin(roll) * w.y + std::cos(roll) * w.z) / std::cos(pitch);
  if (std::abs(v_map.norm()) > 200.0) return {{}, Refusal::OutOfRange};
  return out;
}

// --- Drive-by-wire ---------------------------------------------------------------------------

void to_wheel_speed(double t, const std::array<double, 4>& v, const char* frame_id, WheelSpeedMsg& m) {
  for (double x : v)
    if (!std::isfinite(x)) throw InputError("to_wheel_speed: non-finite wheel speed");
  m = WheelSpeedMsg{};
  set_header(m.header, t, frame_id);
  m.front_left = static_cast<float>(v[0] / kKph);
  m.front_right = static_cast<float>(v[1] / kKph);
  m.rear_left = static_cast<float>(v[2] / kKph);
  m.rear_right = static_cast<float>(v[3] / kKph);
}

Converted<WheelSpeedIn> from_wheel_speed(const WheelSpeedMsg& m) {
  const Converted<double> t = from_time(m.header.stamp);
  if (!t.ok()) return {{}, t.refusal};
  Converted<WheelSpeedIn> out;
  out.value.t = t.value;
  const float raw[4] = {m.front_left, m.front_right, m.rear_left, m.rear_right};
  for (int i = 0; i < 4; ++i) {
    if (!std::isfinite(raw[i])) return {{}, Refusal::NonFinite};
    if (std::abs(raw[i]) > 500.0f) return {{}, Refusal::OutOfRange};  // [km/h]
    out.value.speed[static_cast<std::size_t>(i)] = static_cast<double>(raw[i]) * kKph;
  }
  return out;
}

void to_steering_report(double t, double road_wheel_angle, double steering_ratio, const char* frame_id, SteeringReportMsg& m) {
  if (!std::isfinite(road_wheel_angle) || !(steering_ratio >= 1.0 && steering_ratio <= 50.0) ||
      std::abs(road_wheel_angle * steering_ratio / kDeg) > 1000.0)
    throw InputError("to_steering_report: angle not finite, steering ratio outside [1, 50], or past 1000 deg of steering wheel");
  m = SteeringReportMsg{};
  set_header(m.header, t, frame_id);
  m.steering_wheel_angle = static_cast<float>(road_wheel_angle * steering_ratio / kDeg);
  m.enabled = true;
}

Converted<std::pair<double, double>> from_steering_report(const SteeringReportMsg& m, double steering_ratio) {
  const Converted<double> t = from_time(m.header.stamp);
  if (!t.ok()) return {{}, t.refusal};
  if (!std::isfinite(m.steering_wheel_angle)) return {{}, Refusal::NonFinite};
  if (std::abs(m.steering_wheel_angle) > 1000.0f) return {{}, Refusal::OutOfRange};
  return {{t.value, static_cast<double>(m.steering_wheel_angle) * kDeg / steering_ratio}, Refusal::None};
}

void to_dbw(const sim::Command& c, double steering_ratio, std::uint8_t counter, DbwCommandMsgs& m) {
  if (!c.valid() || c.throttle < 0 || c.throttle > 1 || c.brake < 0 || c.brake > 1e8)
    throw InputError("to_dbw: invalid command (NaN, throttle outside [0, 1], brake outside [0, 1e8] Pa or bad gear)");
  // The float fields on the wire: a value past their range would become inf.
  if (!(steering_ratio >= 1.0 && steering_ratio <= 50.0) || std::abs(c.delta * steering_ratio / kDeg) > 1000.0)
    throw InputError("to_dbw: steering ratio outside [1, 50] or more than 1000 deg of steering wheel");
  m = DbwCommandMsgs{};
  m.steering.angle_cmd = static_cast<float>(c.delta * steering_ratio / kDeg);
  m.steering.enable = true;
  m.steering.rolling_counter = counter;
  m.accelerator.pedal_cmd = static_cast<float>(100.0 * c.throttle);
  m.accelerator.enable = true;
  m.accelerator.rolling_counter = counter;
  m.brake.pedal_cmd = static_cast<float>(c.brake * 1e-3);  // [kPa]
  m.brake.enable = true;
  m.brake.rolling_counter = counter;
  m.gear.data = static_cast<std::uint8_t>(c.gear);
}

Converted<sim::Command> from_dbw(const DbwCommandMsgs& m, double steering_ratio) {
  if (!std::isfinite(m.steering.angle_cmd) || !std::isfinite(m.accelerator.pedal_cmd) || !std::isfinite(m.brake.pedal_cmd))
    return {{}, Refusal::NonFinite};
  if (m.accelerator.pedal_cmd < 0.0f || m.accelerator.pedal_cmd > 100.0f || m.brake.pedal_cmd < 0.0f ||
      m.brake.pedal_cmd > 1e5f || std::abs(m.steering.angle_cmd) > 1000.0f || m.gear.data > model::Powertrain::kNumGears)
    return {{}, Refusal::OutOfRange};
  Converted<sim::Command> out;
  out.value.delta = static_cast<double>(m.steering.angle_cmd) * kDeg / steering_ratio;
  out.value.throttle = static_cast<double>(m.accelerator.pedal_cmd) / 100.0;
  out.value.brake = static_cast<double>(m.brake.pedal_cmd) * 1e3;
  out.value.gear = m.gear.data;
  return out;
}

void to_pt_report(double t, double engine_rpm, int gear, double speed_mps, PtReportMsg& m) {
  if (!std::isfinite(engine_rpm) || !std::isfinite(speed_mps) || std::abs(engine_rpm) > 1e5 || std::abs(speed_mps) > 1e3 ||
      gear < 0 || gear > 127)
    throw InputError("to_pt_report: engine speed, vehicle speed or gear not finite or out of range");
  m = PtReportMsg{};
  m.stamp = to_time(t);
  m.engine_rpm = static_cast<float>(engine_rpm);
  m.engine_on_status = true;
  m.current_gear = static_cast<std::int8_t>(gear);
  m.vehicle_speed_kmph = static_cast<float>(speed_mps / kKph);
}

void to_race_control(const RaceControlIn& s, RaceControlMsg& m) {
  for (int v : {s.heartbeat, s.track_flag, s.veh_flag, s.veh_rank, s.lap_count})
    if (v < 0 || v > 255) throw InputError("to_race_control: a field outside [0, 255]");
  if (!std::isfinite(s.lap_distance) || !std::isfinite(s.round_target_speed))
    throw InputError("to_race_control: a non-finite lap distance or target speed");
  m = RaceControlMsg{};
  m.stamp = to_time(s.t);
  m.base_to_car_heartbeat = static_cast<std::uint8_t>(s.heartbeat);
  m.track_flag = static_cast<std::uint8_t>(s.track_flag);
  m.veh_flag = static_cast<std::uint8_t>(s.veh_flag);
  m.veh_rank = static_cast<std::uint8_t>(s.veh_rank);
  m.lap_count = static_cast<std::uint8_t>(s.lap_count);
  m.lap_distance = static_cast<float>(s.lap_distance);
  m.round_target_speed = static_cast<float>(s.round_target_speed / kMph);
}

void to_ct_report(const CtReportIn& s, CtReportMsg& m) {
  for (int v : {s.ct_state, s.track_flag_ack, s.veh_flag_ack, s.veh_num, s.rolling_counter})
    if (v < 0 || v > 255) throw InputError("to_ct_report: a field outside [0, 255]");
  m = CtReportMsg{};
  m.stamp = to_time(s.t);
  m.track_cond_ack = static_cast<std::uint8_t>(s.track_flag_ack);
  m.veh_sig_ack = static_cast<std::uint8_t>(s.veh_flag_ack);
  m.ct_state = static_cast<std::uint8_t>(s.ct_state);
  m.rolling_counter = static_cast<std::uint8_t>(s.rolling_counter);
  m.veh_num = static_cast<std::uint8_t>(s.veh_num);
}

Converted<CtReportIn> from_ct_report(const CtReportMsg& m) {
  const Converted<double> t = from_time(m.stamp);
  if (!t.ok()) return {{}, t.refusal};
  Converted<CtReportIn> out;
  out.value = {t.value, m.ct_state, m.track_cond_ack, m.veh_sig_ack, m.veh_num, m.rolling_counter};
  return out;
}

// --- Radar -----------------------------------------------------------------------------------

Refusal to_detection_list(const perception::RadarFrame& f, const perception::RadarMount& mount, const char* frame_id,
                          DetectionListMsg& m) {
  constexpr std::size_t kMax = sizeof(m.list_detections) / sizeof(m.list_detections[0]);
  if (f.detections.size() > kMax) return Refusal::TooMany;
  if (!mount.t_vehicle_radar.allFinite() || !std::isfinite(mount.yaw)) return Refusal::NonFinite;
  set_header(m.header, f.t, frame_id);
  m.origin_xpos = static_cast<float>(mount.t_vehicle_radar.x());
  m.origin_ypos = static_cast<float>(mount.t_vehicle_radar.y());
  m.origin_zpos = static_cast<float>(mount.t_vehicle_radar.z());
  m.origin_yaw = static_cast<float>(mount.yaw);
  m.list_numofdetections = static_cast<std::uint32_t>(f.detections.size());
  for (std::size_t i = 0; i < f.detections.size(); ++i) {
    const perception::RadarDetection& d = f.detections[i];
    auto& o = m.list_detections[i];
    o = {};
    o.f_azimuthangle = static_cast<float>(d.azimuth);
    o.f_azimuthanglestd = static_cast<float>(d.azimuth_std);
    o.f_elevationangle = static_cast<float>(d.elevation);
    o.f_elevationanglestd = static_cast<float>(d.elevation_std);
    o.f_range = static_cast<float>(d.range);
    o.f_rangestd = static_cast<float>(d.range_std);
    o.f_rangerate = static_cast<float>(d.range_rate);
    o.f_rangeratestd = static_cast<float>(d.range_rate_std);
    o.s_rcs = static_cast<std::int8_t>(std::clamp(std::lround(d.rcs), -128L, 127L));
    o.u_measurementid = static_cast<std::uint16_t>(i);
    o.u_positivepredictivevalue = static_cast<std::uint8_t>(std::lround(100.0 * std::clamp(d.existence_probability, 0.0, 1.0)));
    o.u_multitargetprobabilitym = static_cast<std::uint8_t>(std::lround(100.0 * std::clamp(d.multi_target_probability, 0.0, 1.0)));
    o.u_ambiguityflag = d.ambiguous ? 0 : 100;  // ARS548: probability the ambiguity is resolved [%]
    o.u_sortindex = static_cast<std::uint16_t>(i);
  }
  return Refusal::None;
}

Refusal from_detection_list(const DetectionListMsg& m, int sensor, perception::RadarFrame& f) {
  const Converted<double> t = from_time(m.header.stamp);
  if (!t.ok()) return t.refusal;
  constexpr std::uint32_t kMax = sizeof(m.list_detections) / sizeof(m.list_detections[0]);
  if (m.list_numofdetections > kMax) return Refusal::TooMany;
  f.t = t.value;
  f.sensor = sensor;
  f.detections.resize(m.list_numofdetections);  // capacity reserved by the caller: no allocation
  for (std::uint32_t i = 0; i < m.list_numofdetections; ++i) {
    const auto& o = m.list_detections[i];
    perception::RadarDetection& d = f.detections[i];
    d = {};
    d.range = o.f_range;
    d.azimuth = o.f_azimuthangle;
    d.elevation = o.f_elevationangle;
    d.range_rate = o.f_rangerate;
    d.range_std = o.f_rangestd;
    d.azimuth_std = o.f_azimuthanglestd;
    d.elevation_std = o.f_elevationanglestd;
    d.range_rate_std = o.f_rangeratestd;
    d.rcs = o.s_rcs;
    d.existence_probability = o.u_positivepredictivevalue / 100.0;
    d.multi_target_probability = o.u_multitargetprobabilitym / 100.0;
    d.ambiguous = o.u_ambiguityflag < 50;
  }
  return Refusal::None;
}

}  // namespace ars::dds
