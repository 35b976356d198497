// gea/nn/mlp.hpp: a multi-layer perceptron with backprop, laid out like PyTorch.
//
// GEA's action tokenizer uses two of them (docs/paper.md, "Action tokenizer"):
// the encoder {21, 4096, 4096, 4096, 1024} and the decoder
// {1024, 4096, 4096, 4096, 21}, 4 Linear layers each; the RL value head is
// {in, 2048, 2048, 2048, 1}. The paper does not name the activation, so it is
// a parameter.
//
// Each Linear stores weight [out x in] row-major and bias [out], as
// torch.nn.Linear, inside one flat parameter buffer (weight then bias, layer
// after layer); gradients live in a second buffer of the same layout, made
// when training first needs it. A batch is N x features, one sample per row.
//
// forward(x) is the training pass: it keeps its activations for backward().
// Inference is const: predict(x) returns Y, predict_into(x, y, workspace)
// writes it into the caller's buffer with the scratch in the caller's
// workspace, so one MLP can serve several threads, each with its own.
// predict_into(x, y, workspace, executor) is the latency mode: the products
// run on an InferenceExecutor's own workers, or all in the calling thread
// (gea/threads.hpp), with the same numbers.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "gea/detail/gemm.hpp"
#include "gea/detail/enum_names.hpp"
#include "gea/detail/flat.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/random.hpp"
#include "gea/threads.hpp"

namespace gea {

/// The activation between layers (none after the last).
enum class Activation { identity, relu, gelu, gelu_tanh, silu, tanh };

template <>
struct enum_names<Activation> {
  static constexpr const char* type = "gea::Activation";
  static constexpr detail::EnumName<Activation> table[] = {
      {Activation::identity, "identity"}, {Activation::relu, "relu"}, {Activation::gelu, "gelu"},
      {Activation::gelu_tanh, "gelu_tanh"}, {Activation::silu, "silu"}, {Activation::tanh, "tanh"}
  };
};

namespace detail {

// Element-wise activation and its derivative, with torch's formulas: gelu is
// the erf form, gelu_tanh torch's approximate='tanh'; relu'(0) = 0 as autograd.
template <class Scalar>
void activate(Activation a, const Scalar* x, Scalar* y, Index n) {
  constexpr Scalar half(0.5), one(1);
  const Scalar inv_sqrt2 = Scalar(0.70710678118654752440);
  const Scalar k0 = Scalar(0.79788456080286535588), k1 = Scalar(0.044715);
  switch (a) {
    case Activation::identity:
      for (Index i = 0; i < n; ++i) y[i] = x[i];
      break;
    case Activation::relu:
      for (Index i = 0; i < n; ++i) y[i] = x[i] > Scalar(0) ? x[i] : Scalar(0);
      break;
    case Activation::gelu:
      for (Index i = 0; i < n; ++i) y[i] = half * x[i] * (one + std::erf(x[i] * inv_sqrt2));
      break;
    case Activation::gelu_tanh:
      for (Index i = 0; i < n; ++i) {
        const Scalar v = x[i];
        y[i] = half * v * (one + std::tanh(k0 * (v + k1 * v * v * v)));
      }
      break;
    case Activation::silu:
      for (Index i = 0; i < n; ++i) y[i] = x[i] / (one + std::exp(-x[i]));
      break;
    case Activation::tanh:
      for (Index i = 0; i < n; ++i) y[i] = std::tanh(x[i]);
      break;
  }
}

/// g[i] *= act'(x[i]) where y = act(x) (y is given so tanh need not recompute).
template <class Scalar>
void activate_backward(Activation a, const Scalar* x, const Scalar* y, Scalar* g, Index n) {
  constexpr Scalar half(0.5), one(1);
  const Scalar inv_sqrt2 = Scalar(0.70710678118654752440);
  const Scalar inv_sqrt_2pi = Scalar(0.39894228040143267794);
  const Scalar k0 = Scalar(0.79788456080286535588), k1 = Scalar(0.044715);
  switch (a) {
    case Activation::identity:
      break;
    case Activation::relu:
      for (Index i = 0; i < n; ++i)
        if (!(x[i] > Scalar(0))) g[i] = Scalar(0);
      break;
    case Activation::gelu:
      for (Index i = 0; i < n; ++i) {
        const Scalar v = x[i];
        const Scalar cdf = half * (one + std::erf(v * inv_sqrt2));
        const Scalar pdf = inv_sqrt_2pi * std::exp(-half * v * v);
        g[i] *= cdf + v * pdf;
      }
      break;
    case Activation::gelu_tanh:
      for (Index i = 0; i < n; ++i) {
        const Scalar v = x[i];
        const Scalar t = std::tanh(k0 * (v + k1 * v * v * v));
        const Scalar dinner = k0 * (one + Scalar(3) * k1 * v * v);
        g[i] *= half * (one + t) + half * v * (one - t * t) * dinner;
      }
      break;
    case Activation::silu:
      for (Index i = 0; i < n; ++i) {
        const Scalar s = one / (one + std::exp(-x[i]));
        g[i] *= s * (one + x[i] * (one - s));
      }
      break;
    case Activation::tanh:
      for (Index i = 0; i < n; ++i) g[i] *= one - y[i] * y[i];
      break;
  }
}

}  // namespace detail

/// A stack of Linear layers with one activation between them.
template <class Scalar>
class MlpT {
 public:
  using Matrix = RowMatrix<Scalar>;
  using VectorType = Vector<Scalar>;
  using WeightMap = Eigen::Map<Matrix>;
  using ConstWeightMap = Eigen::Map<const Matrix>;
  using BiasMap = Eigen::Map<VectorType>;
  using ConstBiasMap = Eigen::Map<const VectorType>;

  MlpT() = default;

  /// widths = {in, h1, ..., out}: widths.size() - 1 Linear layers. Weights are
  /// drawn as torch.nn.Linear draws them (uniform in +-1/sqrt(in)) from `seed`.
  explicit MlpT(std::vector<Index> widths, Activation activation = Activation::relu,
                std::uint64_t seed = 0)
      : MlpT(std::move(widths), activation, seed, true) {}

  /// The same shape with every parameter 0: for weights that are loaded next,
  /// so that no random initialisation is paid for and then overwritten.
  static MlpT zeros(std::vector<Index> widths, Activation activation = Activation::relu) {
    return MlpT(std::move(widths), activation, 0, false);
  }

  /// Scratch of one forward pass: each layer's pre-activation and activation
  /// and its product's GEMM plan. A caller that owns one per thread can run
  /// the const forward() of one shared MLP from several threads at once.
  class Workspace {
    friend class MlpT;
    std::vector<Matrix> pre, act;
    std::vector<detail::GemmPlan<Scalar>> plans;
  };

 private:
  MlpT(std::vector<Index> widths, Activation activation, std::uint64_t seed, bool init)
      : widths_(std::move(widths)), activation_(activation) {
    if (widths_.size() < 2)
      detail::fail<shape_error>("gea::Mlp::Mlp(): need at least {in, out} widths, got ",
                                widths_.size());
    for (std::size_t i = 0; i < widths_.size(); ++i)
      if (widths_[i] <= 0)
        detail::fail<shape_error>("gea::Mlp::Mlp(): width ", i, " must be positive, got ",
                                  widths_[i]);
    offsets_.resize(widths_.size());
    Index total = 0;
    for (Index l = 0; l < num_layers(); ++l) {
      offsets_[l] = total;
      total += widths_[l + 1] * widths_[l] + widths_[l + 1];
    }
    offsets_.back() = total;
    params_ = VectorType::Zero(total);
    delta_.resize(num_layers());
    plans_.resize(2 * num_layers());
    if (init) reset_parameters(seed);
  }

 public:
  Index num_layers() const { return widths_.empty() ? 0 : static_cast<Index>(widths_.size()) - 1; }
  const std::vector<Index>& widths() const { return widths_; }
  Index in_features() const { return widths_.empty() ? 0 : widths_.front(); }
  Index out_features() const { return widths_.empty() ? 0 : widths_.back(); }
  Activation activation() const { return activation_; }

  /// All parameters, flat: layer 0 weight [out x in] row-major, layer 0 bias, layer 1 ...
  VectorType& parameters() { return params_; }
  const VectorType& parameters() const { return params_; }
  /// Gradients, same layout as parameters(). The buffer is allocated (zero)
  /// when training first needs it: an MLP used only for inference holds none,
  /// and the const overload returns an empty vector until then.
  VectorType& gradients() { return grads(); }
  const VectorType& gradients() const { return grads_; }
  Index num_parameters() const { return params_.size(); }

  /// Offsets of layer l's weight and bias inside the flat buffers.
  Index weight_offset(Index l) const { return offsets_[check_layer(l)]; }
  Index bias_offset(Index l) const { return offsets_[check_layer(l)] + widths_[l + 1] * widths_[l]; }

  WeightMap weight(Index l) { return {params_.data() + weight_offset(l), widths_[l + 1], widths_[l]}; }
  ConstWeightMap weight(Index l) const {
    return {params_.data() + weight_offset(l), widths_[l + 1], widths_[l]};
  }
  BiasMap bias(Index l) { return {params_.data() + bias_offset(l), widths_[l + 1]}; }
  ConstBiasMap bias(Index l) const { return {params_.data() + bias_offset(l), widths_[l + 1]}; }
  WeightMap weight_grad(Index l) { return {grads().data() + weight_offset(l), widths_[l + 1], widths_[l]}; }
  BiasMap bias_grad(Index l) { return {grads().data() + bias_offset(l), widths_[l + 1]}; }

  /// torch.nn.Linear's default init: weight and bias uniform in +-1/sqrt(in).
  void reset_parameters(std::uint64_t seed) {
    Rng rng(seed);
    for (Index l = 0; l < num_layers(); ++l) {
      const double bound = 1.0 / std::sqrt(static_cast<double>(widths_[l]));
      Scalar* p = params_.data() + offsets_[l];
      const Index n = widths_[l + 1] * widths_[l] + widths_[l + 1];
      for (Index i = 0; i < n; ++i) p[i] = static_cast<Scalar>(rng.uniform(-bound, bound));
    }
    has_cache_ = false;
  }

  /// In training mode forward() keeps what backward() needs (the default).
  void set_training(bool on) {
    training_ = on;
    if (!on) has_cache_ = false;
  }
  bool training() const { return training_; }

  void zero_grad() {
    VectorType& g = grads();
    detail::set_zero(g.data(), g.size());  // a memory-bound pass: over gea's pool
  }

  /// Y = MLP(X) for X of N x in_features(). Keeps what backward() needs (in
  /// training mode). The returned reference stays valid until the next
  /// forward(). After the first call at a batch size, nothing is allocated.
  const Matrix& forward(const Eigen::Ref<const Matrix>& x) {
    static constexpr const char* where = "gea::Mlp::forward()";
    check_input(x, where);
    input_.resize(x.rows(), in_features());
    input_ = x;
    run(input_.data(), in_features(), input_.rows(), own_);
    has_cache_ = training_;
    return own_.pre.back();
  }

  /// Y = MLP(X), the same numbers as forward(), for inference: const, so
  /// threads can share one MLP.
  Matrix predict(const Eigen::Ref<const Matrix>& x) const {
    Workspace ws;
    Matrix y(x.rows(), out_features());
    predict_into(x, y, ws);
    return y;
  }

  /// predict() into `y` (N x out_features()) with the scratch in `ws`:
  /// threads that each own a workspace can share one MLP. Allocation-free
  /// after the first call at a batch size.
  void predict_into(const Eigen::Ref<const Matrix>& x, Eigen::Ref<Matrix> y, Workspace& ws) const {
    static constexpr const char* where = "gea::Mlp::predict_into()";
    check_input(x, where);
    detail::require_shape(y, x.rows(), out_features(), where, "output");
    run(x.data(), x.outerStride(), x.rows(), ws, 0, &y);
  }

  /// predict_into() with the products on `executor` (the latency mode,
  /// gea/threads.hpp): the same numbers, bit for bit.
  void predict_into(const Eigen::Ref<const Matrix>& x, Eigen::Ref<Matrix> y, Workspace& ws,
                    const InferenceExecutor& executor) const {
    const auto scope = executor.scope();
    predict_into(x, y, ws);
  }

  /// Layers [first, num_layers()) on X, the activated input of layer `first`
  /// (N x widths()[first]), into `y`: for a caller that ran the earlier layers
  /// its own way. predict_from_into(0, x, y, ws) is predict_into(x, y, ws).
  void predict_from_into(Index first, const Eigen::Ref<const Matrix>& x, Eigen::Ref<Matrix> y,
                         Workspace& ws) const {
    static constexpr const char* where = "gea::Mlp::predict_from_into()";
    if (num_layers() == 0) detail::fail<logic_error>(where, ": the MLP has no layers");
    if (first < 0 || first >= num_layers())
      detail::fail<value_error>(where, ": first layer ", first, " is outside [0, ", num_layers(), ")");
    detail::require_cols(x, widths_[std::size_t(first)], where, "input");
    detail::require_shape(y, x.rows(), out_features(), where, "output");
    run(x.data(), x.outerStride(), x.rows(), ws, first, &y);
  }

  /// Given dL/dY for the last training-mode forward(), accumulates parameter
  /// gradients into gradients() and returns dL/dX (valid until the next call).
  const Matrix& backward(const Eigen::Ref<const Matrix>& dy) {
    static constexpr const char* where = "gea::Mlp::backward()";
    if (!has_cache_)
      detail::fail<logic_error>(where, ": call forward() in training mode first");
    const Index n = input_.rows();
    detail::require_shape(dy, n, out_features(), where, "output gradient");
    grads();
    const Index last = num_layers() - 1;
    delta_[last].resize(n, out_features());
    delta_[last] = dy;
    for (Index l = last; l >= 0; --l) {
      const Matrix& g = delta_[l];
      const Matrix& in = l == 0 ? input_ : own_.act[l - 1];
      const Index out_w = widths_[l + 1], in_w = widths_[l];
      // dW += g^T in, db += column sums of g
      plans_[2 * l].template run<true, false>(out_w, in_w, n, Scalar(1), g.data(), out_w, in.data(), in_w,
                                              Scalar(1), weight_grad(l).data(), in_w);
      bias_grad(l).transpose() += g.colwise().sum();
      // dIn = g W
      Matrix& d_in = l == 0 ? grad_input_ : delta_[l - 1];
      d_in.resize(n, in_w);
      plans_[2 * l + 1].template run<false, false>(n, in_w, out_w, Scalar(1), g.data(), out_w,
                                                   weight(l).data(), in_w, Scalar(0), d_in.data(), in_w);
      if (l > 0)
        detail::activate_backward(activation_, own_.pre[l - 1].data(), own_.act[l - 1].data(),
                                  d_in.data(), d_in.size());
    }
    return grad_input_;
  }

 private:
  // The gradient buffer, made on first use. A buffer a caller resized is an error.
  VectorType& grads() {
    if (grads_.size() == 0) grads_ = VectorType::Zero(params_.size());
    if (grads_.size() != params_.size())
      detail::fail<shape_error>("gea::Mlp: the gradient buffer must hold ", params_.size(),
                                " values, got ", grads_.size());
    return grads_;
  }

  void check_input(const Eigen::Ref<const Matrix>& x, const char* where) const {
    if (num_layers() == 0) detail::fail<logic_error>(where, ": the MLP has no layers");
    detail::require_cols(x, in_features(), where, "input");
  }

  // Layers [first, L) on n rows at x (row stride ldx), into ws; returns the
  // output, which is `out` when given (the last layer's product lands there).
  const Scalar* run(const Scalar* x, Index ldx, Index n, Workspace& ws, Index first = 0,
                    Eigen::Ref<Matrix>* out = nullptr) const {
    const Index L = num_layers();
    if (Index(ws.pre.size()) != L) {
      ws.pre.resize(std::size_t(L));
      ws.act.resize(std::size_t(L));
      ws.plans.resize(std::size_t(L));
    }
    const Scalar* in = x;
    Index ld = ldx;
    for (Index l = first; l < L; ++l) {
      const bool last = l + 1 == L;
      Matrix& pre = ws.pre[std::size_t(l)];
      if (!(last && out)) pre.resize(n, widths_[l + 1]);
      Scalar* dst = last && out ? out->data() : pre.data();
      const Index ldd = last && out ? out->outerStride() : widths_[l + 1];
      // pre = in * W^T + b: one GEMM on row-major buffers.
      for (Index r = 0; r < n; ++r)
        Eigen::Map<Vector<Scalar>>(dst + r * ldd, widths_[l + 1]) = bias(l);
      ws.plans[std::size_t(l)].template run<false, true>(n, widths_[l + 1], widths_[l], Scalar(1), in,
                                                         ld, weight(l).data(), widths_[l], Scalar(1), dst, ldd);
      if (last) return dst;
      Matrix& act = ws.act[std::size_t(l)];
      act.resize(n, widths_[l + 1]);
      detail::activate(activation_, pre.data(), act.data(), pre.size());
      in = act.data();
      ld = widths_[l + 1];
    }
    return nullptr;
  }

  Index check_layer(Index l) const {
    if (l < 0 || l >= num_layers())
      detail::fail<value_error>("gea::Mlp: layer ", l, " is outside [0, ", num_layers(), ")");
    return l;
  }

  std::vector<Index> widths_;
  std::vector<Index> offsets_;
  Activation activation_ = Activation::relu;
  VectorType params_, grads_;
  Matrix input_, grad_input_;
  Workspace own_;  // forward()'s scratch, kept for backward()
  std::vector<Matrix> delta_;
  std::vector<detail::GemmPlan<Scalar>> plans_;
  bool training_ = true;
  bool has_cache_ = false;
};

using Mlp = MlpT<float>;
using MlpD = MlpT<double>;

}  // namespace gea
