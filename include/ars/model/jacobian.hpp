#pragma once
/// @file jacobian.hpp
/// Exact Jacobians of a templated vector function by forward-mode AD with ars::Dual. Works for
/// any value scalar the function accepts, nested AD types (ceres::Jet) included.
#include <Eigen/Core>

#include "ars/core/dual.hpp"

namespace ars::model {

/// Evaluates f(x, u) -> y of fixed sizes NX, NU -> NY at scalar T and returns y; fills
/// J_y_x (NY x NX) and J_y_u (NY x NU) when given. f must be a generic callable
/// `template <class S> Eigen::Matrix<S,NY,1> f(const Eigen::Matrix<S,NX,1>&, const Eigen::Matrix<S,NU,1>&)`.
template <int NY, int NX, int NU, typename T, typename F>
Eigen::Matrix<T, NY, 1> evaluate_with_jacobians(const F& f, const Eigen::Matrix<T, NX, 1>& x,
                                                const Eigen::Matrix<T, NU, 1>& u,
                                                Eigen::Matrix<T, NY, NX>* J_y_x,
                                                Eigen::Matrix<T, NY, NU>* J_y_u) {
  if (J_y_x == nullptr && J_y_u == nullptr) return f(x, u);
  using D = Dual<T, NX + NU>;
  Eigen::Matrix<D, NX, 1> xd;
  Eigen::Matrix<D, NU, 1> ud;
  for (int i = 0; i < NX; ++i) xd[i] = D::variable(x[i], i);
  for (int i = 0; i < NU; ++i) ud[i] = D::variable(u[i], NX + i);
  const Eigen::Matrix<D, NY, 1> yd = f(xd, ud);
  Eigen::Matrix<T, NY, 1> y;
  for (int r = 0; r < NY; ++r) {
    y[r] = yd[r].a;
    if (J_y_x) for (int c = 0; c < NX; ++c) (*J_y_x)(r, c) = yd[r].v[c];
    if (J_y_u) for (int c = 0; c < NU; ++c) (*J_y_u)(r, c) = yd[r].v[NX + c];
  }
  return y;
}

}  // namespace ars::model
