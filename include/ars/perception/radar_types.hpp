#pragma once
/// @file radar_types.hpp
/// A 4D radar detection as an ARS548-class sensor reports it (polar measurement with per-axis
/// standard deviations and signal-quality fields), a frame of them, the sensor's mounting and
/// field of view, and the frame transforms radar -> vehicle -> map used by the pipeline.
///
/// Frames: radar (x along the boresight, y left, z up), vehicle (x forward, y left, z up, origin
/// at the centre of gravity on the ground plane), map (ENU). The map is treated as a plane: the
/// vehicle pose is (x, y, psi); roll, pitch and bank are not modelled (the ARS2 pipeline also
/// clusters and gates in 2D plus height).
#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

namespace ars::perception {

/// What produced a simulated return (simulation ground truth; Unknown on real data). Used only by
/// tests and evaluation, never by the pipeline.
enum class DetectionSource : std::uint8_t { Unknown, Target, Clutter, Multipath, FalseAlarm };

struct RadarDetection {
  double range = 0.0;           ///< [m]
  double azimuth = 0.0;         ///< [rad], radar frame, positive left
  double elevation = 0.0;       ///< [rad], positive up
  double range_rate = 0.0;      ///< [m/s], positive receding, relative to the sensor
  double range_std = 0.15;      ///< [m]
  double azimuth_std = 1.7e-3;  ///< [rad]
  double elevation_std = 1.7e-3;  ///< [rad]
  double range_rate_std = 0.1;  ///< [m/s]
  double rcs = 0.0;             ///< radar cross section [dBsm]
  double existence_probability = 1.0;     ///< [0, 1]
  double multi_target_probability = 0.0;  ///< [0, 1]
  /// Generic quality fields some sensors report (the paper names SNR, peak-detection confidence
  /// and RSS); NaN = not reported, and a threshold on an unreported field never rejects.
  double snr = std::numeric_limits<double>::quiet_NaN();              ///< [dB]
  double peak_confidence = std::numeric_limits<double>::quiet_NaN();  ///< [0, 1]
  double rss = std::numeric_limits<double>::quiet_NaN();              ///< [dBm]
  bool ambiguous = false;       ///< the sensor flags an angle/velocity ambiguity
  DetectionSource source = DetectionSource::Unknown;  ///< simulation truth
  int source_index = -1;        ///< simulation truth: opponent index for Target/Multipath
};

/// Where a radar sits on the car and what it sees.
struct RadarMount {
  Eigen::Vector3d t_vehicle_radar = Eigen::Vector3d(2.0, 0.0, 0.6);  ///< [m] in the vehicle frame
  double yaw = 0.0;                ///< boresight relative to vehicle x [rad] (pi: rear-facing)
  double half_fov_azimuth = 1.0472;   ///< [rad] (ARS548: +-60 deg)
  double half_fov_elevation = 0.244;  ///< [rad] (ARS548: +-14 deg)
  double min_range = 0.2;          ///< [m]
  double max_range = 300.0;        ///< [m] (ARS548: up to 300 m)

  /// Whether a point given in the radar frame lies in the field of view and range.
  [[nodiscard]] bool sees(const Eigen::Vector3d& p_radar) const {
    const double r = p_radar.norm();
    if (!(r >= min_range && r <= max_range)) return false;
    const double az = std::atan2(p_radar.y(), p_radar.x());
    const double el = std::asin(p_radar.z() / r);
    return std::abs(az) <= half_fov_azimuth && std::abs(el) <= half_fov_elevation;
  }
};

/// The two ARS548 radars of the AV-24 as modelled here: front bumper and rear wing.
[[nodiscard]] inline RadarMount front_radar() { return {}; }
[[nodiscard]] inline RadarMount rear_radar() {
  RadarMount m;
  m.t_vehicle_radar = Eigen::Vector3d(-2.4, 0.0, 0.7);
  m.yaw = 3.14159265358979323846;
  return m;
}

/// One measurement cycle of one sensor. The detection vector keeps its capacity between
/// cycles, so a reused frame does not allocate.
struct RadarFrame {
  double t = 0.0;   ///< [s]
  int sensor = 0;   ///< index into the pipeline's mounts
  std::vector<RadarDetection> detections;
};

/// The ego car's planar pose and body-frame velocity (from the state estimate or ground truth).
struct EgoKinematics {
  double x = 0.0, y = 0.0;  ///< [m] map
  double psi = 0.0;         ///< [rad] heading
  double vx = 0.0, vy = 0.0;  ///< [m/s] body frame
  double yaw_rate = 0.0;    ///< [rad/s]
};

/// The ego kinematics moved forward by dt at constant body-frame velocity and yaw rate (the
/// heading at mid-interval rotates the displacement), for a radar frame time-stamped between
/// two ego estimates. dt is small (one control period, ~10 ms), so second order is enough.
[[nodiscard]] inline EgoKinematics predict_ego(const EgoKinematics& e, double dt) {
  EgoKinematics out = e;
  const double psi_mid = e.psi + 0.5 * e.yaw_rate * dt;
  const double c = std::cos(psi_mid), s = std::sin(psi_mid);
  out.x += (c * e.vx - s * e.vy) * dt;
  out.y += (s * e.vx + c * e.vy) * dt;
  out.psi = e.psi + e.yaw_rate * dt;
  return out;
}

// ---------------------------------------------------------------------------------------------
// Transforms.

/// Polar (range, azimuth, elevation) to Cartesian in the sensor frame:
/// p = r (cos el cos az, cos el sin az, sin el). J_p_rae: d p / d (r, az, el).
template <class T>
[[nodiscard]] Eigen::Matrix<T, 3, 1> spherical_to_cartesian(T r, T az, T el,
                                                            Eigen::Matrix<T, 3, 3>* J_p_rae = nullptr) {
  using std::cos;
  using std::sin;
  const T ca = cos(az), sa = sin(az), ce = cos(el), se = sin(el);
  if (J_p_rae) {
    *J_p_rae << ce * ca, -r * ce * sa, -r * se * ca,  //
        ce * sa, r * ce * ca, -r * se * sa,           //
        se, T(0), r * ce;
  }
  return {r * ce * ca, r * ce * sa, r * se};
}

/// Inverse of spherical_to_cartesian: (range, azimuth, elevation); p must be non-zero.
template <class T>
[[nodiscard]] Eigen::Matrix<T, 3, 1> cartesian_to_spherical(const Eigen::Matrix<T, 3, 1>& p) {
  using std::asin;
  using std::atan2;
  const T r = p.norm();
  return {r, atan2(p.y(), p.x()), asin(p.z() / r)};
}

/// Rotation from the radar frame to the vehicle frame (yaw about z).
[[nodiscard]] inline Eigen::Matrix3d R_vehicle_radar(const RadarMount& m) {
  const double c = std::cos(m.yaw), s = std::sin(m.yaw);
  Eigen::Matrix3d R;
  R << c, -s, 0, s, c, 0, 0, 0, 1;
  return R;
}

/// A radar-frame point in the vehicle frame: p_v = R_vehicle_radar p_r + t_vehicle_radar.
[[nodiscard]] inline Eigen::Vector3d radar_to_vehicle(const RadarMount& m, const Eigen::Vector3d& p_radar) {
  return R_vehicle_radar(m) * p_radar + m.t_vehicle_radar;
}

/// A vehicle-frame point in the map frame (planar pose; z is kept as height above the road).
[[nodiscard]] inline Eigen::Vector3d vehicle_to_map(const EgoKinematics& ego, const Eigen::Vector3d& p_vehicle) {
  const double c = std::cos(ego.psi), s = std::sin(ego.psi);
  return {ego.x + c * p_vehicle.x() - s * p_vehicle.y(), ego.y + s * p_vehicle.x() + c * p_vehicle.y(),
          p_vehicle.z()};
}

/// Inverse of vehicle_to_map.
[[nodiscard]] inline Eigen::Vector3d map_to_vehicle(const EgoKinematics& ego, const Eigen::Vector3d& p_map) {
  const double c = std::cos(ego.psi), s = std::sin(ego.psi);
  const double dx = p_map.x() - ego.x, dy = p_map.y() - ego.y;
  return {c * dx + s * dy, -s * dx + c * dy, p_map.z()};
}

/// Velocity over ground of the radar's origin, in the vehicle frame: rigid-body motion
/// v_radar = v_cg + omega x t_vehicle_radar with omega = (0, 0, yaw_rate).
[[nodiscard]] inline Eigen::Vector3d radar_velocity_vehicle(const RadarMount& m, const EgoKinematics& ego) {
  const Eigen::Vector3d& t = m.t_vehicle_radar;
  return {ego.vx - ego.yaw_rate * t.y(), ego.vy + ego.yaw_rate * t.x(), 0.0};
}

/// The range rate a static point in direction u (unit, any frame) would show to a sensor moving
/// at v_sensor (same frame): the sensor closes on it at its speed projected on the ray,
/// range_rate = -u . v_sensor.
[[nodiscard]] inline double static_range_rate(const Eigen::Vector3d& u, const Eigen::Vector3d& v_sensor) {
  return -u.dot(v_sensor);
}

}  // namespace ars::perception
