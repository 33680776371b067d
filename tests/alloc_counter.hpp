#pragma once
/// Counts global operator new calls, for the "no allocation on the hot path" tests.
///
/// Include from at most one .cpp per test program. The replacement operators are weak symbols,
/// so two modules that both include this header still link into one program (the definitions
/// are identical). They forward to malloc/free, which keeps AddressSanitizer's allocator (it
/// intercepts malloc) and its new/delete mismatch checks consistent: every form is replaced.
#include <atomic>
#include <cstddef>
#include <cstdlib>
#include <new>

namespace ars::test {
inline std::atomic<long long> g_allocations{0};
/// Allocations so far in this process (all threads).
inline long long allocation_count() { return g_allocations.load(std::memory_order_relaxed); }
}  // namespace ars::test

#define ARS_ALLOC_WEAK __attribute__((weak))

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

ARS_ALLOC_WEAK void* operator new(std::size_t n) { return ars::test::detail::counted_alloc(n); }
ARS_ALLOC_WEAK void* operator new[](std::size_t n) { return ars::test::detail::counted_alloc(n); }
ARS_ALLOC_WEAK void* operator new(std::size_t n, const std::nothrow_t&) noexcept {
  try {
    return ars::test::detail::counted_alloc(n);
  } catch (...) {
    return nullptr;
  }
}
ARS_ALLOC_WEAK void* operator new[](std::size_t n, const std::nothrow_t&) noexcept {
  try {
    return ars::test::detail::counted_alloc(n);
  } catch (...) {
    return nullptr;
  }
}
ARS_ALLOC_WEAK void* operator new(std::size_t n, std::align_val_t al) {
  return ars::test::detail::counted_alloc_aligned(n, al);
}
ARS_ALLOC_WEAK void* operator new[](std::size_t n, std::align_val_t al) {
  return ars::test::detail::counted_alloc_aligned(n, al);
}
ARS_ALLOC_WEAK void operator delete(void* p) noexcept { std::free(p); }
ARS_ALLOC_WEAK void operator delete[](void* p) noexcept { std::free(p); }
ARS_ALLOC_WEAK void operator delete(void* p, std::size_t) noexcept { std::free(p); }
ARS_ALLOC_WEAK void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
ARS_ALLOC_WEAK void operator delete(void* p, const std::nothrow_t&) noexcept { std::free(p); }
ARS_ALLOC_WEAK void operator delete[](void* p, const std::nothrow_t&) noexcept { std::free(p); }
ARS_ALLOC_WEAK void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
ARS_ALLOC_WEAK void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
ARS_ALLOC_WEAK void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
ARS_ALLOC_WEAK void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
