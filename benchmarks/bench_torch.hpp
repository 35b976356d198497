// The torch side of gea's benchmarks: gea's MLPs as a Linear stack on the
// same weights, copies into tensors and the agreement checks of the setups.
#pragma once

#include <gea/nn/mlp.hpp>

#include <algorithm>
#include <cmath>
#include <vector>

#include "bench_support.hpp"

#ifdef GEA_BENCH_HAVE_TORCH
#include <torch/torch.h>
#endif

namespace gea_bench {

/// Multiply-adds x 2 of one sample through Linear layers of these widths.
inline double flops_per_sample(const std::vector<gea::Index>& widths) {
  double f = 0;
  for (std::size_t i = 0; i + 1 < widths.size(); ++i) f += 2.0 * double(widths[i]) * double(widths[i + 1]);
  return f;
}

#ifdef GEA_BENCH_HAVE_TORCH

/// A copy of a row-major matrix as a torch tensor.
inline torch::Tensor to_torch(const Eigen::Ref<const gea::RowMatrix<float>>& m) {
  return torch::from_blob(const_cast<float*>(m.data()), {m.rows(), m.cols()},
                          {m.outerStride(), 1}, torch::kFloat32)
      .clone();
}

/// gea's layers as torch tensors: weight 0, bias 0, weight 1, ... in gea's
/// flat order, so that the flattened gradients line up with gradients().
inline std::vector<torch::Tensor> torch_layers(const gea::Mlp& mlp, bool requires_grad) {
  std::vector<torch::Tensor> layers;
  for (gea::Index l = 0; l < mlp.num_layers(); ++l) {
    layers.push_back(to_torch(mlp.weight(l)).requires_grad_(requires_grad));
    layers.push_back(to_torch(mlp.bias(l).transpose()).reshape({-1}).requires_grad_(requires_grad));
  }
  return layers;
}

/// torch.nn.Linear after Linear on `layers`, relu between them (gea's
/// Activation::relu, the tokenizer's activation).
inline torch::Tensor torch_mlp(const std::vector<torch::Tensor>& layers, torch::Tensor x) {
  for (std::size_t i = 0; i < layers.size(); i += 2) {
    x = torch::nn::functional::linear(x, layers[i], layers[i + 1]);
    if (i + 2 < layers.size()) x = torch::relu(x);
  }
  return x;
}

/// max |a - b| / max |b| over n values, a torch tensor against gea's buffer.
inline double relative_error(const torch::Tensor& a, const float* b, std::int64_t n) {
  const torch::Tensor dense = a.contiguous().to(torch::kFloat32).reshape({-1});
  if (dense.numel() != n) return INFINITY;
  const Eigen::Map<const Eigen::VectorXf> x(dense.data_ptr<float>(), n), y(b, n);
  return double((x - y).cwiseAbs().maxCoeff()) / std::max(1e-30, double(y.cwiseAbs().maxCoeff()));
}

/// Sets the counter rel_err to relative_error(a, b, n); past `tolerance` the case fails.
inline bool check_agreement(benchmark::State& state, const torch::Tensor& a, const float* b, std::int64_t n,
                     double tolerance) {
  const double err = relative_error(a, b, n);
  state.counters["rel_err"] = err;
  if (err <= tolerance) return true;
  state.SkipWithError("torch and gea disagree beyond the tolerance (see rel_err)");
  return false;
}
#endif

}  // namespace gea_bench
