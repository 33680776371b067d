#pragma once
/// @file dbw_dds.hpp
/// The DDS side of ars-dbw-node (compiled into it when the DDS component is built): the
/// controller's commands in from the raptor_dbw_interface topics, the DBW's and the base
/// station's reports out as their ROS messages, and the node's mode.
///   in:  steering_cmd (SteeringCmd, steering-wheel deg), accelerator_pedal_cmd (pedal %),
///        brake_cmd (kPa), gear_cmd (std_msgs/UInt8), ct_report (deep_orange_msgs/CtReport: the
///        stack's state code, which goes into the CAN ct_report frame)
///   out: wheel_speed_report (km/h), steering_report (steering-wheel deg), pt_report (engine
///        speed, gear, vehicle speed), race_control_report (flags, round target speed in mph),
///        /ars/dbw_mode (std_msgs/UInt8: 0 nominal, 1 safe stop; on change and once a second)
#include <cstdint>
#include <memory>
#include <optional>
#include <string>

#include "ars/can/dbw.hpp"

namespace ars::dds {

struct DbwDdsSettings {
  int domain = 0;
  double steering_ratio = 15.0;  ///< steering-wheel angle per road-wheel angle [-] (VehicleParams steering.ratio)
  std::string prefix = "/raptor_dbw_interface";
  std::string mode_topic = "/ars/dbw_mode";
  /// ROS's use_sim_time: stamp the reports with the latest /clock (a simulator's time) instead
  /// of the system clock (0 before the first /clock). The node then also runs on that clock
  /// (ars_dbw_node.cpp).
  bool sim_time = false;
  std::string clock_topic = "/clock";
};

class DbwDdsSide {
 public:
  explicit DbwDdsSide(const DbwDdsSettings& s);
  ~DbwDdsSide();
  DbwDdsSide(const DbwDdsSide&) = delete;
  DbwDdsSide& operator=(const DbwDdsSide&) = delete;

  /// Takes every command message waiting. Once each of the four topics has been heard, returns
  /// the command they make up whenever one of them brought something new; nullopt otherwise.
  /// A message the conversion refuses (a NaN, a pedal over 100 %) is counted, never returned.
  [[nodiscard]] std::optional<can::ActuatorCommand> take_command();
  /// The stack's latest ct_report state code, once one has come (it goes into the CAN
  /// ct_report frame; the flags' acknowledgements come from the base station's own frames).
  [[nodiscard]] std::optional<int> ct_state();
  /// With sim_time: the latest /clock [s] (nullopt before the first); without: nullopt.
  [[nodiscard]] std::optional<double> clock();
  /// Publishes the report a decoded frame of kind `k` updated; wall_s stamps it (system clock).
  void publish(const can::Reports& r, can::ReportKind k, double wall_s);
  /// Publishes the mode when it changed or a second has passed since the last time.
  void publish_mode(bool safe_stop, double t);
  [[nodiscard]] std::uint64_t refused_commands() const;
  [[nodiscard]] std::uint64_t published() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace ars::dds
