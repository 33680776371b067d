#pragma once
/// Counts global operator new calls, for the "no allocation on the hot path" tests.
///
/// The replacement operators are defined once, in alloc_counter.cpp, which the test programs that
/// count allocations link (tests/CMakeLists.txt). They are strong symbols: clang links its
/// sanitizer runtime's own replaceable operators as a whole archive, and a weak replacement
/// loses to them, so a weak counter would read 0 for ever. They forward to malloc/free, which
/// keeps AddressSanitizer's allocator (it intercepts malloc) and its new/delete mismatch checks
/// consistent: every form is replaced.
#include <atomic>
#include <cstddef>
#include <cstdlib>
#include <new>

namespace ars::test {
inline std::atomic<long long> g_allocations{0};
/// Allocations so far in this process (all threads).
inline long long allocation_count() { return g_allocations.load(std::memory_order_relaxed); }
}  // namespace ars::test

namespace ars::test::detail {
inline void* counted_alloc(std::size_t n) {
  ars::test::g_allocations.fetch_add(1, std::memory_order_relaxed);
  if (void* p = std::malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}
inline void* counted_alloc_aligned(std::size_t n, std::align_val_t al) {
  ars::test::g_allocations.fetch_add(1, std::memory_order_relaxed);
  const auto a = static_cast<std::size_t>(al);
  const std::size_t size = (n + a - 1) / a * a;  // aligned_alloc wants a multiple of the alignment
  if (void* p = std::aligned_alloc(a, size == 0 ? a : size)) return p;
  throw std::bad_alloc();
}
}  // namespace ars::test::detail
