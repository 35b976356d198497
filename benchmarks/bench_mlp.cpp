// MLP forward (and a training step) at the GEA tokenizer encoder's shape
// {21, 4096, 4096, 4096, 1024}, gea against libtorch on the same weights.
#include <gea/mlp.hpp>

#include "bench_support.hpp"

#ifdef GEA_BENCH_HAVE_TORCH
#include <torch/torch.h>
#endif

namespace {

const std::vector<gea::Index> kEncoder = {21, 4096, 4096, 4096, 1024};

double flops_per_sample(const std::vector<gea::Index>& w) {
  double f = 0;
  for (std::size_t i = 0; i + 1 < w.size(); ++i) f += 2.0 * double(w[i]) * double(w[i + 1]);
  return f;
}

gea::Mlp& encoder() {
  static gea::Mlp mlp(kEncoder, gea::Activation::relu, 0);
  return mlp;
}

void BM_gea_mlp_forward(benchmark::State& state) {
  const gea::Index batch = state.range(0);
  gea::Mlp& mlp = encoder();
  mlp.set_training(false);
  const auto x = gea_bench::normal(batch, kEncoder.front(), 1);
  for (auto _ : state) benchmark::DoNotOptimize(mlp.forward(x).data());
  gea_bench::set_counters(state, batch, flops_per_sample(kEncoder));
}
BENCHMARK(BM_gea_mlp_forward)->Arg(1)->Arg(32)->Arg(256)->Unit(benchmark::kMillisecond)->UseRealTime();

// The const forward of a shared MLP with the caller's workspace (no input copy).
void BM_gea_mlp_forward_workspace(benchmark::State& state) {
  const gea::Index batch = state.range(0);
  const gea::Mlp& mlp = encoder();
  gea::Mlp::Workspace ws;
  const auto x = gea_bench::normal(batch, kEncoder.front(), 1);
  for (auto _ : state) benchmark::DoNotOptimize(mlp.forward(x, ws).data());
  gea_bench::set_counters(state, batch, flops_per_sample(kEncoder));
}
BENCHMARK(BM_gea_mlp_forward_workspace)->Arg(1)->Arg(32)->Arg(256)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_gea_mlp_train_step(benchmark::State& state) {
  const gea::Index batch = state.range(0);
  gea::Mlp& mlp = encoder();
  mlp.set_training(true);
  const auto x = gea_bench::normal(batch, kEncoder.front(), 1);
  const auto dy = gea_bench::normal(batch, kEncoder.back(), 2);
  for (auto _ : state) {
    mlp.zero_grad();
    mlp.forward(x);
    benchmark::DoNotOptimize(mlp.backward(dy).data());
  }
  gea_bench::set_counters(state, batch, 3 * flops_per_sample(kEncoder));
}
BENCHMARK(BM_gea_mlp_train_step)->Arg(32)->Arg(256)->Unit(benchmark::kMillisecond)->UseRealTime();

#ifdef GEA_BENCH_HAVE_TORCH
torch::nn::Sequential torch_encoder() {
  torch::nn::Sequential seq;
  const gea::Mlp& g = encoder();
  for (std::size_t i = 0; i + 1 < kEncoder.size(); ++i) {
    torch::nn::Linear lin(kEncoder[i], kEncoder[i + 1]);
    torch::NoGradGuard ng;
    const auto l = gea::Index(i);
    lin->weight.copy_(torch::from_blob(const_cast<float*>(g.weight(l).data()), {kEncoder[i + 1], kEncoder[i]}));
    lin->bias.copy_(torch::from_blob(const_cast<float*>(g.bias(l).data()), {kEncoder[i + 1]}));
    seq->push_back(lin);
    if (i + 2 < kEncoder.size()) seq->push_back(torch::nn::ReLU());
  }
  return seq;
}

// Args: batch, torch threads.
void BM_torch_mlp_forward(benchmark::State& state) {
  const gea::Index batch = state.range(0);
  torch::set_num_threads(int(state.range(1)));
  static torch::nn::Sequential seq = torch_encoder();
  auto x_g = gea_bench::normal(batch, kEncoder.front(), 1);
  const auto x = torch::from_blob(x_g.data(), {batch, kEncoder.front()}).clone();
  torch::NoGradGuard ng;
  // Same weights, same input: the outputs agree with gea's.
  const auto y = seq->forward(x).contiguous();
  gea::Mlp& mlp = encoder();
  mlp.set_training(false);
  const auto& ref = mlp.forward(x_g);
  const float err = (Eigen::Map<const gea::RowMatrix<float>>(y.data_ptr<float>(), batch, kEncoder.back()) - ref)
                        .cwiseAbs().maxCoeff() / std::max(1e-30f, ref.cwiseAbs().maxCoeff());
  if (err > 1e-4f) state.SkipWithError("torch and gea disagree");
  for (auto _ : state) benchmark::DoNotOptimize(seq->forward(x).data_ptr());
  gea_bench::set_counters(state, batch, flops_per_sample(kEncoder));
  state.counters["threads"] = double(state.range(1));
}
BENCHMARK(BM_torch_mlp_forward)
    ->ArgsProduct({{1, 32, 256}, {1, 2}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void BM_torch_mlp_train_step(benchmark::State& state) {
  const gea::Index batch = state.range(0);
  torch::set_num_threads(int(state.range(1)));
  static torch::nn::Sequential seq = torch_encoder();
  const auto x = torch::randn({batch, kEncoder.front()});
  const auto dy = torch::randn({batch, kEncoder.back()});
  for (auto _ : state) {
    seq->zero_grad();
    auto y = seq->forward(x);
    y.backward(dy);
    benchmark::DoNotOptimize(seq->parameters()[0].grad().data_ptr());
  }
  gea_bench::set_counters(state, batch, 3 * flops_per_sample(kEncoder));
  state.counters["threads"] = double(state.range(1));
}
BENCHMARK(BM_torch_mlp_train_step)
    ->ArgsProduct({{32, 256}, {1, 2}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
#endif

}  // namespace
