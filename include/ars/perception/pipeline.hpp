#pragma once
/// @file pipeline.hpp
/// ARS2's radar detection pipeline (paper, Sec. "ARS2" perception), one sensor frame at a time:
///  1. quality filters on the signal-quality fields (thresholds are settings; a field the sensor
///     does not report is NaN and never rejects);
///  2. static-point removal: the measured range rate against the one a static point on the same
///     ray would show, -u . v_sensor from the ego motion (rigid body, yaw rate included);
///  3. the radar -> vehicle -> map transform with the ego pose;
///  4. track-boundary gating, p in Omega_outer \ Omega_inner, per detection (paper: "filtered
///     using the track boundary p_i in ..."): gating the points rather than cluster centroids
///     also removes a multipath image that DBSCAN would otherwise merge into a car running next
///     to the wall;
///  5. DBSCAN over (x, y, z, v_r) with v_r the ego-compensated range rate, clusters of at least
///     N_min returns kept;
///  6. cluster features: centroid, mean radial velocity, extent, mean ray direction.
/// Every rejection is counted by reason. All buffers are sized at construction for
/// max_detections, so process() does not allocate.
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <concepts>
#include <limits>
#include <span>
#include <string>
#include <vector>

#include "ars/core/error.hpp"
#include "ars/core/range_check.hpp"
#include "ars/perception/dbscan.hpp"
#include "ars/perception/radar_types.hpp"

namespace ars::perception {

/// Thresholds on a detection's quality fields; -inf / +inf / false disable a test.
struct QualityThresholds {
  double min_existence_probability = 0.5;  ///< [0, 1]
  double max_multi_target_probability = 0.9;  ///< [0, 1]
  bool reject_ambiguous = true;
  double min_rcs = -std::numeric_limits<double>::infinity();  ///< [dBsm]
  double min_snr = -std::numeric_limits<double>::infinity();  ///< [dB], if reported
  double min_peak_confidence = 0.0;                            ///< [0, 1], if reported
  double min_rss = -std::numeric_limits<double>::infinity();  ///< [dBm], if reported
};

/// Track-boundary gate: anything with `bool contains(const Eigen::Vector2d&) const` (e.g.
/// ars::track::Track, which tests inside the outer and outside the inner boundary).
template <class R>
concept Region = requires(const R& r, const Eigen::Vector2d& p) {
  { r.contains(p) } -> std::convertible_to<bool>;
};

/// A region that contains everything (no gating).
struct Everywhere {
  [[nodiscard]] bool contains(const Eigen::Vector2d&) const { return true; }
};

struct PipelineSettings {
  QualityThresholds quality;
  /// A detection is static when |range_rate - (-u . v_sensor)| <= max(static_threshold,
  /// static_sigma * range_rate_std).
  double static_threshold = 1.0;  ///< [m/s]
  double static_sigma = 3.0;      ///< [-]
  /// Clustering over (x, y, z) [m] and compensated v_r [m/s]. Across a car's body at close
  /// range the returns' radial velocities spread by several m/s (the rays fan out), hence the
  /// wide velocity scale.
  DbscanSettings dbscan = [] {
    DbscanSettings d;
    d.eps = 1.0;
    d.scale = Eigen::Vector4d(2.0, 2.0, 2.0, 4.0);
    d.min_points = 3;
    return d;
  }();
  int min_cluster_points = 3;      ///< N_min: a valid cluster has at least this many returns
  int max_detections = 800;        ///< per frame; more are counted as overflow and skipped
  bool gate_track_boundary = true;

  /// The range table, into rc (names prefixed by `prefix` where a larger struct holds this one),
  /// the clustering's under "dbscan.". Probability and confidence thresholds are in [0, 1] or
  /// the infinity that turns them off (a minimum -inf, a maximum +inf); the dB thresholds take
  /// -inf (off) up to an assumed 100 dBsm / dB / 50 dBm, above any return (a car is ~10 dBsm).
  /// The other signs were checked before; their upper bounds are assumed: a static threshold up
  /// to 1e9 m/s (the benchmarks' "everything is static"), 100 sigmas, N_min and max_detections
  /// up to 1e5 (an ARS548 reports 800).
  void check(RangeCheck& rc, const std::string& prefix = {}) const {
    const auto n = [&](const char* f) { return prefix + f; };
    const QualityThresholds& q = quality;
    rc(n("quality.min_existence_probability").c_str(), q.min_existence_probability, -INFINITY, 1.0)(
        n("quality.max_multi_target_probability").c_str(), q.max_multi_target_probability, 0.0, INFINITY)(
        n("quality.min_rcs").c_str(), q.min_rcs, -INFINITY, 100.0, "dBsm")(
        n("quality.min_snr").c_str(), q.min_snr, -INFINITY, 100.0, "dB")(
        n("quality.min_peak_confidence").c_str(), q.min_peak_confidence, -INFINITY, 1.0)(
        n("quality.min_rss").c_str(), q.min_rss, -INFINITY, 50.0, "dBm")(
        n("static_threshold").c_str(), static_threshold, 0.0, 1e9, "m/s")(n("static_sigma").c_str(), static_sigma, 0.0, 100.0)(
        n("min_cluster_points").c_str(), min_cluster_points, 1, 1e5)(n("max_detections").c_str(), max_detections, 1, 1e5);
    dbscan.check(rc, n("dbscan."));
  }
  /// Throws ars::InputError naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    if (!rc.ok()) throw InputError("PipelineSettings: " + rc.errors());
  }
};

/// The free form of PipelineSettings::validate().
inline void validate(const PipelineSettings& s) { s.validate(); }

/// One cluster of moving returns, in the map frame.
struct ClusterMeasurement {
  Eigen::Vector2d p_map = Eigen::Vector2d::Zero();  ///< centroid of the returns [m]
  double z = 0.0;                                   ///< mean height [m]
  /// Mean of the members' unit ray directions (map frame, planar part, not renormalised): the
  /// mean compensated range rate equals u_map . v_target exactly for a rigid target.
  Eigen::Vector2d u_map = Eigen::Vector2d::UnitX();
  double radial_velocity = 0.0;      ///< mean compensated range rate: u . v_target [m/s]
  double radial_velocity_std = 0.1;  ///< of one return [m/s]
  double azimuth_std = 1.7e-3;       ///< of one return, mean [rad]
  Eigen::Vector2d sensor_map = Eigen::Vector2d::Zero();  ///< the sensor's position [m]
  double boresight_map = 0.0;        ///< the sensor's boresight heading in the map [rad]
  Eigen::Vector3d extent = Eigen::Vector3d::Zero();      ///< axis-aligned box size, map axes [m]
  double range = 0.0;                ///< sensor to centroid [m]
  double max_abs_azimuth = 0.0;      ///< largest |azimuth| of a member [rad] (FOV-edge cut test)
  int points = 0;
  int sensor = 0;
};

/// Counts of one frame, by stage and reason.
struct PipelineCounts {
  int input = 0, overflow = 0, non_finite = 0;
  int existence = 0, multi_target = 0, ambiguous = 0, rcs = 0, snr = 0, peak_confidence = 0, rss = 0;
  int out_of_view = 0;  ///< outside the mount's range/FOV (a corrupt detection)
  int static_points = 0, outside_track = 0;
  int clustered = 0;    ///< points given to DBSCAN
  int noise = 0, small_cluster_points = 0;
  int clusters = 0;     ///< valid clusters (measurements)
};

template <Region Gate = Everywhere>
class RadarPipeline {
 public:
  RadarPipeline(std::vector<RadarMount> mounts, const PipelineSettings& s = {}, const Gate* gate = nullptr)
      : mounts_(std::move(mounts)), s_(s), gate_(gate), db_(s.dbscan) {
    s.validate();
    if (mounts_.empty()) throw InputError("RadarPipeline: no radar mounts");
    const auto n = static_cast<std::size_t>(s.max_detections);
    pts_.reserve(n);
    input_index_.reserve(n);
    u_map_.reserve(n);
    meas_.reserve(n);
    member_input_.reserve(n);
    member_offsets_.reserve(n + 1);
    db_.reserve(n);
  }

  [[nodiscard]] const PipelineSettings& settings() const { return s_; }
  [[nodiscard]] const std::vector<RadarMount>& mounts() const { return mounts_; }

  /// Runs one frame with the ego pose at the frame's time; the result stays valid until the
  /// next call. Throws InputError for a sensor index without a mount (a wiring error).
  const std::vector<ClusterMeasurement>& process(const RadarFrame& f, const EgoKinematics& ego) {
    if (f.sensor < 0 || f.sensor >= static_cast<int>(mounts_.size()))
      throw InputError("RadarPipeline: frame from unknown sensor " + std::to_string(f.sensor));
    const RadarMount& m = mounts_[static_cast<std::size_t>(f.sensor)];
    c_ = PipelineCounts{};
    pts_.clear();
    input_index_.clear();
    u_map_.clear();
    meas_.clear();
    member_input_.clear();
    member_offsets_.assign(1, 0);

    // Sensor motion in its own frame, and the radar -> map rotation (planar pose).
    const Eigen::Matrix3d R_vr = R_vehicle_radar(m);
    const Eigen::Vector3d v_radar = R_vr.transpose() * radar_velocity_vehicle(m, ego);
    const double cm = std::cos(ego.psi + m.yaw), sm = std::sin(ego.psi + m.yaw);
    const Eigen::Vector3d p_sensor = vehicle_to_map(ego, m.t_vehicle_radar);
    const QualityThresholds& q = s_.quality;
    const int n = static_cast<int>(f.detections.size());
    c_.input = n;
    const int n_used = std::min(n, s_.max_detections);
    c_.overflow = n - n_used;
    for (int i = 0; i < n_used; ++i) {
      const RadarDetection& d = f.detections[static_cast<std::size_t>(i)];
      if (!(std::isfinite(d.range) && std::isfinite(d.azimuth) && std::isfinite(d.elevation) &&
            std::isfinite(d.range_rate))) {
        ++c_.non_finite;
        continue;
      }
      // Quality (paper: SNR, existence probability, peak confidence, RSS, ambiguity).
      if (!(d.existence_probability >= q.min_existence_probability)) { ++c_.existence; continue; }
      if (d.multi_target_probability > q.max_multi_target_probability) { ++c_.multi_target; continue; }
      if (q.reject_ambiguous && d.ambiguous) { ++c_.ambiguous; continue; }
      if (d.rcs < q.min_rcs) { ++c_.rcs; continue; }
      if (d.snr < q.min_snr) { ++c_.snr; continue; }  // NaN (unreported) compares false
      if (d.peak_confidence < q.min_peak_confidence) { ++c_.peak_confidence; continue; }
      if (d.rss < q.min_rss) { ++c_.rss; continue; }
      if (!(d.range >= m.min_range && d.range <= m.max_range)) { ++c_.out_of_view; continue; }
      // Static removal (paper: "radial velocities matching the negative of the ego velocity").
      // The ray once per detection, in float: one sincosf per angle is ~4x cheaper than the
      // double sincos and was the frame's hot spot. Float's relative error (~6e-8) moves a
      // point at 300 m by ~2e-5 m and the static range rate at 100 m/s by ~1e-5 m/s, four
      // orders below the sensor's 0.15 m / 0.1 m/s noise. The same ray serves the transform.
      const auto az = static_cast<float>(d.azimuth), el = static_cast<float>(d.elevation);
      const float ca = std::cos(az), sa = std::sin(az), ce = std::cos(el), se = std::sin(el);
      const Eigen::Vector3d u(static_cast<double>(ce * ca), static_cast<double>(ce * sa), static_cast<double>(se));
      const double v_comp = d.range_rate - static_range_rate(u, v_radar);
      if (std::abs(v_comp) <= std::max(s_.static_threshold, s_.static_sigma * d.range_rate_std)) {
        ++c_.static_points;
        continue;
      }
      // radar -> map in one rotation: R_map_vehicle(psi) R_vehicle_radar(yaw) = R(psi + yaw).
      const Eigen::Vector2d um(cm * u.x() - sm * u.y(), sm * u.x() + cm * u.y());
      const Eigen::Vector2d pm = p_sensor.head<2>() + d.range * um;
      const double z = p_sensor.z() + d.range * u.z();
      if (s_.gate_track_boundary && gate_ != nullptr && !gate_->contains(pm)) {
        ++c_.outside_track;
        continue;
      }
      pts_.push_back({pm.x(), pm.y(), z, v_comp});
      input_index_.push_back(i);
      u_map_.push_back(um);
    }
    c_.clustered = static_cast<int>(pts_.size());
    const DbscanResult& r = db_.run(pts_);
    c_.noise = r.num_noise + r.num_invalid;
    for (int k = 0; k < r.num_clusters(); ++k) {
      const DbscanCluster& cl = r.clusters[static_cast<std::size_t>(k)];
      if (cl.size < s_.min_cluster_points) {
        c_.small_cluster_points += cl.size;
        continue;
      }
      ClusterMeasurement cm_out;
      cm_out.p_map = cl.centroid.head<2>();
      cm_out.z = cl.centroid.z();
      cm_out.radial_velocity = cl.mean_radial_velocity;
      cm_out.extent = cl.max - cl.min;
      Eigen::Vector2d usum = Eigen::Vector2d::Zero();
      double rr_std = 0.0, az_std = 0.0;
      for (int j : r.cluster_members(k)) {
        const auto ju = static_cast<std::size_t>(j);
        usum += u_map_[ju];
        const RadarDetection& d = f.detections[static_cast<std::size_t>(input_index_[ju])];
        rr_std += d.range_rate_std;
        az_std += d.azimuth_std;
        cm_out.max_abs_azimuth = std::max(cm_out.max_abs_azimuth, std::abs(d.azimuth));
        member_input_.push_back(input_index_[ju]);
      }
      member_offsets_.push_back(static_cast<int>(member_input_.size()));
      const double inv = 1.0 / static_cast<double>(cl.size);
      cm_out.u_map = usum * inv;
      cm_out.radial_velocity_std = rr_std * inv;
      cm_out.azimuth_std = az_std * inv;
      cm_out.sensor_map = p_sensor.head<2>();
      cm_out.boresight_map = ego.psi + m.yaw;
      cm_out.range = (cm_out.p_map - cm_out.sensor_map).norm();
      cm_out.points = cl.size;
      cm_out.sensor = f.sensor;
      meas_.push_back(cm_out);
    }
    c_.clusters = static_cast<int>(meas_.size());
    return meas_;
  }

  [[nodiscard]] const std::vector<ClusterMeasurement>& measurements() const { return meas_; }
  [[nodiscard]] const PipelineCounts& counts() const { return c_; }
  /// The input detection indices of measurement k (for evaluation against simulation truth).
  [[nodiscard]] std::span<const int> measurement_inputs(int k) const {
    const auto b = static_cast<std::size_t>(member_offsets_[static_cast<std::size_t>(k)]);
    const auto e = static_cast<std::size_t>(member_offsets_[static_cast<std::size_t>(k) + 1]);
    return std::span<const int>(member_input_).subspan(b, e - b);
  }
  /// The input indices of the detections that passed quality, static and boundary filters.
  [[nodiscard]] const std::vector<int>& kept_inputs() const { return input_index_; }

 private:
  std::vector<RadarMount> mounts_;
  PipelineSettings s_;
  const Gate* gate_;
  Dbscan db_;
  PipelineCounts c_;
  std::vector<RadarPoint> pts_;
  std::vector<int> input_index_;
  std::vector<Eigen::Vector2d> u_map_;
  std::vector<ClusterMeasurement> meas_;
  std::vector<int> member_input_, member_offsets_;
};

}  // namespace ars::perception
