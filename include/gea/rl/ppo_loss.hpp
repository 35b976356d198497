// gea/rl/ppo_loss.hpp: the clipped PPO objective of one minibatch, its value loss,
// diagnostics and gradients.
//
// GEA's RL stage (docs/paper.md, "RL stage"): PPO with clip 0.2.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <limits>
#include <string_view>

#include "gea/detail/enum_names.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"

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
/// when entropy_coef is 0, max_entropies unless the entropy is normalised.
template <class Scalar>
struct PpoBatchT {
  Vector<Scalar> log_probs;      // log pi_new(a | s): a step's summed token log-probs
  Vector<Scalar> old_log_probs;  // log pi_old(a | s) recorded at rollout
  Vector<Scalar> advantages;     // GAE advantages (normalised here when asked)
  Vector<Scalar> returns;        // value targets
  Vector<Scalar> values;         // current value predictions
  Vector<Scalar> old_values;     // value predictions at rollout
  Vector<Scalar> entropies;      // a step's summed token entropies
  Vector<Scalar> max_entropies;  // a step's maximum entropy (EntropyNormalization::max_entropy only), > 0
};
using PpoBatch = PpoBatchT<float>;
using PpoBatchD = PpoBatchT<double>;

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

/// 1 - Var(target - prediction) / Var(target), NaN when Var(target) is 0
/// (numpy's and Stable-Baselines3's convention); a NaN or Inf input is a
/// value_error naming its row and column.
template <class DA, class DB>
double explained_variance(const Eigen::MatrixBase<DA>& prediction, const Eigen::MatrixBase<DB>& target) {
  if (prediction.size() != target.size() || target.size() == 0)
    detail::fail<shape_error>("gea::explained_variance(): need two non-empty inputs of one size, got ",
                              prediction.size(), " and ", target.size());
  // NaN is the answer for a constant target only: a NaN or Inf input is an error.
  detail::require_finite(prediction.derived(), "gea::explained_variance()", "prediction");
  detail::require_finite(target.derived(), "gea::explained_variance()", "target");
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
void ppo_loss_into(const PpoBatchT<Scalar>& b, const PpoOptions& o, PpoResultT<Scalar>& out);

template <class Scalar>
PpoResultT<Scalar> ppo_loss(const PpoBatchT<Scalar>& b, const PpoOptions& o = {}) {
  PpoResultT<Scalar> r;
  ppo_loss_into(b, o, r);
  return r;
}

/// ppo_loss() into `out`, whose gradient buffers are reused: after the first
/// call at a minibatch size nothing is allocated. Every field of `out` is
/// overwritten; a buffer the options leave unused is emptied.
template <class Scalar>
void ppo_loss_into(const PpoBatchT<Scalar>& b, const PpoOptions& o, PpoResultT<Scalar>& out) {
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
  const bool per_max = has_entropy && o.entropy_normalization == EntropyNormalization::max_entropy;
  if (per_max) {
    check(b.max_entropies, "max_entropies", true);
    for (Index i = 0; i < n; ++i)
      if (!(b.max_entropies(i) > 0))
        detail::fail<value_error>(where, ": max_entropies must be > 0, got ", b.max_entropies(i), " at step ", i);
  }

  // Advantages are normalised block by block below, from these two numbers.
  double adv_mean = 0.0, adv_scale = 1.0;
  if (o.normalize_advantages) {
    if (n < 2)
      detail::fail<value_error>(where, ": advantage normalisation needs at least 2 steps, got 1");
    const auto a = b.advantages.template cast<double>().array();
    adv_mean = a.mean();
    const double std = std::sqrt((a - adv_mean).square().sum() / double(n - 1));
    adv_scale = std + advantage_norm_eps;
  }

  PpoResultT<Scalar>& r = out;
  {  // every number reset, the buffers kept for reuse
    Vector<Scalar> lp = std::move(r.d_log_probs), dv = std::move(r.d_values), de = std::move(r.d_entropies);
    r = PpoResultT<Scalar>{};
    r.d_log_probs = std::move(lp);
    r.d_values = std::move(dv);
    r.d_entropies = std::move(de);
  }
  if (!value) r.d_values.resize(0);
  if (!has_entropy) r.d_entropies.resize(0);
  const double inv_n = 1.0 / double(n);
  r.d_log_probs.resize(n);
  double pg = 0, k1 = 0, k3 = 0, clipped_count = 0;
  // Blocks of steps as array expressions in double, on the stack: Eigen
  // vectorises exp here, which a per-step std::exp does not (they agree to an
  // ulp of double), and no step-sized temporary is allocated.
  constexpr Index block = 512;
  using Block = Eigen::Array<double, Eigen::Dynamic, 1, Eigen::ColMajor, block, 1>;
  for (Index i0 = 0; i0 < n; i0 += block) {
    const Index len = std::min(block, n - i0);
    const Block log_ratio = b.log_probs.segment(i0, len).template cast<double>().array() -
                            b.old_log_probs.segment(i0, len).template cast<double>().array();
    const Block ratio = log_ratio.exp();
    const Block a = o.normalize_advantages
                        ? Block((b.advantages.segment(i0, len).template cast<double>().array() - adv_mean) / adv_scale)
                        : Block(b.advantages.segment(i0, len).template cast<double>().array());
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
  if (has_entropy && per_max) {
    const Eigen::ArrayXd h_max = b.max_entropies.template cast<double>().array();
    r.entropy = (b.entropies.template cast<double>().array() / h_max).mean();
    r.d_entropies = (-o.entropy_coef * inv_n / h_max).matrix().template cast<Scalar>();
  } else if (has_entropy) {
    r.entropy = b.entropies.template cast<double>().mean();
    r.d_entropies = Vector<Scalar>::Constant(n, Scalar(-o.entropy_coef * inv_n));
  }
  if (has_values && has_returns) r.explained_variance = explained_variance(b.values, b.returns);
  r.loss = r.policy_loss + o.value_coef * r.value_loss - o.entropy_coef * r.entropy;
}

}  // namespace gea
