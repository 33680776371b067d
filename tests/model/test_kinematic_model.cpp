#include <catch2/catch.hpp>

#include "ars/model/integrators.hpp"
#include "ars/model/kinematic_single_track.hpp"

using namespace ars::model;

TEMPLATE_TEST_CASE("kinematic model drives the analytic circle", "[model][kinematic]", double, float) {
  using T = TestType;
  const KinematicSingleTrack k(1.7, 1.3);
  const double delta = 0.1, v = 10.0;
  // R = L / (cos(beta) tan(delta)) around the instantaneous centre (Rajamani eq. 2.11).
  const double beta = std::atan(1.3 / 3.0 * std::tan(delta));
  const double R = 3.0 / (std::cos(beta) * std::tan(delta));
  Eigen::Matrix<T, 4, 1> x(T(0), T(0), T(0), T(v));
  const Eigen::Matrix<T, 2, 1> u(T(delta), T(0));
  const double t_quarter = (ars::kPi / 2) * R / v;
  const int n = 2000;
  for (int i = 0; i < n; ++i) x = Rk4::step(k, x, u, t_quarter / n);
  // After a quarter circle the heading turned by pi/2 exactly (psi_dot is constant).
  const double tol = std::is_same_v<T, float> ? 1e-4 : 1e-10;
  CHECK(double(x[KinState::psi]) == Approx(ars::kPi / 2).margin(tol));
  // The CoG moves on a circle of radius R: chord from start to here is R sqrt(2).
  CHECK(std::hypot(double(x[0]), double(x[1])) == Approx(R * std::sqrt(2.0)).epsilon(std::is_same_v<T, float> ? 1e-4 : 1e-9));
}

TEST_CASE("kinematic Jacobians match finite differences", "[model][kinematic][jacobian]") {
  const KinematicSingleTrack k(1.7, 1.3);
  const Eigen::Vector4d x(1, 2, 0.4, 12);
  const Eigen::Vector2d u(0.05, 1.0);
  Eigen::Matrix4d Jx;
  Eigen::Matrix<double, 4, 2> Ju;
  (void)k.derivative(x, u, &Jx, &Ju);
  for (int i = 0; i < 4; ++i) {
    Eigen::Vector4d xp = x, xm = x;
    xp[i] += 1e-6; xm[i] -= 1e-6;
    const Eigen::Vector4d col = (k.derivative(xp, u) - k.derivative(xm, u)) / 2e-6;
    CHECK((col - Jx.col(i)).norm() < 1e-7 * std::max(1.0, col.norm()));
  }
  for (int i = 0; i < 2; ++i) {
    Eigen::Vector2d up = u, um = u;
    up[i] += 1e-6; um[i] -= 1e-6;
    const Eigen::Vector4d col = (k.derivative(x, up) - k.derivative(x, um)) / 2e-6;
    CHECK((col - Ju.col(i)).norm() < 1e-7 * std::max(1.0, col.norm()));
  }
}

TEST_CASE("kinematic model rejects non-physical geometry", "[model][kinematic]") {
  CHECK_THROWS_AS(KinematicSingleTrack(0.0, 1.0), ars::InputError);
}
