// gea/rvq/kmeans.hpp: k-means++ seeding and Lloyd iterations, how the residual
// quantiser initialises its codebooks from data (gea's choice: the paper does
// not say how GEA's codebooks start; docs/rvq.md).
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "gea/detail/inverse_cdf.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/random.hpp"

namespace gea {

/// k-means++ (Arthur & Vassilvitskii 2007) seeding of the K rows of `centres`
/// from the N rows of x: the first centre uniform, each next one drawn with
/// probability proportional to the squared distance to the nearest centre so
/// far. When every point already coincides with a centre (fewer distinct
/// points than K), the next centre is a drawn point plus Gaussian noise of
/// 1e-3 times the points' RMS, so that no two centres coincide (an exact
/// duplicate never wins a tie and would stay unused). Draws from `rng`.
template <class Scalar>
void kmeans_plus_plus(const Eigen::Ref<const RowMatrix<Scalar>>& x, Eigen::Ref<RowMatrix<Scalar>> centres,
                      Rng& rng) {
  static constexpr const char* where = "gea::kmeans_plus_plus()";
  const Index N = x.rows(), K = centres.rows(), D = x.cols();
  if (N < 1) detail::fail<value_error>(where, ": need at least one point, got 0");
  if (centres.cols() != D)
    detail::fail<shape_error>(where, ": centres must have ", D, " columns, got ", centres.rows(), " x ",
                              centres.cols());
  Vector<double> nearest_sq(N);
  Vector<Scalar> sq(N);
  const double rms = std::sqrt(double(x.squaredNorm()) / double(x.size()));
  const double jitter = rms > 0.0 ? 1e-3 * rms : 1e-3;
  for (Index k = 0; k < K; ++k) {
    const double total = k == 0 ? 0.0 : nearest_sq.sum();
    if (total > 0.0) {
      detail::InverseCdf draw(rng.uniform01() * total);
      for (Index i = 0; i < N && draw.offer(i, nearest_sq(i)); ++i) {
      }
      centres.row(k) = x.row(draw.result());
    } else {
      centres.row(k) = x.row(Index(rng.below(std::uint64_t(N))));
      if (k > 0)
        for (Index d = 0; d < D; ++d) centres(k, d) += Scalar(jitter * rng.normal());
    }
    sq.noalias() = (x.rowwise() - centres.row(k)).rowwise().squaredNorm();
    for (Index i = 0; i < N; ++i)
      nearest_sq(i) = k == 0 ? double(sq(i)) : std::min(nearest_sq(i), double(sq(i)));
  }
}

/// One Lloyd update: each centre becomes the mean of the rows of x assigned to
/// it (assign[i] in [0, K)); a centre with no rows stays put. `sums` is the
/// caller's K x D scratch.
template <class Scalar, class Assign>
void lloyd_update(const Eigen::Ref<const RowMatrix<Scalar>>& x, const std::vector<Assign>& assign,
                  Eigen::Ref<RowMatrix<Scalar>> centres, RowMatrix<Scalar>& sums) {
  const Index K = centres.rows();
  GEA_ASSERT(Index(assign.size()) == x.rows());
  sums.setZero(K, centres.cols());
  std::vector<Index> count(std::size_t(K), 0);
  for (Index i = 0; i < x.rows(); ++i) {
    const auto a = Index(assign[std::size_t(i)]);
    GEA_ASSERT(a >= 0 && a < K);
    sums.row(a) += x.row(i);
    ++count[std::size_t(a)];
  }
  for (Index k = 0; k < K; ++k)
    if (count[std::size_t(k)] > 0) centres.row(k) = sums.row(k) / Scalar(count[std::size_t(k)]);
}

}  // namespace gea
