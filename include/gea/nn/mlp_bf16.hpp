// gea/nn/mlp_bf16.hpp: gea::MlpBf16, an inference copy of a gea::Mlp whose Linear
// weights are stored as bfloat16.
//
// This is gea's option, not something the paper states: GEA's action decoder
// {1024, 4096, 4096, 4096, 21} (gea/nn/mlp.hpp) at batch 1 is a chain of
// matrix-vector products whose time is its weight bytes (151 MB in float32)
// over memory bandwidth, and bfloat16 halves those bytes. Only the weights
// are rounded (to nearest even, as torch's Tensor.bfloat16()); biases,
// activations and every sum stay float32, so the outputs differ from the
// float32 MLP by the weight rounding alone (relative 2^-8 at most per
// weight: bfloat16 keeps 8 significant bits) plus float summation order. The
// kernel and its summation order are in gea/detail/bf16.hpp;
// gea/tokenizer/decoder_bf16.hpp decodes action tokens through such a decoder.
// predict_into(x, y, workspace, executor) is the latency mode
// (gea/threads.hpp), with the same numbers.
//
// Opt-in (gea's option): MlpBf16Options{Bf16Activations::round} also rounds
// each layer's input to bfloat16 (to nearest even) and multiplies the two
// bfloat16 operands with AVX512-BF16's vdpbf16ps where the processor has it
// (twice the float32 multiply-add's rate; a portable path otherwise, same
// bits but for subnormals), sums, bias and activation in float32, as
// oneDNN's bf16 inner product does. The outputs then also carry each input's
// rounding (relative 2^-9 per value); docs/tokenizer.md gives the measured
// difference from float32 at GEA's decoder size.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cstdint>
#include <vector>

#include "gea/detail/bf16.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/nn/mlp.hpp"
#include "gea/threads.hpp"

namespace gea {

/// What MlpBf16 rounds besides the weights (gea's option): `keep` leaves
/// every layer's input float32 (the default), `round` rounds it to bfloat16.
enum class Bf16Activations { keep, round };

/// MlpBf16's construction options.
struct MlpBf16Options {
  Bf16Activations activations = Bf16Activations::keep;
};

/// A float32 MLP's layers with bfloat16 weights, for inference: const, so one
/// copy serves several threads, each with its own Workspace.
class MlpBf16 {
 public:
  using Matrix = RowMatrix<float>;

  /// Scratch of one forward pass, owned by the caller: the input and each
  /// hidden layer's output, rows padded to the kernel's multiple of 16 (and,
  /// with rounded activations, the current layer's input as bfloat16).
  class Workspace {
    friend class MlpBf16;
    Matrix input;
    std::vector<Matrix> hidden;
    std::vector<std::uint16_t> rounded;
  };

  MlpBf16() = default;

  /// Rounds every weight of `mlp` to bfloat16; copies the biases, widths and
  /// activation. `options` chooses whether predict() rounds the activations.
  explicit MlpBf16(const Mlp& mlp, MlpBf16Options options = {})
      : widths_(mlp.widths()), activation_(mlp.activation()), options_(checked(options)) {
    const Index L = num_layers();
    w_offsets_.resize(std::size_t(L));
    Index total = 0;
    for (Index l = 0; l < L; ++l) {
      w_offsets_[std::size_t(l)] = total;
      total += widths_[l + 1] * stride(l);
    }
    weights_.assign(std::size_t(total), 0);  // the row padding stays 0
    biases_.resize(std::size_t(L));
    for (Index l = 0; l < L; ++l) {
      const auto w = mlp.weight(l);
      std::uint16_t* dst = weights_.data() + w_offsets_[std::size_t(l)];
      for (Index o = 0; o < w.rows(); ++o)
        for (Index i = 0; i < w.cols(); ++i) dst[o * stride(l) + i] = detail::bf16::round(w(o, i));
      biases_[std::size_t(l)] = mlp.bias(l);
    }
  }

  Index num_layers() const { return widths_.empty() ? 0 : static_cast<Index>(widths_.size()) - 1; }
  const std::vector<Index>& widths() const { return widths_; }
  Index in_features() const { return widths_.empty() ? 0 : widths_.front(); }
  Index out_features() const { return widths_.empty() ? 0 : widths_.back(); }
  Activation activation() const { return activation_; }
  const MlpBf16Options& options() const { return options_; }

  /// Bytes of bfloat16 weights held, the zero padding of each row to a
  /// multiple of 16 included (none when every input width is one; 32 with
  /// rounded activations).
  std::size_t bytes() const { return weights_.size() * sizeof(std::uint16_t); }

  /// Layer l's weight [out x in] as the float32 values its bfloat16 hold.
  Matrix weight(Index l) const {
    check_layer(l);
    Matrix w(widths_[l + 1], widths_[l]);
    const std::uint16_t* src = weights_.data() + w_offsets_[std::size_t(l)];
    for (Index o = 0; o < w.rows(); ++o)
      for (Index i = 0; i < w.cols(); ++i) w(o, i) = detail::bf16::widen(src[o * stride(l) + i]);
    return w;
  }
  const Vector<float>& bias(Index l) const { return biases_[std::size_t(check_layer(l))]; }

  /// Y = MLP(X) for X of N x in_features().
  Matrix predict(const Eigen::Ref<const Matrix>& x) const {
    Workspace ws;
    Matrix y(x.rows(), out_features());
    predict_into(x, y, ws);
    return y;
  }

  /// predict() into `y` (N x out_features()) with the scratch in `ws`; the
  /// last layer writes straight into `y`. Allocation-free after the first call
  /// at a batch size.
  void predict_into(const Eigen::Ref<const Matrix>& x, Eigen::Ref<Matrix> y, Workspace& ws) const {
    static constexpr const char* where = "gea::MlpBf16::predict_into()";
    if (num_layers() == 0) detail::fail<logic_error>(where, ": the MLP has no layers");
    detail::require_cols(x, in_features(), where, "input");
    detail::require_shape(y, x.rows(), out_features(), where, "output");
    if (options_.activations == Bf16Activations::round) return predict_rounded(x, y, ws);
    const Index n = x.rows(), L = num_layers();
    const float* in = x.data();
    Index ld = x.outerStride();
    if (stride(0) != in_features()) {  // the kernel reads whole padded rows
      resize_zero(ws.input, n, stride(0));
      ws.input.leftCols(in_features()) = x;
      in = ws.input.data();
      ld = stride(0);
    }
    if (Index(ws.hidden.size()) != L - 1) ws.hidden.resize(std::size_t(L - 1));
    for (Index l = 0; l < L; ++l) {
      const Index out = widths_[l + 1];
      if (l + 1 == L) {
        detail::bf16::linear({weights_.data() + w_offsets_[std::size_t(l)], stride(l),
                              biases_[std::size_t(l)].data(), out, stride(l), in, ld, n, y.data(),
                              y.outerStride()});
        break;
      }
      Matrix& h = ws.hidden[std::size_t(l)];
      resize_zero(h, n, stride(l + 1));
      detail::bf16::linear({weights_.data() + w_offsets_[std::size_t(l)], stride(l),
                            biases_[std::size_t(l)].data(), out, stride(l), in, ld, n, h.data(), h.cols()});
      for (Index r = 0; r < n; ++r) detail::activate(activation_, h.row(r).data(), h.row(r).data(), out);
      in = h.data();
      ld = h.cols();
    }
  }

  /// predict_into() with the products on `executor` (the latency mode,
  /// gea/threads.hpp): the same numbers, bit for bit.
  void predict_into(const Eigen::Ref<const Matrix>& x, Eigen::Ref<Matrix> y, Workspace& ws,
                    const InferenceExecutor& executor) const {
    const auto scope = executor.scope();
    predict_into(x, y, ws);
  }

 private:
  // predict_into() with every layer's input rounded to bfloat16.
  void predict_rounded(const Eigen::Ref<const Matrix>& x, Eigen::Ref<Matrix> y, Workspace& ws) const {
    const Index n = x.rows(), L = num_layers();
    Index widest = 0;
    for (Index l = 0; l < L; ++l) widest = std::max(widest, stride(l));
    if (ws.rounded.size() < std::size_t(n * widest)) ws.rounded.resize(std::size_t(n * widest));
    if (Index(ws.hidden.size()) != L - 1) ws.hidden.resize(std::size_t(L - 1));
    const float* in = x.data();
    Index ld = x.outerStride();
    for (Index l = 0; l < L; ++l) {
      const Index out = widths_[l + 1];
      detail::bf16::round_rows(in, ld, n, widths_[l], ws.rounded.data(), stride(l));
      const detail::bf16::RoundedLinear p{weights_.data() + w_offsets_[std::size_t(l)], stride(l),
                                          biases_[std::size_t(l)].data(), out, stride(l), ws.rounded.data(),
                                          stride(l), n, y.data(), y.outerStride()};
      if (l + 1 == L) {
        detail::bf16::linear_rounded(p);
        break;
      }
      Matrix& h = ws.hidden[std::size_t(l)];
      if (h.rows() != n || h.cols() != out) h.resize(n, out);
      detail::bf16::RoundedLinear ph = p;
      ph.y = h.data();
      ph.ldy = out;
      detail::bf16::linear_rounded(ph);
      for (Index r = 0; r < n; ++r) detail::activate(activation_, h.row(r).data(), h.row(r).data(), out);
      in = h.data();
      ld = out;
    }
  }

  // Row length of layer l's stored weight and of its input rows.
  Index stride(Index l) const {
    return options_.activations == Bf16Activations::round ? detail::bf16::padded_pairs(widths_[l])
                                                          : detail::bf16::padded(widths_[l]);
  }

  static MlpBf16Options checked(MlpBf16Options o) {
    if (o.activations != Bf16Activations::keep && o.activations != Bf16Activations::round)
      detail::fail<value_error>("gea::MlpBf16::MlpBf16(): options.activations is ", int(o.activations),
                                ", expected Bf16Activations::keep or Bf16Activations::round");
    return o;
  }

  // Padding columns are never written after this, so they stay 0.
  static void resize_zero(Matrix& m, Index rows, Index cols) {
    if (m.rows() != rows || m.cols() != cols) m.setZero(rows, cols);
  }

  Index check_layer(Index l) const {
    if (l < 0 || l >= num_layers())
      detail::fail<value_error>("gea::MlpBf16: layer ", l, " is outside [0, ", num_layers(), ")");
    return l;
  }

  std::vector<Index> widths_;
  Activation activation_ = Activation::relu;
  MlpBf16Options options_;
  std::vector<std::uint16_t> weights_;  // layer after layer, rows padded to stride(l)
  std::vector<Index> w_offsets_;
  std::vector<Vector<float>> biases_;
};

}  // namespace gea
