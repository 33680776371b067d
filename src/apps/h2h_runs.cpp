// Head-to-head module of the scenario tool (kind "h2h", issue 13): the ego races opponents with
// the whole ARS2/ARS3 layer in the loop, on what the car would have and nothing else:
//   ESKF estimate -> radar detections -> tracker -> opponents in the Frenet frame of the ego's
//   line -> behaviour planner (Follow / Attack / Defend / Stop) -> ACC on the leader ->
//   opponent prediction -> Frenet planner (20 Hz) -> offset path + speed -> race driver.
// The ground truth scores the run (passes, clearances, collisions, time behind a car) and
// feeds nothing else.
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "ars/control/acc.hpp"
#include "ars/core/error.hpp"
#include "ars/perception/prediction.hpp"
#include "ars/planning/behaviour.hpp"
#include "ars/planning/frenet.hpp"
#include "ars/planning/offset_path.hpp"
#include "ars/planning/pass_zones.hpp"
#include "ars/sim/lidar_perception.hpp"
#include "ars/sim/radar.hpp"
#include "scenario_runner.hpp"

namespace ars::apps {

namespace {

/// Truth-side scoring of one opponent: progress relative to the ego along the centreline.
struct OppScore {
  double rel = 0.0;     ///< [m] opponent minus ego, accumulated (not wrapped)
  double s_prev = 0.0;  ///< [m] its centreline s at the last tick
  bool ahead = false;
};

}  // namespace

/// Params of kind "h2h" (all optional): attack [0/1] race control's permission; pass_offset [m]
/// the passing line's offset from the ego's line; acc_d0, acc_k_d, acc_tau the ACC; lat_margin,
/// lon_margin [m] the planner's safety box; plan_rate_hz; n_lateral, n_time, n_speed the
/// candidate grid. The rest: the race driver's and the estimator's knobs.
RunResult run_h2h(const sim::Scenario& sc) {
  const bool attack = param(sc, "attack", 1.0) != 0.0;
  const double d_pass = param(sc, "pass_offset", 4.5);
  const double plan_rate = param(sc, "plan_rate_hz", 20.0);
  const bool profile_prediction = param(sc, "profile_prediction", 0.0) != 0.0;
  const bool fallback_hold = param(sc, "fallback_hold", 0.0) != 0.0;
  const bool off_line_cap = param(sc, "off_line_cap", 0.0) != 0.0;
  const bool acc_tyre_limit = param(sc, "acc_tyre_limit", 0.0) != 0.0;
  control::AccSettings acc_s;
  acc_s.d0 = param(sc, "acc_d0", acc_s.d0);
  acc_s.k_d = param(sc, "acc_k_d", acc_s.k_d);
  acc_s.tau_des = param(sc, "acc_tau", acc_s.tau_des);
  auto ctx = prepare_race(sc);
  const track::Track& ref = ctx->path();
  const model::VehicleParams& p = ctx->model.params();
  planning::FrenetSettings fs;
  fs.set_limits(profile_limits(sc, p));
  fs.v_max = sc.vmax_kph / 3.6;
  fs.ego_length = p.length;
  fs.ego_width = p.width;
  // The steering's reach, with 10 % left for the lateral controller's corrections (steer_share;
  // 0.8, room for the fronts' peak slip of 0.08 rad of the 0.28 rad lock too, measured no
  // different over 100 sweep seeds).
  fs.kappa_max = param(sc, "steer_share", 0.9) * std::tan(p.steering.delta_max) / p.wheelbase();
  // The profile and the planner sample the line's curvature differently (2 m stations against
  // the planner's cache and the Werling conversion); 3 % over the profile's diagram keeps a
  // candidate on the line itself from failing on that difference. The diagram is at the
  // scenario's grip margin already (0.9 for the head-to-head runs).
  fs.grip_share = 1.03;
  // lane_change_share 0.9 (93 % of the diagram in a lane change) cost the road course's sweep
  // seeds as many runs as it saved: off by default.
  fs.lane_change_share = param(sc, "lane_change_share", 1.0);
  fs.lat_margin = param(sc, "lat_margin", 2.0);
  fs.lon_margin = param(sc, "lon_margin", 10.0);
  fs.n_lateral = static_cast<int>(param(sc, "n_lateral", fs.n_lateral));
  fs.n_time = static_cast<int>(param(sc, "n_time", fs.n_time));
  fs.n_speed = static_cast<int>(param(sc, "n_speed", fs.n_speed));
  planning::BehaviourSettings bs;
  bs.attack_gap = std::max(bs.attack_gap, acc_s.d0 + 40.0);
  bs.attack_exit_gap = bs.attack_gap + 30.0;
  // The stretches where the passing line is slower than the racing line, or beyond the
  // steering: a pass must be over before the next (planning/pass_zones.hpp). 0: no zones.
  planning::PassZoneSettings zs;
  zs.slow_share = param(sc, "pass_zone_share", zs.slow_share);
  zs.kappa_max = fs.kappa_max;
  zs.lane_change_use = param(sc, "lane_change_use", zs.lane_change_use);
  const bool pass_zones_on = param(sc, "pass_zones", 0.0) != 0.0;
  // Only the lane-change rule of the zones (PassZones::lane_change_ok): no move out or back where
  // the racing line already uses more than lane_change_use of the side grip.
  const bool lane_change_rule = pass_zones_on || param(sc, "lane_change_rule", 0.0) != 0.0;
  const bool pass_line_cap = param(sc, "pass_line_cap", 0.0) != 0.0;
  try {
    acc_s.validate();
    fs.validate();
    bs.validate();
    zs.validate();
  } catch (const std::exception& e) {
    throw InputError("scenario '" + sc.name + "': " + e.what());
  }
  EstimatorBundle est;
  if (sc.estimator) est = attach_estimator(*ctx);
  sim::RadarPerceptionSettings ps;
  ps.radar.seed = sc.seed * 7919 + 17;
  // ARS3's perception: the three LiDARs' boxes in the radars' tracker. The two radars look
  // fore and aft (+-60 deg each); a car alongside is seen by the LiDARs alone.
  const bool use_lidar = param(sc, "lidar", 0.0) != 0.0;
  sim::LidarPerceptionSettings ls;
  ls.lidar.seed = sc.seed * 7919 + 29;
  ls.lidar.lines = static_cast<int>(param(sc, "lidar_lines", ls.lidar.lines));
  ls.lidar.columns = static_cast<int>(param(sc, "lidar_columns", ls.lidar.columns));
  PerceptionBundle per = use_lidar ? attach_perception(*ctx, ps, bool(est.filter), ls, sc.t_max)
                                   : attach_perception(*ctx, ps, bool(est.filter));
  planning::OffsetPath<track::Track> path(ref, 0.0);
  DriverBundle inner = make_race_driver(*ctx, path);
  auto planner = std::make_unique<planning::FrenetPlanner<track::Track>>(ref, fs);
  auto plan = std::make_unique<planning::FrenetTrajectory>();  // the one being driven
  planning::BehaviourPlanner behaviour(bs);
  // The passing line's own profile (its curvature, the racing line's g-g-v diagram): the speed
  // the car may carry there, which on the inside of a turn is below the racing line's.
  // The mirror line's too, for pass_line_cap: an attack explores the track's width, either side.
  // Built only for the knobs that use them.
  const planning::VelocityProfileSettings limits = profile_limits(sc, p);
  const auto offset_profile = [&](bool wanted, double d) {
    return wanted ? planning::line_speed_profile(planning::OffsetPath<track::Track>(ref, d), limits) : planning::SpeedProfile{};
  };
  const planning::SpeedProfile pass_profile = offset_profile(pass_zones_on || pass_line_cap, d_pass);
  const planning::SpeedProfile mirror_profile = offset_profile(pass_line_cap, -d_pass);
  planning::PassZones zones;
  if (pass_zones_on) zones = planning::PassZones(ref, ctx->line_profile, pass_profile, limits, zs);
  else if (lane_change_rule) zones = planning::PassZones(ref, ctx->line_profile, ctx->line_profile, limits, zs);
  control::Acc acc(acc_s);
  acc.reset(sc.start_speed_kph / 3.6);
  planning::RaceControl rc;
  rc.attack_allowed = attack;
  perception::PredictionSettings pred_s;
  pred_s.horizon = fs.horizon;
  std::vector<perception::Prediction> preds(planning::FrenetSettings::kMaxOpponents);
  perception::Prediction coast;  // a coasting track's motion since its last detection
  const auto v_line_at = [&](double si) { return ctx->line_profile.speed_at(ref.wrap_s(si), ref.length()); };
  std::vector<planning::OpponentFrenet> cars;
  cars.reserve(planning::FrenetSettings::kMaxOpponents);
  const double L = ref.length(), v_cap = sc.vmax_kph / 3.6, dt_plan = 1.0 / plan_rate;
  double t_next_plan = 0.0, t_plan = 0.0, v_des = sc.start_speed_kph / 3.6;
  bool have_plan = false, fallback = false, plan_for_traffic = false, plan_off_line = false;
  long plans = 0, fallbacks = 0, checked = 0, reduced = 0;
  double time_behind = 0.0, t_prev = 0.0;
  std::optional<double> s_hint;
  sim::EgoObservation truth;
  planning::BehaviourDecision dec;
  struct Memory {
    int id = -1;
    double t = 0.0, s = 0.0, d = 0.0, v = 0.0;  ///< the track's last measured Frenet state
  };
  std::array<Memory, 64> memory{};
  constexpr double kFreshUpdate = 0.15;  // [s] three radar frames
  const auto plan_at = [&](double tau) -> const planning::FrenetPoint& {
    const int k = std::clamp(static_cast<int>(std::lround(tau / fs.dt)), 0, plan->n - 1);
    return plan->points[std::size_t(k)];
  };
  constexpr double kReinitOffset = 1.0;  // [m] off the plan by more: replan from the car
  constexpr double kReinitSpeed = 2.0;   // [m/s]
  constexpr double kCapPreview = 0.3;    // [s]
  // A plan leaves the line where its offset passes kOffLine [m] anywhere: its speeds, not the
  // line's profile, are for that path.
  constexpr double kOffLine = 0.5;
  constexpr double kLaneChangeBegun = 0.5;  // [m] the driven plan ends this close to the goal offset
  const auto off_line = [](const planning::FrenetTrajectory& tr) {
    for (int i = 0; i < tr.n; ++i)
      if (std::abs(tr.points[std::size_t(i)].d) > kOffLine) return true;
    return false;
  };
  constexpr double kFallbackRange = 60.0;  // [m]
  constexpr double kFallbackDecel = 6.0;   // [m/s^2], about half the tyres' braking
  double fallback_t = -1.0, fallback_cap = 0.0;  // [s] the last tick in fallback (-1: none), [m/s] its ramp
  // The braking the tyres have left where the car is, for what slows it on top of the profile
  // (the ACC, the fallback): the least over the next half second of its line, on the g-g-v of
  // the plan it drives (RoadPoint::braking_limit, at the driver's grip scale). The profile's own
  // braking zones respect the ellipse already; a car ahead that slows for the same corner would
  // otherwise bring the ACC's target down at the full rate limit while the tyres corner, and
  // the rear lets go (seeds 61 and 127 of the sweep spun so). At least kMinBraking: drag and
  // rolling resistance alone give about that at speed.
  constexpr double kMinBraking = 1.0;  // [m/s^2]
  planning::VelocityProfileSettings grip_limits = profile_limits(sc, p);
  double grip_limits_scale = 1.0;
  const auto braking_left = [&](double s, double v) {
    if (const double gs = inner.grip_scale(); gs != grip_limits_scale) {
      grip_limits = profile_limits(sc, p, gs);
      grip_limits_scale = gs;
    }
    double a = std::numeric_limits<double>::infinity();
    for (int i = 0; i <= 2; ++i) {
      const double si = s + 0.25 * v * i;
      a = std::min(a, planning::RoadPoint(path.curvature(si), path.bank(si)).braking_limit(grip_limits, v));
    }
    return std::max(a, kMinBraking);
  };
  const double in_the_way = 0.5 * (fs.ego_width + fs.opp_width) + fs.lat_margin;  // [m] centre to centre
  // With safe_gap, a safety envelope under the plan (control::safe_following_speed): the speed
  // from which the car stops behind any car wholly ahead in its path, whatever that car does
  // within lead_decel. The plan's collision check sees predictions; this sees the gap. Measured
  // on the sweep's hardest seeds it does not pay: by the time a merge puts a car in the path the
  // brakes are at their limit already, and the prediction on the profile (profile_prediction)
  // is what keeps the plan from such merges. Off by default.
  const bool safe_gap_on = param(sc, "safe_gap", 0.0) != 0.0;
  control::SafeGapSettings safe_s;
  safe_s.min_gap = param(sc, "safe_min_gap", 3.0);
  safe_s.reaction = 0.1;  // the 0.04 s actuation latency, a control cycle, the cars' 20 Hz refresh
  // A car in the path: within the two footprints' half widths and kPathMargin [m] of the ego's
  // offset now, or of the plan's at a time (up to kPathHorizon [s]) when the car is still ahead.
  constexpr double kPathMargin = 0.5, kPathHorizon = 1.5, kSafeRange = 150.0;
  const double in_path_width = 0.5 * (fs.ego_width + fs.opp_width) + kPathMargin;
  double t_cars = 0.0;  // [s] when `cars` was measured
  long dropped_tracks = 0;

  DriverBundle h2h = inner;
  h2h.drive = [&](const sim::EgoObservation& seen) {
    using S = model::DynState;
    per.observe(truth, seen);
    const Eigen::Vector2d p_ego(seen.x[S::X], seen.x[S::Y]);
    const track::FrenetPose fe = ref.project(p_ego, seen.x[S::psi], s_hint);
    s_hint = fe.s;
    const double v = std::hypot(seen.x[S::vx], seen.x[S::vy]);
    const double v_line = std::min(v_cap, ctx->line_profile.speed_at(fe.s, L));
    if (seen.t + 1e-9 >= t_next_plan) {
      t_next_plan += dt_plan;
      // Opponents from the tracker, in the Frenet frame of the ego's line.
      cars.clear();
      t_cars = seen.t;
      int n_pred = 0;
      for (const auto& tr : per.perception->tracker().tracks()) {
        if (!tr.confirmed()) continue;
        if (n_pred >= planning::FrenetSettings::kMaxOpponents) {
          ++dropped_tracks;  // counted in the summary: more cars than the planner holds
          continue;
        }
        const track::FrenetPose ft = ref.project(tr.position(), 0.0);
        const double h = ref.heading(ft.s);
        auto m = perception::frenet_motion(ft.s, ft.d, h, tr.velocity(), tr.acceleration(), tr.ukf.P());
        // A coasting track (no detection lately: beside us, between the radars' fields of view)
        // moves on in the map frame at constant velocity, which leaves a turn by v^2 t^2 / 2R
        // (5 m after 1 s at 48 m/s on LVMS's 232 m). Along the track, from its last measured
        // Frenet state, it stays in its lane and races the line as predicted below.
        Memory& mem = memory[std::size_t(tr.id) % memory.size()];
        if (seen.t - tr.t_update < kFreshUpdate || mem.id != tr.id) {
          mem = {tr.id, seen.t, m.s, m.d, m.v};
        } else {
          perception::FrenetMotion last;
          last.s = mem.s;
          last.v = mem.v;
          if (profile_prediction)
            perception::predict(last, v_line_at, pred_s, coast);
          else
            perception::predict(last, perception::PredictionModel::ConstantSpeed, pred_s, coast);
          const perception::PredictedPoint q = coast.at(seen.t - mem.t);
          m.s = ref.wrap_s(q.s);
          m.d = mem.d;
          m.v = q.v;
          m.a = 0.0;
        }
        cars.push_back({tr.id, ref.wrap_ds(m.s - fe.s), m.d, m.v});
        // Each car races the line at its own pace (the ego's profile): it brakes for the
        // corners. At constant speed, a car braking beside the ego is predicted to pull away
        // (sweep seed 39: the planner merged into it); profile_prediction 0 is that model.
        if (profile_prediction)
          perception::predict(m, v_line_at, pred_s, preds[std::size_t(n_pred++)]);
        else
          perception::predict(m, perception::PredictionModel::ConstantSpeed, pred_s, preds[std::size_t(n_pred++)]);
      }
      const planning::PassRoom room{pass_zones_on ? zones.room_ahead(fe.s) : std::numeric_limits<double>::infinity(),
                                    zones.lane_change_ok(fe.s), !pass_zones_on};
      dec = behaviour.step(seen.t, 0.0, d_pass, v_line, cars, rc, room);
      const control::AccResult a = acc_tyre_limit
                                       ? acc.step(dec.gap, dec.v_lead, v, v_line, dec.has_leader, dt_plan, braking_left(fe.s, v))
                                       : acc.step(dec.gap, dec.v_lead, v, v_line, dec.has_leader, dt_plan);
      // The ACC's rate limits are for closing on a car; without one the profile sets the pace.
      v_des = std::min({dec.has_leader ? a.v_des : v_cap, v_cap, dec.speed_cap});
      // The velocity's direction, not the body's: heading error plus the side-slip angle.
      const double beta = std::atan2(seen.x[S::vy], std::max(seen.x[S::vx], 1.0));
      planning::FrenetStart x0 =
          planning::frenet_start(fe.s, fe.d, fe.heading_error + beta, v, seen.out.ax, ref.curvature(fe.s));
      if (have_plan) {
        // Werling sec. IV: replan from the previous plan where the car tracks it, so the plan
        // does not absorb the tracking error (a plan from the measured offset would follow the
        // car wherever it drifts); from the measurement once the car is off it.
        const planning::FrenetPoint& q = plan_at(seen.t - t_plan);
        if (std::abs(q.d - fe.d) < kReinitOffset) {
          x0.d = q.d;
          x0.d_dot = q.d_dot;
          x0.d_ddot = q.d_ddot;
        }
        if (std::abs(q.s_dot - x0.s_dot) < kReinitSpeed) {
          x0.s_dot = q.s_dot;
          x0.s_ddot = q.s_ddot;
        }
      }
      // Only an attack explores the track's width; otherwise the car keeps its line (or the
      // passing line it is on) and the profile and the ACC set its speed.
      // Where no lane change may begin, the car holds the offset it has (an attack's exploring
      // plan would otherwise swing back across to the passing line there), unless it is moving
      // back toward its line and the room allows that anywhere (the lane-change rule alone).
      // A lane change the plan being driven has begun toward that offset is completed, not
      // frozen half-way alongside a car (sweep seeds 348 and 384: held at 3.1 m beside it into
      // LVMS's first turn, the plan braked at 12.9 m/s^2 there).
      const double d_want = dec.passing_line ? d_pass : 0.0;
      const bool moving_back = std::abs(d_want) < std::abs(x0.d);
      const bool begun = have_plan && std::abs(plan->points[std::size_t(plan->n - 1)].d - d_want) < kLaneChangeBegun;
      const double d_goal = room.lane_change_ok || begun || (moving_back && room.move_back_anywhere) ? d_want : x0.d;
      const planning::FrenetGoal goal{d_goal, v_des, &ctx->line_profile, inner.grip_scale(),
                                      dec.mode == planning::BehaviourMode::Attack && room.lane_change_ok};
      const planning::FrenetResult r = planner->plan(x0, goal, std::span(preds.data(), std::size_t(n_pred)));
      ++plans;
      checked += r.counts.checked;
      fallback = r.status != planning::FrenetStatus::Ok;
      if (!fallback) {
        *plan = planner->trajectory();
        path.set(*plan);
        have_plan = true;
        t_plan = seen.t;
        plan_for_traffic = r.counts.collision > 0;
        plan_off_line = off_line(*plan);
        reduced += r.reduced_margin;
      } else {
        // No candidate clears: slow to the car ahead (below). With fallback_hold the plan
        // being driven is held at the offset it has now (FrenetPlanner::hold): it may be a
        // merge toward a car that turned out slower than predicted. Measured no different over
        // 100 sweep seeds (a hold into a hairpin is as bad as a merge), so off by default.
        ++fallbacks;
        if (have_plan && fallback_hold && planner->hold(*plan, seen.t - t_plan)) {
          *plan = planner->trajectory();
          path.set(*plan);
          t_plan = seen.t;
          plan_off_line = off_line(*plan);
        }
      }
    }
    // The driver's own speed law drives toward v_des on the line's profile; the plan caps it,
    // at its speed a preview ahead, where it slows down for a car (cheaper candidates failed on
    // a collision). Where the tyres alone rule out the faster candidates, the profile brakes
    // for the corner itself. With off_line_cap, also wherever the plan leaves the line: the
    // profile is the line's, and an offset on the inside of a hairpin turns tighter than it
    // (by 1 / (1 - kappa d): 35 % at 4 m in the road course's); it fixed the seed that spun
    // there and cost as many others over 100 seeds, so it is off by default.
    double cap = v_des;
    // Off the racing line toward the passing line, the driver's profile (the racing line's) is
    // too fast wherever the passing line is the inside of a turn: there the cap comes down
    // toward the passing line's own profile, in proportion to the offset (the curvature is
    // linear in it), at the driver's grip (speeds scale with its square root), a preview ahead.
    if (pass_line_cap && d_pass != 0.0) {
      const double s_ahead = fe.s + v * kCapPreview;
      // The larger of the car's offset and the plan's a preview ahead, on the side it is on.
      const double d_plan = have_plan ? plan_at(seen.t - t_plan + kCapPreview).d : fe.d;
      const double d_ahead = std::abs(d_plan) > std::abs(fe.d) ? d_plan : fe.d;
      const double share = std::clamp(d_ahead / d_pass, -1.0, 1.0);
      const planning::SpeedProfile& side = share > 0.0 ? pass_profile : mirror_profile;
      const double v_c = ctx->line_profile.speed_at(s_ahead, L), v_p = side.speed_at(s_ahead, L);
      if (v_p < v_c) cap = std::min(cap, std::sqrt(inner.grip_scale()) * (v_c + std::abs(share) * (v_p - v_c)));
    }
    if (have_plan && ((plan_for_traffic && !fallback && plan->v_end < v_des - 0.5) || (off_line_cap && plan_off_line)))
      cap = std::min(cap, plan_at(seen.t - t_plan + kCapPreview).v);
    // No candidate clears: hold the offsets and slow toward the slowest car just ahead in the
    // way, from the speed the fallback began at, at kFallbackDecel or the braking the tyres have
    // left, whichever is less (a step to its speed would brake at the tyres' limit and, in a
    // turn, slide the car wide into it).
    if (fallback) {
      if (fallback_t < 0.0) {
        fallback_t = seen.t;
        fallback_cap = v;
      }
      double v_car = v_cap;
      for (const auto& c : cars)
        if (c.ds > 0.0 && c.ds < kFallbackRange && std::abs(c.d - fe.d) < in_the_way) v_car = std::min(v_car, c.v);
      // The ramp runs on from the fallback's start whether or not a car is in the way this
      // tick; the cap is never below that car's speed (a car that speeds up lifts it again).
      const double decel = acc_tyre_limit ? std::min(kFallbackDecel, braking_left(fe.s, v)) : kFallbackDecel;
      fallback_cap -= decel * (seen.t - fallback_t);
      if (v_car < v_cap) cap = std::min(cap, std::max(v_car, fallback_cap));
      fallback_t = seen.t;
    } else {
      fallback_t = -1.0;
    }
    if (safe_gap_on) {
      // Both cars at the same braking: the car ahead corners where the ego will, on the same
      // kind of tyres. (The ego's braking left mid-corner, 1-2 m/s^2 at the limit, against a
      // car ahead at 8 asks for a stop from 150 m back: sweep seeds 77 and 155 braked so in the
      // S-bend and spun.)
      const double half_lengths = 0.5 * (fs.ego_length + fs.opp_length), age = seen.t - t_cars;
      for (const auto& c : cars) {
        // Only a car wholly ahead: beside one (the footprints overlapping along the line) the
        // brakes cannot help, and slowing there while the plan moves over puts the ego into it.
        const double ds = c.ds - (v - c.v) * age;  // moved on to now at the speeds measured
        if (!(ds > half_lengths) || ds > kSafeRange) continue;
        bool in_path = std::abs(c.d - fe.d) < in_path_width;
        for (double tau = 0.25; have_plan && !in_path && tau <= kPathHorizon + 1e-9; tau += 0.25)
          in_path = ds - (v - c.v) * tau > half_lengths && std::abs(c.d - plan_at(seen.t - t_plan + tau).d) < in_path_width;
        if (in_path) cap = std::min(cap, control::safe_following_speed(safe_s, ds - half_lengths, c.v));
      }
    }
    inner.set_speed_cap(std::max(cap, 0.0));
    if (dec.has_leader && v_des < v_line - 1.0) time_behind += seen.t - t_prev;
    t_prev = seen.t;
    return inner.drive(seen);
  };

  // Scoring on the truth.
  std::vector<OppScore> score(ctx->sim->opponents().size());
  const auto& specs = ctx->sim->opponent_specs();
  double ego_s_prev = 0.0, ego_travel = 0.0;
  bool first = true;
  int passes = 0;
  double t_first_pass = -1.0, pass_speed = -1.0, laps_at_pass = -1.0;
  double min_clear_t = -1.0, min_clear_lon = 0.0;
  double min_clear = std::numeric_limits<double>::infinity(), min_gap_ahead = std::numeric_limits<double>::infinity();
  const auto monitor = [&](const sim::EgoObservation& o) {
    using S = model::DynState;
    truth = o;
    const double s_e = o.frenet.s;
    const auto& opps = ctx->sim->opponents();
    if (first) {
      for (std::size_t i = 0; i < opps.size(); ++i) {
        score[i].rel = ctx->track.wrap_ds(opps[i].s - s_e);
        score[i].s_prev = opps[i].s;
        score[i].ahead = score[i].rel > 0.0;
      }
      ego_s_prev = s_e;
      first = false;
    }
    const double de = ctx->track.wrap_ds(s_e - ego_s_prev);
    ego_s_prev = s_e;
    ego_travel += de;
    const double v = std::hypot(o.x[S::vx], o.x[S::vy]);
    for (std::size_t i = 0; i < opps.size(); ++i) {
      OppScore& sc_i = score[i];
      sc_i.rel += ctx->track.wrap_ds(opps[i].s - sc_i.s_prev) - de;
      sc_i.s_prev = opps[i].s;
      const double half_l = 0.5 * (p.length + specs[i].length);
      if (sc_i.ahead && sc_i.rel < -half_l) {
        sc_i.ahead = false;
        ++passes;
        if (t_first_pass < 0.0) {
          t_first_pass = o.t;
          pass_speed = v * 3.6;
          laps_at_pass = ego_travel / ctx->track.length();
        }
      } else if (!sc_i.ahead && sc_i.rel > half_l) {
        sc_i.ahead = true;  // it got back ahead (or passed us)
      }
      const double lon_gap = std::abs(sc_i.rel) - half_l;
      const double lat_gap = std::abs(o.frenet.d - specs[i].lateral_offset) - 0.5 * (p.width + specs[i].width);
      if (lon_gap < 10.0 && lat_gap < min_clear) {
        min_clear = lat_gap;
        min_clear_t = o.t;
        min_clear_lon = lon_gap;
      }
      if (sc_i.rel > 0.0 && lat_gap < 0.0) min_gap_ahead = std::min(min_gap_ahead, sc_i.rel);
    }
  };
  RunResult r = drive_race(*ctx, h2h, est, monitor);
  Summary& s = r.summary;
  s.set("ego_travel_m", ego_travel);
  s.set_int("passes", passes);
  s.set("time_to_pass_s", t_first_pass);
  s.set("pass_speed_kph", pass_speed);
  s.set("laps_at_first_pass", laps_at_pass);
  s.set("min_clearance_m", min_clear);  // null: never alongside
  s.set("min_clearance_t_s", min_clear_t);
  s.set("min_clearance_lon_gap_m", min_clear_lon);
  s.set("min_gap_m", min_gap_ahead);    // centre to centre behind a car on our line; null: never
  s.set("time_behind_s", time_behind);
  s.set_int("plans", plans);
  s.set_int("plan_fallbacks", fallbacks);
  s.set_int("plans_reduced_margin", reduced);
  s.set_int("tracks_beyond_planner", dropped_tracks);
  s.set("plan_checked_mean", plans > 0 ? double(checked) / double(plans) : 0.0);
  s.set_int("behaviour_transitions", static_cast<long long>(behaviour.transitions()));
  // With the lane-change rule alone the zones are built for lane_change_ok only: none reported.
  s.set_int("pass_zones", pass_zones_on ? zones.zones() : 0);
  s.set("pass_zone_length_m", pass_zones_on ? zones.zone_length() : 0.0);
  s.set("no_lane_change_m", zones.busy_length());
  std::ostringstream log;
  log << "[";
  for (std::size_t k = 0; k < behaviour.logged(); ++k) {
    const planning::BehaviourTransition& t = behaviour.transition(k);
    log << (k ? "," : "") << "{\"t\":" << json_number(t.t) << ",\"from\":\"" << planning::to_string(t.from)
        << "\",\"to\":\"" << planning::to_string(t.to) << "\",\"reason\":\"" << t.reason << "\"}";
  }
  log << "]";
  s.set_json("transitions", log.str());
  return r;
}

std::vector<ScenarioModule> h2h_modules() {
  ScenarioModule m;
  m.kind = "h2h";
  m.run = run_h2h;
  m.params = driver_params({{"attack", 0.0, 1.0, "", "race control allows passing", ParamType::Flag},
                            {"pass_offset", -20.0, 20.0, "m", "the passing line's offset from the ego's line, left positive"},
                            {"plan_rate_hz", 1.0, 100.0, "Hz", "Frenet planner rate"},
                            {"acc_d0", 1.0, 500.0, "m", "ACC target separation"},
                            {"acc_k_d", 0.01, 5.0, "1/s", "ACC gap gain"},
                            {"acc_tau", 0.0, 5.0, "s", "ACC time gap"},
                            {"lat_margin", 0.0, 20.0, "m", "planner safety box around an opponent, sideways"},
                            {"lon_margin", 0.0, 200.0, "m", "planner safety box, fore and aft"},
                            {"lane_change_share", 0.05, 1.0, "", "planner's share of its grip in a lane change"},
                            {"steer_share", 0.3, 1.0, "", "planner's path curvature, share of the steering lock's"},
                            {"profile_prediction", 0.0, 1.0, "", "predict cars on the line's profile (0: constant speed)", ParamType::Flag},
                            {"fallback_hold", 0.0, 1.0, "", "hold the offset when no candidate clears", ParamType::Flag},
                            {"off_line_cap", 0.0, 1.0, "", "cap the speed by the plan wherever it leaves the line", ParamType::Flag},
                            {"acc_tyre_limit", 0.0, 1.0, "", "the ACC and the fallback brake within the tyres' remaining braking", ParamType::Flag},
                            {"pass_zones", 0.0, 1.0, "", "no pass that would end side by side where the passing line is slower", ParamType::Flag},
                            {"pass_zone_share", 0.5, 1.0, "", "a zone: the passing line below this share of the racing line's speed"},
                            {"safe_gap", 0.0, 1.0, "", "never faster than the speed that stops behind a car ahead in the path", ParamType::Flag},
                            {"safe_min_gap", 0.0, 50.0, "m", "the safety envelope's bumper gap left at a stop"},
                            {"lane_change_rule", 0.0, 1.0, "", "the zones' lane-change rule alone (no pass zones)", ParamType::Flag},
                            {"lane_change_use", 0.1, 1.0, "", "no lane change where the racing line uses more of the side grip"},
                            {"pass_line_cap", 0.0, 1.0, "", "toward the passing line, cap the speed by its own profile", ParamType::Flag},
                            {"lidar", 0.0, 1.0, "", "the three LiDARs' boxes fused into the radars' tracker (ARS3)", ParamType::Flag},
                            {"lidar_lines", 2.0, 4096.0, "", "LiDAR scan lines per sensor", ParamType::Integer},
                            {"lidar_columns", 2.0, 20000.0, "", "LiDAR columns per sweep", ParamType::Integer},
                            {"n_lateral", 1.0, 64.0, "", "planner end offsets", ParamType::Integer},
                            {"n_time", 1.0, 16.0, "", "planner durations", ParamType::Integer},
                            {"n_speed", 1.0, 64.0, "", "planner end speeds", ParamType::Integer}});
  for (const sim::ParamSpec& p : estimation_params()) m.params.push_back(p);
  const auto h2h = [](std::string name, std::string description, std::string track, double vmax_kph, double start_kph,
                      double s0, double scale) {
    // One lap: the pass is due within it (the sweep runs two, sweep.cpp).
    sim::Scenario s = make_scenario(std::move(name), std::move(description), std::move(track), 1, vmax_kph);
    s.kind = "h2h";
    s.line = "centre";
    s.estimator = true;
    s.grip_margin = 0.9;    // the tyres' own limits at 90 %, as the time trials plan at 97 %
    s.controller = "lmpc";  // pure pursuit drifts 1 m off a line at 220 km/h; the plan needs it held
    s.start_speed_kph = start_kph;
    // The lap behind a car at 0.7 of the line's pace, should the pass not come, and the start
    // (the sweep sets its own for two laps).
    s.t_max = (s.track == "road" ? 125.0 : 38.0) / 0.7 + 30.0;
    sim::OpponentSpec o;
    o.name = "leader";
    o.s0 = s0;
    o.lateral_offset = 0.0;
    o.speed_scale = scale;
    s.opponents = {o};
    // The racing longitudinal law (ABS, traction control at the slip peak), not the radar
    // scenarios' cautious one: braking for a car in a banked turn must keep the side grip. Grip
    // adaptation as in the time trials: the sweep's plants are unknown.
    s.params = grip_adaptive_params();
    // Behind the ACC's leader, or under any cap, the brakes bite 0.1 s before the profile's
    // braking curve falls below the cap instead of 0.06 s after it (LongitudinalSettings::
    // cap_handover): joined late, the curve planned at 0.9 of the tyres leaves the car above it
    // into the turn-in, where the sweep's seeds 61 and 127 spun on a trail-braked entry.
    s.params["cap_handover"] = 0.1;
    // The grip plan steps down once the estimate is 1 % below it, not 3 % (the time trials'
    // hysteresis): following or alongside, the car cannot pick its line or its braking point, and
    // the sweep's first-left-hander runs drove a 0.92 plan on plants of 0.905-0.917. Seeds
    // 1-400: 384 clean against 378 (10 fixed, 4 broken; docs/planning.md, session 16).
    s.params["grip_tolerance"] = 0.01;
    // Session 17 (docs/planning.md), seeds 1-200 of the sweep 190 -> 198 clean:
    // - ARS3's LiDARs in the tracker: the radars look fore and aft, and a car beside the ego was
    //   lost after 3 s of coasting and merged into (seeds 8, 185). 16 lines of 150 columns, an
    //   eighth of the 32 x 300 default, see a car alongside; the radars see far ahead. Twice the
    //   radar-only run's cost, against 4.5 x at 32 x 300.
    s.params["lidar"] = 1.0;
    s.params["lidar_lines"] = 16.0;
    s.params["lidar_columns"] = 150.0;
    // - No attack begun where the line already asks the tyres for over 80 % of their side grip
    //   (seeds 97, 173, 179: a lane change to the inside of the first left-hander on a weak
    //   plant); the move back is allowed anywhere.
    s.params["lane_change_rule"] = 1.0;
    // - The cars predicted on the line's profile at their own pace: at constant speed a car
    //   braking for a corner is predicted to pull away, and the plan merged in behind it there
    //   (seeds 67, 73, 89, 117, 153).
    s.params["profile_prediction"] = 1.0;
    return s;
  };
  m.scenarios.push_back(h2h("h2h_pass_lvms", "Attack allowed: pass a car at 0.9 x the ego's speed on the parallel line, LVMS",
                            "lvms", 240.0, 210.0, 120.0, 0.9));
  m.scenarios.push_back(h2h("h2h_pass_road", "Attack allowed: the Frenet planner passes a car at 0.8 x speed on the road course",
                            "road", 195.0, 120.0, 100.0, 0.8));
  return {m};
}

}  // namespace ars::apps
