// Opponent prediction along the track: the two motion models against their closed forms, the
// covariance growth against the continuous-time white-noise results, the frame change against a
// hand rotation, and both models against the simulator's opponents on the road course, where
// constant speed must stay inside the Taylor bound |error(T)| <= max|a| T^2 / 2.
#include <catch2/catch.hpp>

#include <cmath>
#include <vector>

#include "ars/perception/prediction.hpp"
#include "ars/sim/race_driver.hpp"
#include "ars/sim/simulator.hpp"
#include "ars/track/embedded.hpp"

using namespace ars;
using perception::FrenetMotion;
using perception::Prediction;
using perception::PredictionModel;
using perception::PredictionSettings;

TEST_CASE("prediction: the models against their closed forms", "[prediction]") {
  PredictionSettings s;  // 4 s at 0.1 s
  Prediction p;
  FrenetMotion m;
  m.s = 100.0;
  m.v = 50.0;
  m.a = -5.0;
  m.d = 3.0;
  perception::predict(m, PredictionModel::ConstantSpeed, s, p);
  REQUIRE(p.n == 41);
  for (double t : {0.0, 1.0, 2.5, 4.0}) {
    CHECK(p.at(t).s == Approx(100.0 + 50.0 * t).margin(1e-9));
    CHECK(p.at(t).d == 3.0);
  }
  // Constant acceleration from 20 m/s at -5 m/s^2: stops at 4 s after 40 m, then stays.
  m.v = 20.0;
  s.horizon = 6.0;
  perception::predict(m, PredictionModel::ConstantAcceleration, s, p);
  for (double t : {1.0, 2.0, 3.0, 4.0}) CHECK(p.at(t).s == Approx(100.0 + 20.0 * t - 2.5 * t * t).margin(1e-9));
  CHECK(p.at(5.0).s == Approx(140.0).margin(1e-9));
  CHECK(p.at(6.0).v == 0.0);
  PredictionSettings bad;
  bad.dt = 0.01;
  bad.horizon = 10.0;  // 1000 samples > 200
  CHECK_THROWS_WITH(bad.validate(), Catch::Contains("limit is 200"));
}

TEST_CASE("prediction: covariance grows as the continuous white-noise models say", "[prediction]") {
  PredictionSettings s;
  s.accel_psd = 2.0;
  s.jerk_psd = 3.0;
  s.lateral_psd = 0.1;
  Prediction p;
  FrenetMotion m;
  m.v = 30.0;
  // From a known state the discretised models are exact: var_s(t) = q t^3 / 3 (white
  // acceleration) and q t^5 / 20 (white jerk); var_d = q_d t.
  perception::predict(m, PredictionModel::ConstantSpeed, s, p);
  for (double t : {1.0, 2.0, 3.0}) CHECK(p.at(t).sigma_s == Approx(std::sqrt(2.0 * t * t * t / 3.0)).epsilon(1e-9));
  CHECK(p.at(3.0).sigma_d == Approx(std::sqrt(0.1 * 3.0)).epsilon(1e-9));
  perception::predict(m, PredictionModel::ConstantAcceleration, s, p);
  for (double t : {1.0, 2.0, 3.0}) CHECK(p.at(t).sigma_s == Approx(std::sqrt(3.0 * std::pow(t, 5) / 20.0)).epsilon(1e-9));
  // Without process noise an initial uncertainty propagates as var_s + var_v t^2.
  s.accel_psd = 0.0;
  m.P_sva.diagonal() << 4.0, 0.25, 0.0;
  perception::predict(m, PredictionModel::ConstantSpeed, s, p);
  CHECK(p.at(2.0).sigma_s == Approx(std::sqrt(4.0 + 0.25 * 4.0)).epsilon(1e-9));
}

TEST_CASE("prediction: a tracker state in the track frame", "[prediction]") {
  const double h = 30.0 * 3.14159265358979323846 / 180.0;
  const Eigen::Vector2d t(std::cos(h), std::sin(h)), n(-std::sin(h), std::cos(h));
  Eigen::Matrix<double, 6, 6> P = Eigen::Matrix<double, 6, 6>::Zero();
  // Position variance 9 m^2 along the tangent, 1 m^2 across it; velocity 4 along.
  P.block<2, 2>(0, 0) = 9.0 * t * t.transpose() + 1.0 * n * n.transpose();
  P.block<2, 2>(2, 2) = 4.0 * t * t.transpose();
  const FrenetMotion m = perception::frenet_motion(10.0, -1.0, h, 40.0 * t + 3.0 * n, -2.0 * t, P);
  CHECK(m.v == Approx(40.0));
  CHECK(m.a == Approx(-2.0));
  CHECK(m.P_sva(0, 0) == Approx(9.0));
  CHECK(m.P_sva(1, 1) == Approx(4.0));
  CHECK(m.var_d == Approx(1.0));
}

TEST_CASE("prediction: against the simulator's opponent on the road course", "[prediction][closed_loop]") {
  const track::Track tr = track::road();
  const model::DynamicSingleTrack model;
  sim::SimSettings ss;
  ss.t_max = 60.0;
  ss.laps = 0;
  sim::Simulator simulator(tr, model, ss);
  planning::SpeedProfileSettings ps;
  ps.mu = 0.6;
  ps.v_max = 195.0 / 3.6;
  const auto profile = sim::centreline_speed_profile(tr, model.params(), ps);
  sim::OpponentSpec o;
  o.s0 = 0.0;
  o.speed_scale = 0.8;
  simulator.add_opponent(o, profile);
  simulator.set_ego(model.rolling_state(tr.position(400.0).x(), tr.position(400.0).y(), tr.heading(400.0), 0.0), 1);
  // The opponent's truth at the 100 Hz control ticks, s unwrapped.
  std::vector<double> t_log, s_log, v_log;
  double last_s = 0.0, laps = 0.0;
  (void)simulator.run([&](const sim::EgoObservation& e) {
    const auto& op = simulator.opponents()[0];
    if (!s_log.empty() && op.s < last_s - 0.5 * tr.length()) laps += tr.length();
    last_s = op.s;
    t_log.push_back(e.t);
    s_log.push_back(op.s + laps);
    v_log.push_back(op.v);
    return sim::Command{0.0, 0.0, 1e6, 1};
  });
  REQUIRE(t_log.size() > 5000);
  const std::size_t n = t_log.size();
  const double dt = t_log[1] - t_log[0];
  PredictionSettings s;
  Prediction cv, ca;
  double err_cv[4] = {}, err_ca[4] = {};
  int samples = 0;
  for (std::size_t i0 = 10; i0 + std::size_t(3.05 / dt) < n; i0 += std::size_t(0.5 / dt)) {
    FrenetMotion m;
    m.s = s_log[i0];
    m.v = v_log[i0];
    m.a = (v_log[i0 + 1] - v_log[i0 - 1]) / (2 * dt);  // what a tracker's acceleration state holds
    perception::predict(m, PredictionModel::ConstantSpeed, s, cv);
    perception::predict(m, PredictionModel::ConstantAcceleration, s, ca);
    for (int k = 1; k <= 3; ++k) {
      const std::size_t ik = i0 + std::size_t(std::lround(k / dt));
      const double T = t_log[ik] - t_log[i0];
      double a_max = 0.0;
      for (std::size_t j = i0 + 1; j + 1 <= ik; ++j) a_max = std::max(a_max, std::abs(v_log[j + 1] - v_log[j - 1]) / (2 * dt));
      const double e_cv = cv.at(T).s - s_log[ik], e_ca = ca.at(T).s - s_log[ik];
      // Taylor: the constant-speed error is bounded by the largest |a| in the window (+ one
      // 10 ms sample of discretisation, 0.5 m at 50 m/s).
      CHECK(std::abs(e_cv) <= 0.5 * a_max * T * T + 0.5);
      err_cv[k] += std::abs(e_cv);
      err_ca[k] += std::abs(e_ca);
    }
    ++samples;
  }
  REQUIRE(samples > 50);
  for (int k = 1; k <= 3; ++k) {
    err_cv[k] /= samples;
    err_ca[k] /= samples;
  }
  WARN("mean |along-track error| at 1/2/3 s, constant speed: " << err_cv[1] << " / " << err_cv[2] << " / " << err_cv[3]
       << " m; constant acceleration: " << err_ca[1] << " / " << err_ca[2] << " / " << err_ca[3] << " m (" << samples << " starts)");
  // The error grows with the horizon for both; the acceleration helps at 1 s, where it holds.
  CHECK(err_cv[1] < err_cv[2]);
  CHECK(err_cv[2] < err_cv[3]);
  CHECK(err_ca[1] < err_ca[2]);
  CHECK(err_ca[1] < err_cv[1]);
}
