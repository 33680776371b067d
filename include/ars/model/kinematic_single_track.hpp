#pragma once
/// @file kinematic_single_track.hpp
/// Kinematic single-track model referenced at the CoG (Rajamani 2011, sec. 2.2, eq. 2.12-2.14).
#include <Eigen/Core>
#include <cmath>
#include <type_traits>

#include "ars/core/error.hpp"
#include "ars/model/jacobian.hpp"

namespace ars::model {

struct KinState {
  static constexpr int X = 0;    ///< map east [m]
  static constexpr int Y = 1;    ///< map north [m]
  static constexpr int psi = 2;  ///< yaw [rad]
  static constexpr int v = 3;    ///< speed at the CoG [m/s]
  static constexpr int size = 4;
};
struct KinInput {
  static constexpr int delta = 0;  ///< road-wheel angle [rad]
  static constexpr int accel = 1;  ///< longitudinal acceleration [m/s^2]
  static constexpr int size = 2;
};

class KinematicSingleTrack {
 public:
  static constexpr int kNx = KinState::size;
  static constexpr int kNu = KinInput::size;
  template <typename T> using State = Eigen::Matrix<T, kNx, 1>;
  template <typename T> using Input = Eigen::Matrix<T, kNu, 1>;

  KinematicSingleTrack(double lf, double lr) : lf_(lf), lr_(lr) {
    if (!(lf > 0.0 && lr > 0.0)) throw InputError("KinematicSingleTrack: lf and lr must be > 0");
  }

  [[nodiscard]] double wheelbase() const { return lf_ + lr_; }

  template <typename T>
  [[nodiscard]] State<T> derivative(const State<T>& x, const Input<T>& u,
                                    std::type_identity_t<Eigen::Matrix<T, kNx, kNx>>* J_xdot_x = nullptr,
                                    std::type_identity_t<Eigen::Matrix<T, kNx, kNu>>* J_xdot_u = nullptr) const {
    const auto f = [this](const auto& xs, const auto& us) { return this->eval(xs, us); };
    return evaluate_with_jacobians<kNx, kNx, kNu>(f, x, u, J_xdot_x, J_xdot_u);
  }

  /// Side-slip angle at the CoG for a road-wheel angle (Rajamani eq. 2.13).
  template <typename T>
  [[nodiscard]] T slip_angle(const T& delta) const {
    using std::atan;
    using std::tan;
    return atan(T(lr_ / wheelbase()) * tan(delta));
  }

 private:
  template <typename T>
  State<T> eval(const State<T>& x, const Input<T>& u) const {
    using std::cos;
    using std::sin;
    using std::tan;
    const T beta = slip_angle(u[KinInput::delta]);
    const T v = x[KinState::v];
    State<T> xd;
    xd[KinState::X] = v * cos(x[KinState::psi] + beta);
    xd[KinState::Y] = v * sin(x[KinState::psi] + beta);
    xd[KinState::psi] = v * cos(beta) * tan(u[KinInput::delta]) / T(wheelbase());
    xd[KinState::v] = u[KinInput::accel];
    return xd;
  }

  double lf_;
  double lr_;
};

}  // namespace ars::model
