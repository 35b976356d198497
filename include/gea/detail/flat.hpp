// gea/detail/flat.hpp: passes over one whole flat buffer (parameters,
// gradients) spread over gea's pool: a squared norm, a largest magnitude, a
// scaling, a zeroing. They are memory-bound, so a single thread leaves half
// the bandwidth unused; each cuts the buffer into blocks that depend on its
// size alone, so the thread count never changes a result.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>

#include "gea/detail/thread_pool.hpp"
#include "gea/matrix.hpp"

namespace gea::detail {

// At most `flat_blocks` blocks of whole grains; a part per thread only for
// buffers of flat_min_per_part values or more.
constexpr int flat_blocks = 64;
constexpr Index flat_block_grain = Index(1) << 14, flat_min_per_part = Index(1) << 18;

template <class F>
void for_flat_blocks(Index n, const F& f) {
  if (n <= 0) return;
  const Index grains = (n + flat_block_grain - 1) / flat_block_grain;
  const Index block = (grains + flat_blocks - 1) / flat_blocks * flat_block_grain;
  const int blocks = int((n + block - 1) / block);
  const Slices parts = slice_work(blocks, 1, double(n), double(flat_min_per_part));
  ThreadPool::current().parallel_for(parts.parts, [&](int p) {
    for (std::ptrdiff_t b = parts.begin(p); b < parts.end(p); ++b) {
      const Index begin = Index(b) * block;
      f(int(b), begin, std::min(n, begin + block) - begin);
    }
  });
}

// Sum of x[i]^2 in double: each block's sum in Scalar (Eigen's vectorised
// order), the blocks' in double in order, so the thread count does not
// change it.
template <class Scalar>
double squared_norm(const Scalar* x, Index n) {
  double part[flat_blocks] = {};
  for_flat_blocks(n, [&](int b, Index begin, Index len) {
    part[b] = double(Eigen::Map<const Vector<Scalar>>(x + begin, len).squaredNorm());
  });
  double sum = 0;
  for (double v : part) sum += v;
  return sum;
}

// max |x[i]|, NaN if one is NaN, 0 for none.
template <class Scalar>
double max_abs(const Scalar* x, Index n) {
  double part[flat_blocks] = {};
  for_flat_blocks(n, [&](int b, Index begin, Index len) {
    part[b] = double(Eigen::Map<const Vector<Scalar>>(x + begin, len).cwiseAbs().template maxCoeff<Eigen::PropagateNaN>());
  });
  double m = 0;
  for (double v : part) {
    if (std::isnan(v)) return v;
    m = std::max(m, v);
  }
  return m;
}

// Whether every x[i] is finite, by max_abs() (Eigen's allFinite() is a
// scalar loop).
template <class Scalar>
bool all_finite(const Scalar* x, Index n) {
  return std::isfinite(max_abs(x, n));
}

// x *= s.
template <class Scalar>
void scale(Scalar* x, Index n, Scalar s) {
  for_flat_blocks(n, [&](int, Index begin, Index len) { Eigen::Map<Vector<Scalar>>(x + begin, len) *= s; });
}

// x = 0.
template <class Scalar>
void set_zero(Scalar* x, Index n) {
  for_flat_blocks(n, [&](int, Index begin, Index len) { Eigen::Map<Vector<Scalar>>(x + begin, len).setZero(); });
}

}  // namespace gea::detail
