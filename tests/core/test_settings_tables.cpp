// Every setting has a range (issue 18, rule 1): each Settings struct declares the range of every
// numeric field in one table, its check(RangeCheck&), and validate() reports every field outside
// it at once, naming the struct, the field and the value. Table-driven, one row per struct:
//  (a) the defaults pass check();
//  (b) range_table() lists entries, each named, with lo <= hi;
//  (c) each of two fields set just outside its range makes validate() throw the struct's
//      exception type with a message that starts with the struct's name and names the field and
//      its value, and both fields set at once are both named.
#include <catch2/catch.hpp>

#include <functional>
#include <stdexcept>
#include <string>
#include <vector>

#include "ars/control/abs.hpp"
#include "ars/control/control_manager.hpp"
#include "ars/control/lmpc.hpp"
#include "ars/control/longitudinal.hpp"
#include "ars/control/mppi.hpp"
#include "ars/control/mppi_kernels.hpp"
#include "ars/control/path_segment.hpp"
#include "ars/control/pure_pursuit.hpp"
#include "ars/core/error.hpp"
#include "ars/core/numeric_csv.hpp"
#include "ars/core/range_check.hpp"
#include "ars/estimation/eskf.hpp"
#include "ars/estimation/failover.hpp"
#include "ars/estimation/grip.hpp"
#include "ars/estimation/imu_fusion.hpp"
#include "ars/estimation/localizer.hpp"
#include "ars/estimation/output_smoother.hpp"
#include "ars/estimation/ukf.hpp"
#include "ars/estimation/wheel_odometry.hpp"
#include "ars/optim/banded_ipm.hpp"
#include "ars/optim/qp.hpp"
#include "ars/perception/dbscan.hpp"
#include "ars/perception/pipeline.hpp"
#include "ars/perception/tracker.hpp"
#include "ars/planning/min_curvature.hpp"
#include "ars/planning/race_line.hpp"
#include "ars/planning/reference_line.hpp"
#include "ars/planning/speed_profile.hpp"
#include "ars/sim/race_driver.hpp"
#include "ars/sim/radar.hpp"

namespace settings_tables {

enum class Throws { InputError, InvalidArgument };

/// One field set just outside its range, and what the message must then say about it.
struct Bad {
  std::function<void()> apply_alone;  ///< defaults with only this field bad, then validate()
  std::string says;                   ///< "field = value" as the message writes it
};

struct Row {
  std::string name;                                  ///< the struct, as its messages begin
  Throws type;
  std::function<std::string()> default_errors;       ///< check() on the defaults
  std::function<std::vector<ars::RangeEntry>()> table;
  std::vector<Bad> bad;                              ///< two fields
  std::function<void()> both_bad;                    ///< both at once, then validate()
};

template <class S>
using Set = std::function<void(S&)>;

/// The row of struct S: `a` and `b` each set one field just outside its range.
template <class S>
Row row(std::string name, Throws type, Set<S> a, std::string says_a, Set<S> b, std::string says_b) {
  const auto run = [](std::vector<Set<S>> sets) {
    return [sets] {
      S s{};
      for (const auto& f : sets) f(s);
      s.validate();
    };
  };
  return {std::move(name),
          type,
          [] {
            ars::RangeCheck rc;
            S{}.check(rc);
            return rc.errors();
          },
          [] { return ars::range_table(S{}); },
          {{run({a}), std::move(says_a)}, {run({b}), std::move(says_b)}},
          run({a, b})};
}

void check_throws(const Row& r, const std::function<void()>& f) {
  if (r.type == Throws::InputError) {
    CHECK_THROWS_AS(f(), ars::InputError);
  } else {
    CHECK_THROWS_AS(f(), std::invalid_argument);
  }
}

namespace c = ars::control;
namespace e = ars::estimation;
namespace o = ars::optim;
namespace p = ars::perception;
namespace pl = ars::planning;
namespace s = ars::sim;
constexpr Throws kInput = Throws::InputError, kInvalid = Throws::InvalidArgument;

std::vector<Row> rows() {
  return {
      // control
      row<c::AbsSettings>("AbsSettings", kInput, [](auto& x) { x.lambda_runaway = 0.991; }, "lambda_runaway = 0.991000",
                          [](auto& x) { x.v_min = 0.09; }, "v_min = 0.090000"),
      row<c::ControlManagerSettings>("ControlManagerSettings", kInput, [](auto& x) { x.deadline = 0.0; }, "deadline = 0.000000",
                                     [](auto& x) { x.event_capacity = 1'000'001; }, "event_capacity = 1000001.000000"),
      row<c::GearSettings>("GearSettings", kInvalid, [](auto& x) { x.max_rear_slip = 1.01; }, "max_rear_slip = 1.010000",
                           [](auto& x) { x.min_shift_interval = -0.01; }, "min_shift_interval = -0.010000"),
      row<c::LongitudinalSettings>("LongitudinalSettings", kInvalid, [](auto& x) { x.throttle.i_limit = 1.01; },
                                   "throttle.i_limit = 1.010000", [](auto& x) { x.deadband = -0.01; }, "deadband = -0.010000"),
      row<c::LmpcSettings>("LmpcSettings", kInput, [](auto& x) { x.horizon = 201; }, "horizon = 201.000000",
                           [](auto& x) { x.qp.feasibility_tol = 0.011; }, "qp.feasibility_tol = 0.011000"),
      row<c::MppiSettings>("MppiSettings", kInvalid, [](auto& x) { x.threads = 65; }, "threads = 65.000000",
                           [](auto& x) { x.sigma[3] = 0.0; }, "sigma.3 = 0.000000"),
      row<c::RaceCostSettings>("RaceCostSettings", kInvalid, [](auto& x) { x.slip_ratio_max = 1.01; }, "slip_ratio_max = 1.010000",
                               [](auto& x) { x.w_rate[2] = -1e-3; }, "w_rate.2 = -0.001000"),
      row<c::KinematicMppiModelSettings>("KinematicMppiModelSettings", kInvalid, [](auto& x) { x.lf = 0.049; }, "lf = 0.049000",
                                         [](auto& x) { x.accel_max = 100.5; }, "accel_max = 100.500000"),
      row<c::DynamicMppiModelSettings>("DynamicMppiModelSettings", kInvalid, [](auto& x) { x.throttle_max = 1.01; },
                                       "throttle_max = 1.010000", [](auto& x) { x.brake_max = -1.0; }, "brake_max = -1.000000"),
      row<c::PathSegmentSettings>("PathSegmentSettings", kInput, [](auto& x) { x.step = 0.0009; }, "step = 0.000900",
                                  [](auto& x) { x.behind = 1000.5; }, "behind = 1000.500000"),
      row<c::PurePursuitSettings>("PurePursuitSettings", kInvalid, [](auto& x) { x.delta_max = 1.51; }, "delta_max = 1.510000",
                                  [](auto& x) { x.wheelbase = 0.09; }, "wheelbase = 0.090000"),
      // optim
      row<o::QpSettings>("QpSettings", kInput, [](auto& x) { x.max_iterations = -1; }, "max_iterations = -1.000000",
                         [](auto& x) { x.kkt_check_tol = 1.01; }, "kkt_check_tol = 1.010000"),
      row<o::BandedIpmSettings>("BandedIpmSettings", kInvalid, [](auto& x) { x.max_iterations = 0; }, "max_iterations = 0.000000",
                                [](auto& x) { x.step_frac = 1.0; }, "step_frac = 1.000000"),
      // estimation
      row<e::EskfSettings<double>>("EskfSettings", kInput, [](auto& x) { x.gnss_bias_sigma[2] = 0.0; }, "gnss_bias_sigma.2 = 0.000000",
                                   [](auto& x) { x.imq_heading.c = 1001.0; }, "imq_heading.c = 1001.000000"),
      row<e::ImqSettings<double>>("ImqSettings", kInput, [](auto& x) { x.c = 0.0; }, "c = 0.000000",
                                  [](auto& x) { x.c = 1e3 + 1.0; }, "c = 1001.000000"),
      row<e::FailoverSettings>("FailoverSettings", kInput, [](auto& x) { x.takeover_after = 0.0; }, "takeover_after = 0.000000",
                               [](auto& x) { x.inflation = 0.99; }, "inflation = 0.990000"),
      row<e::GripEstimatorSettings>("GripEstimatorSettings", kInput, [](auto& x) { x.min_excitation = 0.049; },
                                    "min_excitation = 0.049000", [](auto& x) { x.floor = 1.01; }, "floor = 1.010000"),
      row<e::LocalizerSettings<3>>("LocalizerSettings", kInput, [](auto& x) { x.smoother.tau = 0.0; }, "smoother.tau = 0.000000",
                                   [](auto& x) { x.gnss_lever_arms[1] = Eigen::Vector3d(0.0, 10.5, 0.0); },
                                   "|gnss_lever_arms.1| = 10.500000"),
      row<e::OutputSmootherSettings>("OutputSmootherSettings", kInput, [](auto& x) { x.max_rate_pos = 0.0; },
                                     "max_rate_pos = 0.000000", [](auto& x) { x.max_rate_yaw = 10.5; }, "max_rate_yaw = 10.500000"),
      row<e::WheelOdometrySettings<double>>("WheelOdometrySettings", kInput, [](auto& x) { x.mass = 0.5; }, "mass = 0.500000",
                                            [](auto& x) { x.std_vx_rel = -0.01; }, "std_vx_rel = -0.010000"),
      row<e::WheelScaleSettings>("WheelScaleSettings", kInput, [](auto& x) { x.max_deviation = 0.51; },
                                 "max_deviation = 0.510000", [](auto& x) { x.min_speed = 0.0; }, "min_speed = 0.000000"),
      row<e::UkfSettings>("UkfSettings", kInput, [](auto& x) { x.alpha = 0.0; }, "alpha = 0.000000",
                          [](auto& x) { x.kappa = 100.5; }, "kappa = 100.500000"),
      row<e::ImuFusion<double, 3>::Settings>("ImuFusion::Settings", kInput, [](auto& x) { x.max_age = 0.0; }, "max_age = 0.000000",
                                             [](auto& x) { x.max_age = 1.01; }, "max_age = 1.010000"),
      // perception
      row<p::DbscanSettings>("DbscanSettings", kInput, [](auto& x) { x.min_points = 0; }, "min_points = 0.000000",
                             [](auto& x) { x.scale[1] = 0.0; }, "scale.1 = 0.000000"),
      row<p::PipelineSettings>("PipelineSettings", kInput, [](auto& x) { x.quality.min_existence_probability = 1.01; },
                               "quality.min_existence_probability = 1.010000", [](auto& x) { x.dbscan.eps = 0.0; },
                               "dbscan.eps = 0.000000"),
      row<p::TrackerSettings>("TrackerSettings", kInput, [](auto& x) { x.velocity_window = 17; }, "velocity_window = 17.000000",
                              [](auto& x) { x.gate_distance = 0.09; }, "gate_distance = 0.090000"),
      // planning
      row<pl::MinCurvatureSettings>("MinCurvatureSettings", kInput, [](auto& x) { x.band_tol = 0.51; }, "band_tol = 0.510000",
                                    [](auto& x) { x.reference.smoothing_length = -0.01; },
                                    "reference.smoothing_length = -0.010000"),
      row<pl::ReferenceSettings>("ReferenceSettings", kInput, [](auto& x) { x.step_prep = 100.5; }, "step_prep = 100.500000",
                                 [](auto& x) { x.smoothing_length = 1000.5; }, "smoothing_length = 1000.500000"),
      row<pl::ParallelLineSettings>("ParallelLineSettings", kInput, [](auto& x) { x.step = 0.49; }, "step = 0.490000",
                                    [](auto& x) { x.inside_offset = -0.01; }, "inside_offset = -0.010000"),
      row<pl::TrajectoryReadSettings>("TrajectoryReadSettings", kInput, [](auto& x) { x.max_rows = 3; }, "max_rows = 3.000000",
                                      [](auto& x) { x.spacing_tolerance = 1.01; }, "spacing_tolerance = 1.010000"),
      row<pl::SpeedProfileSettings>("SpeedProfileSettings", kInput, [](auto& x) { x.ax_min = 0.0; }, "ax_min = 0.000000",
                                    [](auto& x) { x.v_max = 250.5; }, "v_max = 250.500000"),
      row<pl::VelocityProfileSettings>("VelocityProfileSettings", kInput, [](auto& x) { x.ggv.exponent = 0.99; },
                                       "ggv.exponent = 0.990000", [](auto& x) { x.ggv.ay_max.y[0] = -1e4 - 1.0; },
                                       "ggv.ay_max.y.0 = -10001.000000"),
      // sim
      row<s::RadarModelSettings>("RadarModelSettings", kInput, [](auto& x) { x.ghost_probability = 1.01; },
                                 "ghost_probability = 1.010000", [](auto& x) { x.rate_hz = 0.09; }, "rate_hz = 0.090000"),
      row<s::RadarPerceptionSettings>("RadarPerceptionSettings", kInput, [](auto& x) { x.tracker.confirm_hits = 0; },
                                      "tracker.confirm_hits = 0.000000", [](auto& x) { x.match_distance = 0.09; },
                                      "match_distance = 0.090000"),
      row<s::RaceDriverSettings>("RaceDriverSettings", kInput, [](auto& x) { x.tc_band = 10.5; }, "tc_band = 10.500000",
                                 [](auto& x) { x.lmpc_settings.r_u = 0.0; }, "lmpc_settings.r_u = 0.000000"),
      // core
      row<ars::NumericCsvSettings>("NumericCsvSettings", kInput, [](auto& x) { x.max_rows = 0; }, "max_rows = 0.000000",
                                   [](auto& x) { x.max_line_length = 15; }, "max_line_length = 15.000000"),
  };
}

}  // namespace settings_tables

TEST_CASE("every Settings struct: one range table, its defaults inside it, every failure named", "[core][settings]") {
  using namespace settings_tables;
  using Catch::Matchers::Contains;
  using Catch::Matchers::StartsWith;
  const std::vector<Row> all = rows();
  CHECK(all.size() == 36);
  for (const Row& r : all) {
    INFO(r.name);
    // (a) the defaults are inside the table.
    CHECK(r.default_errors() == "");
    // (b) the table lists named entries with lo <= hi.
    const std::vector<ars::RangeEntry> table = r.table();
    CHECK_FALSE(table.empty());
    for (const ars::RangeEntry& en : table) {
      INFO(en.name);
      CHECK_FALSE(en.name.empty());
      CHECK(en.lo <= en.hi);
    }
    // (c) one field at a time, then both: the struct's type, its name first, each field's value.
    for (const Bad& b : r.bad) {
      INFO(b.says);
      check_throws(r, b.apply_alone);
      CHECK_THROWS_WITH(b.apply_alone(), StartsWith(r.name + ": ") && Contains(b.says + " is outside ["));
    }
    // A struct of one numeric field sets it twice: only the second value is left to name.
    const auto field = [](const std::string& says) { return says.substr(0, says.find(" = ")); };
    const std::string first = field(r.bad[0].says) == field(r.bad[1].says) ? r.bad[1].says : r.bad[0].says;
    check_throws(r, r.both_bad);
    CHECK_THROWS_WITH(r.both_bad(), StartsWith(r.name + ": ") && Contains(first) && Contains(r.bad[1].says));
  }
}

TEST_CASE("cross-field conditions of the tables are failures named by both fields", "[core][settings]") {
  using Catch::Matchers::Contains;
  ars::control::PurePursuitSettings pp;
  pp.lookahead_min = 90.0;  // above lookahead_max = 80: std::clamp's bounds would be inverted
  CHECK_THROWS_WITH(pp.validate(), Contains("lookahead_min = 90.000000 m is above lookahead_max = 80.000000 m"));
  ars::control::GearSettings g;
  g.downshift_rpm = 8000.0;
  CHECK_THROWS_WITH(g.validate(), Contains("downshift_rpm = 8000.000000 must be below upshift_rpm"));
  ars::control::MppiSettings m;
  m.control_dt = 2.0 * m.dt * m.horizon;
  CHECK_THROWS_WITH(m.validate(), Contains("control_dt = ") && Contains("dt * (horizon - 1)"));
  // A model with fewer inputs ignores the sigma entries past its count.
  m = {};
  m.sigma[2] = 0.0;
  CHECK_THROWS(m.validate());
  CHECK_NOTHROW(m.validate(2));
  ars::estimation::UkfSettings u;
  u.kappa = -4.0;  // alpha^2 (n + kappa) = 0 for a 4-state filter
  CHECK_NOTHROW(u.validate());
  CHECK_THROWS_WITH(u.validate(4), Contains("alpha^2 (n + kappa) = 0.000000 must be > 0 for n = 4"));
  ars::control::AbsSettings a;
  a.lambda_target = 0.3;  // above lambda_runaway = 0.25
  CHECK_THROWS_WITH(a.validate(), Contains("lambda_target = 0.300000 must be in (0, lambda_runaway = 0.250000)"));
  ars::sim::RaceDriverSettings d;
  d.grip_urgent = 0.01;  // below grip_tolerance = 0.03
  CHECK_THROWS_WITH(d.validate(), Contains("grip_urgent = 0.010000 is below grip_tolerance = 0.030000"));
  ars::sim::RadarModelSettings rm;
  rm.target_points_max = 2;  // below target_points_min = 5
  CHECK_THROWS_WITH(rm.validate(), Contains("target_points_max = 2 is below target_points_min = 5"));
}
