// gea/rl/step_tokens.hpp: which token rows make up each step of a rollout.
//
// A step's action is one or more tokens (Q RVQ tokens for a continuous action,
// a few text tokens for a discrete one); token rows are laid out step after
// step, and StepTokens says which rows belong to which step.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <utility>
#include <vector>

#include "gea/error.hpp"
#include "gea/matrix.hpp"

namespace gea {

/// Which token rows make up each step: step s owns rows [offset(s), offset(s + 1)).
/// A step's log-prob is the sum of its tokens' log-probs, its entropy the sum
/// of theirs; gradients spread back unchanged to each token.
class StepTokens {
 public:
  StepTokens() : offsets_{0} {}

  /// Offsets of each step's first row, plus the total row count at the end.
  explicit StepTokens(std::vector<Index> offsets) : offsets_(std::move(offsets)) {
    static constexpr const char* where = "gea::StepTokens::StepTokens()";
    if (offsets_.empty() || offsets_.front() != 0)
      detail::fail<value_error>(where, ": offsets must start at 0");
    for (std::size_t s = 1; s < offsets_.size(); ++s)
      if (offsets_[s] <= offsets_[s - 1])
        detail::fail<value_error>(where, ": step ", s - 1, " has no tokens (offsets ",
                                  offsets_[s - 1], ", ", offsets_[s], ")");
    pairs_ = steps() > 0;
    for (Index s = 0; s < steps() && pairs_; ++s) pairs_ = count(s) == 2;
  }

  /// `steps` steps of `tokens_per_step` tokens each (Q for RVQ actions).
  static StepTokens uniform(Index steps, Index tokens_per_step) {
    if (steps < 0 || tokens_per_step <= 0)
      detail::fail<value_error>("gea::StepTokens::uniform(): need steps >= 0 and tokens_per_step > 0, got ",
                                steps, " and ", tokens_per_step);
    std::vector<Index> offsets(std::size_t(steps) + 1);
    for (Index s = 0; s <= steps; ++s) offsets[std::size_t(s)] = s * tokens_per_step;
    return StepTokens(std::move(offsets));
  }

  /// From each step's token count.
  static StepTokens from_counts(const std::vector<Index>& counts) {
    std::vector<Index> offsets(counts.size() + 1, 0);
    for (std::size_t s = 0; s < counts.size(); ++s) offsets[s + 1] = offsets[s] + counts[s];
    return StepTokens(std::move(offsets));
  }

  Index steps() const { return Index(offsets_.size()) - 1; }
  Index tokens() const { return offsets_.back(); }
  Index offset(Index s) const { return offsets_[std::size_t(s)]; }
  Index count(Index s) const { return offsets_[std::size_t(s) + 1] - offsets_[std::size_t(s)]; }

  /// Per-token values -> per-step sums. A matrix of values is read row by row
  /// (entry t * E + e is (t, e), the flat order of every RL header).
  template <class Derived>
  Vector<typename Derived::Scalar> sum(const Eigen::MatrixBase<Derived>& per_token) const {
    Vector<typename Derived::Scalar> out;
    sum_into(per_token, out);
    return out;
  }
  /// sum() into `out` (resized to steps(); no allocation when it already is).
  template <class Derived>
  void sum_into(const Eigen::MatrixBase<Derived>& per_token, Vector<typename Derived::Scalar>& out) const {
    check(per_token.size(), tokens(), "gea::StepTokens::sum()", "per-token values");
    out.resize(steps());
    // A vector keeps its own linear order (and Eigen's vectorised segment sums);
    // a matrix is flattened row-major, which reshaped() alone would not do.
    if (per_token.rows() == 1 || per_token.cols() == 1)
      sum_flat(per_token.derived().reshaped(), out);
    else
      sum_flat(per_token.derived().template reshaped<Eigen::RowMajor>(), out);
  }

  /// Per-step values -> each token gets its step's value (the gradient of sum()).
  /// A matrix of values is read row by row, as in sum().
  template <class Derived>
  Vector<typename Derived::Scalar> spread(const Eigen::MatrixBase<Derived>& per_step) const {
    Vector<typename Derived::Scalar> out;
    spread_into(per_step, out);
    return out;
  }
  /// spread() into `out` (resized to tokens(); no allocation when it already is).
  template <class Derived>
  void spread_into(const Eigen::MatrixBase<Derived>& per_step, Vector<typename Derived::Scalar>& out) const {
    check(per_step.size(), steps(), "gea::StepTokens::spread()", "per-step values");
    out.resize(tokens());
    if (per_step.rows() == 1 || per_step.cols() == 1)
      spread_flat(per_step.derived().reshaped(), out);
    else
      spread_flat(per_step.derived().template reshaped<Eigen::RowMajor>(), out);
  }

 private:
  template <class Flat, class Out>
  void sum_flat(const Flat& flat, Out& out) const {
    if (pairs_) {
      // Two tokens per step (GEA's RVQ actions): a + b for each pair, the
      // same sum as the general loop without a reduction per step.
      for (Index s = 0; s < steps(); ++s) out(s) = flat(2 * s) + flat(2 * s + 1);
      return;
    }
    for (Index s = 0; s < steps(); ++s) out(s) = flat.segment(offset(s), count(s)).sum();
  }

  template <class Flat, class Out>
  void spread_flat(const Flat& flat, Out& out) const {
    if (pairs_) {
      for (Index s = 0; s < steps(); ++s) out(2 * s) = out(2 * s + 1) = flat(s);
      return;
    }
    for (Index s = 0; s < steps(); ++s) out.segment(offset(s), count(s)).setConstant(flat(s));
  }

  static void check(Index got, Index expected, const char* where, const char* what) {
    if (got != expected)
      detail::fail<shape_error>(where, ": ", what, " has ", got, " entries, expected ", expected);
  }
  std::vector<Index> offsets_;
  bool pairs_ = false;  // every step has two tokens
};

}  // namespace gea
