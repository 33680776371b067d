// The seeded sensor models of ars/sim/sensors.hpp against independent expectations: hand-worked
// lever-arm and mounting geometry, and sample statistics of the noise with tolerances from the
// standard errors of the estimators (every bound below is stated with its derivation).
#include <catch2/catch.hpp>

#include <Eigen/Geometry>
#include <cmath>
#include <cstdint>
#include <iostream>
#include <limits>
#include <vector>

#include "ars/model/dynamic_single_track.hpp"
#include "ars/sim/sensors.hpp"
#include "ars/sim/simulator.hpp"
#include "ars/track/embedded.hpp"

using namespace ars;
using sim::GnssFix;
using sim::GnssReceiver;
using sim::GnssSolution;
using sim::GnssSpec;
using S = model::DynState;

namespace {

/// A rigid-body truth built by hand (ZYX attitude from Eigen's angle-axis, not detail::zyx).
sim::TruthKinematics truth(double t, const Eigen::Vector3d& p, const Eigen::Vector3d& v, double yaw,
                           double roll = 0.0, double pitch = 0.0,
                           const Eigen::Vector3d& omega = Eigen::Vector3d::Zero()) {
  sim::TruthKinematics k;
  k.t = t;
  k.p_map = p;
  k.v_map = v;
  k.roll = roll;
  k.pitch = pitch;
  k.yaw = yaw;
  k.R_map_body = (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
                  Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()))
                     .toRotationMatrix();
  k.omega_body = omega;
  k.f_body = k.R_map_body.transpose() * Eigen::Vector3d(0.0, 0.0, kGravity);
  return k;
}

/// Running sums of a scalar series: mean, sample std dev and autocorrelation at a few lags.
struct Series {
  std::vector<double> x;
  [[nodiscard]] double n() const { return static_cast<double>(x.size()); }
  [[nodiscard]] double mean() const {
    double s = 0;
    for (double v : x) s += v;
    return s / n();
  }
  [[nodiscard]] double stddev() const {
    const double m = mean();
    double s = 0;
    for (double v : x) s += (v - m) * (v - m);
    return std::sqrt(s / (n() - 1.0));
  }
  [[nodiscard]] double autocorr(std::size_t lag) const {
    const double m = mean();
    double num = 0, den = 0;
    for (std::size_t i = 0; i < x.size(); ++i) {
      den += (x[i] - m) * (x[i] - m);
      if (i + lag < x.size()) num += (x[i] - m) * (x[i + lag] - m);
    }
    return num / den;
  }
};

/// Standard error of the sample std dev of N independent normals of std sigma: sigma / sqrt(2 (N - 1)).
double sd_se(double sigma, double n) { return sigma / std::sqrt(2.0 * (n - 1.0)); }

/// Bartlett's large-sample variance of the lag-k sample autocorrelation of a stationary series
/// with autocorrelation rho(h): (1/N) sum_h [rho(h+k)^2 + rho(h-k) rho(h+k) + 2 rho(h)^2 rho(k)^2
/// - 4 rho(k) rho(h) rho(h+k)] (Box, Jenkins & Reinsel, Time Series Analysis, eq. 2.1.13).
template <typename Rho>
double bartlett_var(Rho rho, int k, double n) {
  double s = 0;
  for (int h = -2000; h <= 2000; ++h)
    s += rho(h + k) * rho(h + k) + rho(h - k) * rho(h + k) + 2 * rho(h) * rho(h) * rho(k) * rho(k) -
         4 * rho(k) * rho(h) * rho(h + k);
  return s / n;
}

bool same_fix(const GnssFix& a, const GnssFix& b) {
  return a.t == b.t && a.t_arrival == b.t_arrival && a.solution == b.solution && a.p_map == b.p_map &&
         a.v_map == b.v_map && a.heading == b.heading && a.outlier == b.outlier && a.p_std == b.p_std;
}

/// Samples a receiver for `epochs` epochs at its rate on a constant-velocity truth and returns every fix
/// (polled right after each epoch with a time far ahead, so latency does not hold any back).
std::vector<GnssFix> gnss_stream(GnssReceiver& rx, int epochs, const Eigen::Vector3d& v = Eigen::Vector3d(3, 4, 0)) {
  std::vector<GnssFix> out;
  const double rate = rx.spec().rate_hz;
  for (int i = 0; i < epochs; ++i) {
    const double t = static_cast<double>(i) / rate;
    rx.sample(truth(t, Eigen::Vector3d(100, -50, 0) + v * t, v, 0.7));
    GnssFix f;
    while (rx.poll(t + 1e6, f)) out.push_back(f);
  }
  return out;
}

GnssSpec quiet_gnss() {
  GnssSpec s;
  s.fixed = sim::GnssNoise{0.0, 0.0, 0.0};
  s.float_ = s.fixed;
  s.single = s.fixed;
  return s;
}

sim::ImuSpec quiet_imu(sim::ImuSpec s) {
  s.gyro_noise = s.accel_noise = s.gyro_bias0 = s.accel_bias0 = s.gyro_bias_rw = s.accel_bias_rw = 0.0;
  return s;
}

struct WheelRig {
  track::Track tr = track::lvms();
  model::DynamicSingleTrack model;
  sim::Simulator simu{tr, model};
  /// The car on the centreline at 30 m/s with a yaw rate r and steering delta.
  void place(double r, double delta, double v = 30.0, double wheel_slip = 0.0) {
    sim::EgoState x = model.rolling_state(tr.position(100).x(), tr.position(100).y(), tr.heading(100), v);
    x[S::r] = r;
    x[S::delta] = delta;
    x[S::omega_r] *= 1.0 + wheel_slip;  // rear spin differs from the front (driven axle)
    simu.set_ego(x, 5);
  }
};

}  // namespace

// ---------------------------------------------------------------------------------- determinism

TEST_CASE("sensors: the same seed replays the same stream, another seed differs", "[sensors]") {
  GnssSpec gs = sim::gnss_top();
  gs.dropout_prob = 0.1;
  gs.outlier_prob = 0.1;
  GnssReceiver ga(gs, 11), gb(gs, 11), gc(gs, 12);
  const auto fa = gnss_stream(ga, 400), fb = gnss_stream(gb, 400), fc = gnss_stream(gc, 400);
  REQUIRE(fa.size() == fb.size());
  bool all_same = true;
  for (std::size_t i = 0; i < fa.size(); ++i) all_same = all_same && same_fix(fa[i], fb[i]);
  CHECK(all_same);
  bool differs = fa.size() != fc.size();
  for (std::size_t i = 0; i < std::min(fa.size(), fc.size()); ++i) differs = differs || !same_fix(fa[i], fc[i]);
  CHECK(differs);

  const sim::ImuSpec is = sim::vectornav_imu(Eigen::Vector3d(0.5, 0.1, 0.2));
  sim::ImuModel ia(is, 5), ib(is, 5), ic(is, 6);
  bool imu_same = ia.gyro_bias() == ib.gyro_bias() && ia.accel_bias() == ib.accel_bias(), imu_differs = false;
  for (int i = 0; i < 300; ++i) {
    const auto k = truth(i / is.rate_hz, Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero(), 0.1, 0.0, 0.0,
                         Eigen::Vector3d(0.01, -0.02, 0.3 * std::sin(0.1 * i)));
    const auto a = ia.sample(k), b = ib.sample(k), c = ic.sample(k);
    imu_same = imu_same && a.gyro == b.gyro && a.accel == b.accel && a.t == b.t;
    imu_differs = imu_differs || a.gyro != c.gyro || a.accel != c.accel;
  }
  CHECK(imu_same);
  CHECK(imu_differs);

  WheelRig rig;
  rig.place(0.1, 0.01);
  sim::WheelSpeedSensor wa({}, rig.model.params(), 3), wb({}, rig.model.params(), 3), wc({}, rig.model.params(), 4);
  bool ws_same = true, ws_differs = false;
  for (int i = 0; i < 300; ++i) {
    const auto a = wa.sample(rig.simu), b = wb.sample(rig.simu), c = wc.sample(rig.simu);
    ws_same = ws_same && a.speed == b.speed && a.steer == b.steer;
    ws_differs = ws_differs || a.speed != c.speed || a.steer != c.steer;
  }
  CHECK(ws_same);
  CHECK(ws_differs);

  // Draw-everything-every-epoch: a receiver with dropouts and an outage emits, for every epoch it
  // keeps, exactly the fix of the same seed without them (the rest of the stream is not shifted).
  GnssSpec clean = sim::gnss_top(), lossy = clean;
  lossy.dropout_prob = 0.3;
  lossy.outages = {{5.0, 7.0}};
  GnssReceiver gclean(clean, 21), glossy(lossy, 21);
  const auto all = gnss_stream(gclean, 400), kept = gnss_stream(glossy, 400);
  REQUIRE(all.size() == 400);
  bool subset = kept.size() < all.size();
  for (const auto& f : kept) {
    const auto i = static_cast<std::size_t>(std::lround(f.t * clean.rate_hz));
    subset = subset && i < all.size() && same_fix(f, all[i]);
  }
  CHECK(subset);
}

// --------------------------------------------------------------------------------- GNSS noise

TEST_CASE("sensors: GNSS white noise per solution type matches the reported std devs", "[sensors]") {
  // White share only (correlated_fraction 0): each epoch's errors are independent normals, so the
  // sample std dev over N epochs has standard error sigma / sqrt(2 (N - 1)) and the mean sigma / sqrt(N).
  GnssSpec s = sim::gnss_top();
  s.correlated_fraction = 0.0;
  const int n = 12000;  // epochs per solution type: SE of a std dev 0.65 %, 5 sigma 3.2 %
  const double T = n / s.rate_hz;
  s.solution_schedule = {{T, GnssSolution::Float}, {2 * T, GnssSolution::Single}};
  GnssReceiver rx(s, 99);
  const Eigen::Vector3d l = s.lever_arm;
  const std::array<GnssSolution, 3> types{GnssSolution::Fixed, GnssSolution::Float, GnssSolution::Single};
  const std::array<const sim::GnssNoise*, 3> specs{&s.fixed, &s.float_, &s.single};
  for (std::size_t j = 0; j < 3; ++j) {
    std::array<Series, 3> ep, ev;
    Series eh;
    Eigen::Vector3d p_std = Eigen::Vector3d::Zero(), v_std = Eigen::Vector3d::Zero();
    double h_std = 0;
    bool type_ok = true;
    for (int i = 0; i < n; ++i) {
      const double t = static_cast<double>(static_cast<int>(j) * n + i) / s.rate_hz;
      const double yaw = 3.0 * std::sin(0.01 * t);  // sweeps through +-pi: wrapping must not bias heading
      const Eigen::Vector3d om(0.02, -0.01, 0.3);
      const auto k = truth(t, Eigen::Vector3d(10, 20, 0.5), Eigen::Vector3d(30, -5, 0), yaw, 0.05, -0.02, om);
      rx.sample(k);
      GnssFix f;
      REQUIRE(rx.poll(t + 1.0, f));
      type_ok = type_ok && f.solution == types[j];
      const Eigen::Vector3d dp = f.p_map - (k.p_map + k.R_map_body * l);
      const Eigen::Vector3d dv = f.v_map - (k.v_map + k.R_map_body * om.cross(l));
      for (int a = 0; a < 3; ++a) {
        ep[static_cast<std::size_t>(a)].x.push_back(dp[a]);
        ev[static_cast<std::size_t>(a)].x.push_back(dv[a]);
      }
      eh.x.push_back(wrap_angle(f.heading - yaw));
      p_std = f.p_std;
      v_std = f.v_std;
      h_std = f.heading_std;
    }
    INFO("solution " << to_string(types[j]));
    CHECK(type_ok);
    const sim::GnssNoise& nz = *specs[j];
    // Reported std devs are the spec's, vertical twice the horizontal.
    CHECK(p_std.isApprox(Eigen::Vector3d(nz.pos, nz.pos, 2 * nz.pos)));
    CHECK(v_std.isApprox(Eigen::Vector3d(nz.vel, nz.vel, 2 * nz.vel)));
    CHECK(h_std == Approx(nz.heading));
    const double N = static_cast<double>(n);
    for (std::size_t a = 0; a < 3; ++a) {
      const double sp = p_std[static_cast<Eigen::Index>(a)], sv = v_std[static_cast<Eigen::Index>(a)];
      std::cout << "gnss " << to_string(types[j]) << " axis " << a << ": pos std " << ep[a].stddev() << " (reported "
                << sp << "), vel std " << ev[a].stddev() << " (reported " << sv << ")\n";
      CHECK(std::abs(ep[a].stddev() - sp) < 5 * sd_se(sp, N));
      CHECK(std::abs(ev[a].stddev() - sv) < 5 * sd_se(sv, N));
      CHECK(std::abs(ep[a].mean()) < 5 * sp / std::sqrt(N));
      CHECK(std::abs(ev[a].mean()) < 5 * sv / std::sqrt(N));
      // White: lag-1 autocorrelation 0 with standard error 1 / sqrt(N) (0.9 %).
      CHECK(std::abs(ep[a].autocorr(1)) < 5 / std::sqrt(N));
    }
    std::cout << "gnss " << to_string(types[j]) << ": heading std " << eh.stddev() << " (reported " << h_std << ")\n";
    CHECK(std::abs(eh.stddev() - h_std) < 5 * sd_se(h_std, N));
    CHECK(std::abs(eh.mean()) < 5 * h_std / std::sqrt(N));
  }
}

TEST_CASE("sensors: GNSS correlated share is Gauss-Markov with the spec's fraction and time", "[sensors]") {
  // Position error e = c + w: c first-order Gauss-Markov (variance f sigma^2, lag-h correlation
  // a^h with a = exp(-dt / tau)), w white ((1 - f) sigma^2). So var e = sigma^2 and the
  // autocorrelation is rho(h) = f a^|h| for h != 0. A short tau (0.5 s = 10 epochs) keeps the
  // estimators' variance small; 2000 warm-up epochs (200 tau) reach stationarity (c starts at 0).
  GnssSpec s = sim::gnss_top();
  s.correlated_fraction = 0.3;
  s.correlation_time = 0.5;
  GnssReceiver rx(s, 4242);
  const int warm = 2000, n = 40000;
  const double f = s.correlated_fraction, a = std::exp(-1.0 / (s.rate_hz * s.correlation_time));
  std::array<Series, 3> ep;
  for (int i = 0; i < warm + n; ++i) {
    const double t = i / s.rate_hz;
    const auto k = truth(t, Eigen::Vector3d(1, 2, 0), Eigen::Vector3d::Zero(), 0.4);
    rx.sample(k);
    GnssFix fx;
    REQUIRE(rx.poll(t + 1.0, fx));
    if (i < warm) continue;
    const Eigen::Vector3d dp = fx.p_map - (k.p_map + k.R_map_body * s.lever_arm);
    for (std::size_t j = 0; j < 3; ++j) ep[j].x.push_back(dp[static_cast<Eigen::Index>(j)]);
  }
  const auto rho = [&](int h) { return h == 0 ? 1.0 : f * std::pow(a, std::abs(h)); };
  const double N = static_cast<double>(n);
  const double se1 = std::sqrt(bartlett_var(rho, 1, N)), se10 = std::sqrt(bartlett_var(rho, 10, N));
  // Sample variance of a correlated series: var(s^2) / s^4 = (2 / N) sum_h rho(h)^2.
  double sum_rho2 = 0;
  for (int h = -2000; h <= 2000; ++h) sum_rho2 += rho(h) * rho(h);
  const double rel_se_sd = 0.5 * std::sqrt(2.0 * sum_rho2 / N);  // SE of s / sigma (half that of s^2)
  for (std::size_t j = 0; j < 3; ++j) {
    const double sigma = (j == 2 ? 2.0 : 1.0) * s.fixed.pos;
    const double r1 = ep[j].autocorr(1), r10 = ep[j].autocorr(10);
    std::cout << "gnss correlated axis " << j << ": std " << ep[j].stddev() << " (expect " << sigma << " +- "
              << 5 * rel_se_sd * sigma << "), r1 " << r1 << " (expect " << rho(1) << " +- " << 5 * se1 << "), r10 "
              << r10 << " (expect " << rho(10) << " +- " << 5 * se10 << ")\n";
    CHECK(std::abs(ep[j].stddev() - sigma) < 5 * rel_se_sd * sigma);
    CHECK(std::abs(r1 - rho(1)) < 5 * se1);
    CHECK(std::abs(r10 - rho(10)) < 5 * se10);
  }
}

// ------------------------------------------------------------------------------------ latency

TEST_CASE("sensors: GNSS fixes arrive after the spec's latency, in order", "[sensors]") {
  for (const double latency : {0.0, 0.03, 0.12}) {  // none, under one period, over two periods
    GnssSpec s = sim::gnss_top();
    s.latency = latency;
    GnssReceiver rx(s, 1);
    std::vector<GnssFix> got;
    std::vector<double> polled_at;
    // A 1 kHz computer clock polls; the receiver samples every 50 ticks (20 Hz).
    for (int tick = 0; tick < 4000; ++tick) {
      const double t = tick * 1e-3;
      if (tick % 50 == 0) rx.sample(truth(t, Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero(), 0.0));
      GnssFix f;
      while (rx.poll(t, f)) {
        got.push_back(f);
        polled_at.push_back(t);
      }
    }
    INFO("latency " << latency);
    // Every epoch whose arrival is inside the run came out: 80 epochs, minus those still in flight.
    std::size_t expect = 0;
    for (int e = 0; e < 80; ++e) expect += e * 0.05 + latency <= 3.999 + 1e-9 ? 1u : 0u;
    CHECK(got.size() == expect);
    bool lat_ok = true, not_early = true, prompt = true, ordered = true;
    for (std::size_t i = 0; i < got.size(); ++i) {
      lat_ok = lat_ok && std::abs(got[i].t_arrival - got[i].t - latency) < 1e-12;
      // The poll's 1e-9 s guard is far below the 1 ms clock: never early by more than that.
      not_early = not_early && polled_at[i] >= got[i].t_arrival - 1e-9;
      prompt = prompt && polled_at[i] < got[i].t_arrival + 1e-3;  // released on the first tick after arrival
      if (i > 0) ordered = ordered && got[i].t > got[i - 1].t;
    }
    CHECK(lat_ok);
    CHECK(not_early);
    CHECK(prompt);
    CHECK(ordered);
  }
}

// ------------------------------------------------------------------- dropouts, outliers, outages

TEST_CASE("sensors: GNSS dropout and outlier rates, jump sizes and outages", "[sensors]") {
  GnssSpec s = quiet_gnss();  // noise off: the only error left is the outlier jump
  s.dropout_prob = 0.2;
  s.outlier_prob = 0.1;
  s.outlier_min = 3.0;
  s.outlier_max = 12.0;
  GnssReceiver rx(s, 777);
  const int n = 20000;
  const Eigen::Vector3d v(3, 4, 0);
  const auto fixes = gnss_stream(rx, n, v);
  const double N = static_cast<double>(n);
  const double drops = N - static_cast<double>(fixes.size());
  // Binomial counts: 5 sigma = 5 sqrt(N p (1 - p)) (283 of 20000 at p = 0.2).
  std::cout << "gnss dropouts " << drops << " of " << n << " (expect " << N * s.dropout_prob << " +- "
            << 5 * std::sqrt(N * s.dropout_prob * (1 - s.dropout_prob)) << ")\n";
  CHECK(std::abs(drops - N * s.dropout_prob) < 5 * std::sqrt(N * s.dropout_prob * (1 - s.dropout_prob)));
  double outliers = 0, jump_sum = 0, cos_sum = 0;
  double jmin = std::numeric_limits<double>::infinity(), jmax = 0;
  bool flagged_only = true, vertical_clean = true;
  for (const auto& f : fixes) {
    const auto k = truth(f.t, Eigen::Vector3d(100, -50, 0) + v * f.t, v, 0.7);
    const Eigen::Vector3d d = f.p_map - (k.p_map + k.R_map_body * s.lever_arm);
    const double jump = d.head<2>().norm();
    vertical_clean = vertical_clean && std::abs(d.z()) < 1e-9;
    if (f.outlier) {
      ++outliers;
      jump_sum += jump;
      cos_sum += d.x() / jump;
      jmin = std::min(jmin, jump);
      jmax = std::max(jmax, jump);
    } else {
      flagged_only = flagged_only && jump < 1e-9;  // an unflagged fix is the exact truth
    }
  }
  const double m = static_cast<double>(fixes.size());
  std::cout << "gnss outliers " << outliers << " of " << m << " fixes (expect " << m * s.outlier_prob << " +- "
            << 5 * std::sqrt(m * s.outlier_prob * (1 - s.outlier_prob)) << "), jumps in [" << jmin << ", " << jmax
            << "] m\n";
  CHECK(std::abs(outliers - m * s.outlier_prob) < 5 * std::sqrt(m * s.outlier_prob * (1 - s.outlier_prob)));
  CHECK(flagged_only);
  CHECK(vertical_clean);
  CHECK(jmin >= s.outlier_min - 1e-9);
  CHECK(jmax <= s.outlier_max + 1e-9);
  // Jump length uniform on [min, max]: mean (min + max) / 2, SE (max - min) / sqrt(12 n); direction
  // uniform: mean cos 0 with SE 1 / sqrt(2 n).
  CHECK(std::abs(jump_sum / outliers - 0.5 * (s.outlier_min + s.outlier_max)) <
        5 * (s.outlier_max - s.outlier_min) / std::sqrt(12 * outliers));
  CHECK(std::abs(cos_sum / outliers) < 5 / std::sqrt(2 * outliers));

  // Outages [t0, t1): nothing inside, fixes right up to t0 and again from t1 on.
  GnssSpec so = quiet_gnss();
  so.outages = {{2.0, 3.5}, {10.0, 10.25}};
  GnssReceiver ro(so, 5);
  const auto fo = gnss_stream(ro, 400);  // 20 s
  bool none_inside = true;
  bool before = false, at_end = false;
  for (const auto& f : fo) {
    none_inside = none_inside && !(f.t >= 2.0 && f.t < 3.5) && !(f.t >= 10.0 && f.t < 10.25);
    before = before || std::abs(f.t - 1.95) < 1e-9;
    at_end = at_end || std::abs(f.t - 3.5) < 1e-9;
  }
  CHECK(none_inside);
  CHECK(before);
  CHECK(at_end);
  CHECK(fo.size() == 400u - 30u - 5u);  // 1.5 s and 0.25 s at 20 Hz
  // A schedule to None stops output too.
  GnssSpec sn = quiet_gnss();
  sn.solution_schedule = {{1.0, GnssSolution::None}, {2.0, GnssSolution::Fixed}};
  GnssReceiver rn(sn, 5);
  CHECK(gnss_stream(rn, 60).size() == 40u);
}

// --------------------------------------------------------------------------------- lever arms

TEST_CASE("sensors: GNSS antenna lever arm, hand-worked and general", "[sensors]") {
  // Yaw 90 deg, level: body x is map north. Antenna 1 m ahead, 0.5 m left, 1 m up; yaw rate 0.5 rad/s.
  GnssSpec s = quiet_gnss();
  s.lever_arm = Eigen::Vector3d(1.0, 0.5, 1.0);
  s.latency = 0.0;
  GnssReceiver rx(s, 3);
  rx.sample(truth(0.0, Eigen::Vector3d(10, 20, 0), Eigen::Vector3d(0, 30, 0), 0.5 * kPi, 0, 0,
                  Eigen::Vector3d(0, 0, 0.5)));
  GnssFix f;
  REQUIRE(rx.poll(0.0, f));
  // p + R l: ahead is +Y, left is -X: (10 - 0.5, 20 + 1, 1).
  CHECK(f.p_map.x() == Approx(9.5).margin(1e-12));
  CHECK(f.p_map.y() == Approx(21.0).margin(1e-12));
  CHECK(f.p_map.z() == Approx(1.0).margin(1e-12));
  // v + R (omega x l): omega x l = (-0.25, 0.5, 0) in body, i.e. (-0.5, -0.25, 0) in the map.
  CHECK(f.v_map.x() == Approx(-0.5).margin(1e-12));
  CHECK(f.v_map.y() == Approx(29.75).margin(1e-12));
  CHECK(f.v_map.z() == Approx(0.0).margin(1e-12));
  CHECK(f.heading == Approx(0.5 * kPi).margin(1e-12));

  // General attitude and rates along a constant-velocity path, with the default noise compared as
  // a mean: over 4000 fixed epochs (white share only) the mean error has SE sigma / sqrt(N).
  GnssSpec g = sim::gnss_side();
  g.correlated_fraction = 0.0;
  g.latency = 0.0;
  GnssReceiver rg(g, 8);
  const Eigen::Vector3d v(12, -7, 0), om(0.05, -0.03, 0.6);
  Eigen::Vector3d sum_dp = Eigen::Vector3d::Zero(), sum_dv = Eigen::Vector3d::Zero();
  const int n = 4000;
  for (int i = 0; i < n; ++i) {
    const double t = i / g.rate_hz;
    const auto k = truth(t, Eigen::Vector3d(5, 6, 0) + v * t, v, 2.0, 0.08, -0.04, om);
    rg.sample(k);
    REQUIRE(rg.poll(t, f));
    // Expected antenna by explicit components of R = Rz Ry Rx and a hand cross product.
    const Eigen::Vector3d l = g.lever_arm;
    const Eigen::Vector3d wxl(om.y() * l.z() - om.z() * l.y(), om.z() * l.x() - om.x() * l.z(),
                              om.x() * l.y() - om.y() * l.x());
    sum_dp += f.p_map - (k.p_map + k.R_map_body * l);
    sum_dv += f.v_map - (k.v_map + k.R_map_body * wxl);
  }
  const double N = static_cast<double>(n);
  for (int a = 0; a < 3; ++a) {
    const double sc = a == 2 ? 2.0 : 1.0;
    CHECK(std::abs(sum_dp[a] / N) < 5 * sc * g.fixed.pos / std::sqrt(N));
    CHECK(std::abs(sum_dv[a] / N) < 5 * sc * g.fixed.vel / std::sqrt(N));
  }
}

// ------------------------------------------------------------------------------------------ IMU

TEST_CASE("sensors: IMU mounting rotation and lever arm with noise off", "[sensors]") {
  // Identity mount, 1 m ahead of the CoG, yawing at 2 rad/s: centripetal -w^2 l = (-4, 0, 0).
  sim::ImuSpec s = quiet_imu(sim::novatel_imu("a", Eigen::Vector3d(1.0, 0.0, 0.0)));
  sim::ImuModel imu(s, 1);
  auto k = truth(0.0, Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero(), 0.0, 0, 0, Eigen::Vector3d(0, 0, 2.0));
  auto r = imu.sample(k);
  CHECK(r.gyro.isApprox(Eigen::Vector3d(0, 0, 2.0)));
  CHECK((r.accel - Eigen::Vector3d(-4.0, 0.0, kGravity)).norm() < 1e-12);
  // Next sample, 8 ms later, at 2.5 rad/s: omega_dot = 62.5 rad/s^2, tangential (0, 62.5, 0), centripetal -6.25.
  k = truth(0.008, Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero(), 0.0, 0, 0, Eigen::Vector3d(0, 0, 2.5));
  r = imu.sample(k);
  CHECK((r.accel - Eigen::Vector3d(-6.25, 62.5, kGravity)).norm() < 1e-9);

  // The VectorNav mount Rx(pi) Rz(pi/2) maps IMU x -> body -y, IMU y -> body -x, IMU z -> body -z,
  // so an IMU reads (-b_y, -b_x, -b_z) of a body vector b.
  sim::ImuSpec vn = quiet_imu(sim::vectornav_imu(Eigen::Vector3d(0.3, -0.2, 0.1)));
  sim::ImuModel iv(vn, 1);
  const Eigen::Vector3d w(0.1, 0.2, 0.3), l = vn.lever_arm;
  k = truth(0.0, Eigen::Vector3d::Zero(), Eigen::Vector3d(20, 0, 0), 0.3, 0.05, -0.02, w);
  k.f_body += Eigen::Vector3d(1.5, -3.0, 0.2);  // some acceleration on top of gravity
  r = iv.sample(k);
  const auto body_to_vn = [](const Eigen::Vector3d& b) { return Eigen::Vector3d(-b.y(), -b.x(), -b.z()); };
  CHECK((r.gyro - body_to_vn(w)).norm() < 1e-12);
  // f + w x (w x l) (omega_dot = 0 on the first sample), written out: w x l and w x (w x l).
  const Eigen::Vector3d wxl(w.y() * l.z() - w.z() * l.y(), w.z() * l.x() - w.x() * l.z(), w.x() * l.y() - w.y() * l.x());
  const Eigen::Vector3d wxwxl(w.y() * wxl.z() - w.z() * wxl.y(), w.z() * wxl.x() - w.x() * wxl.z(),
                              w.x() * wxl.y() - w.y() * wxl.x());
  CHECK((r.accel - body_to_vn(k.f_body + wxwxl)).norm() < 1e-12);
  // Second sample one period later with a new rate: the tangential term uses the finite-difference omega_dot.
  const double dt = 1.0 / vn.rate_hz;
  const Eigen::Vector3d w2(0.12, 0.15, 0.5), wd = (w2 - w) / dt;
  auto k2 = k;
  k2.t = dt;
  k2.omega_body = w2;
  r = iv.sample(k2);
  const Eigen::Vector3d expect = k2.f_body + wd.cross(l) + w2.cross(w2.cross(l));
  CHECK((r.gyro - body_to_vn(w2)).norm() < 1e-12);
  CHECK((r.accel - body_to_vn(expect)).norm() < 1e-9);
}

TEST_CASE("sensors: IMU white noise, initial bias and bias random walk", "[sensors]") {
  // White noise: with bias terms off, reading - truth has std density / sqrt(dt) per axis.
  sim::ImuSpec s = sim::novatel_imu("a", Eigen::Vector3d(0.2, 0.1, 0.0));
  s.gyro_bias0 = s.accel_bias0 = s.gyro_bias_rw = s.accel_bias_rw = 0.0;
  sim::ImuModel imu(s, 17);
  const auto k = truth(0.0, Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero(), 0.0);
  const int n = 20000;  // SE of a std dev 0.5 %, 5 sigma 2.5 %
  std::array<Series, 3> eg, ea;
  for (int i = 0; i < n; ++i) {
    auto ki = k;
    ki.t = i / s.rate_hz;
    const auto r = imu.sample(ki);
    for (std::size_t a = 0; a < 3; ++a) {
      const auto ai = static_cast<Eigen::Index>(a);
      eg[a].x.push_back(r.gyro[ai]);
      ea[a].x.push_back(r.accel[ai] - ki.f_body[ai]);
    }
  }
  const double sg = s.gyro_noise * std::sqrt(s.rate_hz), sa = s.accel_noise * std::sqrt(s.rate_hz);
  for (std::size_t a = 0; a < 3; ++a) {
    std::cout << "imu axis " << a << ": gyro std " << eg[a].stddev() << " (expect " << sg << "), accel std "
              << ea[a].stddev() << " (expect " << sa << ")\n";
    CHECK(std::abs(eg[a].stddev() - sg) < 5 * sd_se(sg, n));
    CHECK(std::abs(ea[a].stddev() - sa) < 5 * sd_se(sa, n));
  }

  // Bias: across M seeds and 3 axes, b(0) ~ N(0, bias0^2) and b(T) - b(0) ~ N(0, rw^2 T). The
  // normalised sums of squares are chi-square with k = 3M dof: mean k, sd sqrt(2k) (5 sd = 20 %).
  sim::ImuSpec b = sim::vectornav_imu(Eigen::Vector3d::Zero());
  const int seeds = 400, steps = 400;  // 2 s at 200 Hz, read at 0.5 s and 2 s
  const double dt = 1.0 / b.rate_hz, kdof = 3.0 * seeds;
  double chi_g0 = 0, chi_a0 = 0, chi_g1 = 0, chi_a1 = 0, chi_g2 = 0, chi_a2 = 0;
  const double T1 = 100 * dt, T2 = steps * dt;
  for (int sd = 0; sd < seeds; ++sd) {
    sim::ImuModel m(b, static_cast<std::uint64_t>(1000 + sd));
    const Eigen::Vector3d g0 = m.gyro_bias(), a0 = m.accel_bias();
    chi_g0 += g0.squaredNorm() / (b.gyro_bias0 * b.gyro_bias0);
    chi_a0 += a0.squaredNorm() / (b.accel_bias0 * b.accel_bias0);
    for (int i = 1; i <= steps; ++i) {
      auto ki = k;
      ki.t = i * dt;
      (void)m.sample(ki);
      if (i == 100) {
        chi_g1 += (m.gyro_bias() - g0).squaredNorm() / (b.gyro_bias_rw * b.gyro_bias_rw * T1);
        chi_a1 += (m.accel_bias() - a0).squaredNorm() / (b.accel_bias_rw * b.accel_bias_rw * T1);
      }
    }
    chi_g2 += (m.gyro_bias() - g0).squaredNorm() / (b.gyro_bias_rw * b.gyro_bias_rw * T2);
    chi_a2 += (m.accel_bias() - a0).squaredNorm() / (b.accel_bias_rw * b.accel_bias_rw * T2);
  }
  const double tol = 5 * std::sqrt(2 * kdof);
  std::cout << "imu bias chi2 (dof " << kdof << " +- " << tol << "): b0 gyro " << chi_g0 << " accel " << chi_a0
            << "; rw at " << T1 << " s gyro " << chi_g1 << " accel " << chi_a1 << "; at " << T2 << " s gyro "
            << chi_g2 << " accel " << chi_a2 << "\n";
  for (const double c : {chi_g0, chi_a0, chi_g1, chi_a1, chi_g2, chi_a2}) CHECK(std::abs(c - kdof) < tol);
}

// ------------------------------------------------------------------------------- wheel speeds

TEST_CASE("sensors: wheel speeds are CAN-quantised, unbiased by dither, split by yaw rate", "[sensors]") {
  WheelRig rig;
  const double q = 1.0 / 36.0;  // 0.1 km/h in m/s
  const auto& p = rig.model.params();
  const double r = 0.25, delta = 0.02;
  rig.place(r, delta, 30.0 + 0.3 * q, 0.01);  // a speed between two quanta
  const sim::EgoState& x = rig.simu.ego();
  const double vf = x[S::omega_f] * p.wheel_radius, vr = x[S::omega_r] * p.wheel_radius, h = 0.5 * p.track_width;
  const std::array<double, 4> truth_v{vf - r * h, vf + r * h, vr - r * h, vr + r * h};  // inner (left) wheels slower

  // Noise off: each reading is the truth rounded to the nearest quantum, so within q/2 of it.
  sim::WheelSpeedSpec quiet;
  quiet.noise = 0.0;
  quiet.steer_noise = 0.0;
  sim::WheelSpeedSensor w0(quiet, p, 1);
  const auto r0 = w0.sample(rig.simu);
  for (std::size_t i = 0; i < 4; ++i) CHECK(std::abs(r0.speed[i] - truth_v[i]) <= 0.5 * q + 1e-12);
  CHECK(r0.steer == delta);
  // Left/right of an axle differ by the yaw rate times the track width (each r h from the axle), to one quantum.
  CHECK(std::abs((r0.speed[1] - r0.speed[0]) - r * p.track_width) <= q + 1e-12);
  CHECK(std::abs((r0.speed[3] - r0.speed[2]) - r * p.track_width) <= q + 1e-12);

  // Default noise (0.01 m/s = 0.36 q) dithers the rounding.
  sim::WheelSpeedSpec spec;
  sim::WheelSpeedSensor ws(spec, p, 2);
  const int n = 20000;
  std::array<double, 4> sum{};
  Series steer;
  bool on_grid = true;
  for (int k = 0; k < n; ++k) {
    const auto rd = ws.sample(rig.simu);
    for (std::size_t i = 0; i < 4; ++i) {
      sum[i] += rd.speed[i];
      const double m = rd.speed[i] / q;
      on_grid = on_grid && std::abs(m - std::round(m)) < 1e-9;  // an integer multiple of 0.1 km/h
    }
    steer.x.push_back(rd.steer - delta);
  }
  CHECK(on_grid);
  // Mean of round((v + e) / q) q, e ~ N(0, s^2): random part SE sqrt(s^2 + q^2/12) / sqrt(N) (the
  // reading's variance, quantisation as uniform), plus the deterministic dither residue whose Fourier
  // series is bounded by sum_k q / (pi k) exp(-2 pi^2 k^2 s^2 / q^2) (0.025 q at s = 0.36 q).
  double residue = 0;
  for (int k = 1; k <= 50; ++k)
    residue += q / (kPi * k) * std::exp(-2 * kPi * kPi * k * k * spec.noise * spec.noise / (q * q));
  const double N = static_cast<double>(n);
  const double tol = 5 * std::sqrt(spec.noise * spec.noise + q * q / 12) / std::sqrt(N) + residue;
  for (std::size_t i = 0; i < 4; ++i) {
    std::cout << "wheel " << i << ": mean " << sum[i] / N << " truth " << truth_v[i] << " (+- " << tol << ")\n";
    CHECK(std::abs(sum[i] / N - truth_v[i]) < tol);
  }
  CHECK(std::abs((sum[1] - sum[0]) / N - r * p.track_width) < 2 * tol);
  CHECK(std::abs(steer.stddev() - spec.steer_noise) < 5 * sd_se(spec.steer_noise, N));
  CHECK(std::abs(steer.mean()) < 5 * spec.steer_noise / std::sqrt(N));
}

// ------------------------------------------------------------------------------------- truth

TEST_CASE("sensors: truth kinematics on the banked LVMS turn", "[sensors]") {
  // Slow (1 m/s), on the centreline and aligned with it at mid-turn: roll is the bank, pitch 0
  // (no grade), and the accelerometer-frame specific force is gravity tilted by the bank,
  // f = (0, g sin(bank), g cos(bank)) up to the small drag and the centripetal v^2 kappa.
  const track::Track tr = track::lvms();
  const model::DynamicSingleTrack model;
  sim::Simulator sm(tr, model);
  double s_turn = 0, bank = 0;
  for (double s = 0; s < tr.length(); s += 5.0)
    if (std::abs(tr.bank(s)) > std::abs(bank)) {
      bank = tr.bank(s);
      s_turn = s;
    }
  REQUIRE(std::abs(bank) > 0.05);
  const double v = 1.0;
  sm.set_ego(model.rolling_state(tr.position(s_turn).x(), tr.position(s_turn).y(), tr.heading(s_turn), v), 1);
  const sim::TruthKinematics k = sim::truth_kinematics(sm);
  CHECK(k.p_map.x() == Approx(tr.position(s_turn).x()));
  CHECK(k.p_map.y() == Approx(tr.position(s_turn).y()));
  CHECK(k.v_map.norm() == Approx(v));
  CHECK(k.yaw == Approx(tr.heading(s_turn)));
  CHECK(k.roll == Approx(bank).margin(1e-6));
  CHECK(k.pitch == Approx(0.0).margin(1e-6));
  CHECK((k.R_map_body.transpose() * k.R_map_body - Eigen::Matrix3d::Identity()).norm() < 1e-12);
  // Margin 0.1 m/s^2: rolling resistance and drag at 1 m/s, and v^2 kappa < 0.01 m/s^2.
  CHECK(k.f_body.y() == Approx(kGravity * std::sin(bank)).margin(0.1));
  CHECK(k.f_body.z() == Approx(kGravity * std::cos(bank)).margin(0.1));
}

// -------------------------------------------------------------------------------- bad specs

TEST_CASE("sensors: bad specs throw InputError", "[sensors]") {
  const auto gnss_throws = [](auto edit) {
    GnssSpec s;
    edit(s);
    CHECK_THROWS_AS(GnssReceiver(s, 1), InputError);
  };
  gnss_throws([](GnssSpec& s) { s.rate_hz = 0.0; });
  gnss_throws([](GnssSpec& s) { s.rate_hz = -20.0; });
  gnss_throws([](GnssSpec& s) { s.rate_hz = std::numeric_limits<double>::quiet_NaN(); });
  gnss_throws([](GnssSpec& s) { s.latency = -0.01; });
  gnss_throws([](GnssSpec& s) { s.dropout_prob = -0.1; });
  gnss_throws([](GnssSpec& s) { s.dropout_prob = 1.1; });
  gnss_throws([](GnssSpec& s) { s.outlier_prob = -1e-3; });
  gnss_throws([](GnssSpec& s) { s.outlier_prob = 2.0; });
  gnss_throws([](GnssSpec& s) { s.outlier_min = 5.0, s.outlier_max = 4.0; });
  gnss_throws([](GnssSpec& s) { s.outlier_min = -1.0; });
  gnss_throws([](GnssSpec& s) { s.correlated_fraction = 1.5; });
  gnss_throws([](GnssSpec& s) { s.correlated_fraction = -0.5; });
  gnss_throws([](GnssSpec& s) { s.correlation_time = 0.0; });
  CHECK_NOTHROW(GnssReceiver(GnssSpec{}, 1));

  const auto imu_throws = [](auto edit) {
    sim::ImuSpec s;
    edit(s);
    CHECK_THROWS_AS(sim::ImuModel(s, 1), InputError);
  };
  imu_throws([](sim::ImuSpec& s) { s.rate_hz = 0.0; });
  imu_throws([](sim::ImuSpec& s) { s.gyro_noise = -1e-5; });
  imu_throws([](sim::ImuSpec& s) { s.accel_noise = -1e-5; });
  imu_throws([](sim::ImuSpec& s) { s.gyro_bias_rw = -1e-5; });
  imu_throws([](sim::ImuSpec& s) { s.accel_bias0 = -1e-5; });
  CHECK_NOTHROW(sim::ImuModel(sim::ImuSpec{}, 1));

  const model::VehicleParams p = model::DynamicSingleTrack().params();
  const auto ws_throws = [&](auto edit) {
    sim::WheelSpeedSpec s;
    edit(s);
    CHECK_THROWS_AS(sim::WheelSpeedSensor(s, p, 1), InputError);
  };
  ws_throws([](sim::WheelSpeedSpec& s) { s.rate_hz = 0.0; });
  ws_throws([](sim::WheelSpeedSpec& s) { s.quantum_kph = 0.0; });
  ws_throws([](sim::WheelSpeedSpec& s) { s.noise = -0.01; });
  ws_throws([](sim::WheelSpeedSpec& s) { s.steer_noise = -0.01; });
}

TEST_CASE("sensors: a solution change rescales the correlated error; latency beyond the queue is refused",
          "[sensors]") {
  // Single-point (1.2 m) for 20 s, then RTK fixed (1 cm): the first fixed fix must carry the
  // fixed error level it reports. Before the rescale the correlated share grown under single
  // (0.66 m) carried over, 65x the reported 1 cm. 300 seeds; the std of the first fixed fix's
  // x error is then within 5 standard errors of the sample std dev: 0.01 * 5 / sqrt(598) = 2 mm.
  constexpr int kSeeds = 300;
  Series ex;
  for (int seed = 1; seed <= kSeeds; ++seed) {
    GnssSpec s;
    s.solution_schedule = {{0.0, GnssSolution::Single}, {20.0, GnssSolution::Fixed}};
    GnssReceiver rx(s, static_cast<std::uint64_t>(seed));
    for (int i = 0; i <= 400; ++i) {
      const double t = static_cast<double>(i) / s.rate_hz;
      const auto k = truth(t, Eigen::Vector3d(0, 0, 0), Eigen::Vector3d::Zero(), 0.3);
      rx.sample(k);
      GnssFix f;
      while (rx.poll(t + 1e6, f))
        if (f.solution == GnssSolution::Fixed) {
          ex.x.push_back(f.p_map.x() - (k.R_map_body * s.lever_arm).x());
          REQUIRE(f.p_std.x() == Approx(0.01));
        }
    }
  }
  REQUIRE(ex.x.size() == kSeeds);  // exactly the one fixed epoch at t = 20 s per seed
  INFO("first fixed fix: x error std " << ex.stddev() << " m, reported 0.01 m");
  CHECK(std::abs(ex.stddev() - 0.01) < 5.0 * sd_se(0.01, kSeeds));

  // 16 fixes in flight fill the queue; the spec is refused rather than silently dropping fixes.
  GnssSpec late;
  late.latency = 0.8;  // 16 epochs at 20 Hz
  CHECK_THROWS_AS(GnssReceiver(late, 1), InputError);
  late.latency = 0.7;  // 14 in flight: fine, and every fix still comes out
  GnssReceiver ok(late, 1);
  int out = 0;
  for (int i = 0; i < 200; ++i) {
    const double t = i / late.rate_hz;
    ok.sample(truth(t, Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero(), 0.0));
    GnssFix f;
    while (ok.poll(t, f)) ++out;
  }
  CHECK(out == 200 - 14);  // the last 14 are still in flight at the end
}
