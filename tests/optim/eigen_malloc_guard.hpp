#pragma once
/// Included first by every test file of test_control. It turns on Eigen's run-time heap
/// allocation hook (EIGEN_RUNTIME_NO_MALLOC) and routes Eigen's assertions here, so that
/// test_qp_alloc.cpp and the LMPC and MPPI allocation tests can count Eigen heap allocations
/// inside the solvers' steps. The configuration must be identical in all files of the program: the solver is header-only, and with differing
/// definitions the one-definition rule would let the linker keep an unhooked copy of it (the
/// allocation test has a positive control that would then fail).
#ifndef EIGEN_RUNTIME_NO_MALLOC
#define EIGEN_RUNTIME_NO_MALLOC
#endif
#include <cstdio>
#include <cstdlib>
#include <cstring>

namespace ars_test {
/// Eigen heap allocations made while Eigen::internal::set_is_malloc_allowed(false) was in force.
inline int& eigen_forbidden_allocations() {
  static int count = 0;
  return count;
}
inline void eigen_assert_failed(const char* expr, const char* file, int line) {
  if (std::strstr(expr, "heap allocation is forbidden") != nullptr) {
    ++eigen_forbidden_allocations();  // counted, and the allocation goes ahead
    return;
  }
  std::fprintf(stderr, "%s:%d: Eigen assertion failed: %s\n", file, line, expr);
  std::abort();
}
}  // namespace ars_test

#define eigen_assert(x) ((x) ? static_cast<void>(0) : ::ars_test::eigen_assert_failed(#x, __FILE__, __LINE__))
