// gea/ppo.hpp: what PPO needs around the LLM: GAE, the token policy head with
// constrained decoding, the clipped PPO loss and its gradients, minibatching,
// PopArt value normalisation, the SFT term and the value head's input.
//
// GEA's RL stage (gea_facts.md, "RL stage"): PPO with clip 0.2, 2 epochs x 6
// minibatches, AdamW without schedule; GAE with gamma 0.999 and lambda 0.95;
// decoding constrained to the environment's valid action tokens; a value MLP
// {in, 2048, 2048, 2048, 1} on mean-pooled visual tokens ++ the final LLM
// activation ++ an optional task state; PopArt return normalisation; the SFT
// loss kept with weight 0.1.
//
// Layout: a rollout is T x E (time x environments), row-major, so the flat
// index of (t, e) is t * E + e. A step's action is one or more tokens (Q RVQ
// tokens for a continuous action, a few text tokens for a discrete one); token
// rows are laid out step after step, and StepTokens says which rows belong to
// which step.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numeric>
#include <string_view>
#include <utility>
#include <vector>

#include "gea/detail/enum_names.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/mlp.hpp"
#include "gea/random.hpp"
#include "gea/tokens.hpp"

namespace gea {

/// Per-step flags (terminated, truncated), T x E.
using FlagMatrix = RowMatrix<bool>;
/// A column of token ids (or of set indices, one per row).
using IdVector = Eigen::Matrix<std::int32_t, Eigen::Dynamic, 1>;

// ---------------------------------------------------------------------------
// GAE

struct GaeOptions {
  double gamma = 0.999;  // GEA
  double lambda = 0.95;  // GEA's tau

  void validate(const char* where) const {
    if (!(gamma >= 0.0 && gamma <= 1.0))
      detail::fail<value_error>(where, ": gamma must be in [0, 1], got ", gamma);
    if (!(lambda >= 0.0 && lambda <= 1.0))
      detail::fail<value_error>(where, ": lambda must be in [0, 1], got ", lambda);
  }
};

template <class Scalar>
struct GaeResultT {
  RowMatrix<Scalar> advantages;  // T x E
  RowMatrix<Scalar> returns;     // advantages + values, the value targets
};

namespace detail {

template <class Scalar>
GaeResultT<Scalar> gae(const Eigen::Ref<const RowMatrix<Scalar>>& rewards,
                       const Eigen::Ref<const RowMatrix<Scalar>>& values,
                       const Eigen::Ref<const RowMatrix<Scalar>>& next_values,
                       const Eigen::Ref<const FlagMatrix>& terminated,
                       const Eigen::Ref<const FlagMatrix>& truncated, const GaeOptions& options) {
  static constexpr const char* where = "gea::gae()";
  options.validate(where);
  const Index t_len = rewards.rows(), envs = rewards.cols();
  if (t_len == 0 || envs == 0)
    fail<shape_error>(where, ": the rollout is empty (", t_len, " x ", envs, ")");
  require_shape(values, t_len, envs, where, "values");
  require_shape(next_values, t_len, envs, where, "next_values");
  require_shape(terminated, t_len, envs, where, "terminated");
  require_shape(truncated, t_len, envs, where, "truncated");
  require_finite(rewards, where, "rewards");
  require_finite(values, where, "values");
  require_finite(next_values, where, "next_values");
  GaeResultT<Scalar> out{RowMatrix<Scalar>(t_len, envs), RowMatrix<Scalar>(t_len, envs)};
  const double gamma = options.gamma, gl = options.gamma * options.lambda;
  for (Index e = 0; e < envs; ++e) {
    double next_adv = 0.0;  // A_{t+1}; the last row has none and bootstraps through delta
    for (Index t = t_len - 1; t >= 0; --t) {
      const bool done = terminated(t, e) || truncated(t, e);
      const double bootstrap = terminated(t, e) ? 0.0 : gamma * double(next_values(t, e));
      const double delta = double(rewards(t, e)) + bootstrap - double(values(t, e));
      const double carry = (t + 1 == t_len || done) ? 0.0 : gl * next_adv;
      next_adv = delta + carry;
      out.advantages(t, e) = Scalar(next_adv);
      out.returns(t, e) = Scalar(next_adv + double(values(t, e)));
    }
  }
  return out;
}

}  // namespace detail

/// Generalised advantage estimation over a T x E rollout.
///   delta_t = r_t + gamma * (1 - terminated_t) * V(s_{t+1}) - V(s_t)
///   A_t     = delta_t + gamma * lambda * (1 - done_t) * A_{t+1},  done = terminated | truncated
/// next_values(t, e) is the value of the observation that followed step t: for
/// a terminated or truncated step, the final observation before the reset. So
/// a time-limit truncation bootstraps from that value instead of counting as
/// death (Stable-Baselines3's and TorchRL's choice). The last row bootstraps
/// from next_values alone. returns = A + V.
inline GaeResultT<float> gae(const Eigen::Ref<const RowMatrix<float>>& rewards,
                             const Eigen::Ref<const RowMatrix<float>>& values,
                             const Eigen::Ref<const RowMatrix<float>>& next_values,
                             const Eigen::Ref<const FlagMatrix>& terminated,
                             const Eigen::Ref<const FlagMatrix>& truncated,
                             const GaeOptions& options = {}) {
  return detail::gae<float>(rewards, values, next_values, terminated, truncated, options);
}
inline GaeResultT<double> gae(const Eigen::Ref<const RowMatrix<double>>& rewards,
                              const Eigen::Ref<const RowMatrix<double>>& values,
                              const Eigen::Ref<const RowMatrix<double>>& next_values,
                              const Eigen::Ref<const FlagMatrix>& terminated,
                              const Eigen::Ref<const FlagMatrix>& truncated,
                              const GaeOptions& options = {}) {
  return detail::gae<double>(rewards, values, next_values, terminated, truncated, options);
}

// ---------------------------------------------------------------------------
// Allowed tokens and the token policy head

/// Sets of token ids a constrained decoder may emit, each referred to by the
/// index add() returned: a contiguous range (GEA's action-token block) or any
/// list (the tokens that may continue a valid action word).
class AllowedTokens {
 public:
  /// The ids [first, end); returns the set's index.
  Index add_range(std::int32_t first, std::int32_t end) {
    if (first < 0 || end <= first)
      detail::fail<value_error>("gea::AllowedTokens::add_range(): need 0 <= first < end, got [",
                                first, ", ", end, ")");
    sets_.push_back({first, end, {}});
    return num_sets() - 1;
  }

  /// The ids a TokenMap allows at tuple position `level`.
  Index add_level(const TokenMap& map, std::int32_t level) {
    map.validate("gea::AllowedTokens::add_level()");
    if (level < 0 || level >= map.levels)
      detail::fail<value_error>("gea::AllowedTokens::add_level(): level ", level,
                                " is outside [0, ", map.levels, ")");
    return add_range(map.id(level, 0), map.id(level, 0) + map.codebook_size);
  }

  /// Any ids (order and repeats do not matter); returns the set's index.
  Index add(std::vector<std::int32_t> ids) {
    static constexpr const char* where = "gea::AllowedTokens::add()";
    if (ids.empty()) detail::fail<value_error>(where, ": an allowed set needs at least one id");
    std::sort(ids.begin(), ids.end());
    ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
    if (ids.front() < 0) detail::fail<value_error>(where, ": id ", ids.front(), " is negative");
    if (ids.back() - ids.front() + 1 == std::int32_t(ids.size()))
      return add_range(ids.front(), ids.back() + 1);
    const std::int32_t first = ids.front(), end = ids.back() + 1;
    sets_.push_back({first, end, std::move(ids)});
    return num_sets() - 1;
  }

  Index num_sets() const { return Index(sets_.size()); }

  /// How many ids set `s` allows.
  Index size(Index s) const {
    const Set& set = at(s, "gea::AllowedTokens::size()");
    return set.ids.empty() ? Index(set.end - set.first) : Index(set.ids.size());
  }

  bool contains(Index s, std::int32_t id) const {
    const Set& set = at(s, "gea::AllowedTokens::contains()");
    if (set.ids.empty()) return id >= set.first && id < set.end;
    return std::binary_search(set.ids.begin(), set.ids.end(), id);
  }

  /// The ids of set `s`, in increasing order.
  std::vector<std::int32_t> ids(Index s) const {
    const Set& set = at(s, "gea::AllowedTokens::ids()");
    if (!set.ids.empty()) return set.ids;
    std::vector<std::int32_t> out(std::size_t(set.end - set.first));
    std::iota(out.begin(), out.end(), set.first);
    return out;
  }

  /// The smallest and one past the largest id of set `s`.
  std::int32_t first(Index s) const { return at(s, "gea::AllowedTokens::first()").first; }
  std::int32_t end(Index s) const { return at(s, "gea::AllowedTokens::end()").end; }
  bool is_range(Index s) const { return at(s, "gea::AllowedTokens::is_range()").ids.empty(); }
  /// The list of a set that is not a range (empty for a range).
  const std::vector<std::int32_t>& list(Index s) const { return at(s, "gea::AllowedTokens::list()").ids; }

 private:
  struct Set {
    std::int32_t first, end;
    std::vector<std::int32_t> ids;  // sorted; empty for the range [first, end)
  };
  const Set& at(Index s, const char* where) const {
    if (s < 0 || s >= num_sets())
      detail::fail<value_error>(where, ": set ", s, " is outside [0, ", num_sets(), ")");
    return sets_[std::size_t(s)];
  }
  std::vector<Set> sets_;
};

/// Which allowed set each row of logits uses: one for every row, or one per row.
class RowSets {
 public:
  RowSets(std::int32_t all_rows) : all_(all_rows) {}  // NOLINT: implicit on purpose
  template <class Derived>
  RowSets(const Eigen::MatrixBase<Derived>& per_row) : per_row_(per_row), all_(-1) {}  // NOLINT
  RowSets(const std::vector<std::int32_t>& per_row)  // NOLINT
      : per_row_(Eigen::Map<const IdVector>(per_row.data(), Index(per_row.size()))), all_(-1) {}

  bool per_row() const { return all_ < 0; }
  Index size() const { return per_row_.size(); }
  std::int32_t operator[](Index row) const { return all_ >= 0 ? all_ : per_row_(row); }

 private:
  IdVector per_row_;
  std::int32_t all_;
};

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

  /// Per-token values -> per-step sums.
  template <class Derived>
  Vector<typename Derived::Scalar> sum(const Eigen::MatrixBase<Derived>& per_token) const {
    check(per_token.size(), tokens(), "gea::StepTokens::sum()", "per-token values");
    Vector<typename Derived::Scalar> out(steps());
    for (Index s = 0; s < steps(); ++s) out(s) = per_token.derived().reshaped().segment(offset(s), count(s)).sum();
    return out;
  }

  /// Per-step values -> each token gets its step's value (the gradient of sum()).
  template <class Derived>
  Vector<typename Derived::Scalar> spread(const Eigen::MatrixBase<Derived>& per_step) const {
    check(per_step.size(), steps(), "gea::StepTokens::spread()", "per-step values");
    Vector<typename Derived::Scalar> out(tokens());
    for (Index s = 0; s < steps(); ++s) out.segment(offset(s), count(s)).setConstant(per_step.derived().reshaped()(s));
    return out;
  }

 private:
  static void check(Index got, Index expected, const char* where, const char* what) {
    if (got != expected)
      detail::fail<shape_error>(where, ": ", what, " has ", got, " entries, expected ", expected);
  }
  std::vector<Index> offsets_;
};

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
/// the next one: keep it alive while taking gradients.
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

  /// Masked log-softmax of `logits` (N x V) and the log-probs of the taken ids (N).
  void evaluate(const Eigen::Ref<const Matrix>& logits, const AllowedTokens& allowed,
                const RowSets& rows, const Eigen::Ref<const IdVector>& taken) {
    static constexpr const char* where = "gea::TokenPolicyHead::evaluate()";
    compute(where, logits, allowed, rows);
    if (taken.size() != logits.rows())
      detail::fail<shape_error>(where, ": ", taken.size(), " taken ids for ", logits.rows(), " rows of logits");
    for (Index i = 0; i < taken.size(); ++i) take(where, i, taken(i));
  }

  /// Draws one id per row from the masked softmax with `rng`; log_probs() and
  /// entropies() then describe the draws (the old log-probs of a rollout).
  const IdVector& sample(const Eigen::Ref<const Matrix>& logits, const AllowedTokens& allowed,
                         const RowSets& rows, Rng& rng) {
    static constexpr const char* where = "gea::TokenPolicyHead::sample()";
    compute(where, logits, allowed, rows);
    for (Index i = 0; i < logits.rows(); ++i) {
      const double target = rng.uniform01() * row_probability_sum(i);
      double acc = 0.0;
      Index pick = -1, last = -1;
      for_each_allowed(i, [&](Index c) {
        const double p = std::exp(double(logp_(i, c)));
        if (pick >= 0 || p <= 0.0) return;
        acc += p;
        last = c;
        if (acc > target) pick = c;
      });
      take(where, i, first_id_ + std::int32_t(pick >= 0 ? pick : last));  // rounding can leave the target past the last mass
    }
    return taken_;
  }

  /// The most probable allowed id per row (the lowest id on ties), for evaluation.
  const IdVector& greedy(const Eigen::Ref<const Matrix>& logits, const AllowedTokens& allowed,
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

  Index rows() const { return logp_.rows(); }
  /// N x V masked log-softmax (-inf outside each row's allowed set).
  const Matrix& log_softmax() const { return logp_; }
  /// N log-probs of the taken (or sampled) ids.
  const VectorType& log_probs() const { return logp_taken_; }
  /// N entropies over the allowed sets.
  const VectorType& entropies() const { return entropy_; }
  const IdVector& taken() const { return taken_; }

  /// d_logits += d(sum_i d_log_probs(i) * log_probs(i) + d_entropies(i) * entropies(i)) / d logits.
  /// Either vector may be empty (no such term).
  void add_gradient(const Eigen::Ref<const VectorType>& d_log_probs,
                    const Eigen::Ref<const VectorType>& d_entropies, Eigen::Ref<Matrix> d_logits) const {
    static constexpr const char* where = "gea::TokenPolicyHead::add_gradient()";
    require_evaluated(where);
    const Index n = rows();
    for (const auto* v : {&d_log_probs, &d_entropies})
      if (v->size() != 0 && v->size() != n)
        detail::fail<shape_error>(where, ": a per-row gradient has ", v->size(), " entries, expected ",
                                  n, " (or 0)");
    detail::require_shape(d_logits, n, logp_.cols(), where, "d_logits");
    const Scalar neg_inf = -std::numeric_limits<Scalar>::infinity();
    for (Index i = 0; i < n; ++i) {
      const Scalar g_lp = d_log_probs.size() ? d_log_probs(i) : Scalar(0);
      const Scalar g_h = d_entropies.size() ? d_entropies(i) : Scalar(0);
      if (g_lp == Scalar(0) && g_h == Scalar(0)) continue;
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
  }

  /// The same with per-step gradients, spread to each step's tokens.
  void add_gradient(const StepTokens& steps, const Eigen::Ref<const VectorType>& d_step_log_probs,
                    const Eigen::Ref<const VectorType>& d_step_entropies, Eigen::Ref<Matrix> d_logits) const {
    if (steps.tokens() != rows())
      detail::fail<shape_error>("gea::TokenPolicyHead::add_gradient(): the steps cover ", steps.tokens(),
                                " tokens, the head holds ", rows(), " rows");
    const VectorType lp = d_step_log_probs.size() ? steps.spread(d_step_log_probs) : VectorType();
    const VectorType h = d_step_entropies.size() ? steps.spread(d_step_entropies) : VectorType();
    add_gradient(lp, h, d_logits);
  }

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
    const Scalar m = in.maxCoeff();
    out = in - m;
    e = out.exp();
    const Scalar sum = e.sum();
    const Scalar lse = std::log(sum);
    if (!std::isfinite(m) || !std::isfinite(lse))
      detail::fail<value_error>(where, ": logits row ", row,
                                " has NaN or +inf among its allowed ids, or all of them are -inf");
    out -= lse;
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
  IdVector row_set_, taken_;
  Matrix logp_;
  VectorType entropy_, logp_taken_;
  Eigen::Array<Scalar, Eigen::Dynamic, 3> scratch_;  // column-major: each column one contiguous buffer
  std::vector<char> has_neg_inf_;  // a row with a -inf logit among its allowed ids
};

using TokenPolicyHead = TokenPolicyHeadT<float>;

// ---------------------------------------------------------------------------
// PPO loss

/// The value loss, all with the factor 0.5: none; mse 0.5 (V - R)^2;
/// clipped_max 0.5 max((V - R)^2, (Vc - R)^2) with Vc = V_old + clamp(V - V_old,
/// -c, c) (CleanRL); clipped_prediction 0.5 (Vc - R)^2, the clipped
/// prediction alone (Stable-Baselines3, Habitat). Stable-Baselines3 leaves out
/// the 0.5: its vf_coef c is gea's value_coef 2c.
enum class ValueLoss { none, mse, clipped_max, clipped_prediction };

namespace detail {
inline constexpr EnumName<ValueLoss> value_loss_names[] = {
    {ValueLoss::none, "none"}, {ValueLoss::mse, "mse"}, {ValueLoss::clipped_max, "clipped_max"},
    {ValueLoss::clipped_prediction, "clipped_prediction"}
};
}  // namespace detail

inline const char* to_string(ValueLoss v) { return detail::enum_to_string(v, detail::value_loss_names); }

inline ValueLoss value_loss_from_string(std::string_view s) {
  return detail::enum_from_string(s, detail::value_loss_names, "gea::value_loss_from_string()", "value loss");
}

struct PpoOptions {
  double clip = 0.2;  // GEA
  ValueLoss value_loss = ValueLoss::mse;
  double value_clip = 0.2;  // for the clipped value losses
  double value_coef = 0.5;
  double entropy_coef = 0.0;  // not given for GEA
  bool normalize_advantages = true;

  void validate(const char* where) const {
    auto bad = [&](const char* name, double v) {
      detail::fail<value_error>(where, ": ", name, " must be finite and >= 0, got ", v);
    };
    if (!(clip >= 0.0) || !std::isfinite(clip)) bad("clip", clip);
    if (!(value_clip >= 0.0) || !std::isfinite(value_clip)) bad("value_clip", value_clip);
    if (!(value_coef >= 0.0) || !std::isfinite(value_coef)) bad("value_coef", value_coef);
    if (!std::isfinite(entropy_coef))
      detail::fail<value_error>(where, ": entropy_coef must be finite, got ", entropy_coef);
  }
};

/// One minibatch of S steps. returns and values may be empty with
/// ValueLoss::none, old_values unless the value loss is clipped, entropies
/// when entropy_coef is 0.
template <class Scalar>
struct PpoBatchT {
  Vector<Scalar> log_probs;      // log pi_new(a | s): a step's summed token log-probs
  Vector<Scalar> old_log_probs;  // log pi_old(a | s) recorded at rollout
  Vector<Scalar> advantages;     // GAE advantages (normalised here when asked)
  Vector<Scalar> returns;        // value targets
  Vector<Scalar> values;         // current value predictions
  Vector<Scalar> old_values;     // value predictions at rollout
  Vector<Scalar> entropies;      // a step's summed token entropies
};
using PpoBatch = PpoBatchT<float>;

template <class Scalar>
struct PpoResultT {
  double loss = 0;          // policy_loss + value_coef * value_loss - entropy_coef * entropy
  double policy_loss = 0;   // mean of max(-A r, -A clamp(r, 1 - clip, 1 + clip))
  double value_loss = 0;    // with its 0.5, before value_coef
  double entropy = 0;       // mean step entropy (0 when none was given)
  double approx_kl_k1 = 0;  // mean(-log r)
  double approx_kl_k3 = 0;  // mean(r - 1 - log r)
  double clip_fraction = 0; // fraction of steps with |r - 1| > clip
  double explained_variance = std::numeric_limits<double>::quiet_NaN();  // 1 - Var(R - V) / Var(R)
  Vector<Scalar> d_log_probs;  // d loss / d log_probs (spread it to the tokens: StepTokens)
  Vector<Scalar> d_values;     // d loss / d values (empty with ValueLoss::none)
  Vector<Scalar> d_entropies;  // d loss / d entropies (empty when none were given)
};
using PpoResult = PpoResultT<float>;

/// 1 - Var(target - prediction) / Var(target), NaN when Var(target) is 0
/// (numpy's and Stable-Baselines3's convention).
template <class DA, class DB>
double explained_variance(const Eigen::MatrixBase<DA>& prediction, const Eigen::MatrixBase<DB>& target) {
  if (prediction.size() != target.size() || target.size() == 0)
    detail::fail<shape_error>("gea::explained_variance(): need two non-empty inputs of one size, got ",
                              prediction.size(), " and ", target.size());
  const Eigen::ArrayXd y = target.derived().reshaped().template cast<double>().array();
  const Eigen::ArrayXd r = y - prediction.derived().reshaped().template cast<double>().array();
  const double var_y = (y - y.mean()).square().mean();
  if (var_y == 0.0) return std::numeric_limits<double>::quiet_NaN();
  return 1.0 - (r - r.mean()).square().mean() / var_y;
}

/// The clipped PPO objective of one minibatch, its parts, diagnostics and
/// gradients, as CleanRL / Stable-Baselines3 compute them with autograd
/// (including torch's halving of a gradient at a tie of max()). Advantages are
/// normalised per minibatch when asked: (A - mean) / (std + 1e-8), std with
/// N - 1, which needs at least 2 steps.
template <class Scalar>
PpoResultT<Scalar> ppo_loss(const PpoBatchT<Scalar>& b, const PpoOptions& o = {}) {
  static constexpr const char* where = "gea::ppo_loss()";
  o.validate(where);
  const Index n = b.log_probs.size();
  if (n == 0) detail::fail<shape_error>(where, ": the minibatch is empty");
  auto check = [&](const Vector<Scalar>& v, const char* name, bool required) {
    if (v.size() == 0 && !required) return false;
    if (v.size() != n)
      detail::fail<shape_error>(where, ": ", name, " has ", v.size(), " entries, expected ", n,
                                " (one per step, as log_probs)");
    detail::require_finite(v, where, name);
    return true;
  };
  const bool value = o.value_loss != ValueLoss::none;
  const bool clipped = o.value_loss == ValueLoss::clipped_max || o.value_loss == ValueLoss::clipped_prediction;
  check(b.log_probs, "log_probs", true);
  check(b.old_log_probs, "old_log_probs", true);
  check(b.advantages, "advantages", true);
  const bool has_returns = check(b.returns, "returns", value);
  const bool has_values = check(b.values, "values", value);
  check(b.old_values, "old_values", clipped);
  const bool has_entropy = check(b.entropies, "entropies", o.entropy_coef != 0.0);

  Eigen::ArrayXd adv = b.advantages.template cast<double>().array();
  if (o.normalize_advantages) {
    if (n < 2)
      detail::fail<value_error>(where, ": advantage normalisation needs at least 2 steps, got 1");
    const double mean = adv.mean();
    const double std = std::sqrt((adv - mean).square().sum() / double(n - 1));
    adv = (adv - mean) / (std + 1e-8);
  }

  PpoResultT<Scalar> r;
  const double inv_n = 1.0 / double(n);
  r.d_log_probs.resize(n);
  double pg = 0, k1 = 0, k3 = 0, clipped_count = 0;
  for (Index i = 0; i < n; ++i) {
    const double log_ratio = double(b.log_probs(i)) - double(b.old_log_probs(i));
    const double ratio = std::exp(log_ratio);
    const double a = adv(i);
    const double unclipped = -a * ratio;
    const double clipped_term = -a * std::clamp(ratio, 1.0 - o.clip, 1.0 + o.clip);
    pg += std::max(unclipped, clipped_term);
    // At a tie (ratio inside the clip range) torch halves the gradient between
    // two equal branches whose gradients are equal: the total is -A r.
    r.d_log_probs(i) = Scalar(unclipped >= clipped_term ? -a * ratio * inv_n : 0.0);
    k1 -= log_ratio;
    k3 += (ratio - 1.0) - log_ratio;
    if (std::abs(ratio - 1.0) > o.clip) clipped_count += 1;
  }
  r.policy_loss = pg * inv_n;
  r.approx_kl_k1 = k1 * inv_n;
  r.approx_kl_k3 = k3 * inv_n;
  r.clip_fraction = clipped_count * inv_n;

  if (value) {
    r.d_values.resize(n);
    double vl = 0;
    const double scale = o.value_coef * inv_n;  // d(0.5 e^2)/de = e
    for (Index i = 0; i < n; ++i) {
      const double v = b.values(i), ret = b.returns(i);
      double grad = 0;
      if (o.value_loss == ValueLoss::mse) {
        vl += (v - ret) * (v - ret);
        grad = v - ret;
      } else {
        const double vo = b.old_values(i);
        const double delta = v - vo;
        const double vc = vo + std::clamp(delta, -o.value_clip, o.value_clip);
        const double pass = std::abs(delta) <= o.value_clip ? 1.0 : 0.0;  // clamp's gradient
        const double eu = (v - ret) * (v - ret), ec = (vc - ret) * (vc - ret);
        if (o.value_loss == ValueLoss::clipped_prediction) {
          vl += ec;
          grad = (vc - ret) * pass;
        } else {
          vl += std::max(eu, ec);
          if (eu > ec)
            grad = v - ret;
          else if (ec > eu)
            grad = (vc - ret) * pass;
          else
            grad = 0.5 * (v - ret) + 0.5 * (vc - ret) * pass;
        }
      }
      r.d_values(i) = Scalar(grad * scale);
    }
    r.value_loss = 0.5 * vl * inv_n;
  }
  if (has_entropy) {
    r.entropy = b.entropies.template cast<double>().mean();
    r.d_entropies = Vector<Scalar>::Constant(n, Scalar(-o.entropy_coef * inv_n));
  }
  if (has_values && has_returns) r.explained_variance = explained_variance(b.values, b.returns);
  r.loss = r.policy_loss + o.value_coef * r.value_loss - o.entropy_coef * r.entropy;
  return r;
}

// ---------------------------------------------------------------------------
// Minibatches

/// Shuffle whole environments (each minibatch holds every step of its
/// environments, in time order: what a recurrent or in-context policy needs)
/// or single samples.
enum class MinibatchOver { samples, environments };

struct MinibatchOptions {
  Index epochs = 2;       // GEA
  Index minibatches = 6;  // GEA, per epoch
  MinibatchOver over = MinibatchOver::samples;
  std::uint64_t seed = 0;
};

/// Epochs x minibatches over a T x E rollout, reshuffled each epoch from one
/// seeded generator. Indices are flat, t * E + e. When the units (samples or
/// environments) do not divide evenly, minibatch sizes differ by at most one unit.
class MinibatchSampler {
 public:
  MinibatchSampler(Index steps, Index envs, MinibatchOptions options = {})
      : steps_(steps), envs_(envs), options_(options), rng_(options.seed) {
    static constexpr const char* where = "gea::MinibatchSampler::MinibatchSampler()";
    if (steps <= 0 || envs <= 0)
      detail::fail<shape_error>(where, ": the rollout is empty (", steps, " x ", envs, ")");
    if (options.epochs <= 0 || options.minibatches <= 0)
      detail::fail<value_error>(where, ": epochs and minibatches must be positive, got ", options.epochs,
                                " and ", options.minibatches);
    const Index units = options.over == MinibatchOver::samples ? steps * envs : envs;
    if (options.minibatches > units)
      detail::fail<value_error>(where, ": ", options.minibatches, " minibatches over ", units,
                                options.over == MinibatchOver::samples ? " samples" : " environments",
                                " would leave some empty");
  }

  Index epochs() const { return options_.epochs; }
  Index minibatches() const { return options_.minibatches; }

  /// The next epoch's minibatches.
  std::vector<std::vector<Index>> next_epoch() {
    const bool by_env = options_.over == MinibatchOver::environments;
    std::vector<Index> units(std::size_t(by_env ? envs_ : steps_ * envs_));
    std::iota(units.begin(), units.end(), Index(0));
    rng_.shuffle(units.begin(), units.end());
    const Index m = options_.minibatches, u = Index(units.size());
    std::vector<std::vector<Index>> out(static_cast<std::size_t>(m));
    for (Index k = 0; k < m; ++k) {
      auto& mb = out[std::size_t(k)];
      for (Index j = k * u / m; j < (k + 1) * u / m; ++j) {
        const Index unit = units[std::size_t(j)];
        if (!by_env) {
          mb.push_back(unit);
          continue;
        }
        for (Index t = 0; t < steps_; ++t) mb.push_back(t * envs_ + unit);
      }
    }
    return out;
  }

  /// All epochs, in order: epochs() * minibatches() index lists.
  std::vector<std::vector<Index>> schedule() {
    std::vector<std::vector<Index>> all;
    for (Index e = 0; e < options_.epochs; ++e)
      for (auto& mb : next_epoch()) all.push_back(std::move(mb));
    return all;
  }

 private:
  Index steps_, envs_;
  MinibatchOptions options_;
  Rng rng_;
};

// ---------------------------------------------------------------------------
// PopArt

struct PopArtOptions {
  /// Step size of the running statistics: 0 averages every return seen so far
  /// (exact running mean and variance); beta > 0 is the paper's exponential
  /// moving average, mu <- (1 - beta) mu + beta mean(G).
  double beta = 0.0;
  double min_std = 1e-4;  // van Hasselt et al. 2016 bound sigma to [1e-4, 1e6]
  double max_std = 1e6;
};

/// PopArt (van Hasselt et al. 2016): the value head predicts normalised
/// returns (G - mu) / sigma; when mu and sigma move, the head's last Linear
/// layer is rescaled (W' = W sigma / sigma', b' = (sigma b + mu - mu') / sigma')
/// so that the unnormalised predictions sigma V + mu stay the same. Train the
/// value loss on normalize(returns) against the head's raw output, and read
/// denormalize(output) as the value for GAE. With Adam, the optimiser's moments
/// for the rescaled layer are left as they are (the paper's derivation is for SGD).
template <class Scalar>
class PopArtT {
 public:
  explicit PopArtT(PopArtOptions options = {}) : options_(options) {
    static constexpr const char* where = "gea::PopArt::PopArt()";
    if (!(options.beta >= 0.0 && options.beta <= 1.0))
      detail::fail<value_error>(where, ": beta must be in [0, 1], got ", options.beta);
    if (!(options.min_std > 0.0) || !(options.max_std >= options.min_std) || !std::isfinite(options.max_std))
      detail::fail<value_error>(where, ": need 0 < min_std <= max_std < inf, got ", options.min_std, " and ",
                                options.max_std);
  }

  double mean() const { return mu_; }
  double stddev() const { return sigma_; }
  std::int64_t count() const { return count_; }

  template <class Derived>
  Vector<Scalar> normalize(const Eigen::MatrixBase<Derived>& g) const {
    return ((g.derived().reshaped().template cast<double>().array() - mu_) / sigma_).matrix().template cast<Scalar>();
  }
  template <class Derived>
  Vector<Scalar> denormalize(const Eigen::MatrixBase<Derived>& v) const {
    return (v.derived().reshaped().template cast<double>().array() * sigma_ + mu_).matrix().template cast<Scalar>();
  }

  /// Folds a batch of (unnormalised) returns into the statistics, without
  /// touching any layer (ART alone).
  void update_statistics(const Eigen::Ref<const Vector<Scalar>>& returns) {
    static constexpr const char* where = "gea::PopArt::update()";
    if (returns.size() == 0) detail::fail<shape_error>(where, ": no returns");
    detail::require_finite(returns, where, "returns");
    const Eigen::ArrayXd g = returns.template cast<double>().array();
    const double m1 = g.mean(), m2 = g.square().mean();
    const double w = options_.beta > 0.0 ? options_.beta : double(g.size()) / double(count_ + g.size());
    mu_ += w * (m1 - mu_);
    nu_ += w * (m2 - nu_);
    count_ += g.size();
    sigma_ = std::clamp(std::sqrt(std::max(nu_ - mu_ * mu_, 0.0)), options_.min_std, options_.max_std);
  }

  /// Updates the statistics and rescales the output layer (weight [K x in], bias [K]).
  void update(const Eigen::Ref<const Vector<Scalar>>& returns, Eigen::Ref<RowMatrix<Scalar>> weight,
              Eigen::Ref<Vector<Scalar>> bias) {
    if (bias.size() != weight.rows())
      detail::fail<shape_error>("gea::PopArt::update(): bias has ", bias.size(), " entries for a weight of ",
                                weight.rows(), " rows");
    const double mu_old = mu_, sigma_old = sigma_;
    update_statistics(returns);
    weight *= Scalar(sigma_old / sigma_);
    for (Index k = 0; k < bias.size(); ++k)
      bias(k) = Scalar((sigma_old * double(bias(k)) + mu_old - mu_) / sigma_);
  }

  /// The same on an MLP's last layer.
  void update(const Eigen::Ref<const Vector<Scalar>>& returns, MlpT<Scalar>& value_head) {
    const Index last = value_head.num_layers() - 1;
    update(returns, value_head.weight(last), value_head.bias(last));
  }

 private:
  PopArtOptions options_;
  double mu_ = 0.0, nu_ = 1.0, sigma_ = 1.0;
  std::int64_t count_ = 0;
};

using PopArt = PopArtT<float>;

// ---------------------------------------------------------------------------
// The SFT term

/// Token cross-entropy as Hugging Face's causal-LM loss computes it: the mean
/// over rows whose label is not ignore_index (-100) of -log softmax(logits)[label],
/// over all columns given. Row i is the position that predicts labels(i): the
/// one-position shift Hugging Face applies inside the model is the caller's.
/// GEA keeps this term on the action tokens during RL with weight 0.1
/// (gea_weight): form PPO + 0.1 * SFT by adding add_gradient(d_logits, 0.1).
template <class Scalar>
class SftLossT {
 public:
  using Matrix = RowMatrix<Scalar>;
  static constexpr double gea_weight = 0.1;

  explicit SftLossT(std::int32_t first_id = 0, std::int32_t ignore_index = -100)
      : first_id_(first_id), ignore_(ignore_index) {}

  /// The mean cross-entropy; keeps what add_gradient() needs.
  double forward(const Eigen::Ref<const Matrix>& logits, const Eigen::Ref<const IdVector>& labels) {
    static constexpr const char* where = "gea::SftLoss::forward()";
    const Index n = logits.rows(), v = logits.cols();
    if (labels.size() != n)
      detail::fail<shape_error>(where, ": ", labels.size(), " labels for ", n, " rows of logits");
    rows_.clear();  // a failed call leaves nothing to differentiate
    std::vector<Index> rows;
    for (Index i = 0; i < n; ++i) {
      const std::int32_t y = labels(i);
      if (y == ignore_) continue;
      if (y < first_id_ || std::int64_t(y) >= std::int64_t(first_id_) + v)
        detail::fail<value_error>(where, ": label ", y, " at row ", i, " is outside the logits' ids [",
                                  first_id_, ", ", std::int64_t(first_id_) + v, ") and is not ", ignore_, "");
      rows.push_back(i);
    }
    if (rows.empty())
      detail::fail<value_error>(where, ": every label is ", ignore_, ": no token to train");
    const Index m = Index(rows.size());
    probs_.resize(m, v);
    cols_.resize(m);
    double total = 0;
    for (Index k = 0; k < m; ++k) {
      const Index i = rows[std::size_t(k)];
      const Scalar mx = logits.row(i).maxCoeff();
      probs_.row(k) = (logits.row(i).array() - mx).exp().matrix();
      const Scalar sum = probs_.row(k).sum();
      const double lse = double(mx) + std::log(double(sum));
      if (!std::isfinite(lse) || !std::isfinite(double(mx)))
        detail::fail<value_error>(where, ": logits row ", i, " has a NaN or infinite value");
      probs_.row(k) /= sum;
      cols_(k) = labels(i) - first_id_;
      total += lse - double(logits(i, cols_(k)));
    }
    loss_ = total / double(m);
    rows_ = std::move(rows);
    return loss_;
  }

  double loss() const { return loss_; }
  /// How many rows were trained (labels not ignored).
  Index count() const { return Index(rows_.size()); }

  /// d_logits += scale * d loss / d logits: (softmax - onehot) / count on trained rows.
  void add_gradient(Eigen::Ref<Matrix> d_logits, double scale = 1.0) const {
    static constexpr const char* where = "gea::SftLoss::add_gradient()";
    if (rows_.empty()) detail::fail<logic_error>(where, ": call forward() first");
    if (d_logits.cols() != probs_.cols() || d_logits.rows() <= rows_.back())
      detail::fail<shape_error>(where, ": d_logits is ", d_logits.rows(), " x ", d_logits.cols(),
                                ", not the shape of the logits given to forward()");
    const auto w = Scalar(scale / double(rows_.size()));
    for (Index k = 0; k < Index(rows_.size()); ++k) {
      const Index i = rows_[std::size_t(k)];
      d_logits.row(i) += w * probs_.row(k);
      d_logits(i, cols_(k)) -= w;
    }
  }

 private:
  std::int32_t first_id_, ignore_;
  std::vector<Index> rows_;
  Matrix probs_;
  IdVector cols_;
  double loss_ = 0;
};

using SftLoss = SftLossT<float>;

// ---------------------------------------------------------------------------
// Value head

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
    for (Index i = 0; i < n; ++i) {
      x.row(i).head(visual_dim) =
          visual_tokens.middleRows(i * tokens_per_observation, tokens_per_observation).colwise().mean();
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
