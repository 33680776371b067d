#pragma once
/// @file convert.hpp
/// One conversion per message between the ROS 2 wire types (generated from adapters/dds/idl)
/// and the library's types. Outgoing conversions fill a message whose strings point at storage
/// the caller keeps alive (frame ids are static in the nodes); incoming ones validate and say
/// why a message was refused (Refusal), so a node counts it by reason and never passes a NaN on.
///
/// Units and frames on the wire, as the car's drivers publish them:
///  - sensor_msgs/Imu: the IMU's own frame, rad/s and m/s^2 (specific force);
///  - NovAtel BESTPOS: WGS-84 latitude/longitude [deg], height above MSL [m] plus undulation;
///    BESTVEL: horizontal speed [m/s], track over ground [deg from north, clockwise], vertical
///    speed [m/s]; HEADING2: the dual-antenna baseline azimuth [deg from north, clockwise];
///    their time of validity is the OEM7 header's GPS week and milliseconds;
///  - nav_msgs/Odometry: pose in the map frame (ENU), twist in the vehicle frame (x forward,
///    y left, z up), as REP-103/105 say;
///  - raptor WheelSpeedReport: km/h (the IAC DBW node fills it from the DBC's km/h signals);
///    SteeringReport and SteeringCmd: steering-wheel degrees (road-wheel angle times the
///    steering ratio); AcceleratorPedalCmd: pedal [%]; BrakeCmd: line pressure [kPa] in
///    pedal_cmd (the IAC DBC's brake_pressure_cmd); gear_cmd: std_msgs/UInt8, the gear number.
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <cstdint>
#include <optional>
#include <string>

#include "ars/core/geodetic.hpp"
#include "ars/estimation/localizer.hpp"
#include "ars/perception/radar_types.hpp"
#include "ars/sim/simulator.hpp"

#include "ars548_messages/msg/DetectionList.h"
#include "ars_msgs/msg/BehaviourStatus.h"
#include "ars_msgs/msg/ControllerStatus.h"
#include "ars_msgs/msg/OpponentList.h"
#include "ars_msgs/msg/SimSync.h"
#include "ars_msgs/msg/StepAck.h"
#include "deep_orange_msgs/msg/CtReport.h"
#include "deep_orange_msgs/msg/PtReport.h"
#include "deep_orange_msgs/msg/RaceControlReport.h"
#include "nav_msgs/msg/Odometry.h"
#include "novatel_oem7_msgs/msg/BESTPOS.h"
#include "novatel_oem7_msgs/msg/BESTVEL.h"
#include "novatel_oem7_msgs/msg/HEADING2.h"
#include "raptor_dbw_msgs/msg/AcceleratorPedalCmd.h"
#include "raptor_dbw_msgs/msg/BrakeCmd.h"
#include "raptor_dbw_msgs/msg/SteeringCmd.h"
#include "raptor_dbw_msgs/msg/SteeringReport.h"
#include "raptor_dbw_msgs/msg/WheelSpeedReport.h"
#include "rosgraph_msgs/msg/Clock.h"
#include "sensor_msgs/msg/Imu.h"
#include "std_msgs/msg/UInt8.h"

#include "dds.hpp"

ARS_DDS_TYPE(sensor_msgs_msg_dds__Imu_);
ARS_DDS_TYPE(nav_msgs_msg_dds__Odometry_);
ARS_DDS_TYPE(novatel_oem7_msgs_msg_dds__BESTPOS_);
ARS_DDS_TYPE(novatel_oem7_msgs_msg_dds__BESTVEL_);
ARS_DDS_TYPE(novatel_oem7_msgs_msg_dds__HEADING2_);
ARS_DDS_TYPE(ars548_messages_msg_dds__DetectionList_);
ARS_DDS_TYPE(raptor_dbw_msgs_msg_dds__SteeringCmd_);
ARS_DDS_TYPE(raptor_dbw_msgs_msg_dds__AcceleratorPedalCmd_);
ARS_DDS_TYPE(raptor_dbw_msgs_msg_dds__BrakeCmd_);
ARS_DDS_TYPE(raptor_dbw_msgs_msg_dds__WheelSpeedReport_);
ARS_DDS_TYPE(raptor_dbw_msgs_msg_dds__SteeringReport_);
ARS_DDS_TYPE(std_msgs_msg_dds__UInt8_);
ARS_DDS_TYPE(deep_orange_msgs_msg_dds__PtReport_);
ARS_DDS_TYPE(deep_orange_msgs_msg_dds__CtReport_);
ARS_DDS_TYPE(deep_orange_msgs_msg_dds__RaceControlReport_);
ARS_DDS_TYPE(rosgraph_msgs_msg_dds__Clock_);
ARS_DDS_TYPE(ars_msgs_msg_dds__OpponentList_);
ARS_DDS_TYPE(ars_msgs_msg_dds__ControllerStatus_);
ARS_DDS_TYPE(ars_msgs_msg_dds__BehaviourStatus_);
ARS_DDS_TYPE(ars_msgs_msg_dds__SimSync_);
ARS_DDS_TYPE(ars_msgs_msg_dds__StepAck_);

namespace ars::dds {

using ImuMsg = sensor_msgs_msg_dds__Imu_;
using OdometryMsg = nav_msgs_msg_dds__Odometry_;
using BestPosMsg = novatel_oem7_msgs_msg_dds__BESTPOS_;
using BestVelMsg = novatel_oem7_msgs_msg_dds__BESTVEL_;
using Heading2Msg = novatel_oem7_msgs_msg_dds__HEADING2_;
using DetectionListMsg = ars548_messages_msg_dds__DetectionList_;
using SteeringCmdMsg = raptor_dbw_msgs_msg_dds__SteeringCmd_;
using AcceleratorCmdMsg = raptor_dbw_msgs_msg_dds__AcceleratorPedalCmd_;
using BrakeCmdMsg = raptor_dbw_msgs_msg_dds__BrakeCmd_;
using GearCmdMsg = std_msgs_msg_dds__UInt8_;
using WheelSpeedMsg = raptor_dbw_msgs_msg_dds__WheelSpeedReport_;
using SteeringReportMsg = raptor_dbw_msgs_msg_dds__SteeringReport_;
using PtReportMsg = deep_orange_msgs_msg_dds__PtReport_;
using CtReportMsg = deep_orange_msgs_msg_dds__CtReport_;
using RaceControlMsg = deep_orange_msgs_msg_dds__RaceControlReport_;
using ClockMsg = rosgraph_msgs_msg_dds__Clock_;
using OpponentListMsg = ars_msgs_msg_dds__OpponentList_;
using ControllerStatusMsg = ars_msgs_msg_dds__ControllerStatus_;
using BehaviourStatusMsg = ars_msgs_msg_dds__BehaviourStatus_;
using SimSyncMsg = ars_msgs_msg_dds__SimSync_;
using StepAckMsg = ars_msgs_msg_dds__StepAck_;
using TimeMsg = builtin_interfaces_msg_dds__Time_;

/// Why an incoming message was refused (counted per reason by the nodes).
enum class Refusal { None, BadTime, NonFinite, OutOfRange, BadSolution, TooMany, Count };
[[nodiscard]] const char* to_string(Refusal r);

template <typename T>
struct Converted {
  T value{};
  Refusal refusal = Refusal::None;
  [[nodiscard]] bool ok() const { return refusal == Refusal::None; }
};

// --- Time ------------------------------------------------------------------------------------

/// builtin_interfaces/Time of t >= 0 [s], rounded to the nanosecond; throws InputError for a
/// negative or non-finite t or one past the int32 seconds range.
[[nodiscard]] TimeMsg to_time(double t);
/// The stamp in seconds; BadTime when nanosec >= 1e9 or sec < 0.
[[nodiscard]] Converted<double> from_time(const TimeMsg& m);

/// GPS time of validity in the OEM7 header: week and milliseconds, from t [s] since the
/// configured GPS epoch (week `week0`, start of week), and back.
struct GpsTime {
  std::uint16_t week = 0;
  std::uint32_t milliseconds = 0;
};
[[nodiscard]] GpsTime to_gps_time(double t, std::uint16_t week0);
[[nodiscard]] Converted<double> from_gps_time(std::uint16_t week, std::uint32_t ms, std::uint16_t week0);

// --- IMU -------------------------------------------------------------------------------------

struct ImuSampleIn {
  double t = 0.0;                                  ///< [s]
  Eigen::Vector3d gyro = Eigen::Vector3d::Zero();  ///< IMU frame [rad/s]
  Eigen::Vector3d accel = Eigen::Vector3d::Zero(); ///< IMU frame specific force [m/s^2]
};
/// Orientation is not provided by a raw IMU: orientation_covariance[0] = -1 (sensor_msgs/Imu).
void to_imu(const ImuSampleIn& s, const char* frame_id, ImuMsg& m);
/// NonFinite for any non-finite rate or force; OutOfRange beyond +-50 rad/s or +-500 m/s^2
/// (far past the car's IMUs' ranges: a corrupt sample, not a measurement).
[[nodiscard]] Converted<ImuSampleIn> from_imu(const ImuMsg& m);

// --- GNSS (NovAtel OEM7) ---------------------------------------------------------------------

/// The solution type a receiver reports; Fixed and Float are RTK (carrier phase).
enum class GnssSolutionType { None, Single, Float, Fixed };

/// One fix as a receiver outputs it, in the map frame, before it goes on the wire.
struct GnssFixOut {
  double t = 0.0;          ///< time of validity [s]
  GnssSolutionType solution = GnssSolutionType::Fixed;
  Eigen::Vector3d p_map = Eigen::Vector3d::Zero(), p_std = Eigen::Vector3d::Zero();  ///< antenna [m]
  Eigen::Vector3d v_map = Eigen::Vector3d::Zero();  ///< [m/s]
  double heading = 0.0;      ///< vehicle yaw from the baseline, ENU [rad]
  double heading_std = 0.0;  ///< [rad]
};

struct GnssWireSettings {
  std::uint16_t gps_week0 = 2400;   ///< the GPS week at simulated t = 0
  double undulation = 0.0;          ///< geoid separation reported with BESTPOS [m]
  /// The velocity std dev per solution type the receiver does not report (BESTVEL has none);
  /// the vertical is twice the horizontal, as the simulated receivers' noise model.
  double v_std_fixed = 0.02, v_std_float = 0.05, v_std_single = 0.1;  ///< [m/s]
};

/// BESTPOS, BESTVEL and HEADING2 of one fix, stamped `t_arrival` (when the driver published).
void to_bestpos(const GnssFixOut& f, double t_arrival, const geo::LocalEnuFrame<double>& frame,
                const GnssWireSettings& w, const char* frame_id, std::uint32_t seq, BestPosMsg& m);
void to_bestvel(const GnssFixOut& f, double t_arrival, const GnssWireSettings& w, const char* frame_id,
                std::uint32_t seq, BestVelMsg& m);
void to_heading2(const GnssFixOut& f, double t_arrival, const GnssWireSettings& w, const char* frame_id,
                 std::uint32_t seq, Heading2Msg& m);

/// Each part of a fix as it comes off the wire; t is the GPS time of validity.
struct GnssPositionIn {
  double t = 0.0;
  GnssSolutionType solution = GnssSolutionType::None;
  Eigen::Vector3d p_map = Eigen::Vector3d::Zero(), p_std = Eigen::Vector3d::Zero();
};
struct GnssVelocityIn {
  double t = 0.0;
  GnssSolutionType solution = GnssSolutionType::None;
  Eigen::Vector3d v_map = Eigen::Vector3d::Zero(), v_std = Eigen::Vector3d::Zero();
};
struct GnssHeadingIn {
  double t = 0.0;
  GnssSolutionType solution = GnssSolutionType::None;
  double heading = 0.0, heading_std = 0.0;  ///< ENU yaw [rad]
};
[[nodiscard]] Converted<GnssPositionIn> from_bestpos(const BestPosMsg& m, const geo::LocalEnuFrame<double>& frame,
                                                     const GnssWireSettings& w);
[[nodiscard]] Converted<GnssVelocityIn> from_bestvel(const BestVelMsg& m, const GnssWireSettings& w);
[[nodiscard]] Converted<GnssHeadingIn> from_heading2(const Heading2Msg& m, const GnssWireSettings& w);

/// Joins the three messages of one receiver's epoch (the same GPS time) into the measurement
/// the localizer takes. A part that never gets its partners is dropped when a newer epoch
/// completes, and counted (incomplete()).
class GnssEpochAssembler {
 public:
  explicit GnssEpochAssembler(estimation::GnssSource src) : src_(src) {}
  /// Each returns the completed measurement when this part was the last one missing.
  [[nodiscard]] std::optional<estimation::GnssMeasurement> add(const GnssPositionIn& p);
  [[nodiscard]] std::optional<estimation::GnssMeasurement> add(const GnssVelocityIn& v);
  [[nodiscard]] std::optional<estimation::GnssMeasurement> add(const GnssHeadingIn& h);
  [[nodiscard]] std::uint64_t incomplete() const { return incomplete_; }

 private:
  [[nodiscard]] std::optional<estimation::GnssMeasurement> complete(double t);
  void start(double t);
  estimation::GnssSource src_;
  double t_ = -1.0;
  bool have_p_ = false, have_v_ = false, have_h_ = false;
  GnssPositionIn p_{};
  GnssVelocityIn v_{};
  GnssHeadingIn h_{};
  std::uint64_t incomplete_ = 0;
};

// --- Odometry --------------------------------------------------------------------------------

/// The estimate as nav_msgs/Odometry: pose of the CoG in `map_frame`, the twist in the vehicle
/// frame (the body velocity and the bias-corrected body rates), covariances from the filter.
void to_odometry(const estimation::LocalizerOutput& e, double stamp, const char* map_frame, const char* child_frame,
                 OdometryMsg& m);
/// What the controllers need of an odometry message: the planar pose, the velocity in the
/// heading frame (forward, left), and the heading rate.
struct OdometryIn {
  double t = 0.0;
  double x = 0.0, y = 0.0, z = 0.0;  ///< [m] map
  double yaw = 0.0;                  ///< [rad]
  double vx = 0.0, vy = 0.0;         ///< [m/s], heading frame
  double yaw_rate = 0.0;             ///< heading rate [rad/s]
  Eigen::Quaterniond q_map_body = Eigen::Quaterniond::Identity();
};
[[nodiscard]] Converted<OdometryIn> from_odometry(const OdometryMsg& m);

// --- Drive-by-wire ---------------------------------------------------------------------------

/// km/h on the wire (IAC), m/s in the library.
void to_wheel_speed(double t, const std::array<double, 4>& speed_mps, const char* frame_id, WheelSpeedMsg& m);
struct WheelSpeedIn {
  double t = 0.0;
  std::array<double, 4> speed{};  ///< FL, FR, RL, RR [m/s]
};
[[nodiscard]] Converted<WheelSpeedIn> from_wheel_speed(const WheelSpeedMsg& m);

void to_steering_report(double t, double road_wheel_angle, double steering_ratio, const char* frame_id,
                        SteeringReportMsg& m);
/// The road-wheel angle [rad] of a steering report.
[[nodiscard]] Converted<std::pair<double, double>> from_steering_report(const SteeringReportMsg& m, double steering_ratio);

struct DbwCommandMsgs {
  SteeringCmdMsg steering{};
  AcceleratorCmdMsg accelerator{};
  BrakeCmdMsg brake{};
  GearCmdMsg gear{};
};
/// A command as the four DBW messages; throws InputError for an invalid command (a NaN never
/// reaches the wire). The rolling counter is the caller's (it wraps at 255 as on the car).
void to_dbw(const sim::Command& c, double steering_ratio, std::uint8_t counter, DbwCommandMsgs& m);
/// The bridge's side: the command the four messages carry; OutOfRange for a pedal outside
/// [0, 100] %, a negative pressure or a gear past 6, NonFinite for NaNs.
[[nodiscard]] Converted<sim::Command> from_dbw(const DbwCommandMsgs& m, double steering_ratio);

/// The powertrain report: engine speed, gear and vehicle speed.
void to_pt_report(double t, double engine_rpm, int gear, double speed_mps, PtReportMsg& m);

/// Race control as the DBW node publishes it from the base station's base_to_car_summary
/// frame (deep_orange_msgs/RaceControlReport; the round target speed in mph on the wire).
struct RaceControlIn {
  double t = 0.0;
  int heartbeat = 0, track_flag = 0, veh_flag = 0, veh_rank = 0, lap_count = 0;  ///< 0..255
  double lap_distance = 0.0;  ///< [m]
  double round_target_speed = 0.0;  ///< [m/s]
};
/// Throws InputError for a field outside 0..255 or a non-finite distance or speed.
void to_race_control(const RaceControlIn& s, RaceControlMsg& m);

/// The car team's state, as the stack tells the DBW node (deep_orange_msgs/CtReport on
/// /raptor_dbw_interface/ct_report): the node puts it in the CAN ct_report frame, whose
/// rolling counter is the autonomy heartbeat.
struct CtReportIn {
  double t = 0.0;
  int ct_state = 0;        ///< the team's state-machine code, 0..255 on this message
  int track_flag_ack = 0;  ///< the track flag the stack acts on, looped back
  int veh_flag_ack = 0;    ///< the vehicle flag, looped back
  int veh_num = 0;
  int rolling_counter = 0;
};
/// Throws InputError for a field outside 0..255 (the wire's uint8).
void to_ct_report(const CtReportIn& s, CtReportMsg& m);
[[nodiscard]] Converted<CtReportIn> from_ct_report(const CtReportMsg& m);

// --- Radar (Continental ARS548) --------------------------------------------------------------

/// Up to 800 detections of one frame; TooMany beyond that (the frame is not cut silently).
[[nodiscard]] Refusal to_detection_list(const perception::RadarFrame& f, const perception::RadarMount& mount,
                                        const char* frame_id, DetectionListMsg& m);
/// The frame a detection list carries; `t` from the header. TooMany for a count past 800;
/// detections with a non-finite field are kept (the pipeline refuses and counts them).
[[nodiscard]] Refusal from_detection_list(const DetectionListMsg& m, int sensor, perception::RadarFrame& f);

// --- ars_msgs --------------------------------------------------------------------------------

/// The lock-step acknowledgement of step `sequence` (0: "ready", sent once at start-up) by
/// `node` (a static string), with the number of output messages it has published in total.
void send_ack(Writer<StepAckMsg>& w, const TimeMsg& stamp, std::uint64_t sequence, const char* node, std::uint64_t sent);

/// Takes every odometry sample waiting: counted in `stats` as "odometry", refused ones by
/// reason, an older stamp than the last as out of order; `odom` keeps the newest.
class NodeStats;
void take_odometry(Reader<OdometryMsg>& r, NodeStats& stats, OdometryIn& odom, bool& have_odom);

/// A seconds-and-nanoseconds stamp into a header (frame ids are static strings).
void set_header(std_msgs_msg_dds__Header_& h, double t, const char* frame_id);

}  // namespace ars::dds
