#pragma once
/// @file integrators.hpp
/// Fixed-step integrators as policies: `Integrator::step(model, x, u, h, args...)`. The models'
/// derivative signatures are (x, u, args..., J_xdot_x*, J_xdot_u*).
#include <Eigen/Dense>

namespace ars::model {

/// Classical fourth-order Runge-Kutta; the input is held over the step (zero-order hold).
struct Rk4 {
  template <typename Model, typename State, typename Input, typename... Args>
  [[nodiscard]] static State step(const Model& model, const State& x, const Input& u, double h,
                                  const Args&... args) {
    using T = typename State::Scalar;
    const T hh = T(h);
    const State k1 = model.derivative(x, u, args...);
    const State k2 = model.derivative(State(x + T(0.5) * hh * k1), u, args...);
    const State k3 = model.derivative(State(x + T(0.5) * hh * k2), u, args...);
    const State k4 = model.derivative(State(x + hh * k3), u, args...);
    return x + (hh / T(6.0)) * (k1 + T(2.0) * k2 + T(2.0) * k3 + k4);
  }
};

/// Linearly implicit (Rosenbrock-)Euler: x+ = x + (I - h J)^-1 h f(x). One Jacobian and one LU
/// per step, first order, L-stable: it stays stable on the stiff wheel-spin modes at low speed,
/// where the wheel's time constant I_w V / (C_kappa R^2) falls far below any practical step.
struct LinearlyImplicitEuler {
  template <typename Model, typename State, typename Input, typename... Args>
  [[nodiscard]] static State step(const Model& model, const State& x, const Input& u, double h,
                                  const Args&... args) {
    using T = typename State::Scalar;
    constexpr int N = State::RowsAtCompileTime;
    Eigen::Matrix<T, N, N> J;
    const State f = model.derivative(x, u, args..., &J);
    const Eigen::Matrix<T, N, N> A = Eigen::Matrix<T, N, N>::Identity() - T(h) * J;
    return x + A.partialPivLu().solve(State(T(h) * f));
  }
};

}  // namespace ars::model
