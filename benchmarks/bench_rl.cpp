// The RL stage's hot paths: a LoRA layer's forward + backward at GEA's
// r = 128 on a 4096 x 4096 Linear, and the token policy head (masked
// log-softmax, log-prob, entropy and their gradient) over a vocabulary slice,
// each against libtorch doing the same work when GEA_BENCH_HAVE_TORCH.
// gea runs on one thread; torch's thread count is the benchmark argument and
// is set explicitly before each run.
#include <gea/rl/lora.hpp>
#include <gea/rl/token_head.hpp>

#include "bench_support.hpp"

#ifdef GEA_BENCH_HAVE_TORCH
#include <torch/torch.h>
#endif

namespace {

using Matrix = gea::RowMatrix<float>;

constexpr gea::Index kIn = 4096, kOut = 4096, kRank = 128;

Matrix random_matrix(gea::Index rows, gea::Index cols, std::uint64_t seed, float scale) {
  return gea_bench::normal(rows, cols, seed) * scale;
}

// Per sample. forward: x W^T, x A^T, h B^T; backward: dB, dH, dA, dY W, dH A.
constexpr double kLoraFlops = 2.0 * (2.0 * kIn * kOut + 3.0 * kRank * (kIn + kOut));

gea::LoraLinear& lora_layer() {
  static gea::LoraLinear layer = [] {
    gea::LoraLinear l(kIn, kOut, {kRank, 32.0, 0.1}, 1);
    l.weight() = random_matrix(kOut, kIn, 2, 0.015f);
    l.lora_b() = random_matrix(kOut, kRank, 3, 0.01f);
    return l;
  }();
  return layer;
}

void BM_LoraForwardBackward_gea(benchmark::State& state) {
  const gea::Index n = state.range(0);
  gea::LoraLinear& layer = lora_layer();
  layer.set_training(true);
  const Matrix x = random_matrix(n, kIn, 4, 1.0f), dy = random_matrix(n, kOut, 5, 1.0f);
  for (auto _ : state) {
    layer.zero_grad();
    benchmark::DoNotOptimize(layer.forward(x).data());
    benchmark::DoNotOptimize(layer.backward(dy).data());
  }
  gea_bench::set_counters(state, n, kLoraFlops);
  state.counters["threads"] = 1;
}
BENCHMARK(BM_LoraForwardBackward_gea)->Arg(1)->Arg(32)->Arg(256)->Unit(benchmark::kMillisecond)->UseRealTime();

// The token head over GEA's action-token slice: N positions x 512 logits (ids
// 30000..30511), all allowed; or the whole Qwen2 vocabulary (151,936 logits)
// with a list of 70 allowed ids (LangR's skills as single tokens).
struct HeadCase {
  gea::Index vocab, allowed;
};
HeadCase head_case(int which) { return which == 0 ? HeadCase{512, 512} : HeadCase{151936, 70}; }

std::vector<std::int32_t> listed_ids(const HeadCase& c) {
  std::vector<std::int32_t> ids;
  for (gea::Index k = 0; k < c.allowed; ++k) ids.push_back(std::int32_t(k * (c.vocab / c.allowed) + 7));
  return ids;
}

void BM_TokenHead_gea(benchmark::State& state) {
  const HeadCase c = head_case(int(state.range(0)));
  const gea::Index n = state.range(1);
  gea::AllowedTokens allowed;
  std::vector<std::int32_t> ids;
  if (c.allowed == c.vocab) {
    allowed.add_range(30000, 30000 + std::int32_t(c.vocab));
    for (gea::Index k = 0; k < c.vocab; ++k) ids.push_back(30000 + std::int32_t(k));
  } else {
    ids = listed_ids(c);
    allowed.add(ids);
  }
  gea::TokenPolicyHead head(c.allowed == c.vocab ? 30000 : 0);
  const Matrix logits = random_matrix(n, c.vocab, 6, 2.0f);
  gea::IdVector taken(n);
  for (gea::Index i = 0; i < n; ++i) taken(i) = ids[std::size_t(i * 37) % ids.size()];
  const gea::Vector<float> d_lp = gea::Vector<float>::Constant(n, -0.5f), d_h = gea::Vector<float>::Constant(n, -0.01f);
  Matrix d_logits(n, c.vocab);
  for (auto _ : state) {
    head.evaluate(logits, allowed, 0, taken);
    d_logits.setZero();
    head.add_gradient(d_lp, d_h, d_logits);
    benchmark::DoNotOptimize(d_logits.data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(std::int64_t(state.iterations()) * n);
  state.counters["threads"] = 1;
}
BENCHMARK(BM_TokenHead_gea)
    ->Args({0, 64})
    ->Args({0, 1024})
    ->Args({1, 64})
    ->ArgNames({"vocab_case", "rows"})
    ->Unit(benchmark::kMicrosecond)
    ->UseRealTime();

#ifdef GEA_BENCH_HAVE_TORCH

template <class Derived>
torch::Tensor to_torch(const Eigen::MatrixBase<Derived>& m) {
  const Matrix dense = m;
  return torch::from_blob(const_cast<float*>(dense.data()), {dense.rows(), dense.cols()}, torch::kFloat32).clone();
}

// Args: batch, torch threads.
void BM_LoraForwardBackward_torch(benchmark::State& state) {
  const gea::Index n = state.range(0);
  const int threads = int(state.range(1));
  torch::set_num_threads(threads);
  gea::LoraLinear& layer = lora_layer();
  const torch::Tensor w = to_torch(layer.weight());
  const torch::Tensor b = to_torch(layer.bias()).reshape({kOut});
  torch::Tensor a = to_torch(layer.lora_a()).requires_grad_(true);
  torch::Tensor bb = to_torch(layer.lora_b()).requires_grad_(true);
  const Matrix x_g = random_matrix(n, kIn, 4, 1.0f);
  torch::Tensor x = to_torch(x_g).requires_grad_(true);
  const torch::Tensor dy = to_torch(random_matrix(n, kOut, 5, 1.0f));
  const double s = layer.scaling();
  auto forward = [&](double dropout) {
    const torch::Tensor h = torch::nn::functional::linear(torch::dropout(x, dropout, dropout > 0), a);
    return torch::nn::functional::linear(x, w, b) + s * torch::nn::functional::linear(h, bb);
  };
  {  // Without dropout both compute the same layer.
    torch::NoGradGuard ng;
    const torch::Tensor y = forward(0.0).contiguous();
    layer.set_training(false);
    const Matrix& ref = layer.forward(x_g);
    const float err = (Eigen::Map<const Matrix>(y.data_ptr<float>(), n, kOut) - ref).cwiseAbs().maxCoeff() /
                      std::max(1e-30f, ref.cwiseAbs().maxCoeff());
    if (err > 1e-4f) state.SkipWithError("torch and gea disagree");
  }
  for (auto _ : state) {
    a.mutable_grad() = torch::Tensor();
    bb.mutable_grad() = torch::Tensor();
    x.mutable_grad() = torch::Tensor();
    forward(0.1).backward(dy);
    benchmark::DoNotOptimize(x.grad().data_ptr());
  }
  gea_bench::set_counters(state, n, kLoraFlops);
  state.counters["threads"] = threads;
}
BENCHMARK(BM_LoraForwardBackward_torch)
    ->ArgsProduct({{1, 32, 256}, {1, 2}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void BM_TokenHead_torch(benchmark::State& state) {
  const HeadCase c = head_case(int(state.range(0)));
  const gea::Index n = state.range(1);
  const int threads = int(state.range(2));
  torch::set_num_threads(threads);
  torch::Tensor mask = torch::zeros({1, c.vocab}, torch::kBool);
  std::vector<std::int64_t> cols;
  if (c.allowed == c.vocab) {
    mask.fill_(true);
    for (gea::Index k = 0; k < c.vocab; ++k) cols.push_back(k);
  } else {
    for (auto id : listed_ids(c)) {
      mask[0][id] = true;
      cols.push_back(id);
    }
  }
  mask = mask.expand({n, c.vocab}).contiguous();
  std::vector<std::int64_t> taken(static_cast<std::size_t>(n));
  for (gea::Index i = 0; i < n; ++i) taken[std::size_t(i)] = cols[std::size_t(i * 37) % cols.size()];
  const torch::Tensor taken_t = torch::tensor(taken).reshape({n, 1});
  torch::Tensor logits = to_torch(random_matrix(n, c.vocab, 6, 2.0f)).requires_grad_(true);
  for (auto _ : state) {
    logits.mutable_grad() = torch::Tensor();
    const torch::Tensor logp = torch::log_softmax(logits.masked_fill(~mask, -INFINITY), -1);
    const torch::Tensor lp = logp.gather(1, taken_t).squeeze(1);
    const torch::Tensor entropy = -(logp.exp() * logp.masked_fill(~mask, 0.0)).sum(-1);
    const torch::Tensor loss = -0.5 * lp.sum() - 0.01 * entropy.sum();
    loss.backward();
    benchmark::DoNotOptimize(logits.grad().data_ptr());
  }
  state.SetItemsProcessed(std::int64_t(state.iterations()) * n);
  state.counters["threads"] = threads;
}
BENCHMARK(BM_TokenHead_torch)
    ->ArgsProduct({{0}, {64, 1024}, {1, 2}})
    ->ArgsProduct({{1}, {64}, {1, 2}})
    ->ArgNames({"vocab_case", "rows", "torch_threads"})
    ->Unit(benchmark::kMicrosecond)
    ->UseRealTime();

#endif  // GEA_BENCH_HAVE_TORCH

}  // namespace
