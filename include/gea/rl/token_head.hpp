// gea/rl/token_head.hpp: the token policy head: masked log-softmax over each row's
// allowed ids, log-probs, entropies, sampling and their gradients.
//
// GEA decodes constrained to the environment's valid action tokens
// (docs/paper.md, "RL stage").
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include "gea/detail/inverse_cdf.hpp"
#include "gea/detail/softmax.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/random.hpp"
#include "gea/rl/allowed_tokens.hpp"
#include "gea/rl/step_tokens.hpp"
#include "gea/rl/types.hpp"

namespace gea {

/// The policy over token ids: for each row of logits (one token position) the
/// log-softmax over the row's allowed ids, the log-prob of the taken id, the
/// entropy over the allowed set, seeded sampling, and the gradient of any
/// weighted sum of these with respect to the logits. Ids outside the allowed
/// set get log-prob -inf and gradient 0.
///
/// Logits may cover the whole vocabulary (first_id = 0) or a slice of it:
/// column c is the logit of id first_id + c (e.g. first_id = 30000 for GEA's
/// action tokens). Buffers are kept, so repeated calls at one size allocate
/// nothing. An allowed logit may be -inf (probability 0); NaN or +inf is a
/// value_error. The head refers to the AllowedTokens of the last call until
/// the next one: keep it alive while taking gradients. A temporary
/// AllowedTokens, const or not, does not compile (the rvalue overloads are
/// deleted), so the reference cannot dangle by construction.
template <class Scalar>
class TokenPolicyHeadT {
 public:
  using Matrix = RowMatrix<Scalar>;
  using VectorType = Vector<Scalar>;
  using Array = Eigen::Array<Scalar, Eigen::Dynamic, 1>;

  explicit TokenPolicyHeadT(std::int32_t first_id = 0) : first_id_(first_id) {
    if (first_id < 0)
      detail::fail<value_error>("gea::TokenPolicyHead::TokenPolicyHead(): first_id must be >= 0, got ",
                                first_id);
  }

  std::int32_t first_id() const { return first_id_; }

  /// Masked log-softmax of `logits` (N x V) and the log-probs of the taken ids
  /// (a vector of N; a matrix is a shape_error).
  template <class DT>
  void evaluate(const Eigen::Ref<const Matrix>& logits, const AllowedTokens& allowed, const RowSets& rows,
                const Eigen::MatrixBase<DT>& taken) {
    static constexpr const char* where = "gea::TokenPolicyHead::evaluate()";
    detail::require_vector(taken, where, "taken");
    compute(where, logits, allowed, rows);
    if (taken.size() != logits.rows())
      detail::fail<shape_error>(where, ": ", taken.size(), " taken ids for ", logits.rows(), " rows of logits");
    for (Index i = 0; i < taken.size(); ++i) take(where, i, std::int32_t(taken.derived()(i)));
  }

  /// Draws one id per row from the masked softmax with `rng`; log_probs() and
  /// entropies() then describe the draws (the old log-probs of a rollout).
  const TokenIdVector& sample(const Eigen::Ref<const Matrix>& logits, const AllowedTokens& allowed,
                              const RowSets& rows, Rng& rng) {
    static constexpr const char* where = "gea::TokenPolicyHead::sample()";
    compute(where, logits, allowed, rows);
    for (Index i = 0; i < logits.rows(); ++i) {
      detail::InverseCdf draw(rng.uniform01() * row_probability_sum(i));
      for_each_allowed(i, [&](Index c) { draw.offer(c, std::exp(double(logp_(i, c)))); });
      take(where, i, first_id_ + std::int32_t(draw.result()));
    }
    return taken_;
  }

  /// The most probable allowed id per row (the lowest id on ties), for evaluation.
  const TokenIdVector& greedy(const Eigen::Ref<const Matrix>& logits, const AllowedTokens& allowed,
                              const RowSets& rows) {
    static constexpr const char* where = "gea::TokenPolicyHead::greedy()";
    compute(where, logits, allowed, rows);
    for (Index i = 0; i < logits.rows(); ++i) {
      Index best = -1;
      for_each_allowed(i, [&](Index c) {
        if (best < 0 || logp_(i, c) > logp_(i, best)) best = c;
      });
      take(where, i, first_id_ + std::int32_t(best));
    }
    return taken_;
  }

  // The head keeps a pointer to `allowed` for add_gradient(): a temporary would
  // dangle. `const AllowedTokens&&` is the better match for every rvalue, const
  // (std::move of a const object, a function returning const AllowedTokens) or
  // not, so deleting it alone keeps each of them off the `const&` overloads.
  template <class DT>
  void evaluate(const Eigen::Ref<const Matrix>&, const AllowedTokens&&, const RowSets&,
                const Eigen::MatrixBase<DT>&) = delete;
  const TokenIdVector& sample(const Eigen::Ref<const Matrix>&, const AllowedTokens&&, const RowSets&,
                              Rng&) = delete;
  const TokenIdVector& greedy(const Eigen::Ref<const Matrix>&, const AllowedTokens&&, const RowSets&) = delete;

  Index rows() const { return logp_.rows(); }
  /// N x V masked log-softmax (-inf outside each row's allowed set).
  const Matrix& log_softmax() const { return logp_; }
  /// N log-probs of the taken (or sampled) ids.
  const VectorType& log_probs() const { return logp_taken_; }
  /// N entropies over the allowed sets.
  const VectorType& entropies() const { return entropy_; }
  const TokenIdVector& taken() const { return taken_; }

  /// d_logits += d(sum_i d_log_probs(i) * log_probs(i) + d_entropies(i) * entropies(i)) / d logits.
  /// Either vector may be empty (no such term); a matrix is a shape_error.
  template <class DL, class DE>
  void add_gradient(const Eigen::MatrixBase<DL>& d_log_probs, const Eigen::MatrixBase<DE>& d_entropies,
                    Eigen::Ref<Matrix> d_logits) const {
    static constexpr const char* where = "gea::TokenPolicyHead::add_gradient()";
    detail::require_vector(d_log_probs, where, "d_log_probs");
    detail::require_vector(d_entropies, where, "d_entropies");
    add_row_gradients(d_log_probs.derived(), d_entropies.derived(), d_logits);
  }

  /// The same with per-step gradients, each step's given to every one of its
  /// tokens (the gradient of StepTokens::sum()); nothing is allocated.
  template <class DL, class DE>
  void add_gradient(const StepTokens& steps, const Eigen::MatrixBase<DL>& d_step_log_probs,
                    const Eigen::MatrixBase<DE>& d_step_entropies, Eigen::Ref<Matrix> d_logits) const {
    static constexpr const char* where = "gea::TokenPolicyHead::add_gradient()";
    detail::require_vector(d_step_log_probs, where, "d_step_log_probs");
    detail::require_vector(d_step_entropies, where, "d_step_entropies");
    add_step_gradients(steps, d_step_log_probs.derived(), d_step_entropies.derived(), d_logits);
  }

 private:
  void add_row_gradients(const ConstVectorRef<Scalar>& d_log_probs,
                         const ConstVectorRef<Scalar>& d_entropies, Eigen::Ref<Matrix> d_logits) const {
    static constexpr const char* where = "gea::TokenPolicyHead::add_gradient()";
    require_evaluated(where);
    const Index n = rows();
    check_gradient_sizes(where, "per-row", d_log_probs, d_entropies, n);
    detail::require_shape(d_logits, n, logp_.cols(), where, "d_logits");
    for (Index i = 0; i < n; ++i)
      add_row_gradient(i, d_log_probs.size() ? d_log_probs(i) : Scalar(0),
                       d_entropies.size() ? d_entropies(i) : Scalar(0), d_logits);
  }

  void add_step_gradients(const StepTokens& steps, const ConstVectorRef<Scalar>& d_step_log_probs,
                          const ConstVectorRef<Scalar>& d_step_entropies, Eigen::Ref<Matrix> d_logits) const {
    static constexpr const char* where = "gea::TokenPolicyHead::add_gradient()";
    if (steps.tokens() != rows())
      detail::fail<shape_error>(where, ": the steps cover ", steps.tokens(), " tokens, the head holds ", rows(),
                                " rows");
    check_gradient_sizes(where, "per-step", d_step_log_probs, d_step_entropies, steps.steps());
    require_evaluated(where);
    detail::require_shape(d_logits, rows(), logp_.cols(), where, "d_logits");
    for (Index s = 0; s < steps.steps(); ++s) {
      const Scalar g_lp = d_step_log_probs.size() ? d_step_log_probs(s) : Scalar(0);
      const Scalar g_h = d_step_entropies.size() ? d_step_entropies(s) : Scalar(0);
      for (Index i = steps.offset(s); i < steps.offset(s) + steps.count(s); ++i)
        add_row_gradient(i, g_lp, g_h, d_logits);
    }
  }

 public:
  /// d_logits += the gradient through the log-softmax of an upstream
  /// gradient on log_softmax() (entries outside the allowed sets are ignored).
  void add_log_softmax_gradient(const Eigen::Ref<const Matrix>& d_log_softmax,
                                Eigen::Ref<Matrix> d_logits) const {
    static constexpr const char* where = "gea::TokenPolicyHead::add_log_softmax_gradient()";
    require_evaluated(where);
    detail::require_shape(d_log_softmax, rows(), logp_.cols(), where, "d_log_softmax");
    detail::require_shape(d_logits, rows(), logp_.cols(), where, "d_logits");
    for (Index i = 0; i < rows(); ++i) {
      double total = 0.0;
      for_each_allowed(i, [&](Index c) { total += double(d_log_softmax(i, c)); });
      for_each_allowed(i, [&](Index c) {
        d_logits(i, c) += d_log_softmax(i, c) - std::exp(logp_(i, c)) * Scalar(total);
      });
    }
  }

 private:
  void require_evaluated(const char* where) const {
    if (!allowed_) detail::fail<logic_error>(where, ": call evaluate(), sample() or greedy() first");
  }

  // Each of the two gradients is empty (no such term) or has n entries.
  static void check_gradient_sizes(const char* where, const char* what, const ConstVectorRef<Scalar>& a,
                                   const ConstVectorRef<Scalar>& b, Index n) {
    for (const auto* v : {&a, &b})
      if (v->size() != 0 && v->size() != n)
        detail::fail<shape_error>(where, ": a ", what, " gradient has ", v->size(), " entries, expected ", n,
                                  " (or 0)");
  }

  // d_logits.row(i) += d(g_lp log p_taken + g_h H) / d logits.row(i).
  void add_row_gradient(Index i, Scalar g_lp, Scalar g_h, Eigen::Ref<Matrix>& d_logits) const {
    if (g_lp == Scalar(0) && g_h == Scalar(0)) return;
    const Scalar neg_inf = -std::numeric_limits<Scalar>::infinity();
    // d log p_a / dz_j = [j = a] - p_j;  dH / dz_j = -p_j (log p_j + H)
    const Scalar h = entropy_(i);
    const auto set = Index(row_set_(i));
    if (allowed_->is_range(set)) {
      const Index c0 = allowed_->first(set) - first_id_;
      const Index len = allowed_->end(set) - allowed_->first(set);
      Eigen::Map<const Eigen::Array<Scalar, 1, Eigen::Dynamic>> lp(logp_.row(i).data() + c0, len);
      if (!has_neg_inf_[std::size_t(i)])
        d_logits.row(i).segment(c0, len).array() -= lp.exp() * (g_lp + g_h * (lp + h));
      else  // Eigen's vectorised exp(-inf) is tiny, not 0, and select() is scalar: only here
        d_logits.row(i).segment(c0, len).array() -=
            (lp > neg_inf).select(lp.exp() * (g_lp + g_h * (lp + h)), Scalar(0));
    } else {
      for (std::int32_t id : allowed_->list(set)) {
        const Index c = id - first_id_;
        const Scalar lp = logp_(i, c);
        if (lp > neg_inf) d_logits(i, c) -= std::exp(lp) * (g_lp + g_h * (lp + h));
      }
    }
    d_logits(i, taken_(i) - first_id_) += g_lp;
  }

  template <class F>
  void for_each_allowed(Index i, F&& f) const {
    const auto set = Index(row_set_(i));
    if (allowed_->is_range(set)) {
      for (std::int32_t id = allowed_->first(set); id < allowed_->end(set); ++id) f(Index(id - first_id_));
    } else {
      for (std::int32_t id : allowed_->list(set)) f(Index(id - first_id_));
    }
  }

  double row_probability_sum(Index i) const {
    double total = 0.0;
    for_each_allowed(i, [&](Index c) { total += std::exp(double(logp_(i, c))); });
    return total;
  }

  void compute(const char* where, const Eigen::Ref<const Matrix>& logits, const AllowedTokens& allowed,
               const RowSets& rows) {
    const Index n = logits.rows(), v = logits.cols();
    if (n == 0 || v == 0) detail::fail<shape_error>(where, ": logits are empty (", n, " x ", v, ")");
    if (rows.per_row() && rows.size() != n)
      detail::fail<shape_error>(where, ": ", rows.size(), " row sets for ", n, " rows of logits");
    const std::int64_t end_id = std::int64_t(first_id_) + v;
    allowed_ = nullptr;
    row_set_.resize(n);
    for (Index i = 0; i < n; ++i) {
      const std::int32_t s = rows[i];
      if (s < 0 || s >= allowed.num_sets())
        detail::fail<value_error>(where, ": row ", i, " uses allowed set ", s, ", outside [0, ",
                                  allowed.num_sets(), ")");
      if (allowed.first(s) < first_id_ || allowed.end(s) > end_id)
        detail::fail<value_error>(where, ": row ", i, " uses allowed set ", s, " with ids in [", allowed.first(s),
                                  ", ", allowed.end(s), "), outside the logits' ids [", first_id_, ", ", end_id, ")");
      row_set_(i) = s;
    }
    logp_.resize(n, v);
    has_neg_inf_.resize(std::size_t(n));
    entropy_.resize(n);
    logp_taken_.resize(n);
    taken_.resize(n);
    Index widest = 0;  // scratch sized once for the largest set, so rows of other sizes reuse it
    for (Index i = 0; i < n; ++i) widest = std::max(widest, allowed.size(row_set_(i)));
    if (scratch_.rows() < widest) scratch_.resize(widest, 3);
    const Scalar neg_inf = -std::numeric_limits<Scalar>::infinity();
    for (Index i = 0; i < n; ++i) {
      const Index set = row_set_(i), len = allowed.size(set);
      Eigen::Map<Array> in(scratch_.col(0).data(), len), out(scratch_.col(1).data(), len);
      if (allowed.is_range(set)) {
        const Index c0 = allowed.first(set) - first_id_;
        logp_.row(i).head(c0).setConstant(neg_inf);
        logp_.row(i).tail(v - c0 - len).setConstant(neg_inf);
        in = logits.row(i).segment(c0, len).transpose().array();
        entropy_(i) = row_log_softmax(where, i, len);
        logp_.row(i).segment(c0, len) = out.transpose().matrix();
      } else {
        const auto& ids = allowed.list(set);
        logp_.row(i).setConstant(neg_inf);
        for (Index k = 0; k < len; ++k) in(k) = logits(i, ids[std::size_t(k)] - first_id_);
        entropy_(i) = row_log_softmax(where, i, len);
        for (Index k = 0; k < len; ++k) logp_(i, ids[std::size_t(k)] - first_id_) = out(k);
      }
    }
    allowed_ = &allowed;
  }

  // Column 0 of scratch_ (one row's allowed logits) -> column 1 (their
  // log-softmax), column 2 holding the exponentials; returns the entropy.
  Scalar row_log_softmax(const char* where, Index row, Index len) {
    Eigen::Map<Array> in(scratch_.col(0).data(), len), out(scratch_.col(1).data(), len),
        e(scratch_.col(2).data(), len);
    const detail::LogSoftmaxParts<Scalar> parts = detail::log_softmax(in, e, out);
    const Scalar sum = parts.sum;
    if (!std::isfinite(parts.max) || !std::isfinite(parts.log_sum))
      detail::fail<value_error>(where, ": logits row ", row,
                                " has NaN or +inf among its allowed ids, or all of them are -inf");
    const Scalar neg_inf = -std::numeric_limits<Scalar>::infinity();
    has_neg_inf_[std::size_t(row)] = in.minCoeff() == neg_inf;
    if (!has_neg_inf_[std::size_t(row)]) return -(e * out).sum() / sum;
    // p log p at a -inf logit counts 0 (Eigen's vectorised exp(-inf) is tiny, not 0).
    return -(out > neg_inf).select(e * out, Scalar(0)).sum() / sum;
  }

  void take(const char* where, Index i, std::int32_t id) {
    const Index set = row_set_(i);
    const AllowedTokens* allowed = allowed_;
    allowed_ = nullptr;  // until the row is taken: a failed call leaves nothing to differentiate
    if (!allowed->contains(set, id))
      detail::fail<value_error>(where, ": taken id ", id, " at row ", i, " is not in the row's allowed set ",
                                set, " (", allowed->size(set), " ids in [", allowed->first(set), ", ",
                                allowed->end(set), "))");
    const Scalar lp = logp_(i, id - first_id_);
    if (!(lp > -std::numeric_limits<Scalar>::infinity()))
      detail::fail<value_error>(where, ": taken id ", id, " at row ", i, " has probability 0 (a -inf logit)");
    taken_(i) = id;
    logp_taken_(i) = lp;
    allowed_ = allowed;
  }

  std::int32_t first_id_ = 0;
  const AllowedTokens* allowed_ = nullptr;
  TokenIdVector row_set_, taken_;
  Matrix logp_;
  VectorType entropy_, logp_taken_;
  Eigen::Array<Scalar, Eigen::Dynamic, 3> scratch_;  // column-major: each column one contiguous buffer
  std::vector<char> has_neg_inf_;  // a row with a -inf logit among its allowed ids
};

using TokenPolicyHead = TokenPolicyHeadT<float>;
using TokenPolicyHeadD = TokenPolicyHeadT<double>;

}  // namespace gea
