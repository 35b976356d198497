// gea/detail/bf16.hpp: bfloat16 rounding and the product y = W x + b with W
// stored as bfloat16, x, b and y float32, behind gea::MlpBf16.
//
// A bfloat16 is the top half of a float32 (sign, 8 exponent bits, 7 stored
// mantissa bits), so widening one back to float is a 16-bit shift and costs
// no rounding: the products and sums below are plain float32 arithmetic on
// exactly the weights the rounding kept. linear() never rounds the
// activations to bfloat16 (AVX512-BF16's vdpbf16ps would do that to both
// operands, which is why linear() does not use it even where it exists).
//
// Summation order, the same for every path, thread count and batch size: a
// weight row is stored with its length padded to a multiple of 16 (zeros), and
// each output keeps 16 partial sums, partial s adding w[k] * x[k] for the k
// with k mod 16 == s in increasing k. The 16 partials are then folded in
// halves (s + 8, then + 4, + 2, + 1) and the bias is added last. The AVX-512
// path forms each w[k] * x[k] + partial with one fused multiply-add; the
// portable path writes a multiply and an add, which the compiler may or may
// not contract, so the two paths agree up to that rounding (tests/core checks
// it) while each gives the same bits at every thread count.
//
// The AVX-512 path is compiled for its own functions (a target attribute, no
// flags for the rest of the program) wherever the compiler is GCC or Clang on
// x86-64, and chosen at run time when the processor has AVX-512F; with
// __AVX512F__ defined by the build it is always taken.
//
// The second product, linear_rounded(), is the opt-in one behind
// MlpBf16Options::activations = Bf16Activations::round (gea's option): its
// inputs are bfloat16 too, so AVX512-BF16's vdpbf16ps multiplies pairs of
// them into float32 sums, twice the values per instruction of the float32
// multiply-add and no widening of the weights. Rows of both operands hold
// k-pairs side by side (the row-major layout already does) and are padded to
// a multiple of 32 (zeros). Each output keeps 16 partial sums, partial s
// adding, for each block of 32 in increasing order, first w[k + 1] x[k + 1]
// and then w[k] x[k] with k = 32 t + 2 s (the instruction's order, in Intel's
// SDM pseudocode for VDPBF16PS); the partials are folded as above and the bias
// added last. The product of two bfloat16 is exact in float32, so the
// portable path's multiply and add round as the instruction's fused ones: the
// two give the same bits, except that the instruction treats subnormal
// inputs and results as zero (a product or partial sum below 2^-126 in
// magnitude), which the portable path does not.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cstdint>
#include <cstring>

#include "gea/detail/bytes.hpp"
#include "gea/detail/thread_pool.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"

#if defined(__AVX512F__)
#define GEA_BF16_AVX512 1
#define GEA_BF16_AVX512_TARGET
#elif (defined(__GNUC__) || defined(__clang__)) && defined(__x86_64__)
#define GEA_BF16_AVX512 1
#define GEA_BF16_AVX512_TARGET __attribute__((target("avx512f")))
#endif

// vdpbf16ps (GCC 10 and Clang 9 know it), always behind a run-time check:
// no build flag of gea's or the user's turns it on for the rest of the program.
#if defined(__x86_64__) && ((defined(__clang__) && __clang_major__ >= 9) || \
                            (!defined(__clang__) && defined(__GNUC__) && __GNUC__ >= 10))
#define GEA_BF16_DOT 1
#define GEA_BF16_DOT_TARGET __attribute__((target("avx512bf16,avx512f,avx512bw")))
#endif

#if defined(GEA_BF16_AVX512) || defined(GEA_BF16_DOT)
#include <immintrin.h>
#endif
#ifdef GEA_BF16_DOT
#include <cpuid.h>
#endif

namespace gea::detail::bf16 {

/// float32 -> bfloat16 bits, rounding to nearest with ties to even, as
/// torch's Tensor.bfloat16(); values past the largest bfloat16 round to
/// +-inf. A NaN stays a NaN: rounding its bits as a number could carry a
/// signalling NaN into inf. Its sign and top payload bits are kept and the
/// quiet bit set, as the x86 conversion instruction does (torch writes 0xffff
/// on its vectorised path and 0x7fc0 on its scalar one).
inline std::uint16_t round(float f) {
  std::uint32_t bits;
  std::memcpy(&bits, &f, 4);
  if ((bits & 0x7fffffffu) > 0x7f800000u) return std::uint16_t((bits >> 16) | 0x0040u);
  const std::uint32_t lsb = (bits >> 16) & 1u;
  return std::uint16_t((bits + 0x7fffu + lsb) >> 16);
}

/// bfloat16 bits -> the float32 they stand for (exact).
inline float widen(std::uint16_t b) { return bf16_to_float(b); }

/// Partial sums per output, and the multiple every stored row length rounds up to.
inline constexpr Index lanes = 16;
inline constexpr Index padded(Index k) { return (k + lanes - 1) / lanes * lanes; }

enum class Isa { portable, avx512 };

inline bool has_avx512() {
#if defined(__AVX512F__)
  return true;
#elif defined(GEA_BF16_AVX512)
  static const bool yes = [] {
    __builtin_cpu_init();  // in case this runs before the runtime's own constructors
    return __builtin_cpu_supports("avx512f") != 0;
  }();
  return yes;
#else
  return false;
#endif
}

inline Isa best_isa() { return has_avx512() ? Isa::avx512 : Isa::portable; }

// The arguments of one product; rows of W and of x hold `depth` values
// (a multiple of `lanes`, zero past the real length).
struct Linear {
  const std::uint16_t* w;
  Index ldw;
  const float* b;
  Index out, depth;
  const float* x;
  Index ldx, n;
  float* y;
  Index ldy;
};

inline float fold(float* s) {
  for (Index h = lanes / 2; h >= 1; h /= 2)
    for (Index i = 0; i < h; ++i) s[i] += s[i + h];
  return s[0];
}

// R input rows by C output rows, from input row r and output row j.
template <int R, int C>
void tile_portable(const Linear& p, Index r, Index j) {
  float acc[R][C][lanes] = {};
  for (Index k = 0; k < p.depth; k += lanes) {
    float wf[C][lanes];
    for (int c = 0; c < C; ++c)
      for (Index s = 0; s < lanes; ++s) wf[c][s] = widen(p.w[(j + c) * p.ldw + k + s]);
    for (int q = 0; q < R; ++q) {
      const float* xr = p.x + (r + q) * p.ldx + k;
      for (int c = 0; c < C; ++c)
        for (Index s = 0; s < lanes; ++s) acc[q][c][s] += wf[c][s] * xr[s];
    }
  }
  for (int q = 0; q < R; ++q)
    for (int c = 0; c < C; ++c) p.y[(r + q) * p.ldy + j + c] = fold(acc[q][c]) + p.b[j + c];
}

#ifdef GEA_BF16_AVX512
GEA_BF16_AVX512_TARGET inline float fold_avx512(__m512 v) {
  // The halving order of fold(): lanes s and s + 8 first. (Zero-masked
  // extracts, not casts: see tile_avx512.)
  const __m512d d = _mm512_castps_pd(v);
  const __m256 lo = _mm256_castpd_ps(_mm512_maskz_extractf64x4_pd(0xff, d, 0));
  const __m256 hi = _mm256_castpd_ps(_mm512_maskz_extractf64x4_pd(0xff, d, 1));
  const __m256 a8 = _mm256_add_ps(lo, hi);
  const __m128 a4 = _mm_add_ps(_mm256_castps256_ps128(a8), _mm256_extractf128_ps(a8, 1));
  const __m128 a2 = _mm_add_ps(a4, _mm_movehl_ps(a4, a4));
  const __m128 a1 = _mm_add_ss(a2, _mm_shuffle_ps(a2, a2, 1));
  return _mm_cvtss_f32(a1);
}

template <int R, int C>
GEA_BF16_AVX512_TARGET void tile_avx512(const Linear& p, Index r, Index j) {
  // The zero-masked forms with every lane on: GCC 12's unmasked ones read an
  // undefined vector that -Wall reports as uninitialised.
  constexpr __mmask16 all = 0xffff;
  __m512 acc[R][C];
  for (int q = 0; q < R; ++q)
    for (int c = 0; c < C; ++c) acc[q][c] = _mm512_setzero_ps();
  for (Index k = 0; k < p.depth; k += lanes) {
    __m512 wf[C];
    for (int c = 0; c < C; ++c) {
      const __m256i h = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p.w + (j + c) * p.ldw + k));
      wf[c] = _mm512_castsi512_ps(_mm512_maskz_slli_epi32(all, _mm512_maskz_cvtepu16_epi32(all, h), 16));
    }
    for (int q = 0; q < R; ++q) {
      __m512 xv = _mm512_loadu_ps(p.x + (r + q) * p.ldx + k);
      // xv into a register once: left to itself GCC folds the load into each
      // of the C multiply-adds, C loads where one does, and at a large batch
      // the loads then bound the loop (measured: 0.9x of float32's GEMM rate
      // with the folded loads, 1.1x without, at 1024 x 4096 -> 1024 on one
      // thread). It changes no arithmetic.
#if defined(__GNUC__) || defined(__clang__)
      __asm__("" : "+v"(xv));
#endif
      for (int c = 0; c < C; ++c) acc[q][c] = _mm512_fmadd_ps(wf[c], xv, acc[q][c]);
    }
  }
  for (int q = 0; q < R; ++q)
    for (int c = 0; c < C; ++c) p.y[(r + q) * p.ldy + j + c] = fold_avx512(acc[q][c]) + p.b[j + c];
}
#endif

// Output rows of one block by input rows in fours, so each widened weight
// serves up to four inputs: a batch reads the weights once per four rows
// instead of once per row, and the weights are what a layer's time goes to.
// (Four output rows a tile rather than two or eight: no difference measured.)
template <int R>
void tile_rows(Isa isa, const Linear& p, Index r, Index j, Index block) {
  constexpr int C = 4;
  Index c = 0;
#ifdef GEA_BF16_AVX512
  if (isa == Isa::avx512) {
    for (; c + C <= block; c += C) tile_avx512<R, C>(p, r, j + c);
    for (; c < block; ++c) tile_avx512<R, 1>(p, r, j + c);
    return;
  }
#endif
  (void)isa;
  for (; c + C <= block; c += C) tile_portable<R, C>(p, r, j + c);
  for (; c < block; ++c) tile_portable<R, 1>(p, r, j + c);
}

// Input rows per pass over a slice's weights: as many as fill 2 MB of
// float32 inputs (a multiple of 4, at least 4; gea's choice, 1 to 4 MB
// measured alike). Each block of output rows then meets inputs that the
// last-level cache still holds; with all rows at once (a 4096-row batch of
// 4096 inputs is 64 MB) every block of 16 outputs read the whole batch from
// memory again, and the product ran at 0.7x the float32 GEMM's rate.
inline Index row_block(Index depth) {
  const Index rows = Index(1 << 21) / (std::max<Index>(1, depth) * Index(sizeof(float))) / 4 * 4;
  return std::max<Index>(4, rows);
}

// Outputs [begin, end): blocks of output rows small enough to stay in cache
// while a block of input rows (row_block()) passes over them, so W is read
// from memory once per block of rows.
inline void slice(Isa isa, const Linear& p, Index begin, Index end) {
  constexpr Index block = 16;
  const Index rows = row_block(p.depth);
  for (Index r0 = 0; r0 < p.n; r0 += rows) {
    const Index r1 = std::min(p.n, r0 + rows);
    for (Index j = begin; j < end; j += block) {
      const Index len = std::min(block, end - j);
      Index r = r0;
      for (; r + 4 <= r1; r += 4) tile_rows<4>(isa, p, r, j, len);
      switch (r1 - r) {
        case 3: tile_rows<3>(isa, p, r, j, len); break;
        case 2: tile_rows<2>(isa, p, r, j, len); break;
        case 1: tile_rows<1>(isa, p, r, j, len); break;
        default: break;
      }
    }
  }
}

// Below this many weights per slice a product stays in the calling thread
// (detail::slice_work).
inline constexpr double min_weights_per_part = double(1 << 16);
// Slices of the outputs start at multiples of this.
inline constexpr Index grain = 64;

/// y[r][j] = b[j] + sum_k W[j][k] x[r][k] for r < n, j < out, the outputs
/// cut into slices across gea's thread pool (gea/threads.hpp). Each output's
/// sum is formed in one thread in the order above, so the thread count never
/// changes a bit. `isa` chooses the path; avx512 needs has_avx512().
inline void linear(const Linear& p, Isa isa = best_isa()) {
  GEA_ASSERT(p.depth % lanes == 0 && p.ldw >= p.depth);
  GEA_ASSERT(p.n <= 1 || (p.ldx >= p.depth && p.ldy >= p.out));
  GEA_ASSERT(isa == Isa::portable || has_avx512());
  if (p.n <= 0 || p.out <= 0) return;
  const Slices slices = slice_work(p.out, grain, double(p.out) * double(p.depth), min_weights_per_part);
  ThreadPool::current().parallel_for(slices.parts,
                                      [&](int part) { slice(isa, p, slices.begin(part), slices.end(part)); });
}

// ---- bfloat16 inputs: linear_rounded() ------------------------------------

/// bfloat16 values per vdpbf16ps step, the multiple linear_rounded()'s rows
/// are padded to.
inline constexpr Index pair_lanes = 32;
inline constexpr Index padded_pairs(Index k) { return (k + pair_lanes - 1) / pair_lanes * pair_lanes; }

enum class DotIsa { portable, avx512_bf16 };

/// Whether the processor (and the OS, which must save the AVX-512 registers)
/// has AVX512-BF16 and AVX512BW, and gea's compiler can target them.
inline bool has_avx512_bf16() {
#ifdef GEA_BF16_DOT
  static const bool yes = [] {
    __builtin_cpu_init();
    if (!__builtin_cpu_supports("avx512f") || !__builtin_cpu_supports("avx512bw")) return false;
    unsigned a = 0, b = 0, c = 0, d = 0;
    if (!__get_cpuid_count(7, 1, &a, &b, &c, &d)) return false;
    return (a & (1u << 5)) != 0;  // CPUID.(EAX=7, ECX=1):EAX[5], AVX512_BF16
  }();
  return yes;
#else
  return false;
#endif
}

inline DotIsa best_dot_isa() { return has_avx512_bf16() ? DotIsa::avx512_bf16 : DotIsa::portable; }

#ifdef GEA_BF16_DOT
// round() on 16 floats at once, the same bits (NaN included). Not
// vcvtne2ps2bf16: it treats subnormal inputs as zero, which round() does not.
GEA_BF16_DOT_TARGET inline void round16(const float* x, std::uint16_t* d) {
  constexpr __mmask16 all = 0xffff;
  const __m512i v = _mm512_loadu_si512(x);
  const __m512i hi = _mm512_maskz_srli_epi32(all, v, 16);
  const __m512i lsb = _mm512_and_si512(hi, _mm512_set1_epi32(1));
  const __m512i r = _mm512_maskz_srli_epi32(all, _mm512_add_epi32(_mm512_add_epi32(v, _mm512_set1_epi32(0x7fff)), lsb), 16);
  const __mmask16 nan =
      _mm512_cmpgt_epu32_mask(_mm512_and_si512(v, _mm512_set1_epi32(0x7fffffff)), _mm512_set1_epi32(0x7f800000));
  const __m512i out = _mm512_mask_or_epi32(r, nan, hi, _mm512_set1_epi32(0x40));
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(d), _mm512_maskz_cvtepi32_epi16(all, out));
}
#endif

/// Rows [0, n) of x (k values each, leading dimension ldx) rounded to
/// bfloat16 by round() into dst (leading dimension ldd >= padded_pairs(k)),
/// the row padding written as zeros.
inline void round_rows(const float* x, Index ldx, Index n, Index k, std::uint16_t* dst, Index ldd,
                       DotIsa isa = best_dot_isa()) {
  const Index kp = padded_pairs(k);
  for (Index r = 0; r < n; ++r) {
    const float* xr = x + r * ldx;
    std::uint16_t* d = dst + r * ldd;
    Index i = 0;
#ifdef GEA_BF16_DOT
    if (isa == DotIsa::avx512_bf16)
      for (; i + 16 <= k; i += 16) round16(xr + i, d + i);
#endif
    (void)isa;
    for (; i < k; ++i) d[i] = round(xr[i]);
    for (; i < kp; ++i) d[i] = 0;
  }
}

// The arguments of one linear_rounded(); rows of W and of x hold `depth`
// bfloat16 (a multiple of pair_lanes, zero past the real length).
struct RoundedLinear {
  const std::uint16_t* w;
  Index ldw;
  const float* b;
  Index out, depth;
  const std::uint16_t* x;
  Index ldx, n;
  float* y;
  Index ldy;
};

template <int R, int C>
void dot_tile_portable(const RoundedLinear& p, Index r, Index j) {
  float acc[R][C][lanes] = {};
  for (Index k = 0; k < p.depth; k += pair_lanes) {
    float wf[C][pair_lanes];
    for (int c = 0; c < C; ++c)
      for (Index s = 0; s < pair_lanes; ++s) wf[c][s] = widen(p.w[(j + c) * p.ldw + k + s]);
    for (int q = 0; q < R; ++q) {
      float xf[pair_lanes];
      for (Index s = 0; s < pair_lanes; ++s) xf[s] = widen(p.x[(r + q) * p.ldx + k + s]);
      for (int c = 0; c < C; ++c)
        for (Index s = 0; s < lanes; ++s) {
          acc[q][c][s] += wf[c][2 * s + 1] * xf[2 * s + 1];
          acc[q][c][s] += wf[c][2 * s] * xf[2 * s];
        }
    }
  }
  for (int q = 0; q < R; ++q)
    for (int c = 0; c < C; ++c) p.y[(r + q) * p.ldy + j + c] = fold(acc[q][c]) + p.b[j + c];
}

#ifdef GEA_BF16_DOT
// (GEA_BF16_DOT implies GEA_BF16_AVX512, so fold_avx512() is there.)
template <int R, int C>
GEA_BF16_DOT_TARGET void dot_tile_avx512(const RoundedLinear& p, Index r, Index j) {
  __m512 acc[R][C];
  for (int q = 0; q < R; ++q)
    for (int c = 0; c < C; ++c) acc[q][c] = _mm512_setzero_ps();
  for (Index k = 0; k < p.depth; k += pair_lanes) {
    __m512i wv[C];
    for (int c = 0; c < C; ++c) wv[c] = _mm512_loadu_si512(p.w + (j + c) * p.ldw + k);
    for (int q = 0; q < R; ++q) {
      __m512i xv = _mm512_loadu_si512(p.x + (r + q) * p.ldx + k);
#if defined(__GNUC__) || defined(__clang__)
      __asm__("" : "+v"(xv));  // one load, not C folded ones (see tile_avx512)
#endif
      for (int c = 0; c < C; ++c) acc[q][c] = _mm512_dpbf16_ps(acc[q][c], (__m512bh)wv[c], (__m512bh)xv);
    }
  }
  for (int q = 0; q < R; ++q)
    for (int c = 0; c < C; ++c) p.y[(r + q) * p.ldy + j + c] = fold_avx512(acc[q][c]) + p.b[j + c];
}
#endif

template <int R>
void dot_tile_rows(DotIsa isa, const RoundedLinear& p, Index r, Index j, Index block) {
  constexpr int C = 4;
  Index c = 0;
#ifdef GEA_BF16_DOT
  if (isa == DotIsa::avx512_bf16) {
    for (; c + C <= block; c += C) dot_tile_avx512<R, C>(p, r, j + c);
    for (; c < block; ++c) dot_tile_avx512<R, 1>(p, r, j + c);
    return;
  }
#endif
  (void)isa;
  for (; c + C <= block; c += C) dot_tile_portable<R, C>(p, r, j + c);
  for (; c < block; ++c) dot_tile_portable<R, 1>(p, r, j + c);
}

// slice() for bfloat16 inputs: 2 MB of them per pass over a block of outputs.
inline void dot_slice(DotIsa isa, const RoundedLinear& p, Index begin, Index end) {
  constexpr Index block = 16;
  const Index rows =
      std::max<Index>(4, Index(1 << 21) / (std::max<Index>(1, p.depth) * Index(sizeof(std::uint16_t))) / 4 * 4);
  for (Index r0 = 0; r0 < p.n; r0 += rows) {
    const Index r1 = std::min(p.n, r0 + rows);
    for (Index j = begin; j < end; j += block) {
      const Index len = std::min(block, end - j);
      Index r = r0;
      for (; r + 4 <= r1; r += 4) dot_tile_rows<4>(isa, p, r, j, len);
      switch (r1 - r) {
        case 3: dot_tile_rows<3>(isa, p, r, j, len); break;
        case 2: dot_tile_rows<2>(isa, p, r, j, len); break;
        case 1: dot_tile_rows<1>(isa, p, r, j, len); break;
        default: break;
      }
    }
  }
}

/// y[r][j] = b[j] + sum_k W[j][k] x[r][k] with W and x bfloat16, in the
/// order of this header's second paragraph, the outputs cut into slices
/// across gea's thread pool as linear() does (the thread count never changes
/// a bit). `isa` chooses the path; avx512_bf16 needs has_avx512_bf16().
inline void linear_rounded(const RoundedLinear& p, DotIsa isa = best_dot_isa()) {
  GEA_ASSERT(p.depth % pair_lanes == 0 && p.ldw >= p.depth);
  GEA_ASSERT(p.n <= 1 || (p.ldx >= p.depth && p.ldy >= p.out));
  GEA_ASSERT(isa == DotIsa::portable || has_avx512_bf16());
  if (p.n <= 0 || p.out <= 0) return;
  const Slices slices = slice_work(p.out, grain, double(p.out) * double(p.depth), min_weights_per_part);
  ThreadPool::current().parallel_for(slices.parts,
                                      [&](int part) { dot_slice(isa, p, slices.begin(part), slices.end(part)); });
}

}  // namespace gea::detail::bf16

#undef GEA_BF16_DOT_TARGET
#undef GEA_BF16_DOT

#undef GEA_BF16_AVX512_TARGET
#undef GEA_BF16_AVX512
