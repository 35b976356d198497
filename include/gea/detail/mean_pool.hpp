// gea/detail/mean_pool.hpp: the one mean pooling of token rows, shared by
// gea::mean_pool_tokens() and the value head's input (GEA's value function
// takes the mean of an observation's visual tokens, docs/paper.md "RL stage").
#pragma once

#include <Eigen/Core>

#include "gea/matrix.hpp"

namespace gea::detail {

/// Row i of `out` (N x C) = the mean of rows [i T, (i + 1) T) of `tokens`
/// ((N T) x C). Shapes are the caller's to check.
template <class D, class Out>
void mean_pool_rows(const Eigen::MatrixBase<D>& tokens, Index tokens_per_item, const Eigen::MatrixBase<Out>& out_) {
  using S = typename D::Scalar;
  auto& out = const_cast<Eigen::MatrixBase<Out>&>(out_);  // Eigen's idiom for writable expression arguments
  for (Index i = 0; i < out.rows(); ++i)
    out.row(i) = tokens.middleRows(i * tokens_per_item, tokens_per_item).colwise().sum() / S(tokens_per_item);
}

}  // namespace gea::detail
