// Example: the error-state EKF (ars/estimation/eskf.hpp) on IMU and GNSS samples read from CSV.
//
//   example_eskf_from_csv IMU.csv GNSS.csv OUT.csv [TRUTH.csv]
//
// `ars-sim export-sensors SCENARIO --out DIR` writes such files (DIR/imu.csv, gnss.csv, truth.csv).
// Every file starts with this header line; one row per sample, in time order:
//   IMU.csv    t,gx,gy,gz,ax,ay,az        t [s]; angular rate [rad/s] and specific force [m/s^2]
//              in the body frame (x forward, y left, z up) at the centre of gravity
//   GNSS.csv   t,t_arrival,x,y,z,sx,sy,sz,vx,vy,vz,svx,svy,svz,heading,heading_std,lever_x,lever_y,lever_z
//              validity and arrival time [s]; antenna position (map ENU) and std devs [m]; antenna
//              velocity and std devs [m/s]; vehicle yaw from the dual antenna and std dev [rad];
//              the antenna's lever arm from the CoG in the body frame [m]
//   TRUTH.csv  t,x,y,z,vx,vy,vz,roll,pitch,yaw   the CoG's true map position [m], velocity [m/s]
//              and ZYX attitude [rad], one row per IMU.csv row
// OUT.csv: the estimate in TRUTH.csv's columns plus pos_std, its horizontal std dev [m], at every
// IMU sample from the first fix on. Exits 1 if most fixes are refused or, with TRUTH.csv, if the
// horizontal position RMSE is above 0.5 m; 2 on bad input (missing file, wrong header or column
// count, a bad number: "FILE:LINE: ...").
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <string>
#include <vector>

#include "ars/core/error.hpp"
#include "ars/core/numeric_csv.hpp"
#include "ars/estimation/eskf.hpp"

int main(int argc, char** argv) try {
  using namespace ars::estimation;
  if (argc != 4 && argc != 5) {
    std::cerr << "usage: example_eskf_from_csv IMU.csv GNSS.csv OUT.csv [TRUTH.csv]\n";
    return 2;
  }
  const ars::NumericCsv imu = ars::read_numeric_csv(argv[1], "t,gx,gy,gz,ax,ay,az");
  const ars::NumericCsv gnss = ars::read_numeric_csv(argv[2], "t,t_arrival,x,y,z,sx,sy,sz,vx,vy,vz,svx,svy,svz,heading,heading_std,"
                                      "lever_x,lever_y,lever_z");
  const ars::NumericCsv truth = argc == 5 ? ars::read_numeric_csv(argv[4], "t,x,y,z,vx,vy,vz,roll,pitch,yaw")
                                           : ars::NumericCsv{};
  if (truth.rows() > 0 && truth.rows() != imu.rows())
    throw ars::InputError(std::string(argv[4]) + ": needs one row per IMU row");

  // Settings: the noise densities of one 125 Hz IMU held over each sample interval; the rest
  // (IMQ weighting of the residuals, GNSS error model, 0.5 s of history) at the defaults.
  EskfSettings<double> settings;
  settings.accel_noise = 1e-2;  // [m/s^2/sqrt(Hz)]
  settings.gyro_noise = 3e-4;   // [rad/s/sqrt(Hz)]
  Eskf<double> eskf(settings);

  std::ofstream out(argv[3]);
  if (!out) throw ars::InputError(std::string("cannot write '") + argv[3] + "'");
  out << "t,x,y,z,vx,vy,vz,roll,pitch,yaw,pos_std\n";
  std::size_t g = 0;  // next GNSS row
  double se = 0.0;
  int n_err = 0;
  for (std::size_t i = 0; i < imu.rows(); ++i) {
    const double* m = imu.row(i);
    const ImuSample<double> sample{m[0], {m[1], m[2], m[3]}, {m[4], m[5], m[6]}};
    if (!eskf.initialised()) {
      // Start at the first fix that has arrived: position and yaw from GNSS, roll and pitch
      // levelled from the accelerometer (exact at constant speed; the fixes of the first second
      // correct the tilt an accelerating car shows), generous initial std devs.
      if (g >= gnss.rows() || gnss.value(g, 1) > sample.t) continue;
      const double* f = gnss.row(g++);
      const Eigen::Vector3d a = sample.accel;
      NominalState<double> x0;
      x0.q = Eigen::AngleAxisd(f[14], Eigen::Vector3d::UnitZ()) *
             Eigen::AngleAxisd(std::atan2(-a.x(), std::hypot(a.y(), a.z())), Eigen::Vector3d::UnitY()) *
             Eigen::AngleAxisd(std::atan2(a.y(), a.z()), Eigen::Vector3d::UnitX());
      x0.p = Eigen::Vector3d(f[2], f[3], f[4]) - x0.q * Eigen::Vector3d(f[16], f[17], f[18]);
      x0.v = Eigen::Vector3d(f[8], f[9], f[10]);
      Eigen::Matrix<double, 18, 1> var;
      var << Eigen::Vector3d::Constant(0.1), Eigen::Vector3d::Constant(0.01), 0.01, 0.01, 1e-4,
          Eigen::Vector3d::Constant(2.5e-3), Eigen::Vector3d::Constant(1e-6), settings.gnss_bias_sigma.cwiseAbs2();
      eskf.init(f[0], x0, var.asDiagonal().toDenseMatrix());
    }
    eskf.propagate(sample);
    // Every fix that has arrived by now, fused at its own (earlier) validity time.
    for (; g < gnss.rows() && gnss.value(g, 1) <= sample.t; ++g) {
      const double* f = gnss.row(g);
      const Eigen::Vector3d lever(f[16], f[17], f[18]);
      eskf.update_position({f[0], {f[2], f[3], f[4]}, lever, {f[5], f[6], f[7]}});
      eskf.update_velocity({f[0], {f[8], f[9], f[10]}, lever, {f[11], f[12], f[13]}});
      eskf.update_heading({f[0], f[14], f[15]});
    }
    const NominalState<double>& x = eskf.state();
    const Eigen::Vector3d e = eskf.euler();  // roll, pitch, yaw
    const double pos_std = std::sqrt(eskf.covariance()(0, 0) + eskf.covariance()(1, 1));
    char buf[256];
    std::snprintf(buf, sizeof buf, "%.4f,%.4f,%.4f,%.4f,%.4f,%.4f,%.4f,%.6f,%.6f,%.6f,%.4f\n", sample.t, x.p.x(),
                  x.p.y(), x.p.z(), x.v.x(), x.v.y(), x.v.z(), e.x(), e.y(), e.z(), pos_std);
    out << buf;
    if (truth.rows() > 0 && std::abs(truth.value(i, 0) - sample.t) > 1e-6)
      throw ars::ParseError(argv[4], static_cast<int>(i) + 2, "time differs from the IMU row's");
    if (truth.rows() > 0 && sample.t > 3.0) {  // after a 3 s warm-up
      se += std::pow(x.p.x() - truth.value(i, 1), 2) + std::pow(x.p.y() - truth.value(i, 2), 2);
      ++n_err;
    }
  }
  if (!eskf.initialised()) throw ars::InputError("no GNSS fix arrived during the IMU data");
  const long long fused = eskf.fused(Channel::Position);
  std::printf("%zu IMU samples, %zu GNSS fixes: %lld position, %lld velocity, %lld heading updates fused\n",
              imu.rows(), gnss.rows(), fused, eskf.fused(Channel::Velocity), eskf.fused(Channel::Heading));
  if (2 * fused < static_cast<long long>(g)) {
    std::printf("FAIL: most fixes were refused (the filter diverged)\n");
    return 1;
  }
  if (n_err == 0) return 0;
  const double rmse = std::sqrt(se / n_err);
  std::printf("horizontal position RMSE against the truth: %.3f m\n", rmse);
  return std::isfinite(rmse) && rmse < 0.5 ? 0 : 1;
} catch (const std::exception& e) {
  std::cerr << "example_eskf_from_csv: " << e.what() << "\n";
  return 2;
}
