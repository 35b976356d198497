// gea/rl/ppo_loss.hpp: the clipped PPO objective of one minibatch, its value loss,
// diagnostics and gradients (the minibatch itself: gea/rl/ppo_batch.hpp).
//
// GEA's RL stage (docs/paper.md, "RL stage"): PPO with clip 0.2.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string_view>
#include <vector>

#include "gea/detail/enum_names.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/rl/ppo_batch.hpp"
#include "gea/rl/types.hpp"

namespace gea {

/// The value loss, all with the factor 0.5: none; mse 0.5 (V - R)^2;
/// clipped_max 0.5 max((V - R)^2, (Vc - R)^2) with Vc = V_old + clamp(V - V_old,
/// -c, c) (CleanRL); clipped_prediction 0.5 (Vc - R)^2, the clipped
/// prediction alone (Stable-Baselines3, Habitat). Stable-Baselines3 leaves out
/// the 0.5: its vf_coef c is gea's value_coef 2c.
enum class ValueLoss { none, mse, clipped_max, clipped_prediction };

template <>
struct enum_names<ValueLoss> {
  static constexpr const char* type = "gea::ValueLoss";
  static constexpr detail::EnumName<ValueLoss> table[] = {
      {ValueLoss::none, "none"}, {ValueLoss::mse, "mse"}, {ValueLoss::clipped_max, "clipped_max"},
      {ValueLoss::clipped_prediction, "clipped_prediction"}
  };
};

/// How the entropy bonus weighs each step's entropy. none: mean(H). max_entropy:
/// mean(H / H_max) with H_max the step's maximum entropy in its environment
/// (PpoBatchT::max_entropies, e.g. Q log K for Q tokens over K allowed ids),
/// so that 1 means uniform in every environment whatever the size of its
/// action space. The paper applies its entropy coefficient "on an entropy
/// normalised per environment"; max_entropy is gea's reading of that.
enum class EntropyNormalization { none, max_entropy };

template <>
struct enum_names<EntropyNormalization> {
  static constexpr const char* type = "gea::EntropyNormalization";
  static constexpr detail::EnumName<EntropyNormalization> table[] = {
      {EntropyNormalization::none, "none"}, {EntropyNormalization::max_entropy, "max_entropy"}
  };
};

/// What ppo_loss() adds to the advantages' standard deviation before dividing by it.
inline constexpr double advantage_norm_eps = 1e-8;

struct PpoOptions {
  double clip = 0.2;  // GEA
  ValueLoss value_loss = ValueLoss::mse;
  double value_clip = 0.2;  // for the clipped value losses
  double value_coef = 0.5;
  double entropy_coef = 0.0;  // gea's default; GEA's 1e-4 is in RlPreset::gea() (gea/rl/preset.hpp)
  EntropyNormalization entropy_normalization = EntropyNormalization::none;
  bool normalize_advantages = true;
  /// 0: the advantages of a minibatch are normalised as one pool. K > 0: the
  /// batch's task_ids (each in [0, K)) say which task each step belongs to,
  /// and each task is normalised with its own mean and standard deviation, so
  /// a benchmark with small rewards keeps advantages of size 1 beside one with
  /// large rewards (gea's choice for multi-task RL; docs/rl.md).
  std::int32_t num_tasks = 0;

  void validate() const {
    static constexpr const char* where = "gea::PpoOptions::validate()";
    auto non_negative = [&](const char* name, double v) {
      if (!(v >= 0.0) || !std::isfinite(v))
        detail::fail<value_error>(where, ": ", name, " must be finite and >= 0, got ", v);
    };
    non_negative("clip", clip);
    non_negative("value_clip", value_clip);
    non_negative("value_coef", value_coef);
    if (num_tasks < 0) detail::fail<value_error>(where, ": num_tasks must be >= 0, got ", num_tasks);
    if (!std::isfinite(entropy_coef))
      detail::fail<value_error>(where, ": entropy_coef must be finite, got ", entropy_coef);
    if (value_loss != ValueLoss::none && value_loss != ValueLoss::mse && value_loss != ValueLoss::clipped_max &&
        value_loss != ValueLoss::clipped_prediction)
      detail::fail<value_error>(where, ": value_loss must be one of none, mse, clipped_max, clipped_prediction, got ",
                                int(value_loss));
    if (entropy_normalization != EntropyNormalization::none &&
        entropy_normalization != EntropyNormalization::max_entropy)
      detail::fail<value_error>(where, ": entropy_normalization must be none or max_entropy, got ",
                                int(entropy_normalization));
  }
};

template <class Scalar>
struct PpoResultT {
  double loss = 0;          // policy_loss + value_coef * value_loss - entropy_coef * entropy
  double policy_loss = 0;   // mean of max(-A r, -A clamp(r, 1 - clip, 1 + clip))
  double value_loss = 0;    // with its 0.5, before value_coef
  double entropy = 0;       // mean step entropy, mean(H / H_max) when normalised (0 when none was given)
  double approx_kl_k1 = 0;  // mean(-log r)
  double approx_kl_k3 = 0;  // mean(r - 1 - log r)
  double clip_fraction = 0; // fraction of steps with |r - 1| > clip
  double explained_variance = std::numeric_limits<double>::quiet_NaN();  // 1 - Var(R - V) / Var(R)
  Vector<Scalar> d_log_probs;  // d loss / d log_probs (spread it to the tokens: StepTokens)
  Vector<Scalar> d_values;     // d loss / d values (empty with ValueLoss::none)
  Vector<Scalar> d_entropies;  // d loss / d entropies (empty when none were given)
};
using PpoResult = PpoResultT<float>;
using PpoResultD = PpoResultT<double>;

/// The mean and unbiased standard deviation (N - 1) of some advantages, and
/// how many there were. A task with one step has std 0; one with none, count 0.
struct AdvantageMoments {
  double mean = 0;
  double std = 0;
  double count = 0;
};


namespace detail {
// explained_variance() with its two double arrays in the caller's storage.
template <class DA, class DB>
double explained_variance(const Eigen::MatrixBase<DA>& prediction, const Eigen::MatrixBase<DB>& target,
                          Eigen::ArrayXd& y, Eigen::ArrayXd& r) {
  if (prediction.size() != target.size() || target.size() == 0)
    fail<shape_error>("gea::explained_variance(): need two non-empty inputs of one size, got ", prediction.size(),
                      " and ", target.size());
  // NaN is the answer for a constant target only: a NaN or Inf input is an error.
  require_finite(prediction.derived(), "gea::explained_variance()", "prediction");
  require_finite(target.derived(), "gea::explained_variance()", "target");
  flat_row_major_into(target, y);
  flat_row_major_into(prediction, r);
  r = y - r;
  const double var_y = (y - y.mean()).square().mean();
  if (var_y == 0.0) return std::numeric_limits<double>::quiet_NaN();
  return 1.0 - (r - r.mean()).square().mean() / var_y;
}
}  // namespace detail

/// 1 - Var(target - prediction) / Var(target), NaN when Var(target) is 0
/// (numpy's and Stable-Baselines3's convention); a NaN or Inf input is a
/// value_error naming its row and column. A matrix (T x E) is read row by row,
/// so a vector in t * E + e order pairs with the matrix entry by entry.
template <class DA, class DB>
double explained_variance(const Eigen::MatrixBase<DA>& prediction, const Eigen::MatrixBase<DB>& target) {
  Eigen::ArrayXd y, r;
  return detail::explained_variance(prediction, target, y, r);
}

/// What ppo_loss_into() needs besides its result: the explained variance's
/// two arrays and the normalised entropy's maxima, in double. Keep one per
/// thread and pass it to every call: after the first at a minibatch size,
/// nothing is allocated.
struct PpoLossWorkspace {
  Eigen::ArrayXd target, residual, max_entropies;
  Eigen::ArrayXd sums, squares, normalized;  // the advantages' moments, per task
};

/// The clipped PPO objective of one minibatch, its parts, diagnostics and
/// gradients, as CleanRL / Stable-Baselines3 compute them with autograd
/// (including torch's halving of a gradient at a tie of max()). Advantages are
/// normalised per minibatch when asked: (A - mean) / (std + 1e-8), std with
/// N - 1, which needs at least 2 steps; with PpoOptions::num_tasks, per task.
/// One process: data-parallel training calls ppo_loss(comm, ...)
/// (gea/rl/distributed.hpp).
template <class Scalar>
void ppo_loss_into(const PpoBatchT<Scalar>& batch, const PpoOptions& options, PpoResultT<Scalar>& out,
                   PpoLossWorkspace& workspace);

template <class Scalar>
PpoResultT<Scalar> ppo_loss(const PpoBatchT<Scalar>& batch, const PpoOptions& options = {}) {
  PpoResultT<Scalar> r;
  PpoLossWorkspace ws;
  ppo_loss_into(batch, options, r, ws);
  return r;
}

namespace detail {

// Which of a minibatch's optional fields take part, once they are checked.
struct PpoTerms {
  Index steps = 0;
  bool value = false;                  // a value loss (returns and values given)
  bool returns_and_values = false;     // given, with a value loss or without: explained variance
  bool entropy = false;                // entropies given
  bool per_max = false;                // the entropy normalised by max_entropies
};

// Every field the options need has one entry per step, all finite; the
// maxima of a normalised entropy are positive.
template <class Scalar>
PpoTerms check_ppo_batch(const PpoBatchT<Scalar>& b, const PpoOptions& o, const char* where) {
  PpoTerms t;
  t.steps = b.log_probs.size();
  if (t.steps == 0) fail<shape_error>(where, ": the minibatch is empty");
  auto check = [&](const typename PpoBatchT<Scalar>::View& v, const char* name, bool required) {
    if (v.size() == 0 && !required) return false;
    if (v.size() != t.steps)
      fail<shape_error>(where, ": ", name, " has ", v.size(), " entries, expected ", t.steps,
                        " (one per step, as log_probs)");
    require_finite(v.map(), where, name);
    return true;
  };
  t.value = o.value_loss != ValueLoss::none;
  const bool clipped = o.value_loss == ValueLoss::clipped_max || o.value_loss == ValueLoss::clipped_prediction;
  check(b.log_probs, "log_probs", true);
  check(b.old_log_probs, "old_log_probs", true);
  check(b.advantages, "advantages", true);
  const bool has_returns = check(b.returns, "returns", t.value);
  const bool has_values = check(b.values, "values", t.value);
  t.returns_and_values = has_returns && has_values;
  check(b.old_values, "old_values", clipped);
  t.entropy = check(b.entropies, "entropies", o.entropy_coef != 0.0);
  if (!b.task_ids.empty() || (o.num_tasks > 0 && o.normalize_advantages)) {
    if (o.num_tasks == 0)
      fail<value_error>(where, ": the minibatch has task_ids but PpoOptions::num_tasks is 0 (set it to the number of "
                        "tasks to normalise per task)");
    if (b.task_ids.size() != t.steps)
      fail<shape_error>(where, ": task_ids has ", b.task_ids.size(), " entries, expected ", t.steps,
                        " (one per step, as log_probs)");
    for (Index i = 0; i < t.steps; ++i)
      if (b.task_ids(i) < 0 || b.task_ids(i) >= o.num_tasks)
        fail<value_error>(where, ": task id ", b.task_ids(i), " at step ", i, " is outside [0, ", o.num_tasks, ")");
  }
  t.per_max = t.entropy && o.entropy_normalization == EntropyNormalization::max_entropy;
  if (t.per_max) {
    check(b.max_entropies, "max_entropies", true);
    for (Index i = 0; i < t.steps; ++i)
      if (!(b.max_entropies(i) > 0))
        fail<value_error>(where, ": max_entropies must be > 0, got ", b.max_entropies(i), " at step ", i);
  }
  return t;
}

// Every number of `r` reset, its gradient buffers kept for reuse (and emptied
// where the options leave them unused).
template <class Scalar>
void reset_ppo_result(PpoResultT<Scalar>& r, const PpoTerms& t) {
  Vector<Scalar> lp = std::move(r.d_log_probs), dv = std::move(r.d_values), de = std::move(r.d_entropies);
  r = PpoResultT<Scalar>{};
  r.d_log_probs = std::move(lp);
  r.d_values = std::move(dv);
  r.d_entropies = std::move(de);
  if (!t.value) r.d_values.resize(0);
  if (!t.entropy) r.d_entropies.resize(0);
  r.d_log_probs.resize(t.steps);
}

// The two passes of the advantages' moments, per task (one pool: task ids
// null, `tasks` 1). First pass: sums[2k] the sum of task k's advantages,
// sums[2k + 1] their count. Second, with the means of the (reduced) first
// pass: squares[k] the sum of (A - mean_k)^2 over task k. One pool keeps the
// Eigen reductions one process has always used, so its numbers do not move.
template <class Scalar>
void advantage_sums(const Eigen::Map<const Vector<Scalar>>& adv, const std::int32_t* task, Index tasks,
                    double* sums) {
  if (task == nullptr) {
    sums[0] = adv.template cast<double>().sum();
    sums[1] = double(adv.size());
    return;
  }
  std::fill(sums, sums + 2 * tasks, 0.0);
  for (Index i = 0; i < adv.size(); ++i) {
    sums[2 * task[i]] += double(adv(i));
    sums[2 * task[i] + 1] += 1.0;
  }
}

template <class Scalar>
void advantage_squares(const Eigen::Map<const Vector<Scalar>>& adv, const std::int32_t* task, Index tasks,
                       const double* sums, double* squares) {
  if (task == nullptr) {
    squares[0] = (adv.template cast<double>().array() - sums[0] / sums[1]).square().sum();
    return;
  }
  std::fill(squares, squares + tasks, 0.0);
  for (Index i = 0; i < adv.size(); ++i) {
    const Index k = task[i];
    const double d = double(adv(i)) - sums[2 * k] / sums[2 * k + 1];
    squares[k] += d * d;
  }
}

inline AdvantageMoments moments_of(const double* sums, const double* squares, Index k) {
  const double count = sums[2 * k + 1];
  if (count == 0) return {};
  return {sums[2 * k] / count, count > 1 ? std::sqrt(squares[k] / (count - 1)) : 0.0, count};
}

// (A - mean) / scale turns the advantages into the normalised ones; per task,
// the normalised advantages are in the workspace's `normalized`.
struct AdvantageNormalizer {
  double mean = 0.0, scale = 1.0;
  bool per_task = false;
};

// The tasks of a batch (null when it is one pool) and their number.
template <class Scalar>
const std::int32_t* task_ids_of(const PpoBatchT<Scalar>& b, const PpoOptions& o) {
  return o.num_tasks > 0 ? b.task_ids.data() : nullptr;
}
inline Index task_count(const PpoOptions& o) { return o.num_tasks > 0 ? Index(o.num_tasks) : 1; }

// The normaliser from the moments' sums and squares (reduced over the ranks
// or not): one pool needs at least 2 steps; per task, a task with one step
// has std 0, so its advantage becomes 0 (gea's choice, docs/rl.md).
template <class Scalar>
AdvantageNormalizer advantage_normalizer(const PpoBatchT<Scalar>& b, const PpoOptions& o, const double* sums,
                                         const double* squares, Eigen::ArrayXd& normalized, const char* where,
                                         const char* over) {
  AdvantageNormalizer a;
  if (!o.normalize_advantages) return a;
  if (o.num_tasks == 0) {
    if (sums[1] < 2) fail<value_error>(where, ": advantage normalisation needs at least 2 steps", over, ", got ", sums[1]);
    const AdvantageMoments m = moments_of(sums, squares, 0);
    a.mean = m.mean;
    a.scale = m.std + advantage_norm_eps;
    return a;
  }
  a.per_task = true;
  const Index n = b.advantages.size();
  normalized.resize(n);
  for (Index i = 0; i < n; ++i) {
    const AdvantageMoments m = moments_of(sums, squares, b.task_ids(i));
    normalized(i) = (double(b.advantages(i)) - m.mean) / (m.std + advantage_norm_eps);
  }
  return a;
}

// The clipped surrogate, its gradient and the ratio diagnostics.
template <class Scalar>
void ppo_policy_terms(const PpoBatchT<Scalar>& b, const PpoOptions& o, const AdvantageNormalizer& norm,
                      const Eigen::ArrayXd& normalized, PpoResultT<Scalar>& r) {
  const Index n = b.log_probs.size();
  const double inv_n = 1.0 / double(n);
  const auto lp = b.log_probs.map(), old_lp = b.old_log_probs.map(), adv = b.advantages.map();
  double pg = 0, k1 = 0, k3 = 0, clipped_count = 0;
  // Blocks of steps as array expressions in double, on the stack: Eigen
  // vectorises exp here, which a per-step std::exp does not (they agree to an
  // ulp of double), and no step-sized temporary is allocated.
  constexpr Index block = 512;
  using Block = Eigen::Array<double, Eigen::Dynamic, 1, Eigen::ColMajor, block, 1>;
  for (Index i0 = 0; i0 < n; i0 += block) {
    const Index len = std::min(block, n - i0);
    const Block log_ratio = lp.segment(i0, len).template cast<double>().array() -
                            old_lp.segment(i0, len).template cast<double>().array();
    const Block ratio = log_ratio.exp();
    const Block a = norm.per_task ? Block(normalized.segment(i0, len))
                    : o.normalize_advantages
                        ? Block((adv.segment(i0, len).template cast<double>().array() - norm.mean) / norm.scale)
                        : Block(adv.segment(i0, len).template cast<double>().array());
    const Block unclipped = -a * ratio;
    const Block clipped_term = -a * ratio.max(1.0 - o.clip).min(1.0 + o.clip);
    pg += unclipped.max(clipped_term).sum();
    // At a tie (ratio inside the clip range) torch halves the gradient between
    // two equal branches whose gradients are equal: the total is -A r.
    r.d_log_probs.segment(i0, len) =
        (unclipped >= clipped_term).select(unclipped * inv_n, 0.0).matrix().template cast<Scalar>();
    k1 -= log_ratio.sum();
    k3 += ((ratio - 1.0) - log_ratio).sum();
    clipped_count += double(((ratio - 1.0).abs() > o.clip).count());
  }
  r.policy_loss = pg * inv_n;
  r.approx_kl_k1 = k1 * inv_n;
  r.approx_kl_k3 = k3 * inv_n;
  r.clip_fraction = clipped_count * inv_n;
}

// One step's value loss term (before the 0.5 and the mean) and its gradient.
struct ValueTerm {
  double loss = 0, grad = 0;
};

inline ValueTerm ppo_value_term(const PpoOptions& o, double v, double ret, double vo) {
  if (o.value_loss == ValueLoss::mse) return {(v - ret) * (v - ret), v - ret};
  const double delta = v - vo;
  const double vc = vo + std::clamp(delta, -o.value_clip, o.value_clip);
  const double pass = std::abs(delta) <= o.value_clip ? 1.0 : 0.0;  // clamp's gradient
  const double eu = (v - ret) * (v - ret), ec = (vc - ret) * (vc - ret);
  if (o.value_loss == ValueLoss::clipped_prediction) return {ec, (vc - ret) * pass};
  if (eu > ec) return {eu, v - ret};
  if (ec > eu) return {ec, (vc - ret) * pass};
  return {eu, 0.5 * (v - ret) + 0.5 * (vc - ret) * pass};  // torch halves the gradient at a tie of max()
}

template <class Scalar>
void ppo_value_terms(const PpoBatchT<Scalar>& b, const PpoOptions& o, PpoResultT<Scalar>& r) {
  const Index n = b.values.size();
  const double inv_n = 1.0 / double(n);
  r.d_values.resize(n);
  double vl = 0;
  const double scale = o.value_coef * inv_n;  // d(0.5 e^2)/de = e
  const bool clipped = o.value_loss != ValueLoss::mse;
  // Plain pointers and a local copy of the options: through the views and the
  // result's vector the compiler reloads them on every step.
  const PpoOptions opt = o;
  const Scalar *values = b.values.data(), *returns = b.returns.data(), *old_values = b.old_values.data();
  Scalar* d_values = r.d_values.data();
  for (Index i = 0; i < n; ++i) {
    const ValueTerm t =
        ppo_value_term(opt, double(values[i]), double(returns[i]), clipped ? double(old_values[i]) : 0.0);
    vl += t.loss;
    d_values[i] = Scalar(t.grad * scale);
  }
  r.value_loss = 0.5 * vl * inv_n;
}

template <class Scalar>
void ppo_entropy_terms(const PpoBatchT<Scalar>& b, const PpoOptions& o, bool per_max, PpoResultT<Scalar>& r,
                       PpoLossWorkspace& ws) {
  const Index n = b.entropies.size();
  const double inv_n = 1.0 / double(n);
  if (per_max) {
    Eigen::ArrayXd& h_max = ws.max_entropies;
    h_max = b.max_entropies.map().template cast<double>().array();
    r.entropy = (b.entropies.map().template cast<double>().array() / h_max).mean();
    r.d_entropies = (-o.entropy_coef * inv_n / h_max).matrix().template cast<Scalar>();
  } else {
    r.entropy = b.entropies.map().template cast<double>().mean();
    r.d_entropies = Vector<Scalar>::Constant(n, Scalar(-o.entropy_coef * inv_n));
  }
}

}  // namespace detail

namespace detail {

// Everything after the advantages' normaliser, the same with or without a
// communicator.
template <class Scalar>
void ppo_loss_terms(const PpoBatchT<Scalar>& batch, const PpoOptions& options, const PpoTerms& terms,
                    const AdvantageNormalizer& norm, PpoResultT<Scalar>& out, PpoLossWorkspace& workspace) {
  reset_ppo_result(out, terms);
  ppo_policy_terms(batch, options, norm, workspace.normalized, out);
  if (terms.value) ppo_value_terms(batch, options, out);
  if (terms.entropy) ppo_entropy_terms(batch, options, terms.per_max, out, workspace);
  if (terms.returns_and_values)
    out.explained_variance =
        explained_variance(batch.values.map(), batch.returns.map(), workspace.target, workspace.residual);
  out.loss = out.policy_loss + options.value_coef * out.value_loss - options.entropy_coef * out.entropy;
}

// The first pass of the moments into the workspace's sums (2 per task).
template <class Scalar>
void local_advantage_sums(const PpoBatchT<Scalar>& b, const PpoOptions& o, PpoLossWorkspace& ws) {
  ws.sums.resize(2 * task_count(o));
  advantage_sums(b.advantages.map(), task_ids_of(b, o), task_count(o), ws.sums.data());
}
template <class Scalar>
void local_advantage_squares(const PpoBatchT<Scalar>& b, const PpoOptions& o, PpoLossWorkspace& ws) {
  ws.squares.resize(task_count(o));
  advantage_squares(b.advantages.map(), task_ids_of(b, o), task_count(o), ws.sums.data(), ws.squares.data());
}

}  // namespace detail

/// ppo_loss() into `out`, whose gradient buffers are reused, with the scratch
/// in `workspace`: after the first call at a minibatch size nothing is
/// allocated. Every field of `out` is overwritten; a buffer the options leave
/// unused is emptied. One process only: data-parallel training calls the
/// collective ppo_loss_into(comm, ...) of gea/rl/distributed.hpp, which
/// normalises with every rank's advantages.
template <class Scalar>
void ppo_loss_into(const PpoBatchT<Scalar>& batch, const PpoOptions& options, PpoResultT<Scalar>& out,
                   PpoLossWorkspace& workspace) {
  static constexpr const char* where = "gea::ppo_loss()";
  options.validate();
  const detail::PpoTerms terms = detail::check_ppo_batch(batch, options, where);
  detail::AdvantageNormalizer norm;
  if (options.normalize_advantages) {
    detail::local_advantage_sums(batch, options, workspace);
    detail::local_advantage_squares(batch, options, workspace);
    norm = detail::advantage_normalizer(batch, options, workspace.sums.data(), workspace.squares.data(),
                                        workspace.normalized, where, "");
  }
  detail::ppo_loss_terms(batch, options, terms, norm, out, workspace);
}

/// The moments of each task's advantages (advantages and task_ids flat in
/// t * E + e order, a T x E matrix read row by row; ids in [0, num_tasks)),
/// computed as ppo_loss() normalises them with PpoOptions::num_tasks: entry k
/// is task k's, count 0 for a task with no step.
template <class DA, class DT>
std::vector<AdvantageMoments> task_advantage_moments(const Eigen::MatrixBase<DA>& advantages,
                                                     const Eigen::MatrixBase<DT>& task_ids, std::int32_t num_tasks) {
  static constexpr const char* where = "gea::task_advantage_moments()";
  Vector<double> adv;
  Vector<std::int32_t> ids;
  detail::task_lists(advantages, task_ids, num_tasks, adv, ids, where, "advantages");
  Eigen::ArrayXd sums(2 * num_tasks), squares(num_tasks);
  const Eigen::Map<const Vector<double>> a(adv.data(), adv.size());
  detail::advantage_sums(a, ids.data(), num_tasks, sums.data());
  detail::advantage_squares(a, ids.data(), num_tasks, sums.data(), squares.data());
  std::vector<AdvantageMoments> out;
  for (Index k = 0; k < num_tasks; ++k) out.push_back(detail::moments_of(sums.data(), squares.data(), k));
  return out;
}

}  // namespace gea
