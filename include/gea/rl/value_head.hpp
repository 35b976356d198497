// gea/rl/value_head.hpp: GEA's value function: its input (mean-pooled visual
// tokens ++ final LLM activation ++ task state) and its MLP.
//
// docs/paper.md, "RL stage": a value MLP of 4 layers, hidden 2048, on the
// mean-pooled visual tokens ++ the final LLM activation for the observation
// ++ an optional task state.
#pragma once

#include <Eigen/Core>
#include <cstdint>

#include "gea/detail/mean_pool.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/nn/mlp.hpp"

namespace gea {

/// GEA's value function input, in this column order:
///   [ mean-pooled visual tokens (visual_dim) | final LLM activation (llm_dim) | task state (state_dim) ]
/// The visual tokens of observation n are rows [n K, (n + 1) K) of an (N K) x
/// visual_dim matrix (K visual tokens per observation, e.g. 196); the LLM
/// activation is the final hidden state for the observation, N x llm_dim; the
/// task state is optional (state_dim 0).
struct ValueHeadInput {
  Index visual_dim = 0;
  Index llm_dim = 0;
  Index state_dim = 0;

  Index features() const { return visual_dim + llm_dim + state_dim; }

  /// The value MLP {features(), hidden, hidden, hidden, 1} (GEA: hidden 2048;
  /// the paper does not name the activation).
  template <class Scalar = float>
  MlpT<Scalar> make_mlp(Activation activation = Activation::relu, std::uint64_t seed = 0,
                        Index hidden = 2048) const {
    validate("gea::ValueHeadInput::make_mlp()");
    return MlpT<Scalar>({features(), hidden, hidden, hidden, 1}, activation, seed);
  }

  /// N x features() rows for the value MLP.
  template <class DV, class DL, class DS>
  RowMatrix<typename DV::Scalar> assemble(const Eigen::MatrixBase<DV>& visual_tokens, Index tokens_per_observation,
                                          const Eigen::MatrixBase<DL>& llm_activation,
                                          const Eigen::MatrixBase<DS>& task_state) const {
    using Scalar = typename DV::Scalar;
    static constexpr const char* where = "gea::ValueHeadInput::assemble()";
    validate(where);
    const Index n = llm_activation.rows();
    if (tokens_per_observation <= 0)
      detail::fail<value_error>(where, ": tokens_per_observation must be positive, got ", tokens_per_observation);
    if (n == 0) detail::fail<shape_error>(where, ": no observations");
    detail::require_shape(visual_tokens, n * tokens_per_observation, visual_dim, where, "visual tokens");
    detail::require_shape(llm_activation, n, llm_dim, where, "LLM activation");
    if (state_dim > 0 || task_state.size() > 0) detail::require_shape(task_state, n, state_dim, where, "task state");
    RowMatrix<Scalar> x(n, features());
    // Pooled into its own n x visual_dim matrix, as mean_pool_tokens() does, then
    // copied: Eigen vectorises a sum into a block that starts unaligned in each
    // row differently, and the last bits would differ from mean_pool_tokens().
    RowMatrix<Scalar> pooled(n, visual_dim);
    detail::mean_pool_rows(visual_tokens, tokens_per_observation, pooled);
    x.leftCols(visual_dim) = pooled;
    for (Index i = 0; i < n; ++i) {
      x.row(i).segment(visual_dim, llm_dim) = llm_activation.row(i);
      if (state_dim > 0) x.row(i).tail(state_dim) = task_state.row(i);
    }
    detail::require_finite(x, where, "the value input");
    return x;
  }

  /// Without a task state.
  template <class DV, class DL>
  RowMatrix<typename DV::Scalar> assemble(const Eigen::MatrixBase<DV>& visual_tokens, Index tokens_per_observation,
                                          const Eigen::MatrixBase<DL>& llm_activation) const {
    return assemble(visual_tokens, tokens_per_observation, llm_activation,
                    RowMatrix<typename DV::Scalar>(llm_activation.rows(), 0));
  }

 private:
  void validate(const char* where) const {
    if (visual_dim < 0 || llm_dim < 0 || state_dim < 0 || features() == 0)
      detail::fail<value_error>(where, ": need non-negative widths with a positive sum, got visual ", visual_dim,
                                ", llm ", llm_dim, ", state ", state_dim);
  }
};

}  // namespace gea
