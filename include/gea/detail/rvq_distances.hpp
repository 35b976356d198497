// gea/detail/rvq_distances.hpp: nearest-code search of the residual quantiser, shared
// by its greedy encoder, its training pass, k-means and beam search.
//
// The squared distance ||r - c_k||^2 = ||r||^2 + ||c_k||^2 - 2 r.c_k; the
// ||r||^2 term is the same for every code and is left out of the search.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <limits>

#include "gea/detail/gemm.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"

namespace gea::detail {

/// Batches of at most this many rows (samples x beams) get their distances
/// code by code, reading each code once with its norm, instead of by GEMM,
/// whose packing of the K x D codebook dominates at such sizes (docs/rvq.md).
inline constexpr Index rvq_small_batch_rows = 8;

/// Partial distances ||c_k||^2 - 2 r.c_k of `rows` residuals (rows x D at r)
/// to the K codes of `book` (level q) into dist_out (rows x K), the code norms
/// into norms (K). Code norms are recomputed on every call: the codebooks are
/// writable through public references, so a cache could go stale unseen, and
/// the recomputation costs one pass over the codebook (docs/rvq.md).
template <class Scalar>
void rvq_partial_distances(const Eigen::Map<const RowMatrix<Scalar>>& book, Index q, const Scalar* r,
                           Index rows, Scalar* dist_out, Scalar* norms_out, GemmPlan<Scalar>& plan,
                           const char* where) {
  const Index K = book.rows(), D = book.cols();
  const Eigen::Map<const RowMatrix<Scalar>> res(r, rows, D);
  Eigen::Map<RowMatrix<Scalar>> dist(dist_out, rows, K);
  Eigen::Map<Vector<Scalar>> norms(norms_out, K);
  if (rows <= rvq_small_batch_rows) {
    for (Index k = 0; k < K; ++k) {
      const Scalar c2 = book.row(k).squaredNorm();
      norms(k) = c2;
      for (Index n = 0; n < rows; ++n) dist(n, k) = c2 - Scalar(2) * res.row(n).dot(book.row(k));
    }
  } else {
    norms.noalias() = book.rowwise().squaredNorm();
    // rows > rvq_small_batch_rows: never a one-row product.
    plan.template run_many_rows<false, true>(rows, K, D, Scalar(-2), r, D, book.data(), D, Scalar(0), dist_out, K);
    dist.rowwise() += norms.transpose();
  }
  for (Index k = 0; k < K; ++k)
    if (!std::isfinite(double(norms(k))))
      fail<value_error>(where, ": code ", k, " of level ", q, " is not finite (its squared norm is ",
                        norms(k), ")");
}

/// Lowest index of the smallest of d[0..n); throws if it is not finite.
template <class Scalar>
Index rvq_argmin(const Scalar* d, Index n, const char* where) {
  Index best = -1;
  Scalar value = std::numeric_limits<Scalar>::infinity();
  for (Index k = 0; k < n; ++k)
    if (d[k] < value) {
      value = d[k];
      best = k;
    }
  if (best < 0 || !std::isfinite(double(value)))
    fail<value_error>(where, ": the distances overflowed (inputs or codes too large)");
  return best;
}

/// Scratch of a nearest-code search: distances, code norms, the GEMM plan.
template <class Scalar>
struct RvqSearchScratch {
  RowMatrix<Scalar> dist;
  Vector<Scalar> norms;
  GemmPlan<Scalar> plan;
};

/// Nearest code of `book` for each of `rows` residual rows at r, written to
/// out[n * stride].
template <class Scalar, class Out>
void rvq_nearest(const Eigen::Map<const RowMatrix<Scalar>>& book, Index q, const Scalar* r, Index rows,
                 RvqSearchScratch<Scalar>& s, Out* out, Index stride, const char* where) {
  const Index K = book.rows();
  s.dist.resize(rows, K);
  s.norms.resize(K);
  rvq_partial_distances(book, q, r, rows, s.dist.data(), s.norms.data(), s.plan, where);
  for (Index n = 0; n < rows; ++n) out[n * stride] = static_cast<Out>(rvq_argmin(s.dist.data() + n * K, K, where));
}

}  // namespace gea::detail
