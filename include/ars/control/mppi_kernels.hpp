#pragma once
/// @file mppi_kernels.hpp
/// The lane machinery of the MPPI controller (ars/control/mppi.hpp): a fixed-width pack scalar,
/// its elementary functions, Gaussian draws from the counter-based generator, and the two vehicle
/// dynamics policies that evaluate the ars::model single-track models on packs.
///
/// Why a pack scalar: the rollouts are independent, so W of them run in the W lanes of one value
/// (structure of arrays across rollouts). `Pack<float, W>` is a plain array with element-wise
/// operators written as loops over the lanes; at -O2/-O3 GCC and Clang turn each loop into SIMD
/// instructions (SSE2 on the x86-64 baseline, AVX2 where the kernel is built for it). The
/// ars::model models are templates on their scalar, so they run on packs unchanged: their
/// equations stay in one place. What the scalar code does with branches (clamp_s, max_s, abs_s
/// from ars/core/scalar.hpp, the torque map's segment search) is provided here lane-wise with the
/// same semantics, found by argument-dependent lookup (or, for LinearTable, as an explicit
/// specialisation, see ARS_MPPI_DECLARE_PACK_TABLE).
///
/// Elementary functions on float lanes are the Cephes single-precision polynomials (S. Moshier,
/// Cephes Math Library, sinf/cosf/atanf/expf/logf), branch-free so they vectorise; on double lanes
/// they call the standard library per lane (the reference the float path is tested against).
/// The tyre (AxleTyre::forces on the float pack) and the Box-Muller draws use bounded-argument
/// kernels of their own instead (minimax fits and an integer angle reduction; see there).
/// abs_s, max_s and min_s match the scalar helpers except in the sign of a zero.
#include <Eigen/Core>
#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>
#include <tuple>
#include <type_traits>
#include <utility>

#include "ars/core/counter_rng.hpp"
#include "ars/core/interp.hpp"
#include "ars/core/range_check.hpp"
#include "ars/core/scalar.hpp"
#include "ars/model/dynamic_single_track.hpp"
#include "ars/model/kinematic_single_track.hpp"
#include "ars/model/params.hpp"

#if (defined(__AVX2__) && defined(__FMA__)) || defined(__AVX512F__) || defined(__AVX__) || defined(__SSE4_1__)
#include <immintrin.h>
#elif defined(__SSE2__)
#include <emmintrin.h>
#endif

/// Inlines every call made by the function it marks (the whole call tree where the bodies are
/// visible): the MPPI's per-step lane kernels, so that the models' equations, the Magic Formula
/// and the elementary functions are evaluated in registers without a call or a pack spilled to
/// memory at each boundary. Only the pack path is marked; the models' own code is unchanged.
#ifndef ARS_MPPI_FLATTEN
#if defined(__GNUC__)
#define ARS_MPPI_FLATTEN [[gnu::flatten]]
#else
#define ARS_MPPI_FLATTEN
#endif
#endif

/// Keeps a function out of its callers (and out of ARS_MPPI_FLATTEN's inlining).
#ifndef ARS_MPPI_NOINLINE
#if defined(__GNUC__)
#define ARS_MPPI_NOINLINE [[gnu::noinline]]
#else
#define ARS_MPPI_NOINLINE
#endif
#endif

namespace ars::simd {

/// Bytes per vector: one AVX register where the code is compiled for AVX2 and FMA (for example
/// -march=x86-64-v3 or -march=native), one SSE register on the x86-64 baseline. The choice is
/// made at compile time, as Eigen makes its own: the same source runs 4 or 8 float lanes per
/// instruction depending on the flags of the translation unit that instantiates the controller.
#if defined(__AVX512F__) && defined(__AVX512DQ__)
inline constexpr int kVectorBytes = 64;
#elif defined(__AVX2__) && defined(__FMA__)
inline constexpr int kVectorBytes = 32;
#else
inline constexpr int kVectorBytes = 16;
#endif

/// Lanes per pack for a real type: two vectors' worth (SSE2: 8 floats, 4 doubles; AVX2: 16 and 8).
/// Two independent vectors per operation give the out-of-order core a second chain to overlap.
template <typename T>
inline constexpr int kLanes = 2 * kVectorBytes / static_cast<int>(sizeof(T));

namespace detail {
// kVectorBytes-byte vectors (GCC/Clang vector extensions): one SSE or AVX register. A pack
// is an array of them, so its values stay in registers and every operation is a vector
// instruction (plain arrays of lanes left GCC storing and reloading every temporary).
template <typename T> struct Vec;
template <> struct Vec<float> {
  typedef float V __attribute__((vector_size(kVectorBytes)));
  typedef std::int32_t I __attribute__((vector_size(kVectorBytes)));
  typedef std::uint32_t U __attribute__((vector_size(kVectorBytes)));
  static constexpr int L = kVectorBytes / 4;
};
template <> struct Vec<double> {
  typedef double V __attribute__((vector_size(kVectorBytes)));
  typedef std::int64_t I __attribute__((vector_size(kVectorBytes)));
  typedef std::uint64_t U __attribute__((vector_size(kVectorBytes)));
  static constexpr int L = kVectorBytes / 8;
};
/// Bit select: m lanes all ones pick a, all zeros b.
template <typename V, typename I>
[[nodiscard]] inline V vsel(I m, V a, V b) noexcept {
  return std::bit_cast<V>((std::bit_cast<I>(a) & m) | (std::bit_cast<I>(b) & ~m));
}
/// Bit select on the sign bit of each lane of m: a where it is set, b where it is clear (one
/// BLENDVPS where the target has it; an arithmetic shift to a full mask and vsel otherwise).
template <typename V, typename U>
[[nodiscard]] inline V vsel_sign(U m, V a, V b) noexcept {
#if defined(__AVX__)
  if constexpr (sizeof(V) == 32 && sizeof(a[0]) == 4)
    return std::bit_cast<V>(_mm256_blendv_ps(std::bit_cast<__m256>(b), std::bit_cast<__m256>(a), std::bit_cast<__m256>(m)));
#endif
#if defined(__SSE4_1__)
  if constexpr (sizeof(V) == 16 && sizeof(a[0]) == 4)
    return std::bit_cast<V>(_mm_blendv_ps(std::bit_cast<__m128>(b), std::bit_cast<__m128>(a), std::bit_cast<__m128>(m)));
#endif
  using I = decltype(std::bit_cast<V>(a) == a);
  return vsel(std::bit_cast<I>(m) >> (8 * sizeof(a[0]) - 1), a, b);
}
/// The x86 MAXPS / MINPS semantics: a > b ? a : b and a < b ? a : b (b where either is NaN). Used
/// where a compare-and-select has exactly this form, so the result is the same bit for bit; with
/// AVX2 or AVX-512 it is one instruction (GCC does not match the bit select to it). The SSE2
/// build keeps the select: there the intrinsics made GCC 12's code for the rollout 1.6x slower.
template <typename V>
[[nodiscard]] inline V vmaxi(V a, V b) noexcept {
#if defined(__AVX512F__) && defined(__AVX512DQ__)
  if constexpr (sizeof(V) == 64 && sizeof(a[0]) == 4) return std::bit_cast<V>(_mm512_max_ps(std::bit_cast<__m512>(a), std::bit_cast<__m512>(b)));
  if constexpr (sizeof(V) == 64 && sizeof(a[0]) == 8) return std::bit_cast<V>(_mm512_max_pd(std::bit_cast<__m512d>(a), std::bit_cast<__m512d>(b)));
#elif defined(__AVX2__) && defined(__FMA__)
  if constexpr (sizeof(V) == 32 && sizeof(a[0]) == 4) return std::bit_cast<V>(_mm256_max_ps(std::bit_cast<__m256>(a), std::bit_cast<__m256>(b)));
  if constexpr (sizeof(V) == 32 && sizeof(a[0]) == 8) return std::bit_cast<V>(_mm256_max_pd(std::bit_cast<__m256d>(a), std::bit_cast<__m256d>(b)));
#endif
  return vsel(a > b, a, b);
}
template <typename V>
[[nodiscard]] inline V vmini(V a, V b) noexcept {
#if defined(__AVX512F__) && defined(__AVX512DQ__)
  if constexpr (sizeof(V) == 64 && sizeof(a[0]) == 4) return std::bit_cast<V>(_mm512_min_ps(std::bit_cast<__m512>(a), std::bit_cast<__m512>(b)));
  if constexpr (sizeof(V) == 64 && sizeof(a[0]) == 8) return std::bit_cast<V>(_mm512_min_pd(std::bit_cast<__m512d>(a), std::bit_cast<__m512d>(b)));
#elif defined(__AVX2__) && defined(__FMA__)
  if constexpr (sizeof(V) == 32 && sizeof(a[0]) == 4) return std::bit_cast<V>(_mm256_min_ps(std::bit_cast<__m256>(a), std::bit_cast<__m256>(b)));
  if constexpr (sizeof(V) == 32 && sizeof(a[0]) == 8) return std::bit_cast<V>(_mm256_min_pd(std::bit_cast<__m256d>(a), std::bit_cast<__m256d>(b)));
#endif
  return vsel(a < b, a, b);
}
}  // namespace detail

template <typename T, int W>
struct alignas(kVectorBytes) Pack {
  static_assert(std::is_floating_point_v<T>, "Pack holds float or double lanes");
  using value_type = T;
  using VT = detail::Vec<T>;
  using V = typename VT::V;
  using I = typename VT::I;
  static constexpr int L = VT::L;  ///< lanes per vector
  static constexpr int N = W / L;  ///< vectors per pack
  static_assert(W % L == 0, "a pack is whole vectors");
  static constexpr int size = W;
  V v[N];

  Pack() = default;
  // Implicit from constants (as ars::Dual), so model code can write T(1.0) and x * 2.0.
  constexpr Pack(T s) noexcept {  // NOLINT(google-explicit-constructor)
    for (int n = 0; n < N; ++n) v[n] = V{} + s;
  }
  template <typename U>
    requires(std::is_arithmetic_v<U> && !std::is_same_v<U, T>)
  constexpr Pack(U s) noexcept : Pack(static_cast<T>(s)) {}  // NOLINT(google-explicit-constructor)

  [[nodiscard]] static Pack load(const T* p) noexcept {
    Pack r;
    std::memcpy(&r.v[0], p, sizeof(r.v));
    return r;
  }
  void store(T* p) const noexcept { std::memcpy(p, &v[0], sizeof(v)); }
  [[nodiscard]] T operator[](int i) const noexcept { return v[i / L][i % L]; }
  void set(int i, T x) noexcept { v[i / L][i % L] = x; }

#define ARS_PACK_BINOP(op)                                               \
  friend Pack operator op(const Pack& a, const Pack& b) noexcept {       \
    Pack r;                                                              \
    for (int n = 0; n < N; ++n) r.v[n] = a.v[n] op b.v[n];               \
    return r;                                                            \
  }                                                                      \
  Pack& operator op##=(const Pack& b) noexcept {                         \
    for (int n = 0; n < N; ++n) v[n] = v[n] op b.v[n];                   \
    return *this;                                                        \
  }
  ARS_PACK_BINOP(+)
  ARS_PACK_BINOP(-)
  ARS_PACK_BINOP(*)
  ARS_PACK_BINOP(/)
#undef ARS_PACK_BINOP
  friend Pack operator-(const Pack& a) noexcept {
    Pack r;
    for (int n = 0; n < N; ++n) r.v[n] = -a.v[n];
    return r;
  }
  friend Pack operator+(const Pack& a) noexcept { return a; }
};

/// Applies a per-vector function to every vector of the pack.
#define ARS_PACK_MAP(r, ...)                       \
  for (int n = 0; n < Pack<T, W>::N; ++n) {        \
    r.v[n] = (__VA_ARGS__);                        \
  }

// ---- lane-wise selection (1 = true, 0 = false as values of T) ---------------------------------
template <typename T, int W>
[[nodiscard]] inline Pack<T, W> select(const Pack<T, W>& m, const Pack<T, W>& a, const Pack<T, W>& b) noexcept {
  Pack<T, W> r;
  ARS_PACK_MAP(r, detail::vsel(m.v[n] != T(0), a.v[n], b.v[n]))
  return r;
}
template <typename T, int W>
[[nodiscard]] inline Pack<T, W> less(const Pack<T, W>& a, const Pack<T, W>& b) noexcept {
  Pack<T, W> r;
  const typename Pack<T, W>::V one = typename Pack<T, W>::V{} + T(1), zero{};
  ARS_PACK_MAP(r, detail::vsel(a.v[n] < b.v[n], one, zero))
  return r;
}
/// a >= b ? a : b and a <= b ? a : b (max_s, min_s). They differ from MAXPS(a, b) = a > b ? a : b
/// (MINPS) only where a == b, and there only in the sign of a zero (max(-0, +0) is +0 here, -0 in
/// the scalar code); a NaN in either gives b in both forms. So they are the one instruction
/// (detail::vmaxi), not a compare and a select.
template <typename T, int W>
[[nodiscard]] inline Pack<T, W> vmax(const Pack<T, W>& a, const Pack<T, W>& b) noexcept {
  Pack<T, W> r;
  ARS_PACK_MAP(r, detail::vmaxi(a.v[n], b.v[n]))
  return r;
}
template <typename T, int W>
[[nodiscard]] inline Pack<T, W> vmin(const Pack<T, W>& a, const Pack<T, W>& b) noexcept {
  Pack<T, W> r;
  ARS_PACK_MAP(r, detail::vmini(a.v[n], b.v[n]))
  return r;
}
/// 1 where the lane is finite (x - x is 0 for finite x, NaN for inf and NaN).
template <typename T, int W>
[[nodiscard]] inline Pack<T, W> finite_mask(const Pack<T, W>& a) noexcept {
  Pack<T, W> r;
  const typename Pack<T, W>::V one = typename Pack<T, W>::V{} + T(1), zero{};
  ARS_PACK_MAP(r, detail::vsel((a.v[n] - a.v[n]) == zero, one, zero))
  return r;
}

// The ars/core/scalar.hpp helpers, lane-wise with the same semantics (NaN handling included).
/// |x| by clearing the sign bit (one AND): the same as the scalar x < 0 ? -x : x except that
/// abs(-0) is +0 (the scalar code keeps -0) and a NaN loses its sign bit (it stays NaN).
template <typename T, int W>
[[nodiscard]] inline Pack<T, W> abs_s(const Pack<T, W>& a) noexcept {
  using I = typename Pack<T, W>::I;
  using V = typename Pack<T, W>::V;
  Pack<T, W> r;
  const I mask = ~std::bit_cast<I>(-V{});  // all bits but the sign (-V{} is -0)
  ARS_PACK_MAP(r, std::bit_cast<V>(std::bit_cast<I>(a.v[n]) & mask))
  return r;
}
template <typename T, int W>
[[nodiscard]] inline Pack<T, W> max_s(const Pack<T, W>& a, const Pack<T, W>& b) noexcept {
  return vmax(a, b);
}
template <typename T, int W>
[[nodiscard]] inline Pack<T, W> min_s(const Pack<T, W>& a, const Pack<T, W>& b) noexcept {
  return vmin(a, b);
}
template <typename T, int W, typename L, typename H>
[[nodiscard]] inline Pack<T, W> clamp_s(const Pack<T, W>& x, const L& lo, const H& hi) noexcept {
  const Pack<T, W> l(lo), h(hi);
  Pack<T, W> r;
  // x < l ? l : (x > h ? h : x), NaN through, as MAXPS(l, MINPS(h, x)).
  ARS_PACK_MAP(r, detail::vmaxi(l.v[n], detail::vmini(h.v[n], x.v[n])))
  return r;
}

// ---- float elementary functions on one vector, branch-free ----------------------------
namespace detail {
using VF = Vec<float>::V;
using VI = Vec<float>::I;
using VU = Vec<float>::U;
[[nodiscard]] inline VF splat(float s) noexcept { return VF{} + s; }
[[nodiscard]] inline VI splati(std::int32_t s) noexcept { return VI{} + s; }
inline constexpr float kNaNf = std::numeric_limits<float>::quiet_NaN();

/// True when every lane of the mask is set (one movemask where the target has it).
[[nodiscard]] inline bool all_v(VI m) noexcept {
#if defined(__AVX512F__) && defined(__AVX512DQ__)
  return _mm512_movepi32_mask(std::bit_cast<__m512i>(m)) == 0xffff;
#elif defined(__AVX2__) && defined(__FMA__)
  return _mm256_movemask_ps(std::bit_cast<__m256>(m)) == 0xff;
#elif defined(__SSE2__)
  return _mm_movemask_ps(std::bit_cast<__m128>(m)) == 0xf;
#else
  bool all = true;
  for (int l = 0; l < Vec<float>::L; ++l) all = all && m[l] != 0;
  return all;
#endif
}
/// sin and cos (Cephes sinf/cosf: octant reduction with a three-part pi/4, degree 7/8
/// polynomials; ~1 ulp on |x| <= 8192). Larger or non-finite arguments give NaN.
inline void sincos_v(VF x, VF& s, VF& c) noexcept {
  const VF zero{};
  // |x| and the sign by the sign bit (one and, one xor at the end, in place of compare-and-select).
  const VU sx = std::bit_cast<VU>(x) & 0x80000000u;
  VF ax = std::bit_cast<VF>(std::bit_cast<VU>(x) ^ sx);
  // Every lane within |x| < 0.78 (< pi/4: the models' steering angles, slip angles and yaw
  // against the road): the octant is 0, the reduction subtracts 0 and no swap or sign change
  // follows, so the polynomials apply to |x| directly (the same operations on the same values).
  if (all_v(ax < splat(0.78f))) {
    const VF z = ax * ax;
    const VF ps = ((splat(-1.9515295891e-4f) * z + splat(8.3321608736e-3f)) * z - splat(1.6666654611e-1f)) * z * ax + ax;
    s = std::bit_cast<VF>(std::bit_cast<VU>(ps) ^ sx);
    c = ((splat(2.443315711809948e-5f) * z - splat(1.388731625493765e-3f)) * z + splat(4.166664568298827e-2f)) * z * z -
        splat(0.5f) * z + splat(1.0f);
    return;
  }
  const VI bad = ~(ax <= splat(8192.0f));
  ax = vsel(bad, zero, ax);
  VI j = __builtin_convertvector(ax * splat(1.27323954473516f), VI);
  j = (j + 1) & ~1;
  const VF y = __builtin_convertvector(j, VF);
  const VF xr = ((ax - y * splat(0.78515625f)) - y * splat(2.4187564849853515625e-4f)) - y * splat(3.77489497744594108e-8f);
  const VF z = xr * xr;
  const VF ps = ((splat(-1.9515295891e-4f) * z + splat(8.3321608736e-3f)) * z - splat(1.6666654611e-1f)) * z * xr + xr;
  const VF pc = ((splat(2.443315711809948e-5f) * z - splat(1.388731625493765e-3f)) * z + splat(4.166664568298827e-2f)) *
                    z * z - splat(0.5f) * z + splat(1.0f);
  const VI swap = (j & 2) != 0;
  const VF sv = vsel(swap, pc, ps);
  const VF cv = vsel(swap, ps, pc);
  // Octant signs: bit 2 of j (of j + 2 for cos) moved to the sign bit.
  const VU sneg = (std::bit_cast<VU>(j & 4) << 29) ^ sx;
  const VU cneg = std::bit_cast<VU>((j + 2) & 4) << 29;
  s = vsel(bad, splat(kNaNf), std::bit_cast<VF>(std::bit_cast<VU>(sv) ^ sneg));
  c = vsel(bad, splat(kNaNf), std::bit_cast<VF>(std::bit_cast<VU>(cv) ^ cneg));
}

/// atan (Cephes atanf: reduction to |x| <= tan(pi/8), degree-9 odd polynomial; ~1 ulp).
[[nodiscard]] inline VF atan_v(VF x) noexcept {
  const VF zero{}, one = splat(1.0f);
  const VU sx = std::bit_cast<VU>(x) & 0x80000000u;  // odd: |x| in, the sign back at the end
  const VF ax = std::bit_cast<VF>(std::bit_cast<VU>(x) ^ sx);
  // Every lane within |x| <= tan(pi/8) (the models' slip ratios vy / vx of a car that is not
  // sliding): the reduction below picks num = |x|, den = 1 and y0 = 0 there, so the polynomial
  // applies to |x| itself (|x| / 1 and 0 + y are exact: the same bits, without the selects and
  // the division).
  const auto poly = [](VF xr) {
    const VF z = xr * xr;
    return (((splat(8.05374449538e-2f) * z - splat(1.38776856032e-1f)) * z + splat(1.99777106478e-1f)) * z -
            splat(3.33329491539e-1f)) * z * xr + xr;
  };
  if (all_v(~(ax > splat(0.4142135623730950f)))) return std::bit_cast<VF>(std::bit_cast<VU>(poly(ax)) ^ sx);
  const VI big = ax > splat(2.414213562373095f);
  const VI mid = ax > splat(0.4142135623730950f);
  const VF num = vsel(big, -one, vsel(mid, ax - one, ax));
  const VF den = vsel(big, ax, vsel(mid, ax + one, one));
  const VF y0 = vsel(big, splat(1.5707963267948966f), vsel(mid, splat(0.7853981633974483f), zero));
  const VF y = y0 + poly(num / den);
  return std::bit_cast<VF>(std::bit_cast<VU>(y) ^ sx);
}

/// exp (Cephes expf: x = n ln2 + r, degree-6 polynomial in r, 2^n by the exponent bits; ~1 ulp).
/// Saturates: exp(x > 88) = exp(88), exp(x < -87) = 0; NaN stays NaN.
/// exp_core_v is the same for arguments already in [-87, 88] (no clamps, no NaN handling).
[[nodiscard]] inline VF exp_core_v(VF xc) noexcept {
  const VF t = xc * splat(1.44269504088896341f) + splat(0.5f);
  VI n = __builtin_convertvector(t, VI);
  n += __builtin_convertvector(n, VF) > t;  // floor: the mask is -1 where truncation rounded up
  const VF fn = __builtin_convertvector(n, VF);
  const VF r = (xc - fn * splat(0.693359375f)) + fn * splat(2.12194440e-4f);
  const VF z = r * r;
  const VF p = (((((splat(1.9875691500e-4f) * r + splat(1.3981999507e-3f)) * r + splat(8.3334519073e-3f)) * r +
                  splat(4.1665795894e-2f)) * r + splat(1.6666665459e-1f)) * r + splat(5.0000001201e-1f)) * z + r +
                splat(1.0f);
  const VF scale = std::bit_cast<VF>((n + 127) << 23);
  return p * scale;
}
[[nodiscard]] inline VF exp_v(VF x) noexcept {
  VF xc = vmini(x, splat(88.0f));  // x < 88 ? x : 88, so NaN -> 88 here, restored at the end
  const VI under = ~(xc > splat(-87.0f));
  xc = vmaxi(xc, splat(-87.0f));  // = under ? -87 : xc
  const VF e = vsel(under, VF{}, exp_core_v(xc));
  return vsel(x == x, e, x);
}

/// Natural log for x > 0 (Cephes logf: mantissa in [sqrt(1/2), sqrt(2)), degree-9 polynomial;
/// ~1 ulp on normal numbers); x <= 0 or NaN gives NaN, +inf gives +inf.
/// log_core_v is the same for positive normal finite x (no checks): the Box-Muller radius's.
[[nodiscard]] inline VF log_core_v(VF x) noexcept {
  const VU b = std::bit_cast<VU>(x);
  VI e = std::bit_cast<VI>((b >> 23) & 0xffu) - 126;
  const VF m0 = std::bit_cast<VF>((b & 0x007fffffu) | 0x3f000000u);  // [0.5, 1)
  const VI lo = m0 < splat(0.707106781186547524f);
  e += lo;  // -1 where lo
  // lo ? 2 m0 - 1 : m0 - 1, as (m0 - 1) + (lo ? m0 : +0): m0 - 1 and 2 m0 - 1 are exact either
  // way (Sterbenz; 2 m0 - 1 < 0.5 is a multiple of 2^-24), so the same bits, one operation less.
  const VF m = (m0 - splat(1.0f)) + std::bit_cast<VF>(std::bit_cast<VI>(m0) & lo);
  const VF z = m * m;
  VF y = ((((((((splat(7.0376836292e-2f) * m - splat(1.1514610310e-1f)) * m + splat(1.1676998740e-1f)) * m -
               splat(1.2420140846e-1f)) * m + splat(1.4249322787e-1f)) * m - splat(1.6668057665e-1f)) * m +
             splat(2.0000714765e-1f)) * m - splat(2.4999993993e-1f)) * m + splat(3.3333331174e-1f)) * m * z;
  const VF fe = __builtin_convertvector(e, VF);
  y += splat(-2.12194440e-4f) * fe;
  y += splat(-0.5f) * z;
  return m + y + splat(0.693359375f) * fe;
}
[[nodiscard]] inline VF log_v(VF x) noexcept {
  const VF r = log_core_v(x);
  const VF inf = splat(std::numeric_limits<float>::infinity());
  const VI valid = (x > VF{}) & (x < inf);
  return vsel(valid, r, vsel(x == inf, inf, splat(kNaNf)));
}

/// tanh = sign(x) (1 - 2 / (exp(2|x|) + 1)): absolute error ~1e-7 (relative near 0 worse, which
/// the models' uses, smooth sign functions, do not see).
[[nodiscard]] inline VF tanh_v(VF x) noexcept {
  const VU sx = std::bit_cast<VU>(x) & 0x80000000u;  // odd: |x| in, the sign back at the end
  const VF ax = std::bit_cast<VF>(std::bit_cast<VU>(x) ^ sx);
  // Saturated lanes: for |x| >= 10, 2 / (exp(2|x|) + 1) <= 4.2e-9 is below half an ulp of 1
  // (2.98e-8), so the formula below returns +-1 exactly; when every lane is there (the models'
  // smooth signs of wheel speed and speed, at speed) the exp and the division are skipped. The
  // result is the same bit for bit either way.
  if (all_v(ax >= splat(10.0f))) return std::bit_cast<VF>(std::bit_cast<VU>(splat(1.0f)) ^ sx);
  // 2 min(|x|, 20) is in [0, 40], inside exp's range: its clamps would not act.
  const VF e = exp_core_v(splat(2.0f) * vmini(ax, splat(20.0f)));
  const VF t = splat(1.0f) - splat(2.0f) / (e + splat(1.0f));
  return vsel(x == x, std::bit_cast<VF>(std::bit_cast<VU>(t) ^ sx), x);
}
/// IEEE square root (the instruction; std::sqrt keeps errno and does not vectorise).
[[nodiscard]] inline VF sqrt_v(VF x) noexcept {
#if defined(__AVX512F__) && defined(__AVX512DQ__)
  return std::bit_cast<VF>(_mm512_sqrt_ps(std::bit_cast<__m512>(x)));
#elif defined(__AVX2__) && defined(__FMA__)
  return std::bit_cast<VF>(_mm256_sqrt_ps(std::bit_cast<__m256>(x)));
#elif defined(__SSE2__)
  return std::bit_cast<VF>(_mm_sqrt_ps(std::bit_cast<__m128>(x)));
#else
  VF r;
  for (int l = 0; l < Vec<float>::L; ++l) r[l] = std::sqrt(x[l]);
  return r;
#endif
}
[[nodiscard]] inline VF sin_v(VF x) noexcept { VF s, c; sincos_v(x, s, c); return s; }
[[nodiscard]] inline VF cos_v(VF x) noexcept { VF s, c; sincos_v(x, s, c); return c; }
[[nodiscard]] inline VF tan_v(VF x) noexcept { VF s, c; sincos_v(x, s, c); return s / c; }

// ---- the Magic Formula's kernels (float lanes only; see AxleTyre::forces below) ----------------
// The tyre's arguments are bounded (its slips are >= 0 once combined, its shape factor C <= 2 on
// the fast path), so atan and sin need neither the sign handling nor the general range reduction
// of atan_v and sincos_v. The polynomials are minimax fits derived for this code (Lawson's
// iteratively reweighted least squares on 4000 Chebyshev nodes, in long double, coefficients then
// rounded to float and the rounded polynomial's error measured on 2e5 points); the errors of the
// float evaluation are tested in tests/control/test_mppi.cpp ("MPPI tyre kernels").

/// atan(y) for y >= -1 (NaN through, +inf -> pi/2): t = min(y, 1) / max(y, 1) in [-1, 1] and
/// atan(y) = t Q(t^2) for y <= 1, pi/2 - t Q(t^2) above (atan(y) + atan(1/y) = pi/2 for y > 0).
/// Q: degree 7 in t^2 on [0, 1], |Q(s) - atan(t)/t| <= 1.2e-7 with float coefficients, so the
/// relative error of atan(t) is ~1.2e-7 (tested: <= 2.5e-7 relative on [-1, 1e3] in float).
/// One division, against Cephes's three-way reduction's three nested selects and the sign handling.
[[nodiscard]] inline VF atan_tyre_v(VF y) noexcept {
  const VF one = splat(1.0f);
  // MINPS/MAXPS return the second operand when either is NaN: a NaN y goes through as NaN / NaN.
  const VF t = vmini(one, y) / vmaxi(one, y);
  const VF z = t * t;
  const VF q = ((((((splat(-4.780456889e-03f) * z + splat(2.455713041e-02f)) * z + splat(-5.990472436e-02f)) * z +
                   splat(9.942759573e-02f)) * z + splat(-1.402941942e-01f)) * z + splat(1.997137517e-01f)) * z +
                splat(-3.333209455e-01f)) * z + splat(9.999999404e-01f);
  const VF p = t * q;
  return vsel(y > one, splat(1.57079632679489662f) - p, p);
}

/// sin(th) for th in [-pi/2, pi] (NaN through): u = min(th, pi - th) in [-pi/2, pi/2] (sin(pi -
/// th) = sin th; pi in two parts, so pi - th is exact to float rounding), then u R(u^2), R of
/// degree 4 on [0, (pi/2)^2], |R(s) - sin(u)/u| <= 8e-9 with float coefficients (tested: <=
/// 1.5e-7 absolute, 3e-7 relative on [-pi/2, pi] in float).
[[nodiscard]] inline VF sin_tyre_v(VF th) noexcept {
  const VF r = (splat(3.14159274101257324f) - th) + splat(-8.742277657347586e-8f);
  const VF u = vmini(th, r);  // th < r ? th : r; a NaN th makes r NaN as well
  const VF z = u * u;
  const VF q = (((splat(2.605224836e-06f) * z + splat(-1.980907546e-04f)) * z + splat(8.333050646e-03f)) * z +
                splat(-1.666665822e-01f)) * z;
  return u * q + u;
}

/// A function of one variable on [0, 1] as polynomial pieces of degree 5, one piece per float lane
/// of a vector (16 with AVX-512, 8 with AVX2), evaluated on lanes by one permute per coefficient
/// (VPERMPS: the segment index picks each lane's coefficient from a register) and Horner's rule
/// with FMA. For the tyre's shape functions (PreparedAxleTyre), where it replaces an atan-atan-sin
/// chain. Only the AVX2 and AVX-512 builds have it (kHasShapeTable): the x86-64 baseline has no
/// variable permute.
struct ShapeTable {
  static constexpr int kSegments = sizeof(VF) == 64 ? 16 : 8;
  static constexpr int kDegree = 5;
  alignas(64) float c[kDegree + 1][kSegments]{};  ///< c[j][s]: coefficient of t^j on segment s, t in [0, 1]

  /// Interpolates f at the Chebyshev points of each segment [s, s + 1] / kSegments (in double,
  /// then the coefficients rounded to float). For smooth f the error falls as kSegments^-6
  /// (tested in tests/control/test_mppi.cpp against the tyre's own formula).
  template <typename F>
  static ShapeTable fit(const F& f) {
    ShapeTable tb;
    constexpr int n = kDegree + 1;
    for (int s = 0; s < kSegments; ++s) {
      double tn[n], dd[n];
      for (int i = 0; i < n; ++i) {
        tn[i] = 0.5 - 0.5 * std::cos(kPi * (i + 0.5) / n);
        dd[i] = f((s + tn[i]) / kSegments);
      }
      for (int j = 1; j < n; ++j)  // Newton's divided differences
        for (int i = n - 1; i >= j; --i) dd[i] = (dd[i] - dd[i - 1]) / (tn[i] - tn[i - j]);
      double m[n] = {dd[n - 1]};  // the Newton form expanded to powers of t
      for (int i = n - 2, deg = 0; i >= 0; --i, ++deg) {
        m[deg + 1] = m[deg];
        for (int k = deg; k >= 1; --k) m[k] = m[k - 1] - tn[i] * m[k];
        m[0] = dd[i] - tn[i] * m[0];
      }
      for (int j = 0; j < n; ++j) tb.c[j][s] = static_cast<float>(m[j]);
    }
    return tb;
  }
};

#if defined(__AVX512F__) && defined(__AVX512DQ__)
inline constexpr bool kHasShapeTable = sizeof(VF) == 64;
#elif defined(__AVX2__) && defined(__FMA__)
inline constexpr bool kHasShapeTable = sizeof(VF) == 32;
#else
inline constexpr bool kHasShapeTable = false;
#endif

/// The table at x = kSegments u for u in [0, 1] (segment min(floor(x), kSegments - 1), t = x -
/// segment). NaN gives NaN (t is NaN whatever segment the conversion's integer indefinite picks).
[[nodiscard]] inline VF shape_table_v([[maybe_unused]] const ShapeTable& tb, [[maybe_unused]] VF x) noexcept {
#if defined(__AVX512F__) && defined(__AVX512DQ__)
  if constexpr (sizeof(VF) == 64) {
    const __m512 xv = std::bit_cast<__m512>(x);
    const __m512i i = _mm512_min_epi32(_mm512_cvttps_epi32(xv), _mm512_set1_epi32(ShapeTable::kSegments - 1));
    const __m512 t = _mm512_sub_ps(xv, _mm512_cvtepi32_ps(i));
    __m512 y = _mm512_permutexvar_ps(i, _mm512_load_ps(tb.c[ShapeTable::kDegree]));
    for (int j = ShapeTable::kDegree - 1; j >= 0; --j)
      y = _mm512_fmadd_ps(y, t, _mm512_permutexvar_ps(i, _mm512_load_ps(tb.c[j])));
    return std::bit_cast<VF>(y);
  }
#elif defined(__AVX2__) && defined(__FMA__)
  if constexpr (sizeof(VF) == 32) {
    const __m256 xv = std::bit_cast<__m256>(x);
    const __m256i i = _mm256_min_epi32(_mm256_cvttps_epi32(xv), _mm256_set1_epi32(ShapeTable::kSegments - 1));
    const __m256 t = _mm256_sub_ps(xv, _mm256_cvtepi32_ps(i));
    __m256 y = _mm256_permutevar8x32_ps(_mm256_load_ps(tb.c[ShapeTable::kDegree]), i);
    for (int j = ShapeTable::kDegree - 1; j >= 0; --j)
      y = _mm256_fmadd_ps(y, t, _mm256_permutevar8x32_ps(_mm256_load_ps(tb.c[j]), i));
    return std::bit_cast<VF>(y);
  }
#endif
  return x * splat(kNaNf);  // not reached: callers check kHasShapeTable
}
}  // namespace detail

// ---- elementary functions on packs (found by ADL from the models' `using std::sin; sin(x)`) ----
#define ARS_PACK_UNARY(name, vec_fn)                                            \
  template <typename T, int W>                                                  \
  [[nodiscard]] inline Pack<T, W> name(const Pack<T, W>& a) noexcept {          \
    Pack<T, W> r;                                                               \
    if constexpr (std::is_same_v<T, float>) {                                   \
      ARS_PACK_MAP(r, detail::vec_fn(a.v[n]))                                   \
    } else {                                                                    \
      T out[W];                                                                 \
      for (int i = 0; i < W; ++i) out[i] = std::name(a[i]);                     \
      r = Pack<T, W>::load(out);                                                \
    }                                                                           \
    return r;                                                                   \
  }
ARS_PACK_UNARY(sin, sin_v)
ARS_PACK_UNARY(cos, cos_v)
ARS_PACK_UNARY(tan, tan_v)
ARS_PACK_UNARY(atan, atan_v)
ARS_PACK_UNARY(exp, exp_v)
ARS_PACK_UNARY(log, log_v)
ARS_PACK_UNARY(tanh, tanh_v)
#undef ARS_PACK_UNARY

template <typename T, int W>
[[nodiscard]] inline Pack<T, W> sqrt(const Pack<T, W>& a) noexcept {
  Pack<T, W> r;
  // std::sqrt keeps errno semantics and does not vectorise; the instruction is IEEE sqrt.
#if defined(__AVX512F__) && defined(__AVX512DQ__)
  if constexpr (std::is_same_v<T, float>) {
    ARS_PACK_MAP(r, std::bit_cast<typename Pack<T, W>::V>(_mm512_sqrt_ps(std::bit_cast<__m512>(a.v[n]))))
  } else {
    ARS_PACK_MAP(r, std::bit_cast<typename Pack<T, W>::V>(_mm512_sqrt_pd(std::bit_cast<__m512d>(a.v[n]))))
  }
#elif defined(__AVX2__) && defined(__FMA__)
  if constexpr (std::is_same_v<T, float>) {
    ARS_PACK_MAP(r, std::bit_cast<typename Pack<T, W>::V>(_mm256_sqrt_ps(std::bit_cast<__m256>(a.v[n]))))
  } else {
    ARS_PACK_MAP(r, std::bit_cast<typename Pack<T, W>::V>(_mm256_sqrt_pd(std::bit_cast<__m256d>(a.v[n]))))
  }
#elif defined(__SSE2__)
  if constexpr (std::is_same_v<T, float>) {
    ARS_PACK_MAP(r, std::bit_cast<typename Pack<T, W>::V>(_mm_sqrt_ps(std::bit_cast<__m128>(a.v[n]))))
  } else {
    ARS_PACK_MAP(r, std::bit_cast<typename Pack<T, W>::V>(_mm_sqrt_pd(std::bit_cast<__m128d>(a.v[n]))))
  }
#else
  T out[W];
  for (int i = 0; i < W; ++i) out[i] = std::sqrt(a[i]);
  r = Pack<T, W>::load(out);
#endif
  return r;
}

/// Both sin and cos with one reduction.
template <typename T, int W>
inline void sincos(const Pack<T, W>& a, Pack<T, W>& s, Pack<T, W>& c) noexcept {
  if constexpr (std::is_same_v<T, float>) {
    for (int n = 0; n < Pack<T, W>::N; ++n) detail::sincos_v(a.v[n], s.v[n], c.v[n]);
  } else {
    T so[W], co[W];
    for (int i = 0; i < W; ++i) {
      so[i] = std::sin(a[i]);
      co[i] = std::cos(a[i]);
    }
    s = Pack<T, W>::load(so);
    c = Pack<T, W>::load(co);
  }
}

/// model::sin_cos on packs (found by argument-dependent lookup): sincos above, one reduction for
/// both; the lanes get the separate sin and cos's bits.
template <typename T, int W>
inline void sin_cos(const Pack<T, W>& a, Pack<T, W>& s, Pack<T, W>& c) noexcept {
  sincos(a, s, c);
}

/// Piecewise-linear table lookup on lanes: y0 + sum_i slope_i clamp(q - x_{i-1}, 0, x_i - x_{i-1}),
/// which is LinearTable's interpolation (held constant outside) without the segment search.
template <std::size_t N, typename T, int W>
[[nodiscard]] inline Pack<T, W> table_lookup(const LinearTable<N>& tab, const Pack<T, W>& q, Pack<T, W>* dy_dq) noexcept {
  using V = typename Pack<T, W>::V;
  Pack<T, W> y(static_cast<T>(tab.y[0]));
  Pack<T, W> d(T(0));
  const V zero{};
  for (std::size_t i = 1; i < N; ++i) {
    const V x0 = V{} + static_cast<T>(tab.x[i - 1]);
    const V len = V{} + static_cast<T>(tab.x[i] - tab.x[i - 1]);
    const V slope = V{} + static_cast<T>((tab.y[i] - tab.y[i - 1]) / (tab.x[i] - tab.x[i - 1]));
    for (int n = 0; n < Pack<T, W>::N; ++n) {
      const V u = q.v[n] - x0;
      const V c = detail::vmaxi(zero, detail::vmini(len, u));  // u < 0 ? 0 : (u > len ? len : u)
      y.v[n] += slope * c;
      d.v[n] = detail::vsel((u > zero) & (u < len), slope, d.v[n]);
    }
  }
  if (dy_dq) *dy_dq = d;
  return y;
}

/// Record gather: for each lane l, the `Nf` (2 or 4) consecutive floats at rec[idx[l]] + offset
/// (rec an array of records of `Rec` type, offset in floats) into out[0..Nf-1], lane l. It is an
/// array-of-structures to structure-of-arrays transpose: one 16- or 8-byte load per lane and
/// shuffles, where per-lane scalar stores followed by a vector load would stall on the store
/// forwarding. On 4, 8 and 16 float lanes per vector (SSE2, AVX2, AVX-512: each 16-byte part of a
/// vector holds four records, transposed in place); other widths take the per-lane loop. The
/// values are moved, not computed: the result is the same either way.
template <int Nf, typename Rec, int W>
inline void gather_fields(const Rec* rec, std::size_t offset, const int* idx, Pack<float, W>* out) noexcept {
  static_assert(Nf == 2 || Nf == 4, "2 or 4 fields");
  constexpr int L = Pack<float, W>::L;
  const auto ptr = [&](int l) {
    return reinterpret_cast<const char*>(rec + idx[l]) + offset * sizeof(float);
  };
  // One 16-byte load per record (or one 8-byte load, widened in registers: the upper two lanes
  // are not used), shared by the vector paths below.
  typedef float F4 __attribute__((vector_size(16)));
  typedef float F2 __attribute__((vector_size(8)));
  [[maybe_unused]] const auto load = [&](int l) {
    if constexpr (Nf == 4) {
      F4 f;
      std::memcpy(&f, ptr(l), sizeof(f));
      return f;
    } else {
      F2 f;
      std::memcpy(&f, ptr(l), sizeof(f));
      return F4(__builtin_shufflevector(f, f, 0, 1, 0, 1));
    }
  };
  if constexpr (L == 16) {
    // Records l0 + 4j + k (j the 16-byte part, k = 0..3) in part j of r[k]; the same 4 x 4
    // transpose as below in each of the four parts (indices 16.. are the second operand's).
    typedef float F8 __attribute__((vector_size(32)));
    using V = typename Pack<float, W>::V;
    for (int n = 0; n < Pack<float, W>::N; ++n) {
      const int l0 = n * L;
      V r[4];
      for (int k = 0; k < 4; ++k) {
        const F8 a = __builtin_shufflevector(load(l0 + k), load(l0 + 4 + k), 0, 1, 2, 3, 4, 5, 6, 7);
        const F8 b = __builtin_shufflevector(load(l0 + 8 + k), load(l0 + 12 + k), 0, 1, 2, 3, 4, 5, 6, 7);
        r[k] = __builtin_shufflevector(a, b, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
      }
      const V t0 = __builtin_shufflevector(r[0], r[1], 0, 16, 1, 17, 4, 20, 5, 21, 8, 24, 9, 25, 12, 28, 13, 29);
      const V t1 = __builtin_shufflevector(r[2], r[3], 0, 16, 1, 17, 4, 20, 5, 21, 8, 24, 9, 25, 12, 28, 13, 29);
      out[0].v[n] = __builtin_shufflevector(t0, t1, 0, 1, 16, 17, 4, 5, 20, 21, 8, 9, 24, 25, 12, 13, 28, 29);
      out[1].v[n] = __builtin_shufflevector(t0, t1, 2, 3, 18, 19, 6, 7, 22, 23, 10, 11, 26, 27, 14, 15, 30, 31);
      if constexpr (Nf == 4) {
        const V t2 = __builtin_shufflevector(r[0], r[1], 2, 18, 3, 19, 6, 22, 7, 23, 10, 26, 11, 27, 14, 30, 15, 31);
        const V t3 = __builtin_shufflevector(r[2], r[3], 2, 18, 3, 19, 6, 22, 7, 23, 10, 26, 11, 27, 14, 30, 15, 31);
        out[2].v[n] = __builtin_shufflevector(t2, t3, 0, 1, 16, 17, 4, 5, 20, 21, 8, 9, 24, 25, 12, 13, 28, 29);
        out[3].v[n] = __builtin_shufflevector(t2, t3, 2, 3, 18, 19, 6, 7, 22, 23, 10, 11, 26, 27, 14, 15, 30, 31);
      }
    }
  } else if constexpr (L == 4 || L == 8) {
    using V = typename Pack<float, W>::V;
    for (int n = 0; n < Pack<float, W>::N; ++n) {
      const int l0 = n * L;
      V r[4];
      for (int k = 0; k < 4; ++k) {
        if constexpr (L == 8) {
          r[k] = __builtin_shufflevector(load(l0 + k), load(l0 + 4 + k), 0, 1, 2, 3, 4, 5, 6, 7);  // records k, k + 4
        } else {
          r[k] = load(l0 + k);
        }
      }
      // 4 x 4 transpose within each 16-byte half.
      if constexpr (L == 8) {
        const V t0 = __builtin_shufflevector(r[0], r[1], 0, 8, 1, 9, 4, 12, 5, 13);
        const V t1 = __builtin_shufflevector(r[2], r[3], 0, 8, 1, 9, 4, 12, 5, 13);
        out[0].v[n] = __builtin_shufflevector(t0, t1, 0, 1, 8, 9, 4, 5, 12, 13);
        out[1].v[n] = __builtin_shufflevector(t0, t1, 2, 3, 10, 11, 6, 7, 14, 15);
        if constexpr (Nf == 4) {
          const V t2 = __builtin_shufflevector(r[0], r[1], 2, 10, 3, 11, 6, 14, 7, 15);
          const V t3 = __builtin_shufflevector(r[2], r[3], 2, 10, 3, 11, 6, 14, 7, 15);
          out[2].v[n] = __builtin_shufflevector(t2, t3, 0, 1, 8, 9, 4, 5, 12, 13);
          out[3].v[n] = __builtin_shufflevector(t2, t3, 2, 3, 10, 11, 6, 7, 14, 15);
        }
      } else {
        const V t0 = __builtin_shufflevector(r[0], r[1], 0, 4, 1, 5);
        const V t1 = __builtin_shufflevector(r[2], r[3], 0, 4, 1, 5);
        out[0].v[n] = __builtin_shufflevector(t0, t1, 0, 1, 4, 5);
        out[1].v[n] = __builtin_shufflevector(t0, t1, 2, 3, 6, 7);
        if constexpr (Nf == 4) {
          const V t2 = __builtin_shufflevector(r[0], r[1], 2, 6, 3, 7);
          const V t3 = __builtin_shufflevector(r[2], r[3], 2, 6, 3, 7);
          out[2].v[n] = __builtin_shufflevector(t2, t3, 0, 1, 4, 5);
          out[3].v[n] = __builtin_shufflevector(t2, t3, 2, 3, 6, 7);
        }
      }
    }
  } else {
    float a[Nf][W];
    for (int l = 0; l < W; ++l) {
      float f[Nf];
      std::memcpy(f, ptr(l), sizeof(f));
      for (int k = 0; k < Nf; ++k) a[k][l] = f[k];
    }
    for (int k = 0; k < Nf; ++k) out[k] = Pack<float, W>::load(a[k]);
  }
}

/// Whether the W ints at a and b are all equal (vector compares of the pack's width).
template <int W>
[[nodiscard]] inline bool same_ints(const int* a, const int* b) noexcept {
  constexpr int L = detail::Vec<float>::L;
  if constexpr (W % L == 0) {
    detail::VI d{};
    for (int n = 0; n < W / L; ++n) {
      detail::VI x, y;
      std::memcpy(&x, a + n * L, sizeof(x));
      std::memcpy(&y, b + n * L, sizeof(y));
      d |= x ^ y;
    }
    return detail::all_v(d == 0);
  } else {
    bool same = true;
    for (int l = 0; l < W; ++l) same &= a[l] == b[l];
    return same;
  }
}

/// Lane-wise truncation to int of values in int range (static_cast<int> per lane), and back.
template <typename T, int W>
inline void to_int(const Pack<T, W>& x, int* out) noexcept {
  if constexpr (std::is_same_v<T, float>) {
    for (int n = 0; n < Pack<T, W>::N; ++n) {
      const auto iv = __builtin_convertvector(x.v[n], detail::VI);
      std::memcpy(out + n * Pack<T, W>::L, &iv, sizeof(iv));
    }
  } else {
    for (int l = 0; l < W; ++l) out[l] = static_cast<int>(x[l]);
  }
}
template <typename T, int W>
[[nodiscard]] inline Pack<T, W> from_int(const int* in) noexcept {
  Pack<T, W> r;
  if constexpr (std::is_same_v<T, float>) {
    for (int n = 0; n < Pack<T, W>::N; ++n) {
      detail::VI iv;
      std::memcpy(&iv, in + n * Pack<T, W>::L, sizeof(iv));
      r.v[n] = __builtin_convertvector(iv, detail::VF);
    }
  } else {
    T a[W];
    for (int l = 0; l < W; ++l) a[l] = static_cast<T>(in[l]);
    r = Pack<T, W>::load(a);
  }
  return r;
}

/// A standard normal pair per lane from 32 counter bits (Box & Muller 1958): 16 bits for the radius
/// (u1 in (0, 1], so |z| <= sqrt(32 ln 2) = 4.71: the 2.5e-6 tail beyond is cut) and 16 for the
/// angle. The variance bias of the 16-bit radius is -1e-4 relative (E[-ln u1] = 1 - ln(2 pi N)/(2N)).
/// kSecond = false computes z0 alone (the same bits; z1 is left as it was): for an odd draw count.
template <typename T, int W, bool kSecond = true>
inline void normal_pair(const std::uint32_t* bits, Pack<T, W>& z0, [[maybe_unused]] Pack<T, W>& z1) noexcept {
  if constexpr (std::is_same_v<T, float>) {
    using detail::splat;
    using detail::VF;
    using detail::VI;
    using detail::VU;
    for (int n = 0; n < Pack<T, W>::N; ++n) {
      VU b;
      std::memcpy(&b, bits + Pack<T, W>::L * n, sizeof(b));
      // u1 in (0, 1] is a normal float: the log needs none of log_v's checks.
      const VF u = __builtin_convertvector(std::bit_cast<VI>((b >> 16) + 1u), VF) * splat(1.0f / 65536.0f);
      const VF r = detail::sqrt_v(splat(-2.0f) * detail::log_core_v(u));
      // The angle 2 pi m / 65536 - pi, m = the low 16 bits, reduced in integers: the same angle is
      // 2 pi m' / 65536 with m' = m - 32768 = m ^ 0x8000 (mod 65536), = q pi/2 + phi with the
      // quadrant q = (m' + 8192) >> 14 (mod 4) and phi = 2 pi f / 65536, f = ((m' + 8192) mod
      // 16384) - 8192 in [-8192, 8192): |phi| <= pi/4 exactly, with no reduction error. sin and
      // cos of phi are sincos_v's (Cephes) polynomials on that range; the quadrant swaps them
      // and sets the signs: sin(q pi/2 + phi) = (s, c, -s, -c)[q], cos = (c, -s, -c, s)[q].
      // mq's low 16 bits are those of ((m ^ 0x8000) + 0x2000) whatever b's high half is, and only
      // they are used: the quadrant's two bits are mq's bits 14 and 15.
      const VU mq = (b ^ 0x8000u) + 0x2000u;
      const VF phi = __builtin_convertvector(std::bit_cast<VI>(mq & 0x3fffu) - 0x2000, VF) *
                     splat(static_cast<float>(2.0 * kPi / 65536.0));
      const VF zz = phi * phi;
      const VF ps = ((splat(-1.9515295891e-4f) * zz + splat(8.3321608736e-3f)) * zz - splat(1.6666654611e-1f)) * zz * phi + phi;
      const VF pc = ((splat(2.443315711809948e-5f) * zz - splat(1.388731625493765e-3f)) * zz + splat(4.166664568298827e-2f)) *
                        zz * zz - splat(0.5f) * zz + splat(1.0f);
      // The quadrant's bits moved to the sign bit: q & 1 (bit 14, the swap: a select on the sign
      // bit) and q & 2 (bit 15, sin's sign); cos's sign is bit 1 of q + 1, (q & 2) ^ (q & 1) << 1.
      const VU swap = mq << 17;
      const VU sneg = (mq << 16) & 0x80000000u, cneg = sneg ^ (swap & 0x80000000u);
      const VF cv = std::bit_cast<VF>(std::bit_cast<VU>(detail::vsel_sign(swap, ps, pc)) ^ cneg);
      z0.v[n] = r * cv;
      if constexpr (kSecond) {
        const VF sv = std::bit_cast<VF>(std::bit_cast<VU>(detail::vsel_sign(swap, pc, ps)) ^ sneg);
        z1.v[n] = r * sv;
      }
    }
  } else {  // the reference: the standard library's log, sin and cos per lane
    Pack<T, W> u1, u2;
    T a1[W], a2[W];
    for (int i = 0; i < W; ++i) {
      a1[i] = static_cast<T>((bits[i] >> 16) + 1u) * T(1.0 / 65536.0);
      a2[i] = static_cast<T>(bits[i] & 0xffffu) * T(1.0 / 65536.0);
    }
    u1 = Pack<T, W>::load(a1);
    u2 = Pack<T, W>::load(a2);
    const Pack<T, W> r = sqrt(Pack<T, W>(T(-2)) * log(u1));
    // The angle 2 pi u2 - pi in [-pi, pi).
    Pack<T, W> s, c;
    sincos(Pack<T, W>(T(2.0 * kPi)) * u2 - Pack<T, W>(T(kPi)), s, c);
    z0 = r * c;
    if constexpr (kSecond) z1 = r * s;
  }
}
#undef ARS_PACK_MAP

/// The models' derivative() routes every call through model::evaluate_with_jacobians, whose
/// forward-AD branch (ars::Dual of the scalar) would instantiate the model on Dual<Pack>. This
/// more specialised overload, found by argument-dependent lookup through the packs in the Eigen
/// types, evaluates f only: Jacobians of packs are not supported and come back as NaN.
template <int NY, int NX, int NU, typename T, int W, typename F>
Eigen::Matrix<Pack<T, W>, NY, 1> evaluate_with_jacobians(const F& f, const Eigen::Matrix<Pack<T, W>, NX, 1>& x,
                                                         const Eigen::Matrix<Pack<T, W>, NU, 1>& u,
                                                         Eigen::Matrix<Pack<T, W>, NY, NX>* J_y_x,
                                                         Eigen::Matrix<Pack<T, W>, NY, NU>* J_y_u) {
  const Pack<T, W> nan(std::numeric_limits<T>::quiet_NaN());
  if (J_y_x) J_y_x->setConstant(nan);
  if (J_y_u) J_y_u->setConstant(nan);
  return f(x, u);
}

}  // namespace ars::simd

namespace Eigen {
/// Lets packs live in the models' fixed-size Eigen state vectors (coefficient access only).
template <typename T, int W>
struct NumTraits<ars::simd::Pack<T, W>> : NumTraits<T> {
  using Real = ars::simd::Pack<T, W>;
  using NonInteger = Real;
  using Nested = Real;
  using Literal = Real;
  enum { IsComplex = 0, IsInteger = 0, IsSigned = 1, RequireInitialization = 0, ReadCost = 1, AddCost = 1, MulCost = 1 };
};
}  // namespace Eigen

/// The models look up the torque map with LinearTable::operator()<T>, a member template whose
/// scalar segment search cannot run on lanes: it is explicitly specialised for the pack types that
/// the dynamics policies use, forwarding to simd::table_lookup (same interpolation, lane-wise).
#define ARS_MPPI_DECLARE_PACK_TABLE(T, W)                                                              \
  namespace ars {                                                                                      \
  template <>                                                                                          \
  template <>                                                                                          \
  inline simd::Pack<T, W> LinearTable<std::tuple_size_v<decltype(model::Powertrain{}.torque_map.x)>>:: \
  operator()<simd::Pack<T, W>>(const simd::Pack<T, W>& q, simd::Pack<T, W>* dy_dq) const {             \
    return simd::table_lookup(*this, q, dy_dq);                                                        \
  }                                                                                                    \
  }
ARS_MPPI_DECLARE_PACK_TABLE(float, simd::kLanes<float>)
ARS_MPPI_DECLARE_PACK_TABLE(double, simd::kLanes<double>)

namespace ars::model {
/// The torque map on float lanes, held for the rollouts (DynamicSingleTrack::Constants): the
/// segments' start, length and slope converted to float and broadcast once, then simd::table_lookup's
/// interpolation y0 + sum_i slope_i clamp(q - x_i, 0, len_i) with the same values in the same order
/// (the same bits as that lookup). When every lane lies in one segment k (the rollouts' engine
/// speeds in one gear mostly do), the terms below k are slope_i len_i and those above are zero, so
/// the sum is its prefix up to k, accumulated once here by the same operations, plus
/// slope_k (q - x_k): the same bits again, for one multiply-add. That needs each clamp below k to
/// return len_i exactly, which holds where the breakpoints and their differences are exact in
/// float (checked here; otherwise every call takes the sum).
template <std::size_t N, int W>
struct PreparedTable<simd::Pack<float, W>, N> {
  using P = simd::Pack<float, W>;
  using V = typename P::V;
  V x0[N - 1]{}, x1[N - 1]{}, len[N - 1]{}, slope[N - 1]{}, prefix[N]{};
  float xs[N]{};
  bool one_segment_path = true;

  explicit PreparedTable(const LinearTable<N>& t) {
    for (std::size_t i = 0; i < N; ++i) {
      xs[i] = static_cast<float>(t.x[i]);
      one_segment_path = one_segment_path && static_cast<double>(xs[i]) == t.x[i];
    }
    prefix[0] = V{} + static_cast<float>(t.y[0]);
    for (std::size_t i = 1; i < N; ++i) {
      x0[i - 1] = V{} + xs[i - 1];
      x1[i - 1] = V{} + xs[i];
      len[i - 1] = V{} + static_cast<float>(t.x[i] - t.x[i - 1]);
      slope[i - 1] = V{} + static_cast<float>((t.y[i] - t.y[i - 1]) / (t.x[i] - t.x[i - 1]));
      one_segment_path = one_segment_path && xs[i] - xs[i - 1] == static_cast<float>(t.x[i] - t.x[i - 1]);
      prefix[i] = madd(slope[i - 1], len[i - 1], prefix[i - 1]);
    }
  }

  [[nodiscard]] P operator()(const P& q) const noexcept {
    P y;
    if (one_segment_path) {
      // The first lane's segment (a NaN or a lane outside the table ends in the sum below).
      const float q0 = q.v[0][0];
      std::size_t k = 0;
      while (k + 2 < N && !(q0 <= xs[k + 1])) ++k;
      simd::detail::VI in = simd::detail::VI{} == 0;
      for (int n = 0; n < P::N; ++n) in &= (q.v[n] >= x0[k]) & (q.v[n] <= x1[k]);
      if (simd::detail::all_v(in)) {
        for (int n = 0; n < P::N; ++n) y.v[n] = madd(slope[k], q.v[n] - x0[k], prefix[k]);
        return y;
      }
    }
    for (int n = 0; n < P::N; ++n) {
      V a = prefix[0];
      for (std::size_t i = 0; i + 1 < N; ++i) {
        const V u = q.v[n] - x0[i];
        a = madd(slope[i], simd::detail::vmaxi(V{}, simd::detail::vmini(len[i], u)), a);
      }
      y.v[n] = a;
    }
    return y;
  }

 private:
  /// a b + c, fused where the target has FMA (as the compiler contracts table_lookup's a += b c
  /// there), so that the prefix above and the sum round alike.
  static V madd(V a, V b, V c) noexcept {
#if defined(__AVX512F__) && defined(__AVX512DQ__)
    if constexpr (sizeof(V) == 64) return std::bit_cast<V>(_mm512_fmadd_ps(std::bit_cast<__m512>(a), std::bit_cast<__m512>(b), std::bit_cast<__m512>(c)));
#elif defined(__AVX2__) && defined(__FMA__)
    if constexpr (sizeof(V) == 32) return std::bit_cast<V>(_mm256_fmadd_ps(std::bit_cast<__m256>(a), std::bit_cast<__m256>(b), std::bit_cast<__m256>(c)));
#endif
    return a * b + c;
  }
};

/// The tyre on float lanes (the MPPI's rollouts): AxleTyre::forces's combined slip and Magic
/// Formula with the bounded-argument kernels (simd::detail::atan_tyre_v, sin_tyre_v) in place of
/// the general atan and sin, and one division per axle: the normalised slips are products with
/// the reciprocal peak slips and both direction cosines share 1 / rho. The constants (reciprocal
/// peaks, B peak, E, C, D0 / Fz0) are converted once, when the rollouts' model constants are set
/// up, not on every call. The equations are forces()'s and magic_formula()'s, in the same order;
/// the combined slip rho >= 0 and E <= 1 (VehicleParams::check) keep every atan argument >= 0,
/// and C <= 2 keeps C atan(.) in [0, pi], the sin kernel's range. A curve with E = 0 (the
/// longitudinal ones) skips the inner atan: bx - 0 (bx - atan(bx)) is bx for finite bx. C > 2
/// (allowed by the range table, not met by any tyre here) takes the general functions.
/// Error against the double model: ~3e-7 relative per force (the kernels' bounds above plus
/// float rounding), the size of the general float functions' own. Double lanes and the
/// simulator's double model keep the generic forces().
template <int W>
struct PreparedAxleTyre<simd::Pack<float, W>> {
  using P = simd::Pack<float, W>;
  using V = typename P::V;
  struct Curve {
    P B_peak, E, D;  ///< B times the peak slip, E, D0 / Fz0
    V C;
    bool has_E;
  };
  static constexpr double kEps = 1e-9;  ///< forces()'s regularisation
  AxleTyre tyre;
  P inv_kappa_peak, inv_alpha_peak, eps2;
  Curve lon, lat;
  bool bounded;  ///< C <= 2 on both curves: the bounded kernels apply
  bool tabled = false;  ///< the shape tables below are fitted and used
  simd::detail::ShapeTable lon_shape, lat_shape;

  /// The bounded kernels. With `tabulate` (and an AVX2 or AVX-512 build, bounded curves), each
  /// curve's shape is fitted once as a table instead (see shape() below): about 20 us, so for
  /// holders that keep the object, not for a call's temporary.
  explicit PreparedAxleTyre(const AxleTyre& t, bool tabulate = false)
      : tyre(t), inv_kappa_peak(1.0 / t.kappa_peak), inv_alpha_peak(1.0 / t.alpha_peak), eps2(kEps * kEps),
        lon(curve(t.lon, t.kappa_peak)), lat(curve(t.lat, t.alpha_peak)), bounded(t.lon.C <= 2.0 && t.lat.C <= 2.0) {
    if (tabulate && bounded && simd::detail::kHasShapeTable) {
      lon_shape = simd::detail::ShapeTable::fit([&](double u) { return shape(t.lon, t.kappa_peak, u); });
      lat_shape = simd::detail::ShapeTable::fit([&](double u) { return shape(t.lat, t.alpha_peak, u); });
      tabled = true;
    }
  }

  /// The pure-slip curve per unit combined slip, h(rho) = sin(C atan(B p rho - E (B p rho -
  /// atan(B p rho)))) / rho (p the peak slip; h(0) = C B p), as a function of u = rho / (1 + rho)
  /// in [0, 1): forces() is then kn D Fz h_lon(rho) and an D Fz h_lat(rho), the same equations
  /// without the direction cosines' division, and u maps every slip, however large, into the table.
  /// h is smooth in u (h ~ sin(C pi / 2) / rho = O(1 - u) as rho grows).
  [[nodiscard]] static double shape(const MagicFormula& mf, double peak, double u) {
    const double rho = u / (1.0 - u);
    const double bp = mf.B * peak;
    if (rho < 1e-12) return mf.C * bp;
    const double bx = bp * rho;
    return std::sin(mf.C * std::atan(bx - mf.E * (bx - std::atan(bx)))) / rho;
  }

  [[nodiscard]] AxleForces<P> operator()(const P& kappa, const P& alpha, const P& Fz) const {
    if (!bounded) {  // generic: forces() as written (never tabulated)
      const P kn = kappa / P(tyre.kappa_peak);
      const P an = alpha / P(tyre.alpha_peak);
      const P rho = sqrt(kn * kn + an * an + eps2);
      return {kn / rho * magic_formula(tyre.lon, P(rho * P(tyre.kappa_peak)), Fz),
              an / rho * magic_formula(tyre.lat, P(rho * P(tyre.alpha_peak)), Fz)};
    }
    const P kn = kappa * inv_kappa_peak;
    const P an = alpha * inv_alpha_peak;
    const P rho = sqrt(kn * kn + an * an + eps2);
    if (tabled) {
      const P x = P(float(simd::detail::ShapeTable::kSegments)) * rho / (P(1.0f) + rho);  // kSegments u
      P hx, hy;
      for (int n = 0; n < P::N; ++n) {
        hx.v[n] = simd::detail::shape_table_v(lon_shape, x.v[n]);
        hy.v[n] = simd::detail::shape_table_v(lat_shape, x.v[n]);
      }
      return {kn * (lon.D * Fz * hx), an * (lat.D * Fz * hy)};
    }
    const P inv_rho = P(1.0f) / rho;
    // magic_formula(mf, rho * peak, Fz) with B peak folded into one constant.
    const auto mf_sin = [&](const Curve& c) {
      const P bx = rho * c.B_peak;
      P y = bx, r;
      if (c.has_E) {
        P a;
        for (int n = 0; n < P::N; ++n) a.v[n] = simd::detail::atan_tyre_v(bx.v[n]);
        y = bx - c.E * (bx - a);
      }
      for (int n = 0; n < P::N; ++n) r.v[n] = simd::detail::sin_tyre_v(c.C * simd::detail::atan_tyre_v(y.v[n]));
      return r;
    };
    const P Dx = lon.D * Fz, Dy = lat.D * Fz;
    return {kn * inv_rho * (Dx * mf_sin(lon)), an * inv_rho * (Dy * mf_sin(lat))};
  }

 private:
  static Curve curve(const MagicFormula& mf, double peak) {
    return {P(mf.B * peak), P(mf.E), P(mf.D0 / mf.Fz0), V{} + static_cast<float>(mf.C), mf.E != 0.0};
  }
};

/// AxleTyre::forces on the float pack: the prepared kernel above (its constants set up per call).
template <>
inline AxleForces<simd::Pack<float, simd::kLanes<float>>> AxleTyre::forces<simd::Pack<float, simd::kLanes<float>>>(
    const simd::Pack<float, simd::kLanes<float>>& kappa, const simd::Pack<float, simd::kLanes<float>>& alpha,
    const simd::Pack<float, simd::kLanes<float>>& Fz) const {
  return PreparedAxleTyre<simd::Pack<float, simd::kLanes<float>>>(*this)(kappa, alpha, Fz);
}
}  // namespace ars::model

namespace ars::control {

/// What the vehicle dynamics policies hand the race cost after each step, per lane.
template <typename P>
struct VehicleLanes {
  P X, Y;          ///< CoG position, map frame [m]
  P psi;           ///< yaw [rad]
  P v;             ///< speed along the body x axis [m/s]
  P alpha_f, alpha_r;  ///< axle slip angles [rad] (0 in the kinematic model)
  P kappa_f, kappa_r;  ///< longitudinal slips, SAE sign [-] (0 in the kinematic model)
};

/// Settings of the kinematic policy.
struct KinematicMppiModelSettings {
  double lf = 1.7238;        ///< CoG to front axle [m] (AV-24)
  double lr = 1.248;         ///< CoG to rear axle [m]
  double delta_max = 0.279;  ///< road-wheel angle bound [rad]
  double accel_min = -15.0;  ///< deceleration bound [m/s^2]
  double accel_max = 8.0;    ///< acceleration bound [m/s^2]

  /// The range table, into rc: the policy's own bounds since it had them; lf and lr, which
  /// only had to be > 0 (KinematicSingleTrack), take the vehicle table's 0.05 .. 5 m.
  void check(RangeCheck& rc) const {
    rc("lf", lf, 0.05, 5.0, "m")("lr", lr, 0.05, 5.0, "m")("delta_max", delta_max, 1e-3, 1.5, "rad")(
        "accel_min", accel_min, -100.0, 0.0, "m/s^2")("accel_max", accel_max, 0.0, 100.0, "m/s^2");
  }
  /// Throws std::invalid_argument naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    rc.throw_if_any("KinematicMppiModelSettings");
  }
};

/// Kinematic single-track dynamics policy (ars::model::KinematicSingleTrack, Rajamani eq. 2.12-2.14)
/// with inputs [delta, accel]; explicit Euler (the model is not stiff: its only rates are v/L).
class KinematicMppiModel {
 public:
  static constexpr int kNx = model::KinState::size;
  static constexpr int kNu = model::KinInput::size;
  template <typename P> using Outputs = VehicleLanes<P>;

  explicit KinematicMppiModel(const KinematicMppiModelSettings& s = {}) : s_((s.validate(), s)), model_(s.lf, s.lr) {}
  [[nodiscard]] const KinematicMppiModelSettings& settings() const { return s_; }
  void input_bounds(double* lo, double* hi) const {
    lo[0] = -s_.delta_max; hi[0] = s_.delta_max;
    lo[1] = s_.accel_min; hi[1] = s_.accel_max;
  }
  void check(double /*dt*/, RangeCheck& /*rc*/) const {}

  /// x <- x + dt f(x, u); fills the cost's view.
  template <typename P>
  ARS_MPPI_FLATTEN void step(P* x, const P* u, double dt, Outputs<P>& out) const {
    using S = model::KinState;
    Eigen::Matrix<P, kNx, 1> xs;
    for (int i = 0; i < kNx; ++i) xs[i] = x[i];
    const Eigen::Matrix<P, kNu, 1> us(u[0], u[1]);
    const Eigen::Matrix<P, kNx, 1> xd = model_.derivative(xs, us);
    const P h(dt);
    for (int i = 0; i < kNx; ++i) x[i] += h * xd[i];
    out.X = x[S::X];
    out.Y = x[S::Y];
    out.psi = x[S::psi];
    out.v = x[S::v];
    out.alpha_f = out.alpha_r = out.kappa_f = out.kappa_r = P(0.0);
  }

 private:
  KinematicMppiModelSettings s_;
  model::KinematicSingleTrack model_;
};

/// Settings of the dynamic policy.
struct DynamicMppiModelSettings {
  double throttle_max = 1.0;   ///< pedal bound [0, 1]
  double brake_max = 6.0e6;    ///< line pressure bound [Pa]

  /// The range table, into rc. brake_max is also held to the vehicle's own line pressure when
  /// the policy is built; here it has the vehicle table's widest, 5e7 Pa.
  void check(RangeCheck& rc, const std::string& prefix = {}) const {
    const auto n = [&](const std::string& f) { return prefix + f; };
    rc(n("throttle_max").c_str(), throttle_max, 0.0, 1.0)(n("brake_max").c_str(), brake_max, 0.0, 5e7, "Pa");
  }
  /// Throws std::invalid_argument naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    rc.throw_if_any("DynamicMppiModelSettings");
  }
};

/// Dynamic single-track policy (ars::model::DynamicSingleTrack: combined-slip Magic Formula tyres,
/// wheel spin, powertrain, brakes, aero, banking) with inputs [delta_cmd, throttle, brake].
///
/// Integration: linearly implicit Euler with a diagonal approximate Jacobian on the stiff states,
/// x_i+ = x_i + h f_i / (1 + h j_i) (a first-order Rosenbrock-W method: consistent for any
/// Jacobian approximation, Hairer & Wanner, "Solving ODEs II", sec. IV.7). The wheel spins' time
/// constant I_w V / (C_kappa R^2) is ~2 ms at 10 m/s, far below the 20 ms step, and explicit Euler
/// diverges there; j_i is the linear-tyre value of -df_i/dx_i: C_kappa R^2 / (I_w V) for the
/// wheels, (C_f + C_r) / (m V) for vy and (C_f lf^2 + C_r lr^2) / (Iz V) for r, with each
/// stiffness B C D at the axle's current load. The steering lag and the load-transfer lag stay
/// explicit (stable for dt < 2 tau; checked).
class DynamicMppiModel {
 public:
  static constexpr int kNx = model::DynState::size;
  static constexpr int kNu = model::DynInput::size;
  template <typename P> using Outputs = VehicleLanes<P>;

  explicit DynamicMppiModel(const model::VehicleParams& p = model::av24(), const DynamicMppiModelSettings& s = {})
      : s_(s), model_(p), ck_f_(stiffness(p.tyre_lon_front)), ck_r_(stiffness(p.tyre_lon_rear)),
        ca_f_(stiffness(p.tyre_lat_front)), ca_r_(stiffness(p.tyre_lat_rear)), pf_(*this), pd_(*this) {
    RangeCheck rc;
    s.check(rc);
    if (!(s.brake_max <= p.brakes.pressure_max))
      rc.fail("brake_max = " + std::to_string(s.brake_max) + " Pa is above the vehicle's brakes.pressure_max = " +
              std::to_string(p.brakes.pressure_max) + " Pa");
    rc.throw_if_any("DynamicMppiModelSettings");
  }
  [[nodiscard]] const model::DynamicSingleTrack& model() const { return model_; }
  /// Gear and road the horizon is predicted in (held over the horizon; set before each step).
  /// The constants of the rollouts' model evaluations follow them (see Prepared).
  void set_conditions(int gear, const model::Road& road) {
    gear_ = gear;
    road_ = road;
    road_trig_ = model::RoadTrig(road);
    pf_ = Prepared<PF>(*this);
    pd_ = Prepared<PD>(*this);
  }
  [[nodiscard]] int gear() const { return gear_; }
  [[nodiscard]] const model::Road& road() const { return road_; }

  void input_bounds(double* lo, double* hi) const {
    const auto& st = model_.params().steering;
    lo[0] = -st.delta_max; hi[0] = st.delta_max;
    lo[1] = 0.0; hi[1] = s_.throttle_max;
    lo[2] = 0.0; hi[2] = s_.brake_max;
  }
  void check(double dt, RangeCheck& rc) const {
    const auto& p = model_.params();
    const double tau = std::min(p.steering.tau, p.tau_load_transfer);
    if (!(dt < 2.0 * tau))
      rc.fail("dt = " + std::to_string(dt) + " s must be < 2 x the shortest explicit lag (" +
              std::to_string(tau) + " s) for the dynamic model");
  }

  template <typename P>
  ARS_MPPI_FLATTEN void step(P* x, const P* u, double dt, Outputs<P>& out) const {
    if constexpr (std::is_same_v<P, PF>) {
      step(pf_, x, u, dt, out);
    } else if constexpr (std::is_same_v<P, PD>) {
      step(pd_, x, u, dt, out);
    } else {
      step(Prepared<P>(*this), x, u, dt, out);
    }
  }

 private:
  using PF = simd::Pack<float, simd::kLanes<float>>;
  using PD = simd::Pack<double, simd::kLanes<double>>;

  /// Every constant of one step on lanes of type P for the current gear and road: the model's
  /// (model::DynamicSingleTrack::Constants, the values its equations use, converted once) and the
  /// integrator's below. Rebuilt by set_conditions; held for the two pack types the controller
  /// uses (a copy of the policy holds its own: no pointers into the policy) and built per step
  /// for any other.
  template <typename P>
  struct Prepared {
    model::DynamicSingleTrack::Constants<P> model;
    P slip_speed_min, mu, ca_f, ca_r, k_wf, k_wr, inv_m, lf2, lr2, inv_Iz;
    explicit Prepared(const DynamicMppiModel& d) : Prepared(d, d.model_.params(), d.model_.overall_ratio(d.gear_)) {}

   private:
    static model::DynamicSingleTrack::Constants<P> constants(const DynamicMppiModel& d) {
      if constexpr (std::is_same_v<P, PF>)  // the tyres tabulated once, at construction
        return {d.model_, d.gear_, d.road_, d.road_trig_, d.tyre_f_, d.tyre_r_};
      else
        return {d.model_, d.gear_, d.road_, d.road_trig_};
    }
    Prepared(const DynamicMppiModel& d, const model::VehicleParams& p, double G)
        : model(constants(d)), slip_speed_min(model::DynamicSingleTrack::kSlipSpeedMin),
          mu(d.road_.mu_scale), ca_f(d.ca_f_), ca_r(d.ca_r_),
          k_wf(d.ck_f_ * (p.wheel_radius * p.wheel_radius) / p.Iw_front),
          k_wr(d.ck_r_ * (p.wheel_radius * p.wheel_radius) / (p.Iw_rear + p.powertrain.engine_inertia * G * G)),
          inv_m(1.0 / p.mass), lf2(p.lf * p.lf), lr2(p.lr * p.lr), inv_Iz(1.0 / p.Iz) {}
  };

  static double stiffness(const model::MagicFormula& mf) { return mf.B * mf.C * mf.D0 / mf.Fz0; }

  template <typename P>
  void step(const Prepared<P>& c, P* x, const P* u, double dt, Outputs<P>& out) const {
    using S = model::DynState;
    Eigen::Matrix<P, kNx, 1> xs;
    for (int i = 0; i < kNx; ++i) xs[i] = x[i];
    const Eigen::Matrix<P, kNu, 1> us(u[0], u[1], u[2]);
    model::DynOutputs<P> o;
    const Eigen::Matrix<P, kNx, 1> xd = model_.derivative(xs, us, c.model, &o);
    const P h(dt);
    const P den = max_s(abs_s(x[S::vx]), c.slip_speed_min);
    const P mu = c.mu;
    const P inv_den = P(1.0) / den;
    const P Cf = c.ca_f * o.Fz_f * mu, Cr = c.ca_r * o.Fz_r * mu;
    const P j_wf = c.k_wf * o.Fz_f * mu * inv_den;
    const P j_wr = c.k_wr * o.Fz_r * mu * inv_den;
    const P j_vy = (Cf + Cr) * c.inv_m * inv_den;
    const P j_r = (Cf * c.lf2 + Cr * c.lr2) * c.inv_Iz * inv_den;
    for (int i : {S::X, S::Y, S::psi, S::vx, S::delta, S::ax_lt}) x[i] += h * xd[i];
    x[S::vy] += h * xd[S::vy] / (P(1.0) + h * j_vy);
    x[S::r] += h * xd[S::r] / (P(1.0) + h * j_r);
    x[S::omega_f] += h * xd[S::omega_f] / (P(1.0) + h * j_wf);
    x[S::omega_r] += h * xd[S::omega_r] / (P(1.0) + h * j_wr);
    out.X = x[S::X];
    out.Y = x[S::Y];
    out.psi = x[S::psi];
    out.v = x[S::vx];
    out.alpha_f = o.alpha_f;
    out.alpha_r = o.alpha_r;
    out.kappa_f = o.kappa_f;
    out.kappa_r = o.kappa_r;
  }

  DynamicMppiModelSettings s_;
  model::DynamicSingleTrack model_;
  double ck_f_ = 0, ck_r_ = 0, ca_f_ = 0, ca_r_ = 0;  ///< B C D0 / Fz0 per axle [1/rad or -]
  int gear_ = 4;
  model::Road road_{};
  model::RoadTrig road_trig_{road_};  ///< the road's bank and grade trigonometry, once per set_conditions
  /// The float lanes' tyres, tabulated once (model::PreparedAxleTyre); copied into pf_ by each
  /// set_conditions.
  model::PreparedAxleTyre<PF> tyre_f_{model_.front_tyre(), true}, tyre_r_{model_.rear_tyre(), true};
  Prepared<PF> pf_;
  Prepared<PD> pd_;
};

/// The dynamic policy with one signed pedal instead of separate throttle and brake: inputs
/// [delta_cmd, pedal], pedal in [-1, 1], throttle = throttle_max max(pedal, 0) and brake pressure =
/// brake_max max(-pedal, 0), evaluated by DynamicMppiModel. Why: with the two pedals as separate
/// inputs, the noise is clamped at each pedal's zero bound, so the applied samples of an idle pedal
/// are all >= 0 and the weighted update drifts it off zero: in closed loop on the road course that
/// gave 0.3 throttle with 0.2 MPa of brake at once on a straight. One signed pedal has its zero
/// inside its range, and it cannot command both pedals at once.
class DynamicPedalMppiModel {
 public:
  static constexpr int kNx = DynamicMppiModel::kNx;
  static constexpr int kNu = 2;
  template <typename P> using Outputs = VehicleLanes<P>;

  explicit DynamicPedalMppiModel(const model::VehicleParams& p = model::av24(), const DynamicMppiModelSettings& s = {})
      : base_(p, s), throttle_max_(s.throttle_max), brake_max_(s.brake_max) {}
  [[nodiscard]] const DynamicMppiModel& base() const { return base_; }
  [[nodiscard]] const model::DynamicSingleTrack& model() const { return base_.model(); }
  void set_conditions(int gear, const model::Road& road) { base_.set_conditions(gear, road); }
  void input_bounds(double* lo, double* hi) const {
    double l3[3], h3[3];
    base_.input_bounds(l3, h3);
    lo[0] = l3[0]; hi[0] = h3[0];
    lo[1] = brake_max_ > 0 ? -1.0 : 0.0;
    hi[1] = throttle_max_ > 0 ? 1.0 : 0.0;
  }
  void check(double dt, RangeCheck& rc) const { base_.check(dt, rc); }
  /// The three-pedal command of a pedal value [throttle 0..1, brake Pa].
  [[nodiscard]] std::pair<double, double> pedals(double pedal) const {
    return {throttle_max_ * std::max(pedal, 0.0), brake_max_ * std::max(-pedal, 0.0)};
  }

  template <typename P>
  void step(P* x, const P* u, double dt, Outputs<P>& out) const {
    const P zero(0.0);
    const P u3[3] = {u[0], P(throttle_max_) * max_s(u[1], zero), P(brake_max_) * max_s(-u[1], zero)};
    base_.step(x, u3, dt, out);
  }

 private:
  DynamicMppiModel base_;
  double throttle_max_, brake_max_;
};

}  // namespace ars::control
