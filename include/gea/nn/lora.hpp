// gea/nn/lora.hpp: a LoRA adapter on a frozen Linear layer.
//
// GEA finetunes the LLM in its RL stage with LoRA r = 128, alpha = 32,
// dropout 0.1 (docs/paper.md, "RL stage"). The layer computes
//   y = W x + b + s * B (A dropout(x)),   s = alpha / r (0.25 for GEA), or alpha / sqrt(r) (rsLoRA),
// with W [out x in] and b frozen and only A [r x in] and B [out x r] trained.
// A starts uniform in +-1/sqrt(in) (PEFT's kaiming_uniform with a = sqrt(5))
// and B at 0, so the layer's output is unchanged at initialisation. Dropout
// acts on the adapter path only, in training mode only.
//
// LoRA dropout and PPO: with dropout on, log pi_new of the first minibatch is
// computed under fresh dropout masks while log pi_old came from another pass,
// so the first ratio is not 1 even before any update. forward(x, row_keys)
// draws each row's mask from (seed, key) alone: compute the old log-probs in
// training mode with the keys the update will use (say the sample's flat index
// and the update number), and the first minibatch's ratio is exactly 1 whatever
// the minibatch order. The alternatives are eval-mode old log-probs with
// dropout off in the update too, or dropout 0 for RL (what TRL's PPO does).
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

#include "gea/detail/gemm.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/random.hpp"

namespace gea {

struct LoraOptions {
  Index rank = 128;      // GEA
  double alpha = 32.0;   // GEA
  double dropout = 0.1;  // GEA
  bool rslora = false;   // scale by alpha / sqrt(r) instead of alpha / r

  double scaling() const { return rslora ? alpha / std::sqrt(double(rank)) : alpha / double(rank); }

  void validate() const {
    static constexpr const char* where = "gea::LoraOptions::validate()";
    if (rank <= 0) detail::fail<value_error>(where, ": rank must be > 0, got ", rank);
    if (!std::isfinite(alpha)) detail::fail<value_error>(where, ": alpha must be finite, got ", alpha);
    if (!(dropout >= 0.0 && dropout < 1.0))
      detail::fail<value_error>(where, ": dropout must be in [0, 1), got ", dropout);
  }
};

template <class Scalar>
class LoraLinearT {
 public:
  using Matrix = RowMatrix<Scalar>;
  using VectorType = Vector<Scalar>;
  using MatrixMap = Eigen::Map<Matrix>;
  using ConstMatrixMap = Eigen::Map<const Matrix>;

  LoraLinearT() = default;

  /// A Linear [out x in] with zero base weight and bias (load them with
  /// weight() and bias()) and a fresh adapter drawn from `seed`.
  LoraLinearT(Index in, Index out, LoraOptions options = {}, std::uint64_t seed = 0)
      : in_(in), out_(out), options_(options) {
    static constexpr const char* where = "gea::LoraLinear::LoraLinear()";
    options_.validate();
    if (in <= 0 || out <= 0)
      detail::fail<shape_error>(where, ": in and out must be positive, got ", in, " and ", out);
    weight_ = Matrix::Zero(out, in);
    no_input_gradient_.resize(0, in);
    bias_ = VectorType::Zero(out);
    params_ = VectorType::Zero(rank() * in + out * rank());
    grads_ = VectorType::Zero(params_.size());
    reset_adapter(seed);
  }

  Index in_features() const { return in_; }
  Index out_features() const { return out_; }
  Index rank() const { return options_.rank; }
  const LoraOptions& options() const { return options_; }
  double scaling() const { return options_.scaling(); }

  /// The frozen base layer, as torch.nn.Linear stores it.
  MatrixMap weight() { return {weight_.data(), out_, in_}; }
  ConstMatrixMap weight() const { return {weight_.data(), out_, in_}; }
  Eigen::Map<VectorType> bias() { return {bias_.data(), out_}; }
  Eigen::Map<const VectorType> bias() const { return {bias_.data(), out_}; }

  /// The trainable parameters, flat: A [r x in] row-major, then B [out x r].
  VectorType& parameters() { return params_; }
  const VectorType& parameters() const { return params_; }
  VectorType& gradients() { return grads_; }
  const VectorType& gradients() const { return grads_; }
  Index num_parameters() const { return params_.size(); }
  MatrixMap lora_a() { return {params_.data(), rank(), in_}; }
  ConstMatrixMap lora_a() const { return {params_.data(), rank(), in_}; }
  MatrixMap lora_b() { return {params_.data() + rank() * in_, out_, rank()}; }
  ConstMatrixMap lora_b() const { return {params_.data() + rank() * in_, out_, rank()}; }
  MatrixMap lora_a_grad() { return {grads_.data(), rank(), in_}; }
  MatrixMap lora_b_grad() { return {grads_.data() + rank() * in_, out_, rank()}; }

  /// A uniform in +-1/sqrt(in), B = 0; the dropout stream restarts from `seed`.
  void reset_adapter(std::uint64_t seed) {
    Rng rng(seed);
    const double bound = 1.0 / std::sqrt(double(in_));
    for (Index i = 0; i < rank() * in_; ++i) params_(i) = Scalar(rng.uniform(-bound, bound));
    lora_b().setZero();
    seed_ = seed;
    dropout_rng_.reseed(mix(seed, 0x6c6f7261u));
    has_cache_ = false;
  }

  void zero_grad() { grads_.setZero(); }

  /// Training mode keeps what backward() needs and applies dropout (the default).
  void set_training(bool on) {
    training_ = on;
    if (!on) has_cache_ = false;
  }
  bool training() const { return training_; }

  /// Y = X W^T + b + s * dropout(X) A^T B^T for X of N x in. Dropout masks come
  /// from the layer's own stream.
  const Matrix& forward(const Eigen::Ref<const Matrix>& x) { return run_forward(x, nullptr); }

  /// The same with row i's dropout mask drawn from (seed, row_keys[i]) alone,
  /// so a sample gets the same mask in every pass that gives it the same key.
  const Matrix& forward(const Eigen::Ref<const Matrix>& x, const std::vector<std::uint64_t>& row_keys) {
    if (Index(row_keys.size()) != x.rows())
      detail::fail<shape_error>("gea::LoraLinear::forward(): ", row_keys.size(), " row keys for ", x.rows(),
                                " rows");
    return run_forward(x, &row_keys);
  }

  /// Given dL/dY for the last training-mode forward(), accumulates dL/dA and
  /// dL/dB into gradients() and returns dL/dX (skipped, and a 0 x in matrix
  /// returned, when input_gradient is false: the first layer needs none).
  /// After the first call at a batch size, forward() and backward() allocate nothing.
  const Matrix& backward(const Eigen::Ref<const Matrix>& dy, bool input_gradient = true) {
    static constexpr const char* where = "gea::LoraLinear::backward()";
    if (merged_) detail::fail<logic_error>(where, ": the adapter is merged; unmerge() before training");
    if (!has_cache_) detail::fail<logic_error>(where, ": call forward() in training mode first");
    const Index n = hidden_.rows(), r = rank();
    detail::require_shape(dy, n, out_, where, "output gradient");
    const Scalar s = Scalar(scaling());
    const Scalar* b = params_.data() + r * in_;
    // dB += s dY^T H;  dH = s dY B;  dA += dH^T dropout(X)
    plans_[3].run(true, false, out_, r, n, s, dy.data(), dy.outerStride(), hidden_.data(), r, Scalar(1),
                  lora_b_grad().data(), r);
    d_hidden_.resize(n, r);
    plans_[4].run(false, false, n, r, out_, s, dy.data(), dy.outerStride(), b, r, Scalar(0), d_hidden_.data(), r);
    plans_[5].run(true, false, r, in_, n, Scalar(1), d_hidden_.data(), r, dropped_.data(), in_, Scalar(1),
                  grads_.data(), in_);
    if (!input_gradient) return no_input_gradient_;
    // dX = dY W + mask .* (dH A)
    grad_input_.resize(n, in_);
    plans_[6].run(false, false, n, in_, out_, Scalar(1), dy.data(), dy.outerStride(), weight_.data(), in_,
                  Scalar(0), grad_input_.data(), in_);
    if (!masked_) {
      plans_[7].run(false, false, n, in_, r, Scalar(1), d_hidden_.data(), r, params_.data(), in_, Scalar(1),
                    grad_input_.data(), in_);
    } else {
      scratch_.resize(n, in_);
      plans_[7].run(false, false, n, in_, r, Scalar(1), d_hidden_.data(), r, params_.data(), in_, Scalar(0),
                    scratch_.data(), in_);
      grad_input_.array() += scratch_.array() * mask_.array();
    }
    return grad_input_;
  }

  /// W += s B A, after which forward() is the plain Linear. A and B are kept
  /// as they were, and the few weights whose rounding lost bits (where
  /// |W + s B A| moved up a binade) are recorded, so that unmerge() restores W
  /// bit for bit.
  void merge() {
    if (merged_) detail::fail<logic_error>("gea::LoraLinear::merge(): already merged");
    merged_params_ = params_;
    restore_at_.clear();
    restore_value_.clear();
    apply_delta(+1, [&](Index at, Scalar before, Scalar after, double delta) {
      const Scalar back = Scalar(double(after) - delta);  // what unmerge() will compute
      if (std::memcmp(&back, &before, sizeof(Scalar)) != 0) {
        restore_at_.push_back(at);
        restore_value_.push_back(before);
      }
    });
    merged_ = true;
    has_cache_ = false;
  }

  /// W -= s B A with the A and B that were merged, then the recorded weights put back.
  void unmerge() {
    if (!merged_) detail::fail<logic_error>("gea::LoraLinear::unmerge(): not merged");
    apply_delta(-1, [](Index, Scalar, Scalar, double) {});
    for (std::size_t k = 0; k < restore_at_.size(); ++k) weight_.data()[restore_at_[k]] = restore_value_[k];
    restore_at_.clear();
    restore_value_.clear();
    merged_params_.resize(0);
    merged_ = false;
  }

  bool merged() const { return merged_; }
  /// How many weights merge() recorded for an exact unmerge().
  Index restore_count() const { return Index(restore_at_.size()); }

 private:
  static std::uint64_t mix(std::uint64_t seed, std::uint64_t key) {
    std::uint64_t z = seed + 0x9e3779b97f4a7c15ULL * (key + 1);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
  }

  const Matrix& run_forward(const Eigen::Ref<const Matrix>& x, const std::vector<std::uint64_t>* keys) {
    static constexpr const char* where = "gea::LoraLinear::forward()";
    if (in_ == 0) detail::fail<logic_error>(where, ": the layer has no shape");
    detail::require_cols(x, in_, where, "input");
    const Index n = x.rows(), r = rank();
    output_.resize(n, out_);
    output_.rowwise() = bias_.transpose();
    plans_[0].run(false, true, n, out_, in_, Scalar(1), x.data(), x.outerStride(), weight_.data(), in_, Scalar(1),
                  output_.data(), out_);
    has_cache_ = false;
    if (merged_) return output_;
    const bool drop = training_ && options_.dropout > 0.0;
    const Scalar* adapter_in = x.data();
    Index adapter_ld = x.outerStride();
    masked_ = drop;
    if (drop) {
      draw_masks(n, keys);
      dropped_.resize(n, in_);
      dropped_.array() = x.array() * mask_.array();
      adapter_in = dropped_.data();
      adapter_ld = in_;
    } else {
      if (training_) {
        dropped_.resize(n, in_);
        dropped_ = x;  // backward needs the adapter's input
      }
    }
    hidden_.resize(n, r);
    plans_[1].run(false, true, n, r, in_, Scalar(1), adapter_in, adapter_ld, params_.data(), in_, Scalar(0),
                  hidden_.data(), r);
    plans_[2].run(false, true, n, out_, r, Scalar(scaling()), hidden_.data(), r, params_.data() + r * in_, r,
                  Scalar(1), output_.data(), out_);
    has_cache_ = training_;
    return output_;
  }

  // Inverted dropout as torch: keep with probability 1 - p, scaled by 1 / (1 - p).
  void draw_masks(Index n, const std::vector<std::uint64_t>* keys) {
    const double p = options_.dropout;
    const auto kept = Scalar(1.0 / (1.0 - p));
    mask_.resize(n, in_);
    for (Index i = 0; i < n; ++i) {
      Rng row_rng(keys ? mix(seed_, (*keys)[std::size_t(i)]) : 0);
      Rng& rng = keys ? row_rng : dropout_rng_;
      for (Index j = 0; j < in_; ++j) mask_(i, j) = rng.uniform01() < p ? Scalar(0) : kept;
    }
  }

  // W += sign * s B A on the merged copies of A and B, in double and in row
  // blocks (so no out x in double matrix is ever held); `visit` sees each
  // weight before and after.
  template <class Visit>
  void apply_delta(int sign, Visit&& visit) {
    const Index r = rank(), block = 64;
    const RowMatrix<double> a = Eigen::Map<const Matrix>(merged_params_.data(), r, in_).template cast<double>();
    RowMatrix<double> b = Eigen::Map<const Matrix>(merged_params_.data() + r * in_, out_, r).template cast<double>();
    b *= double(sign) * scaling();
    RowMatrix<double> delta(block, in_);
    for (Index r0 = 0; r0 < out_; r0 += block) {
      const Index rows = std::min(block, out_ - r0);
      merge_plan_.run(false, false, rows, in_, r, 1.0, b.data() + r0 * r, r, a.data(), in_, 0.0, delta.data(), in_);
      for (Index i = 0; i < rows; ++i)
        for (Index j = 0; j < in_; ++j) {
          Scalar& w = weight_(r0 + i, j);
          const Scalar before = w;
          w = Scalar(double(before) + delta(i, j));
          visit((r0 + i) * in_ + j, before, w, double(sign) * delta(i, j));
        }
    }
  }

  Index in_ = 0, out_ = 0;
  LoraOptions options_;
  Matrix weight_;
  VectorType bias_;
  VectorType params_, grads_, merged_params_;
  Matrix output_, dropped_, mask_, hidden_, d_hidden_, grad_input_, scratch_, no_input_gradient_;
  detail::GemmPlan<Scalar> plans_[8];
  detail::GemmPlan<double> merge_plan_;
  Rng dropout_rng_;
  std::uint64_t seed_ = 0;
  std::vector<Index> restore_at_;  // weights whose merge lost bits, and their values before
  std::vector<Scalar> restore_value_;
  bool training_ = true;
  bool has_cache_ = false;
  bool masked_ = false;  // the last forward drew dropout masks
  bool merged_ = false;
};

using LoraLinear = LoraLinearT<float>;
using LoraLinearD = LoraLinearT<double>;

}  // namespace gea
