// QpSolver::solve() must not touch the heap once the solver is sized and G factorised (the MPC's
// real-time path). Two counters: the program's replacement global operator new (alloc_counter.cpp:
// std::vector and anything else using new) and Eigen's EIGEN_RUNTIME_NO_MALLOC hook (Eigen allocates with malloc, which
// operator new would not see; see eigen_malloc_guard.hpp). Each has a positive control, so a
// counter that silently stopped counting fails the test instead of passing it.
#include "optim/eigen_malloc_guard.hpp"  // first in every file of test_control (see that file)

#include <catch2/catch.hpp>

#include <cstdlib>
#include <limits>
#include <new>
#include <vector>

#include "alloc_counter.hpp"
#include "ars/optim/qp.hpp"

namespace {
// Counts both kinds of heap use between construction and stop(): operator new through the
// program's replacement operators (alloc_counter.cpp), Eigen's mallocs through its hook.
class HeapCounter {
 public:
  HeapCounter() {
    news0_ = ars::test::allocation_count();
    eigen0_ = ars_test::eigen_forbidden_allocations();
    Eigen::internal::set_is_malloc_allowed(false);
    counting_ = true;
  }
  ~HeapCounter() { stop(); }
  void stop() {
    if (!counting_) return;
    counting_ = false;
    Eigen::internal::set_is_malloc_allowed(true);
    news_ = ars::test::allocation_count() - news0_;
    eigen_ = ars_test::eigen_forbidden_allocations() - eigen0_;
  }
  [[nodiscard]] long long news() const { return news_; }
  [[nodiscard]] int eigen() const { return eigen_; }

 private:
  bool counting_ = false;
  long long news0_ = 0, news_ = 0;
  int eigen0_ = 0, eigen_ = 0;
};
}  // namespace

using namespace ars::optim;
using Eigen::MatrixXd;
using Eigen::VectorXd;

TEST_CASE("the heap counters count (positive controls)", "[optim][qp][alloc]") {
  HeapCounter c;
  {
    std::vector<int> v(16);
    Eigen::VectorXd e(64);
    v[0] = 1;
    e.setZero();
  }
  c.stop();
  CHECK(c.news() >= 1);
  CHECK(c.eigen() >= 1);
}

TEST_CASE("QpSolver::solve does not allocate after resize and set_hessian", "[optim][qp][alloc]") {
  const int n = 60;
  // MPC-like: tridiagonal G, box bounds, rate rows |x_i - x_{i-1}| <= 0.1, one equality.
  SymmetricBandedMatrix gb(n, 1, false);
  VectorXd a(n);
  for (int i = 0; i < n; ++i) {
    gb.set(i, i, 9.0);
    if (i + 1 < n) gb.set(i, i + 1, -4.0);
    a(i) = -2.5 * std::sin(0.25 * i);
  }
  const MatrixXd G = gb.to_dense();
  std::vector<Eigen::Triplet<double>> t;
  for (int i = 0; i < n; ++i) {
    t.emplace_back(2 * i, i, -1.0);
    t.emplace_back(2 * i + 1, i, 1.0);
    if (i > 0) {
      t.emplace_back(2 * i, i - 1, 1.0);
      t.emplace_back(2 * i + 1, i - 1, -1.0);
    }
  }
  SparseRowMatrix Ain(2 * n, n);
  Ain.setFromTriplets(t.begin(), t.end());
  const MatrixXd Ain_dense(Ain);
  const VectorXd bin = VectorXd::Constant(2 * n, -0.1);
  MatrixXd Aeq = MatrixXd::Zero(1, n);
  Aeq(0, 0) = 1.0;
  const SparseRowMatrix Aeq_s = Aeq.sparseView();
  const VectorXd beq = VectorXd::Constant(1, 0.05);
  const VectorXd lo = VectorXd::Constant(n, -1.5), hi = VectorXd::Constant(n, 1.5);
  VectorXd a2 = a * 1.05, bad_lo = lo;
  bad_lo(3) = 2.0;  // lo > hi
  const VectorXd bin_infeasible = VectorXd::Constant(2 * n, 0.5);  // |rate| <= -0.5
  std::vector<ActiveConstraint> wrong;
  for (int i = 0; i < n; ++i) wrong.push_back({ActiveConstraint::Kind::LowerBound, i});

  QpSolver s(n, 1, 2 * n);
  REQUIRE(s.set_hessian(gb));
  const QpResult& warmup = s.solve(a, Aeq_s, beq, Ain, bin, lo, hi);
  REQUIRE(warmup.status == QpStatus::Optimal);
  REQUIRE(warmup.active_set.size() > 10);

  QpStatus st[9];
  int its[9];
  {
    HeapCounter c;
    st[0] = s.solve(a2, Aeq_s, beq, Ain, bin, lo, hi).status;                    // cold, sparse rows
    its[0] = s.result().iterations;
    st[1] = s.solve(a, Aeq_s, beq, Ain, bin, lo, hi, s.result().active_set).status;  // warm
    its[1] = s.result().iterations;
    st[2] = s.solve(a, Aeq, beq, Ain_dense, bin, lo, hi).status;                  // dense rows
    st[3] = s.solve(a, Aeq_s, beq, Ain, bin, lo, hi, wrong).status;               // warm, wrong set: drops
    st[4] = s.solve(a, Aeq_s, beq, Ain, bin_infeasible, lo, hi).status;
    st[5] = s.solve(a, Aeq_s, beq, Ain, bin, bad_lo, hi).status;
    st[6] = s.set_hessian(gb) ? QpStatus::Optimal : QpStatus::NotConvex;          // banded refactorisation
    st[7] = s.solve(a, Aeq_s, beq, Ain, bin, VectorXd(), VectorXd()).status;      // no bounds
    s.settings().max_iterations = 2;
    st[8] = s.solve(a, Aeq_s, beq, Ain, bin, lo, hi).status;
    s.settings().max_iterations = 0;
    c.stop();
    CHECK(c.news() == 0);
    CHECK(c.eigen() == 0);
  }
  CHECK(st[0] == QpStatus::Optimal);
  CHECK(st[1] == QpStatus::Optimal);
  CHECK(its[1] < its[0]);
  CHECK(st[2] == QpStatus::Optimal);
  CHECK(st[3] == QpStatus::Optimal);
  CHECK(st[4] == QpStatus::Infeasible);
  CHECK(st[5] == QpStatus::InvalidInput);
  CHECK(st[6] == QpStatus::Optimal);
  CHECK(st[7] == QpStatus::Optimal);
  CHECK(st[8] == QpStatus::MaxIterations);

  // The dense path: solve() is allocation-free as well; the dense set_hessian is not promised to
  // be (Eigen's blocked LLT and triangular solve take work space).
  QpSolver sd(n, 1, 2 * n);
  REQUIRE(sd.set_hessian(G));
  REQUIRE(sd.solve(a, Aeq, beq, Ain_dense, bin, lo, hi).status == QpStatus::Optimal);
  {
    HeapCounter c;
    const QpStatus s1 = sd.solve(a2, Aeq, beq, Ain_dense, bin, lo, hi, sd.result().active_set).status;
    const QpStatus s2 = sd.solve(a, Aeq_s, beq, Ain, bin, lo, hi).status;
    c.stop();
    CHECK(c.news() == 0);
    CHECK(c.eigen() == 0);
    CHECK(s1 == QpStatus::Optimal);
    CHECK(s2 == QpStatus::Optimal);
  }
}
