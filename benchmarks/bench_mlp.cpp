// MLP forward and training step at the GEA tokenizer encoder's shape
// {21, 4096, 4096, 4096, 1024}, gea against libtorch on the same weights.
//
// The torch side of gea's MLPs (the Linear stack with relu between layers on
// gea's weights) is in bench_torch.hpp.
#include <gea/nn/mlp.hpp>

#include <algorithm>
#include <cmath>
#include <vector>

#include "bench_models.hpp"
#include "bench_support.hpp"
#include "bench_torch.hpp"

#ifdef GEA_BENCH_HAVE_TORCH
#include <torch/torch.h>
#endif


namespace {

using gea::Index;
using gea_bench::encoder;
using gea_bench::kEncoder;
using gea_bench::kTrainFlopsFactor;


// A GEA-size case runs about one timed iteration, so each case makes one
// untimed call first (the torch cases' setup check is theirs): the first call
// at a batch size sizes the scratch and touches its pages.

void gea_forward(benchmark::State& state, Index batch) {
  const gea::Mlp& mlp = encoder();
  gea::Mlp::Workspace ws;
  const auto x = gea_bench::normal(batch, kEncoder.front(), 1);
  gea::RowMatrix<float> y(batch, kEncoder.back());
  mlp.predict_into(x, y, ws);
  for (auto _ : state) {
    mlp.predict_into(x, y, ws);
    benchmark::DoNotOptimize(y.data());
  }
  gea_bench::set_counters(state, batch, gea_bench::flops_per_sample(kEncoder));
}

void gea_train_step(benchmark::State& state, Index batch) {
  gea::Mlp& mlp = encoder();
  mlp.set_training(true);
  const auto x = gea_bench::normal(batch, kEncoder.front(), 1);
  const auto dy = gea_bench::normal(batch, kEncoder.back(), 2);
  const auto step = [&] {
    mlp.zero_grad();
    mlp.forward(x);
    return mlp.backward(dy).data();
  };
  step();
  for (auto _ : state) benchmark::DoNotOptimize(step());
  gea_bench::set_counters(state, batch, kTrainFlopsFactor * gea_bench::flops_per_sample(kEncoder));
}

#ifdef GEA_BENCH_HAVE_TORCH
const std::vector<torch::Tensor>& torch_encoder() {
  static const std::vector<torch::Tensor> layers = gea_bench::torch_layers(encoder(), false);
  return layers;
}

void torch_forward(benchmark::State& state, Index batch) {
  const auto x_g = gea_bench::normal(batch, kEncoder.front(), 1);
  const torch::Tensor x = gea_bench::to_torch(x_g);
  const auto& layers = torch_encoder();
  c10::InferenceMode guard;
  const gea::RowMatrix<float> ref = encoder().predict(x_g);
  gea_bench::check_agreement(state, gea_bench::torch_mlp(layers, x), ref.data(), ref.size(), 1e-4);
  for (auto _ : state) benchmark::DoNotOptimize(gea_bench::torch_mlp(layers, x).data_ptr());
  gea_bench::set_counters(state, batch, gea_bench::flops_per_sample(kEncoder));
}

// As gea's step: gradients zeroed in place and accumulated into, and the
// input gradient computed too.
void torch_train_step(benchmark::State& state, Index batch) {
  const auto x_g = gea_bench::normal(batch, kEncoder.front(), 1);
  const auto dy_g = gea_bench::normal(batch, kEncoder.back(), 2);
  const torch::Tensor x = gea_bench::to_torch(x_g).requires_grad_(true), dy = gea_bench::to_torch(dy_g);
  static std::vector<torch::Tensor> layers = gea_bench::torch_layers(encoder(), true);
  const auto step = [&] {
    for (torch::Tensor p : layers)
      if (p.grad().defined()) p.mutable_grad().zero_();
    if (x.grad().defined()) x.mutable_grad().zero_();
    gea_bench::torch_mlp(layers, x).backward(dy);
  };
  // Same weights, input and output gradient: the parameter gradients agree with gea's.
  step();
  gea::Mlp& mlp = encoder();
  mlp.set_training(true);
  mlp.zero_grad();
  mlp.forward(x_g);
  mlp.backward(dy_g);
  std::vector<torch::Tensor> grads;
  for (const auto& p : layers) grads.push_back(p.grad().reshape({-1}));
  gea_bench::check_agreement(state, torch::cat(grads), mlp.gradients().data(), mlp.num_parameters(), 1e-3);
  for (auto _ : state) {
    step();
    benchmark::DoNotOptimize(layers.front().grad().data_ptr());
  }
  gea_bench::set_counters(state, batch, kTrainFlopsFactor * gea_bench::flops_per_sample(kEncoder));
}
#endif

const bool registered = [] {
  gea_bench::add("mlp_forward", "gea", {1, 32, 256}, gea_forward);
#ifdef GEA_BENCH_HAVE_TORCH
  gea_bench::add("mlp_forward", "torch", {1, 32, 256}, torch_forward);
#endif
  gea_bench::add("mlp_train_step", "gea", {32, 256}, gea_train_step);
#ifdef GEA_BENCH_HAVE_TORCH
  gea_bench::add("mlp_train_step", "torch", {32, 256}, torch_train_step);
#endif
  return true;
}();

}  // namespace
