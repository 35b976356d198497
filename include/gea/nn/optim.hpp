// gea/nn/optim.hpp: AdamW, learning-rate schedules and gradient clipping over
// flat parameter buffers.
//
// GEA trains the action tokenizer with AdamW, cosine decay to 0 after a linear
// warmup over the first 10% of updates, and the RL stage with AdamW without a
// schedule (docs/paper.md). AdamW here is torch.optim.AdamW's update to the
// letter: decoupled decay p -= lr*wd*p before the Adam step, bias-corrected
// moments, eps added after the square root.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <limits>
#include <type_traits>
#include <vector>

#include "gea/detail/flat.hpp"
#include "gea/detail/thread_pool.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"

namespace gea {

struct AdamWOptions {
  double lr = 1e-3;
  double beta1 = 0.9;
  double beta2 = 0.999;
  double eps = 1e-8;
  double weight_decay = 1e-2;

  void validate() const {
    auto bad = [&](const char* name, double v, const char* range) {
      detail::fail<value_error>("gea::AdamWOptions::validate(): ", name, " must be ", range, ", got ", v);
    };
    if (!(lr >= 0.0) || !std::isfinite(lr)) bad("lr", lr, "finite and >= 0");
    if (!(beta1 >= 0.0 && beta1 < 1.0)) bad("beta1", beta1, "in [0, 1)");
    if (!(beta2 >= 0.0 && beta2 < 1.0)) bad("beta2", beta2, "in [0, 1)");
    if (!(eps >= 0.0) || !std::isfinite(eps)) bad("eps", eps, "finite and >= 0");
    if (!(weight_decay >= 0.0) || !std::isfinite(weight_decay))
      bad("weight_decay", weight_decay, "finite and >= 0");
  }
};

/// AdamW over a flat buffer of n parameters. Weight decay may differ by range
/// (parameter groups): set_weight_decay(offset, size, 0) for biases, say.
template <class Scalar>
class AdamWT {
 public:
  using VectorType = Vector<Scalar>;

  AdamWT() = default;
  explicit AdamWT(Index n, AdamWOptions options = {}) : options_(options) {
    options_.validate();
    if (n < 0) detail::fail<value_error>("gea::AdamW::AdamW(): size must be >= 0, got ", n);
    m_ = VectorType::Zero(n);
    v_ = VectorType::Zero(n);
    groups_ = {{0, n, options_.weight_decay}};
  }

  Index size() const { return m_.size(); }
  const AdamWOptions& options() const { return options_; }
  std::int64_t steps() const { return step_; }

  /// Weight decay `wd` for parameters [offset, offset + count).
  void set_weight_decay(Index offset, Index count, double wd) {
    static constexpr const char* where = "gea::AdamW::set_weight_decay()";
    if (offset < 0 || count < 0 || offset + count > size())
      detail::fail<value_error>(where, ": range [", offset, ", ", offset + count,
                                ") is outside the ", size(), " parameters");
    if (!(wd >= 0.0) || !std::isfinite(wd))
      detail::fail<value_error>(where, ": weight decay must be finite and >= 0, got ", wd);
    if (count == 0) return;
    // Keep groups_ a sorted, disjoint cover of [0, size()): cut out the range, insert it.
    std::vector<Group> next;
    const Index end = offset + count;
    for (const Group& g : groups_) {
      const Index g_end = g.offset + g.count;
      if (g_end <= offset || g.offset >= end) {
        next.push_back(g);
        continue;
      }
      if (g.offset < offset) next.push_back({g.offset, offset - g.offset, g.decay});
      if (g.offset <= offset) next.push_back({offset, count, wd});
      if (g_end > end) next.push_back({end, g_end - end, g.decay});
    }
    groups_ = std::move(next);
  }
  /// The weight decay of parameter i.
  double weight_decay(Index i) const {
    for (const Group& g : groups_)
      if (i >= g.offset && i < g.offset + g.count) return g.decay;
    detail::fail<value_error>("gea::AdamW::weight_decay(): parameter ", i, " is outside [0, ", size(), ")");
  }

  // The parameters and gradients are lists: each argument is an Eigen vector
  // (or a one-row or one-column block or map); a matrix is a shape_error.

  /// One update at the options' learning rate.
  template <class P, class G>
  void step(const Eigen::MatrixBase<P>& params, const Eigen::MatrixBase<G>& grads) {
    step(params, grads, options_.lr);
  }

  /// One update at learning rate `lr` (from a schedule), as torch.optim.AdamW
  /// (single-tensor path): p *= 1 - lr*wd; m = lerp(m, g, 1 - b1);
  /// v = b2*v + (1 - b2)*g*g; p -= lr/(1 - b1^t) * m / (sqrt(v)/sqrt(1 - b2^t) + eps).
  template <class P, class G>
  void step(const Eigen::MatrixBase<P>& params, const Eigen::MatrixBase<G>& grads, double lr) {
    static constexpr const char* where = "gea::AdamW::step()";
    detail::require_vector(params, where, "params");
    detail::require_vector(grads, where, "grads");
    // Eigen's idiom for a writable expression argument (a Map or a Block).
    Eigen::Ref<VectorType> p(const_cast<P&>(params.derived()));
    update<true>(p, Eigen::Ref<const VectorType>(grads), lr, where);
  }

  /// The largest |p| step(params, grads, lr) would leave, with the same
  /// arithmetic, changing nothing (infinity if any value would be non-finite):
  /// a caller can refuse an update before it happens.
  template <class P, class G>
  double max_abs_after_step(const Eigen::MatrixBase<P>& params, const Eigen::MatrixBase<G>& grads, double lr) const {
    static constexpr const char* where = "gea::AdamW::max_abs_after_step()";
    detail::require_vector(params, where, "params");
    detail::require_vector(grads, where, "grads");
    const Eigen::Ref<const VectorType> p(params);
    return const_cast<AdamWT*>(this)->template update<false>(p, Eigen::Ref<const VectorType>(grads), lr, where);
  }

  /// The moments and step count, for checkpoints.
  const VectorType& first_moment() const { return m_; }
  const VectorType& second_moment() const { return v_; }

  /// Restores state saved from first_moment(), second_moment() and steps().
  template <class M, class V>
  void restore(const Eigen::MatrixBase<M>& first, const Eigen::MatrixBase<V>& second, std::int64_t steps) {
    static constexpr const char* where = "gea::AdamW::restore()";
    detail::require_vector(first, where, "the first moment");
    detail::require_vector(second, where, "the second moment");
    const Eigen::Ref<const VectorType> m(first), v(second);
    if (m.size() != size() || v.size() != size())
      detail::fail<shape_error>(where, ": expected moments of ", size(), " values, got ", m.size(),
                                " and ", v.size());
    if (steps < 0) detail::fail<value_error>(where, ": steps must be >= 0, got ", steps);
    detail::require_finite(m, where, "first moment");
    detail::require_finite(v, where, "second moment");
    if ((v.array() < Scalar(0)).any())
      detail::fail<value_error>(where, ": second moment has a negative value");
    m_ = m;
    v_ = v;
    step_ = steps;
  }

 private:
  // step() (Write) or its dry run: returns max |p'| over every parameter,
  // infinity if one would be non-finite. The dry run writes nothing (the
  // const_cast above never reaches a store).
  template <bool Write, class Params>
  double update(Params& params, const ConstVectorRef<Scalar>& grads, double lr, const char* where) {
    if (params.size() != size() || grads.size() != size())
      detail::fail<shape_error>(where, ": expected ", size(), " parameters and gradients, got ",
                                params.size(), " and ", grads.size());
    if (!(lr >= 0.0) || !std::isfinite(lr))
      detail::fail<value_error>(where, ": lr must be finite and >= 0, got ", lr);
    const std::int64_t t = step_ + 1;
    if (Write) step_ = t;
    const double b1 = options_.beta1, b2 = options_.beta2;
    const double bias1 = 1.0 - std::pow(b1, double(t));
    const double bias2_sqrt = std::sqrt(1.0 - std::pow(b2, double(t)));
    Constants k;
    k.step_size = Scalar(lr / bias1);
    k.w1 = Scalar(1.0 - b1);
    k.s2 = Scalar(b2);
    k.w2 = Scalar(1.0 - b2);
    k.bc2 = Scalar(bias2_sqrt);
    k.eps = Scalar(options_.eps);
    // Elementwise, so the values are cut into fixed runs spread over gea's
    // pool (gea/threads.hpp); only the max and finiteness are combined, which
    // the order does not change.
    Scalar max_abs(0);
    bool finite = true;
    for (const Group& grp : groups_) {
      k.shrink = Scalar(1.0 - lr * grp.decay);
      k.decay = grp.decay != 0.0;
      const detail::Slices slices = detail::slice_work(grp.count, 1, double(grp.count), double(run_length), max_parts);
      Scalar part_max[max_parts];
      bool part_finite[max_parts];
      Scalar* p = const_cast<Scalar*>(params.data());  // written only when Write
      const Scalar* g = grads.data();
      detail::ThreadPool::current().parallel_for(slices.parts, [&](int part) {
        const Index begin = grp.offset + slices.begin(part), end = grp.offset + slices.end(part);
        part_max[part] = Scalar(0);
        part_finite[part] = true;
        for (Index b = begin; b < end; b += block) {
          const Index n = std::min<Index>(block, end - b);
          run_block<Write>(k, p + b, g + b, m_.data() + b, v_.data() + b, n, part_max[part], part_finite[part]);
        }
      });
      for (int i = 0; i < slices.parts; ++i) {
        max_abs = std::max(max_abs, part_max[i]);
        finite = finite && part_finite[i];
      }
    }
    return finite ? double(max_abs) : std::numeric_limits<double>::infinity();
  }

  struct Constants {
    Scalar step_size, w1, s2, w2, bc2, eps, shrink;
    bool decay;
  };
  // Values per thread at least, at most this many threads, and the block
  // worked on in registers and on the stack.
  static constexpr Index run_length = Index(1) << 16;
  static constexpr int max_parts = 64;
  static constexpr Index block = 256;

  // The update of n <= block values, vectorised; the same arithmetic, in the
  // same order, for the dry run and for step().
  template <bool Write>
  static void run_block(const Constants& k, Scalar* params, const Scalar* grads, Scalar* m_buf, Scalar* v_buf,
                        Index n, Scalar& max_abs, bool& finite) {
    using Arr = Eigen::Array<Scalar, Eigen::Dynamic, 1, Eigen::ColMajor, block, 1>;
    using Map = Eigen::Map<const Eigen::Array<Scalar, Eigen::Dynamic, 1>>;
    const Map g(grads, n);
    Arr p = Map(params, n), m = Map(m_buf, n), v = Map(v_buf, n);
    if (k.decay) p *= k.shrink;
    m += k.w1 * (g - m);  // torch's lerp with weight < 0.5
    v = v * k.s2 + k.w2 * g * g;
    p += -k.step_size * (m / (v.sqrt() / k.bc2 + k.eps));
    if constexpr (Write) {
      using Out = Eigen::Map<Eigen::Array<Scalar, Eigen::Dynamic, 1>>;
      Out(params, n) = p;
      Out(m_buf, n) = m;
      Out(v_buf, n) = v;
    }
    // One vectorised pass (allFinite() is a scalar loop): a NaN propagates
    // into the maximum, an infinity is the maximum.
    const Scalar top = p.abs().template maxCoeff<Eigen::PropagateNaN>();
    if (!(top <= std::numeric_limits<Scalar>::max()))
      finite = false;
    else
      max_abs = std::max(max_abs, top);
  }

  struct Group {
    Index offset, count;
    double decay;
  };
  AdamWOptions options_;
  VectorType m_, v_;
  std::vector<Group> groups_;
  std::int64_t step_ = 0;
};

using AdamW = AdamWT<float>;
using AdamWD = AdamWT<double>;

// Schedules return the learning rate for update `step` (0-based, the value to
// use for the step-th call of AdamW::step), as Hugging Face transformers'
// LambdaLR schedules multiply the peak rate.

/// A constant rate, with an optional linear warmup from 0.
struct ConstantSchedule {
  double peak_lr = 1e-3;
  std::int64_t warmup_steps = 0;

  double lr(std::int64_t step) const {
    if (step < warmup_steps) return peak_lr * double(step) / double(std::max<std::int64_t>(1, warmup_steps));
    return peak_lr;
  }
};

/// get_linear_schedule_with_warmup: 0 -> peak over warmup, then linearly to 0 at total.
struct LinearSchedule {
  double peak_lr = 1e-3;
  std::int64_t warmup_steps = 0;
  std::int64_t total_steps = 1;

  double lr(std::int64_t step) const {
    if (step < warmup_steps) return peak_lr * double(step) / double(std::max<std::int64_t>(1, warmup_steps));
    const double rest = double(total_steps - step) / double(std::max<std::int64_t>(1, total_steps - warmup_steps));
    return peak_lr * std::max(0.0, rest);
  }
};

/// get_cosine_schedule_with_warmup (num_cycles 0.5): 0 -> peak over warmup,
/// then half a cosine to 0 at total. GEA: warmup = 10% of the updates. Past
/// total_steps the rate stays 0 (Hugging Face's formula would rise again).
struct CosineWarmupSchedule {
  double peak_lr = 1e-3;
  std::int64_t warmup_steps = 0;
  std::int64_t total_steps = 1;

  /// GEA's setting: warmup over the first 10% of `total` updates.
  static CosineWarmupSchedule gea(double peak_lr, std::int64_t total) {
    return {peak_lr, total / 10, total};
  }

  double lr(std::int64_t step) const {
    if (step < warmup_steps) return peak_lr * double(step) / double(std::max<std::int64_t>(1, warmup_steps));
    const double progress = std::min(
        1.0, double(step - warmup_steps) / double(std::max<std::int64_t>(1, total_steps - warmup_steps)));
    constexpr double pi = 3.14159265358979323846;
    return peak_lr * std::max(0.0, 0.5 * (1.0 + std::cos(pi * 2.0 * 0.5 * progress)));
  }
};

namespace detail {

// clip_grad_norm_ over the buffers that for_each(f) hands to f one by one.
template <class Scalar, class ForEach>
double clip_grad_norm_over(ForEach for_each, double max_norm, bool error_if_nonfinite) {
  static constexpr const char* where = "gea::clip_grad_norm()";
  if (!(max_norm >= 0.0))
    detail::fail<value_error>(where, ": max_norm must be >= 0, got ", max_norm);
  double sq = 0.0;
  for_each([&](auto& g) { sq += squared_norm(g.data(), Index(g.size())); });
  const double norm = std::sqrt(sq);
  if (error_if_nonfinite && !std::isfinite(norm))
    detail::fail<value_error>(where, ": the gradient norm is ", norm);
  const double coef = max_norm / (norm + 1e-6);
  if (coef < 1.0) for_each([&](auto& g) { scale(g.data(), Index(g.size()), Scalar(coef)); });
  return norm;
}

}  // namespace detail

/// torch.nn.utils.clip_grad_norm_ over a parameter list: the gradients of
/// several buffers clipped by their joint L2 norm, sqrt of the sum of the
/// buffers' squared norms (summed in double). Scales every buffer by
/// max_norm / (norm + 1e-6) when that is below 1 and returns the norm before.
/// A non-finite norm is a value_error when error_if_nonfinite (torch's flag).
///   gea::clip_grad_norm({&policy.gradients(), &value.gradients()}, 0.5);
template <class Scalar>
double clip_grad_norm(std::initializer_list<Vector<Scalar>*> buffers, double max_norm,
                      bool error_if_nonfinite = false) {
  for (const Vector<Scalar>* g : buffers)
    if (g == nullptr) detail::fail<value_error>("gea::clip_grad_norm(): a gradient buffer is null");
  return detail::clip_grad_norm_over<Scalar>(
      [&](auto f) {
        for (Vector<Scalar>* g : buffers) f(*g);
      },
      max_norm, error_if_nonfinite);
}

/// clip_grad_norm() over one flat buffer (or a segment of one): a vector, or
/// a one-row or one-column block or map of one; a matrix is a shape_error.
template <class Scalar, class Derived>
double clip_grad_norm(const Eigen::MatrixBase<Derived>& grads, double max_norm, bool error_if_nonfinite = false) {
  static_assert(std::is_same_v<Scalar, typename Derived::Scalar>, "gea::clip_grad_norm(): one scalar type");
  detail::require_vector(grads, "gea::clip_grad_norm()", "grads");
  Eigen::Ref<Vector<Scalar>> g(const_cast<Derived&>(grads.derived()));
  return detail::clip_grad_norm_over<Scalar>([&](auto f) { f(g); }, max_norm, error_if_nonfinite);
}

}  // namespace gea
