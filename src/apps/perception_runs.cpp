// Perception module of the scenario tool: radar opponent tracking experiments (issue:
// perception). With `estimator: true` (the built-in radar scenarios) the ESKF of the estimation
// module runs in the loop and both the race driver (pure pursuit) and the perception see the
// ego estimate; the simulated front and rear ARS548 radars, the detection pipeline and the UKF
// tracker run as a 20 Hz task, and the run reports the tracking errors against the opponents'
// true states (the ground truth is used for nothing else).
#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <string>

#include "ars/control/acc.hpp"
#include "ars/perception/prediction.hpp"
#include "ars/core/error.hpp"
#include "ars/sim/lidar_perception.hpp"
#include "ars/sim/radar.hpp"
#include "ars/track/embedded.hpp"
#include "scenario_runner.hpp"

namespace ars::apps {

namespace {

/// attach_perception with the LiDARs whose boxes the tracker takes (their fields of view).
PerceptionBundle attach_perception_with(RaceContext& ctx, const sim::RadarPerceptionSettings& ps, bool on_estimate,
                                        std::vector<perception::LidarFov> lidars);

/// [m] arc length where the track's tightest corner begins (first |kappa| within 20 % of the
/// maximum), e.g. the 15 m hairpin of the embedded road course.
double tightest_corner_s(const track::Track& trk) {
  double kmax = 0.0;
  for (double s = 0.0; s < trk.length(); s += 1.0) kmax = std::max(kmax, std::abs(trk.curvature(s)));
  for (double s = 0.0; s < trk.length(); s += 1.0)
    if (std::abs(trk.curvature(s)) >= 0.8 * kmax) return s;
  return 0.0;
}

/// Scenario params of kind "radar" (all optional):
///   start_before_tightest [m]: place the ego car this far before the tightest corner and read
///     the opponents' s0 relative to the ego car;
///   ghost_probability [-], false_alarm_mean [-], wall_points [-]: radar model overrides;
///   acc [0/1]: follow the car ahead on the ego's line with the ACC (control/acc.hpp), its leader
///     taken from the radar tracker; acc_d0 [m], acc_k_d [1/s], acc_tau [s]: its settings;
///     settle_s [s]: the gap error is scored from this time on;
///   lidar [0/1]: the three LiDARs, their detector and the fusion of their boxes into the same
///     tracker (sim/lidar_perception.hpp), with a radar-only reference tracker beside it whose
///     figures the run reports under radar_only_*; lidar_lines, lidar_columns: the scan pattern.
RunResult run_radar(const sim::Scenario& sc_in) {
  sim::Scenario sc = sc_in;
  double start_before = -1.0, settle_s = 20.0;
  bool use_acc = false, use_lidar = false;
  sim::LidarPerceptionSettings ls;
  ls.lidar.seed = sc.seed * 7919 + 29;
  control::AccSettings acc_s;
  sim::RadarPerceptionSettings ps;
  ps.radar.seed = sc.seed * 7919 + 17;
  for (const auto& [k, v] : sc.params) {
    if (k == "start_before_tightest") start_before = v;
    else if (k == "ghost_probability") ps.radar.ghost_probability = v;
    else if (k == "false_alarm_mean") ps.radar.false_alarm_mean = v;
    else if (k == "wall_points") ps.radar.wall_points = static_cast<int>(v);
    else if (k == "acc") use_acc = v != 0.0;
    else if (k == "acc_d0") acc_s.d0 = v;
    else if (k == "acc_k_d") acc_s.k_d = v;
    else if (k == "acc_tau") acc_s.tau_des = v;
    else if (k == "settle_s") settle_s = v;
    else if (k == "lidar") use_lidar = v != 0.0;
    else if (k == "lidar_lines") ls.lidar.lines = static_cast<int>(v);
    else if (k == "lidar_columns") ls.lidar.columns = static_cast<int>(v);
    // the rest are the race driver's and the estimator's (kRadarParams below; run_scenario checked them)
  }
  try {
    acc_s.validate();
  } catch (const std::invalid_argument& e) {
    throw InputError("scenario '" + sc.name + "': " + e.what());
  }
  ps.radar_only_reference = use_lidar;
  double s_ego = -1.0;
  if (start_before >= 0.0) {
    const track::Track trk = track::load(sc.track);
    s_ego = trk.wrap_s(tightest_corner_s(trk) - start_before);
    for (auto& o : sc.opponents) o.s0 = trk.wrap_s(s_ego + o.s0);
  }
  const auto ctx = prepare_race(sc);
  if (s_ego >= 0.0) {
    // On the ego's own line, level with s_ego on the centreline.
    const auto& path = ctx->path();
    const double s_line = path.project(ctx->track.position(s_ego)).s;
    const double v0 = std::min(sc.start_speed_kph / 3.6, ctx->line_profile.speed_at(s_line, path.length()));
    const Eigen::Vector2d p0 = path.position(s_line);
    ctx->sim->set_ego(ctx->model.rolling_state(p0.x(), p0.y(), path.heading(s_line), v0), 2);
  }
  DriverBundle driver = make_race_driver(*ctx);
  // The estimator after the ego is placed: it starts from the known start pose. Its sensor tasks
  // are added before the perception task, so on a shared tick they have run first.
  EstimatorBundle est;
  if (sc.estimator) est = attach_estimator(*ctx);
  // The LiDARs' world is the track's (walls, poles, gantry); the scenario's cars, moving or
  // stopped (speed_scale 0), are the simulator's opponents and in every sweep as boxes.
  PerceptionBundle per = use_lidar ? attach_perception(*ctx, ps, bool(est.filter), ls, sc.t_max)
                                   : attach_perception(*ctx, ps, bool(est.filter));
  sim::RadarPerception* perception = per.perception.get();
  const sim::LidarPerception* lidar = per.lidar.get();
  // ACC (Follow mode): the leader is the nearest confirmed track ahead on the ego's line, in the
  // track's Frenet frame; its speed is the track velocity along the track. The gap the ACC sees
  // is the tracker's; the one scored below is the truth's (centre to centre along the track).
  control::Acc acc(acc_s);
  acc.reset(sc.start_speed_kph / 3.6);
  const double v_cap = sc.vmax_kph / 3.6, L = ctx->track.length();
  auto wrap_ds = [L](double ds) { return ds - L * std::floor(ds / L + 0.5); };
  double min_gap = std::numeric_limits<double>::infinity(), err_sq = 0.0, acc_time = 0.0;
  // The gap over time for the ACC plot, at the control rate (sized by t_max, which the
  // scenario loader bounds; capped all the same).
  constexpr std::size_t kMaxAccSamples = 1u << 20;
  std::vector<double> acc_t, acc_gap;
  if (use_acc) {
    const auto n = std::min<std::size_t>(kMaxAccSamples, static_cast<std::size_t>(sc.t_max * sc.control_rate_hz) + 1);
    acc_t.reserve(n);
    acc_gap.reserve(n);
  }
  long long err_n = 0, acc_cycles = 0, cycles = 0;
  auto follow = [&](const sim::EgoObservation& ego, const sim::EgoObservation& truth) {
    using S = model::DynState;
    const track::FrenetPose fe = ctx->track.project({ego.x[S::X], ego.x[S::Y]}, ego.x[S::psi]);
    const double v_ego = std::hypot(ego.x[S::vx], ego.x[S::vy]);
    bool has = false;
    double gap = 0.0, v_lead = 0.0;
    for (const auto& tr : perception->tracker().tracks()) {
      if (!tr.confirmed()) continue;
      const track::FrenetPose ft = ctx->track.project(tr.position(), 0.0);
      const double ds = wrap_ds(ft.s - fe.s);
      if (ds <= 0.0 || ds > 250.0 || std::abs(ft.d - fe.d) > 2.0 || (has && ds >= gap)) continue;
      has = true;
      gap = ds;
      const double h = ctx->track.heading(ft.s);
      v_lead = tr.velocity().dot(Eigen::Vector2d(std::cos(h), std::sin(h)));
    }
    const double s_line = ctx->path().project({ego.x[S::X], ego.x[S::Y]}).s;
    const double v_line = std::min(v_cap, ctx->line_profile.speed_at(s_line, ctx->path().length()));
    const control::AccResult r = acc.step(gap, v_lead, v_ego, v_line, has, 1.0 / sc.control_rate_hz);
    driver.set_speed_cap(std::min(v_cap, r.v_des));
    ++cycles;
    if (has) ++acc_cycles;
    // Scoring on the truth: the nearest opponent ahead, centre to centre along the track.
    double true_gap = std::numeric_limits<double>::infinity();
    for (const auto& op : ctx->sim->opponents()) {
      const double ds = wrap_ds(op.s - truth.frenet.s);
      if (ds > -5.0) true_gap = std::min(true_gap, std::abs(ds));
    }
    if (std::isfinite(true_gap)) {
      if (acc_t.size() < kMaxAccSamples) {
        acc_t.push_back(truth.t);
        acc_gap.push_back(true_gap);
      }
      min_gap = std::min(min_gap, true_gap);
      if (truth.t >= settle_s) {
        err_sq += (true_gap - acc_s.d0) * (true_gap - acc_s.d0);
        ++err_n;
      }
    }
    acc_time = truth.t;
  };
  // Prediction (issue 13): every 0.5 s, each confirmed track matched to a true opponent (within
  // 5 m) is predicted with both models from the tracker's state; 1, 2 and 3 s later the
  // predicted arc length is scored against that opponent's true one.
  struct Pending {
    double t0;
    std::size_t opp;
    double s_cv[3], s_ca[3];
    int done = 0;
  };
  std::vector<Pending> pending;
  pending.reserve(512);
  double pred_err_cv[3] = {}, pred_err_ca[3] = {};
  long long pred_n[3] = {};
  double next_pred = 1.0;
  perception::PredictionSettings pred_s;
  perception::Prediction pred_cv, pred_ca;
  auto score_predictions = [&](double t) {
    const auto& opps = ctx->sim->opponents();
    if (t >= next_pred) {
      next_pred += 0.5;
      for (const auto& tr : perception->tracker().tracks()) {
        if (!tr.confirmed()) continue;
        std::size_t best = opps.size();
        double bd = 5.0;
        for (std::size_t i = 0; i < opps.size(); ++i)
          if ((opps[i].p - tr.position()).norm() < bd) bd = (opps[i].p - tr.position()).norm(), best = i;
        if (best == opps.size() || pending.size() >= 4096) continue;
        const track::FrenetPose f = ctx->track.project(tr.position(), 0.0);
        const auto m = perception::frenet_motion(f.s, f.d, ctx->track.heading(f.s), tr.velocity(), tr.acceleration(), tr.ukf.P());
        perception::predict(m, perception::PredictionModel::ConstantSpeed, pred_s, pred_cv);
        perception::predict(m, perception::PredictionModel::ConstantAcceleration, pred_s, pred_ca);
        Pending pd{t, best, {}, {}, 0};
        for (int k = 0; k < 3; ++k) {
          pd.s_cv[k] = pred_cv.at(k + 1.0).s;
          pd.s_ca[k] = pred_ca.at(k + 1.0).s;
        }
        pending.push_back(pd);
      }
    }
    for (auto& pd : pending) {
      while (pd.done < 3 && t >= pd.t0 + pd.done + 1.0) {
        const double s_true = opps[pd.opp].s;
        pred_err_cv[pd.done] += std::abs(wrap_ds(pd.s_cv[pd.done] - s_true));
        pred_err_ca[pd.done] += std::abs(wrap_ds(pd.s_ca[pd.done] - s_true));
        ++pred_n[pd.done];
        ++pd.done;
      }
    }
  };
  // With the LiDARs: the range (ego centre to the car's, truth) at which each opponent first
  // had a confirmed track on it in the fused tracker, checked every control tick.
  std::vector<double> confirmed_range(ctx->sim->opponents().size(), std::numeric_limits<double>::quiet_NaN());
  auto watch_confirmation = [&](const sim::EgoObservation& o) {
    using S = model::DynState;
    const auto& opps = ctx->sim->opponents();
    for (std::size_t i = 0; i < opps.size(); ++i)
      if (std::isnan(confirmed_range[i]) && perception->match(opps[i]) != nullptr)
        confirmed_range[i] = (opps[i].p - Eigen::Vector2d(o.x[S::X], o.x[S::Y])).norm();
  };
  sim::RunStatus status = ctx->sim->run([&](const sim::EgoObservation& o) {
    score_predictions(o.t);
    if (lidar) watch_confirmation(o);
    if (!est.filter) {
      if (use_acc) follow(o, o);
      return driver.drive(o);
    }
    sim::EgoObservation seen = o;
    est.filter(seen);
    if (est.ready && !est.ready()) return coast_command(o);
    per.observe(o, seen);
    if (use_acc) follow(seen, o);
    return driver.drive(seen);
  });
  // These runs are time-boxed experiments: reaching t_max is their normal end.
  if (status == sim::RunStatus::TimeLimit) status = sim::RunStatus::Completed;
  RunResult r = summarize(*ctx, status);
  if (driver.finish) driver.finish(r.summary);
  const sim::RadarRunMetrics& m = perception->metrics();
  Summary& s = r.summary;
  for (int k = 0; k < 3; ++k) {
    const std::string h = std::to_string(k + 1);
    s.set("pred_err_cv_" + h + "s_m", pred_n[k] > 0 ? pred_err_cv[k] / double(pred_n[k]) : -1.0);
    s.set("pred_err_ca_" + h + "s_m", pred_n[k] > 0 ? pred_err_ca[k] / double(pred_n[k]) : -1.0);
  }
  s.set_int("pred_samples_3s", pred_n[2]);
  if (use_acc) {
    r.acc_t = std::move(acc_t);
    r.acc_gap_m = std::move(acc_gap);
    r.acc_d0_m = acc_s.d0;
    s.set("acc_d0_m", acc_s.d0);
    s.set("min_gap_m", min_gap);
    s.set("gap_rms_err_m", err_n > 0 ? std::sqrt(err_sq / double(err_n)) : -1.0);
    s.set("acc_leader_fraction", cycles > 0 ? double(acc_cycles) / double(cycles) : 0.0);
    (void)acc_time;
  }
  using M = sim::RadarRunMetrics;
  // Summary has no string setter (scenario_runner is shared): the value is JSON-encoded here.
  s.extra.emplace_back("ego_source", "\"" + perception->ego_source_name() + "\"");
  s.set("ego_pos_err_mean_m", M::mean(m.ego_pos_err));
  s.set("ego_pos_err_max_m",
        m.ego_pos_err.empty() ? 0.0 : *std::max_element(m.ego_pos_err.begin(), m.ego_pos_err.end()));
  s.set("ego_yaw_err_max_deg", m.ego_yaw_err_max * 180.0 / kPi);
  s.set("ego_speed_err_max_mps", m.ego_speed_err_max);
  s.set_int("ego_fallback_cycles", m.ego_fallback_cycles);
  s.set("opp_dist_err_mean_m", M::mean(m.dist_err));
  s.set("opp_dist_err_std_m", M::stddev(m.dist_err));
  s.set("opp_vel_err_mean_mps", M::mean(m.vel_err));
  s.set("opp_vel_err_std_mps", M::stddev(m.vel_err));
  // The same samples split by whether the track had a detection that cycle or was coasting.
  s.set_int("measured_samples", static_cast<long long>(m.vel_err_measured.size()));
  s.set("opp_dist_err_measured_mean_m", M::mean(m.dist_err_measured));
  s.set("opp_vel_err_measured_mean_mps", M::mean(m.vel_err_measured));
  s.set("opp_vel_err_measured_std_mps", M::stddev(m.vel_err_measured));
  s.set_int("coast_samples", static_cast<long long>(m.vel_err_coast.size()));
  s.set("opp_dist_err_coast_mean_m", M::mean(m.dist_err_coast));
  s.set("opp_vel_err_coast_mean_mps", M::mean(m.vel_err_coast));
  s.set("opp_vel_err_coast_std_mps", M::stddev(m.vel_err_coast));
  s.set_int("false_tracks_confirmed", m.false_tracks_confirmed);
  s.set_int("track_losses", m.track_losses);
  s.set("stop_detect_delay_s", m.stop_detect_delay);
  s.set_int("false_stop_flags", m.false_stop_flags);
  s.set("tracked_fraction", m.in_range_samples > 0 ? double(m.tracked_samples) / m.in_range_samples : 0.0);
  s.set("max_update_gap_s", m.max_update_gap);
  s.set("opp_range_min_m", m.min_range);
  s.set("opp_range_max_m", m.max_range);
  s.set("opp_speed_min_mps", m.min_speed);
  s.set("opp_speed_max_mps", m.max_speed);
  s.set_int("ghosts_outside_track", m.ghosts_outside);
  s.set_int("ghosts_outside_track_kept", m.ghosts_outside_kept);
  s.set_int("max_frame_detections", m.max_frame_detections);
  const auto& c = m.totals;
  s.set_counts("radar_rejections", {{"non_finite", c.non_finite},
                                    {"existence", c.existence},
                                    {"multi_target", c.multi_target},
                                    {"ambiguous", c.ambiguous},
                                    {"rcs", c.rcs},
                                    {"out_of_view", c.out_of_view},
                                    {"static", c.static_points},
                                    {"outside_track", c.outside_track},
                                    {"dbscan_noise", c.noise},
                                    {"small_cluster", c.small_cluster_points},
                                    {"overflow", c.overflow}});
  const auto& tc = perception->tracker().counts();
  s.set_counts("tracker", {{"births", tc.births},
                           {"confirmations", tc.confirmations},
                           {"deletions", tc.deletions},
                           {"updates", tc.updates},
                           {"rejected_updates", tc.rejected_updates},
                           {"absorbed", tc.absorbed}});
  if (lidar) {
    // The fused run's LiDAR figures, then the radar-only reference tracker's on the same radar
    // clusters (the radar_h2h_* keys above are the fused tracker's).
    const sim::LidarRunMetrics& lm = lidar->metrics();
    const M& rm = perception->reference_metrics();
    s.set("track_latency_s", m.lag());
    s.set_int("lidar_lines", ls.lidar.lines);
    s.set_int("lidar_columns", ls.lidar.columns);
    s.set_int("lidar_sweeps", lm.sweeps);
    s.set_int("lidar_refused_sweeps", lm.refused_sweeps);
    s.set_int("lidar_ego_fallback_sweeps", lm.ego_fallback_sweeps);
    s.set_int("lidar_detections", lm.detections);
    s.set_int("lidar_false_detections", lm.false_detections);
    s.set("lidar_box_err_mean_m", M::mean(lm.box_err));
    s.set("lidar_box_err_max_m", lm.box_err.empty() ? 0.0 : *std::max_element(lm.box_err.begin(), lm.box_err.end()));
    s.set("lidar_detection_age_mean_s", lm.age_mean());
    s.set("lidar_detection_age_max_s", lm.age_max);
    s.set("lidar_max_detection_range_m", lm.max_detection_range);
    // The first opponent standing still (speed_scale 0) is "the obstacle"; without one, the first.
    std::size_t obst = 0;
    for (std::size_t i = 0; i < sc.opponents.size(); ++i)
      if (sc.opponents[i].speed_scale == 0.0) {
        obst = i;
        break;
      }
    const bool has_opp = obst < lm.first_detection_range.size();
    s.set("lidar_first_detection_range_m", has_opp ? lm.first_detection_range[obst] : -1.0);
    s.set("lidar_first_detection_t_s", has_opp ? lm.first_detection_t[obst] : -1.0);
    s.set("fused_track_confirmed_range_m", obst < confirmed_range.size() ? confirmed_range[obst] : -1.0);
    const auto& tc2 = perception->tracker().counts();
    s.set_counts("tracker_lidar", {{"births", tc2.lidar_births},
                                   {"updates", tc2.lidar_updates},
                                   {"retrodicted", tc2.lidar_retrodicted},
                                   {"invalid", tc2.lidar_invalid}});
    s.set("radar_only_opp_dist_err_mean_m", M::mean(rm.dist_err));
    s.set("radar_only_opp_dist_err_std_m", M::stddev(rm.dist_err));
    s.set("radar_only_opp_vel_err_mean_mps", M::mean(rm.vel_err));
    s.set("radar_only_opp_vel_err_std_mps", M::stddev(rm.vel_err));
    s.set("radar_only_track_latency_s", rm.lag());
    s.set("radar_only_tracked_fraction", rm.in_range_samples > 0 ? double(rm.tracked_samples) / rm.in_range_samples : 0.0);
    s.set_int("radar_only_false_tracks_confirmed", rm.false_tracks_confirmed);
    s.set_int("radar_only_track_losses", rm.track_losses);
    s.set("radar_only_detected", rm.tracked_samples > 0);
    const auto& x = ctx->sim->ego();
    s.set("final_speed_mps", std::hypot(x[model::DynState::vx], x[model::DynState::vy]));
  }
  // The estimator's own figures (pos_rmse_m, ...), as in a race run with the estimator.
  if (est.finish) est.finish(s);
  return r;
}

sim::Scenario radar_scenario(std::string name, std::string description, std::string track, double t_max,
                             double vmax_kph) {
  sim::Scenario s;
  s.name = std::move(name);
  s.description = std::move(description);
  s.kind = "radar";
  s.track = std::move(track);
  s.laps = 0;
  s.t_max = t_max;
  s.vmax_kph = vmax_kph;
  s.estimator = true;  // perception on the ego estimate (ESKF), as on the car
  return s;
}

sim::OpponentSpec opponent(std::string name, double s0, double offset, double scale) {
  sim::OpponentSpec o;
  o.name = std::move(name);
  o.s0 = s0;
  o.lateral_offset = offset;
  o.speed_scale = scale;
  return o;
}

}  // namespace

PerceptionBundle attach_perception(RaceContext& ctx, const sim::RadarPerceptionSettings& ps, bool on_estimate) {
  return attach_perception_with(ctx, ps, on_estimate, {});
}

PerceptionBundle attach_perception(RaceContext& ctx, const sim::RadarPerceptionSettings& ps, bool on_estimate,
                                   const sim::LidarPerceptionSettings& ls, double t_max) {
  auto lidar = std::make_shared<sim::LidarPerception>(ctx.track, ls);
  PerceptionBundle b = attach_perception_with(ctx, ps, on_estimate, lidar->lidar_fovs());
  // Up to four boxes a sweep from each sensor; t_max is bounded by the scenario loader.
  lidar->reserve_samples(static_cast<std::size_t>(std::max(t_max, 0.0) * 3.0 * ls.lidar.rate_hz * 4.0));
  lidar->attach(*ctx.sim, *b.perception);
  b.lidar = std::move(lidar);
  return b;
}

namespace {

PerceptionBundle attach_perception_with(RaceContext& ctx, const sim::RadarPerceptionSettings& ps, bool on_estimate,
                                        std::vector<perception::LidarFov> lidars) {
  PerceptionBundle b;
  b.perception = std::make_shared<sim::RadarPerception>(ctx.track, ps, std::move(lidars));
  if (on_estimate) {
    // The latest estimate the driver got: the simulator runs its tasks before the driver on a
    // shared tick, so at a radar frame this is the estimate of the previous control tick, and it
    // is moved forward to the frame's time (perception::predict_ego, one control period).
    struct Seen {
      sim::EgoObservation o;
      bool valid = false;
    };
    auto seen = std::make_shared<Seen>();
    b.perception->set_ego_source(
        [seen](const sim::Simulator& x, bool& fallback) {
          if (!seen->valid) {
            fallback = true;
            return sim::ground_truth_ego(x);
          }
          return perception::predict_ego(sim::ego_kinematics(seen->o), x.time() - seen->o.t);
        },
        "estimate");
    b.observe = [seen](const sim::EgoObservation& truth, const sim::EgoObservation& est) {
      seen->o = est;
      // Before its first GNSS fix the estimator leaves the truth in the observation: not an estimate.
      using S = model::DynState;
      seen->valid = est.x[S::X] != truth.x[S::X] || est.x[S::Y] != truth.x[S::Y] || est.x[S::psi] != truth.x[S::psi];
    };
  } else {
    b.observe = [](const sim::EgoObservation&, const sim::EgoObservation&) {};
  }
  // Corner braking is not a stop: the braking the ego's own speed profile demands is expected.
  b.perception->set_expected_braking(sim::profile_braking(ctx.path(), ctx.line_profile));
  b.perception->attach(*ctx.sim);
  return b;
}

}  // namespace

std::vector<ScenarioModule> perception_modules() {
  ScenarioModule m;
  m.kind = "radar";
  m.run = run_radar;
    m.params = driver_params(
      {{"start_before_tightest", 0.0, 1e4, "m", "start this far before the tightest corner, opponents' s0 relative"},
       {"ghost_probability", 0.0, 1.0, "", "radar model: a multipath image per opponent return"},
       {"false_alarm_mean", 0.0, 200.0, "", "radar model: false alarms per cycle"},
       {"wall_points", 0.0, 2000.0, "", "radar model: wall samples drawn per cycle", ParamType::Integer},
       {"acc", 0.0, 1.0, "", "follow the car ahead with the ACC", ParamType::Flag},
       {"acc_d0", 1.0, 500.0, "m", "ACC target separation"},
       {"acc_k_d", 0.01, 5.0, "1/s", "ACC gap gain"},
       {"acc_tau", 0.0, 5.0, "s", "ACC time gap"},
       {"settle_s", 0.0, 1e4, "s", "the gap error is scored from this time on"},
       {"lidar", 0.0, 1.0, "", "LiDAR detection fused into the tracker, a radar-only reference beside it", ParamType::Flag},
       {"lidar_lines", 2.0, 4096.0, "", "LiDAR scan lines per sensor", ParamType::Integer},
       {"lidar_columns", 2.0, 20000.0, "", "LiDAR columns per sweep", ParamType::Integer}});
  for (const sim::ParamSpec& p : estimation_params()) m.params.push_back(p);
  {
    auto s = radar_scenario("radar_h2h_lvms",
                            "Radar tracking of two opponents on LVMS: overtaken ahead, then behind (30 s)",
                            "lvms", 30.0, 250.0);
    s.opponents = {opponent("slow", 60.0, 4.0, 0.7), opponent("fast", 250.0, -4.0, 0.8)};
    m.scenarios.push_back(s);
  }
  {
    // Paper, Experiments "Perception and Prediction": on track at LVMS "the opponent vehicle
    // maintained varying speeds and relative distances from the ego vehicle"; here the issue's
    // upper end, 80 m/s: an opponent on 1.11 x the ego's 260 km/h-capped profile
    // (80 m/s where the ego is at its 72 m/s cap) starts 250 m behind, closes in the rear radar,
    // overtakes on a line 4 m to the left and pulls away in the front radar.
    auto s = radar_scenario("radar_h2h_fast",
                            "Radar tracking of an opponent at up to 80 m/s overtaking the ego car on LVMS (40 s)",
                            "lvms", 40.0, 260.0);
    s.start_speed_kph = 240.0;
    s.opponents = {opponent("overtaker", -250.0, 4.0, 1.11)};
    m.scenarios.push_back(s);
  }
  {
    auto s = radar_scenario("radar_h2h_road", "Radar tracking of a slower opponent on the road course (35 s)",
                            "road", 35.0, 195.0);
    s.opponents = {opponent("slow", 60.0, 3.0, 0.6)};
    m.scenarios.push_back(s);
  }
  {
    auto s = radar_scenario("radar_fov_gap",
                            "Following an opponent through the 15 m hairpin of the road course: FOV gaps (20 s)",
                            "road", 20.0, 195.0);
    s.params["start_before_tightest"] = 150.0;
    s.start_speed_kph = 90.0;
    // 150 m ahead on the same speed profile: while both cars are in and around the hairpin the
    // leader is out of both radars' view (or moving across the ray) for about 2 s.
    s.opponents = {opponent("leader", 150.0, 3.5, 1.0)};
    m.scenarios.push_back(s);
  }
  {
    auto s = radar_scenario("radar_opponent_stop",
                            "An opponent ahead on LVMS brakes to a stop at 8 m/s^2 at t = 8 s (20 s)", "lvms",
                            20.0, 200.0);
    auto o = opponent("stopper", 90.0, 4.0, 0.45);
    o.stop_time = 8.0;
    o.stop_decel = 8.0;
    s.opponents = {o};
    m.scenarios.push_back(s);
  }
  {
    // Paper, Experiments (ACC at LVRC): the ego commanded 60 km/h behind a slower car; here the
    // road course, a leader at 0.7 of the same 60 km/h-capped profile 80 m ahead on the same line.
    auto s = radar_scenario("acc_follow_road", "ACC: the ego at up to 60 km/h behind a slower leader on the road course (60 s)",
                            "road", 60.0, 60.0);
    s.start_speed_kph = 60.0;
    s.opponents = {opponent("leader", 80.0, 0.0, 0.7)};
    s.params["acc"] = 1.0;
    s.params["settle_s"] = 30.0;
    m.scenarios.push_back(s);
  }
  {
    // Follow mode without attack permission: a leader on the same line at 0.9 x the ego's
    // profile, two laps of LVMS (~85 s at the leader's pace) behind it.
    auto s = radar_scenario("h2h_follow_lvms", "ACC behind a leader on the same line at 0.9 x the ego's speed, LVMS, no attack (100 s)",
                            "lvms", 100.0, 230.0);
    s.start_speed_kph = 180.0;
    s.opponents = {opponent("leader", 120.0, 0.0, 0.9)};
    s.params["acc"] = 1.0;
    s.params["settle_s"] = 25.0;
    m.scenarios.push_back(s);
  }
  {
    // Issue 17 (ARS3: radar-LiDAR fusion): radar_h2h_road's run with the three LiDARs' boxes in
    // the same tracker; the radar-only reference tracker on the same radar clusters gives the
    // radar_only_* figures (radar_h2h_road's own, as the run is the same).
    auto s = radar_scenario("fusion_h2h_road",
                            "Radar plus LiDAR tracking of a slower opponent on the road course, radar-only beside it (35 s)",
                            "road", 35.0, 195.0);
    s.opponents = {opponent("slow", 60.0, 3.0, 0.6)};
    s.params["lidar"] = 1.0;
    m.scenarios.push_back(s);
  }
  {
    // Issue 17: a car stopped on the ego's line (the centreline here) 150 m beyond the hairpin's
    // exit, out of sight behind its walls until the ego turns out of it. The radar removes its
    // returns as static; the LiDAR's boxes give a stopped track the ACC stops behind.
    auto s = radar_scenario("lidar_static_obstacle_road",
                            "A car stopped 150 m beyond the road course's hairpin: found by LiDAR, missed by radar; the ACC stops (30 s)",
                            "road", 30.0, 195.0);
    s.params["start_before_tightest"] = 150.0;
    s.start_speed_kph = 90.0;
    s.opponents = {opponent("stopped", 365.0, 0.0, 0.0)};
    s.params["lidar"] = 1.0;
    s.params["acc"] = 1.0;
    // Twice the default gap gain: the gap closes on d_0 with a 2 s time constant (4 s by
    // default), so the ego is at rest within the run.
    s.params["acc_k_d"] = 0.5;
    s.params["settle_s"] = 1e4;  // no gap error to score: the leader does not move
    m.scenarios.push_back(s);
  }
  // The radar figures were set on the centreline, where the opponents' lines are placed, with the
  // driver's earlier longitudinal law (a 0.5 s speed preview, the fixed 3 % traction-control
  // slip, the slip guard instead of the ABS, the paper's deadband brake selection). The relative
  // geometry of the head-to-head runs hangs on how the ego drives, so they keep it.
  for (auto& s : m.scenarios) {
    s.line = "centre";
    for (const auto& [k, v] : {std::pair<const char*, double>{"speed_preview", 0.5}, {"tc_fixed_slip", 0.03},
                               {"abs", 0.0}, {"brake_on_profile", 0.0}})
      s.params.emplace(k, v);
  }
  return {m};
}

}  // namespace ars::apps
