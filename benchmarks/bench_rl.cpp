// The RL stage's hot paths, each against libtorch doing the same work when
// GEA_BENCH_HAVE_TORCH, with the two compared in each torch case's setup:
//   lora_forward_backward  a LoRA layer's forward + backward at GEA's r = 128
//                          on a 4096 x 4096 Linear (batch: rows);
//   ppo_loss               the clipped PPO objective and its gradient to the
//                          token log-probs, 2 tokens per step (batch: tokens);
//   gae                    GAE over a 1024 x 1024 (T x E) rollout (batch: T E);
//   token_head             the masked log-softmax over Qwen2's 152,064-id
//                          vocabulary with 512 allowed ids and the taken ids'
//                          log-probs (batch: rows);
//   token_head_grad        log-softmax, log-prob, entropy and their gradient
//                          over GEA's 512-id action slice (batch: rows).
#include <gea/rl/gae.hpp>
#include <gea/nn/lora.hpp>
#include <gea/rl/ppo_loss.hpp>
#include <gea/rl/step_tokens.hpp>
#include <gea/rl/token_head.hpp>

#include <cmath>
#include <limits>
#include <string>

#include "bench_support.hpp"

#ifdef GEA_BENCH_HAVE_TORCH
#include <torch/torch.h>
#endif

namespace {

using gea::Index;
using Matrix = gea::RowMatrix<float>;

Matrix random_matrix(Index rows, Index cols, std::uint64_t seed, float scale) {
  return gea_bench::normal(rows, cols, seed) * scale;
}

// ---- LoRA ------------------------------------------------------------------

constexpr Index kIn = 4096, kOut = 4096, kRank = 128;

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

void lora_gea(benchmark::State& state, Index n) {
  gea::LoraLinear& layer = lora_layer();
  layer.set_training(true);
  const Matrix x = random_matrix(n, kIn, 4, 1.0f), dy = random_matrix(n, kOut, 5, 1.0f);
  for (auto _ : state) {
    layer.zero_grad();
    benchmark::DoNotOptimize(layer.forward(x).data());
    benchmark::DoNotOptimize(layer.backward(dy).data());
  }
  gea_bench::set_counters(state, n, kLoraFlops);
}

// ---- PPO loss ----------------------------------------------------------------

constexpr Index kPpoTokens = 1 << 20, kTokensPerStep = 2, kPpoSteps = kPpoTokens / kTokensPerStep;

// Token log-probs of the current policy, the steps' rollout log-probs and
// advantages; new and old differ by about 0.1 per token, so that a share of
// the ratios falls outside the clip range.
struct PpoData {
  gea::Vector<float> token_log_probs, old_log_probs, advantages;
  gea::StepTokens steps = gea::StepTokens::uniform(kPpoSteps, kTokensPerStep);

  PpoData() : token_log_probs(kPpoTokens), old_log_probs(kPpoSteps), advantages(kPpoSteps) {
    gea::Rng rng(21);
    gea::Vector<float> old_tokens(kPpoTokens);
    for (Index i = 0; i < kPpoTokens; ++i) {
      old_tokens(i) = float(-rng.uniform(0.5, 3.0));
      token_log_probs(i) = old_tokens(i) + float(0.1 * rng.normal());
    }
    old_log_probs = steps.sum(old_tokens);
    for (Index s = 0; s < kPpoSteps; ++s) advantages(s) = float(rng.normal());
  }
  static const PpoData& get() {
    static const PpoData d;
    return d;
  }
};

gea::PpoOptions ppo_options() {
  gea::PpoOptions o;  // the clipped surrogate alone, advantages normalised per minibatch
  o.value_loss = gea::ValueLoss::none;
  o.entropy_coef = 0.0;
  return o;
}

// The step log-probs from the tokens', the loss, its gradient spread back to the tokens.
struct PpoGea {
  gea::PpoBatch batch;
  gea::PpoResult result;
  gea::PpoLossWorkspace workspace;
  gea::Vector<float> step_log_probs, d_tokens;

  void run(const PpoData& d) {
    d.steps.sum_into(d.token_log_probs, step_log_probs);
    batch.log_probs = step_log_probs;
    gea::ppo_loss_into(batch, ppo_options(), result, workspace);
    d.steps.spread_into(result.d_log_probs, d_tokens);
  }
};

// Reads the token log-probs, the steps' old log-probs and advantages, writes the token gradients.
constexpr double kPpoBytes = sizeof(float) * (2.0 * kPpoTokens + 2.0 * kPpoSteps);

void ppo_gea(benchmark::State& state, Index) {
  const PpoData& d = PpoData::get();
  PpoGea g;
  g.batch.old_log_probs = d.old_log_probs;
  g.batch.advantages = d.advantages;
  for (auto _ : state) {
    g.run(d);
    benchmark::DoNotOptimize(g.d_tokens.data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * kPpoTokens);
  gea_bench::set_bandwidth(state, kPpoBytes);
}

// ---- GAE -----------------------------------------------------------------------

constexpr Index kGaeT = 1024, kGaeE = 1024;
constexpr double kGamma = 0.999, kLambda = 0.95;  // GEA

struct GaeData {
  Matrix rewards, values, next_values;
  gea::StepFlagMatrix terminated, truncated;

  GaeData()
      : rewards(random_matrix(kGaeT, kGaeE, 31, 1.0f)),
        values(random_matrix(kGaeT, kGaeE, 32, 1.0f)),
        next_values(random_matrix(kGaeT, kGaeE, 33, 1.0f)),
        terminated(kGaeT, kGaeE),
        truncated(kGaeT, kGaeE) {
    gea::Rng rng(34);
    for (Index i = 0; i < terminated.size(); ++i) {
      terminated.data()[i] = rng.uniform01() < 0.01;
      truncated.data()[i] = rng.uniform01() < 0.005;
    }
  }
  static const GaeData& get() {
    static const GaeData d;
    return d;
  }
};

// Reads rewards, values, next values and the two flags; writes advantages and returns.
constexpr double kGaeBytes = double(kGaeT) * kGaeE * (5.0 * sizeof(float) + 2.0 * sizeof(bool));

void gae_gea(benchmark::State& state, Index) {
  const GaeData& d = GaeData::get();
  const gea::GaeOptions o{kGamma, kLambda};
  for (auto _ : state) {
    gea::GaeResult r = gea::gae(d.rewards, d.values, d.next_values, d.terminated, d.truncated, o);
    benchmark::DoNotOptimize(r.advantages.data());
    benchmark::DoNotOptimize(r.returns.data());
  }
  state.SetItemsProcessed(state.iterations() * kGaeT * kGaeE);
  gea_bench::set_bandwidth(state, kGaeBytes);
}

// ---- Token head ------------------------------------------------------------------

// A vocabulary of `vocab` logits per row starting at id `first_id`, `allowed`
// of them allowed (a range when all are, else every vocab / allowed-th id),
// and each row's taken id among them.
struct HeadCase {
  Index vocab, allowed;
  std::int32_t first_id;
  Index rows;

  std::vector<std::int32_t> ids() const {
    std::vector<std::int32_t> out;
    const Index offset = vocab > allowed ? 7 : 0;  // spread ids away from the vocabulary's edges
    for (Index k = 0; k < allowed; ++k) out.push_back(first_id + std::int32_t(k * (vocab / allowed) + offset));
    return out;
  }
  gea::AllowedTokens allowed_tokens() const {
    gea::AllowedTokens a;
    a.add(ids());
    return a;
  }
  gea::TokenIdVector taken() const {
    const std::vector<std::int32_t> all = ids();
    gea::TokenIdVector t(rows);
    for (Index i = 0; i < rows; ++i) t(i) = all[std::size_t(i * 37) % all.size()];
    return t;
  }
  Matrix logits() const { return random_matrix(rows, vocab, 6, 2.0f); }
};

constexpr Index kQwen2Vocab = 152064;  // Qwen2's embedding rows
HeadCase full_vocab(Index rows) { return {kQwen2Vocab, 512, 0, rows}; }
HeadCase action_slice(Index rows) { return {512, 512, 30000, rows}; }  // GEA's action tokens 30000..30511

// Reads the allowed logits, writes the N x V log-softmax (-inf outside the allowed ids).
double head_bytes(const HeadCase& c) { return double(sizeof(float)) * double(c.rows) * double(c.vocab + c.allowed); }

void token_head_gea(benchmark::State& state, Index n) {
  const HeadCase c = full_vocab(n);
  const gea::AllowedTokens allowed = c.allowed_tokens();
  const gea::TokenIdVector taken = c.taken();
  const Matrix logits = c.logits();
  gea::TokenPolicyHead head(c.first_id);
  head.evaluate(logits, allowed, 0, taken);  // the head keeps its buffers: later calls allocate nothing
  for (auto _ : state) {
    head.evaluate(logits, allowed, 0, taken);
    benchmark::DoNotOptimize(head.log_probs().data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * n);
  gea_bench::set_bandwidth(state, head_bytes(c));
}

// The PPO-side weights of the head's two outputs.
constexpr float kLogProbGrad = -0.5f, kEntropyGrad = -0.01f;

struct HeadGradGea {
  HeadCase c;
  gea::AllowedTokens allowed = c.allowed_tokens();
  gea::TokenIdVector taken = c.taken();
  Matrix logits = c.logits(), d_logits = Matrix(c.rows, c.vocab);
  gea::Vector<float> d_lp = gea::Vector<float>::Constant(c.rows, kLogProbGrad),
                     d_h = gea::Vector<float>::Constant(c.rows, kEntropyGrad);
  gea::TokenPolicyHead head{c.first_id};

  void run() {
    head.evaluate(logits, allowed, 0, taken);
    d_logits.setZero();
    head.add_gradient(d_lp, d_h, d_logits);
  }
};

void token_head_grad_gea(benchmark::State& state, Index n) {
  HeadGradGea g{action_slice(n)};
  g.run();
  for (auto _ : state) {
    g.run();
    benchmark::DoNotOptimize(g.d_logits.data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * n);
}

#ifdef GEA_BENCH_HAVE_TORCH

template <class Derived>
torch::Tensor to_torch(const Eigen::MatrixBase<Derived>& m) {
  const Matrix dense = m.template cast<float>();
  return torch::from_blob(const_cast<float*>(dense.data()), {dense.rows(), dense.cols()}, torch::kFloat32).clone();
}

// max |torch - gea| / max |gea| over all entries (t is made contiguous float).
template <class Derived>
double relative_gap(const torch::Tensor& t, const Eigen::MatrixBase<Derived>& ref) {
  const Matrix r = ref.template cast<float>();
  const torch::Tensor c = t.detach().to(torch::kFloat32).contiguous().reshape({r.rows(), r.cols()});
  const Eigen::Map<const Matrix> m(c.data_ptr<float>(), r.rows(), r.cols());
  return double((m - r).cwiseAbs().maxCoeff()) / std::max(1e-30, double(r.cwiseAbs().maxCoeff()));
}

// Stops the case when a relative gap exceeds its tolerance.
bool agree(benchmark::State& state, const char* what, double gap, double tolerance) {
  if (gap <= tolerance) return true;
  state.SkipWithError((std::string("torch and gea disagree on ") + what + ": relative gap " +
                       std::to_string(gap))
                          .c_str());
  return false;
}

void lora_torch(benchmark::State& state, Index n) {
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
    layer.set_training(false);
    const bool ok = agree(state, "the LoRA output", relative_gap(forward(0.0), layer.forward(x_g)), 1e-4);
    layer.set_training(true);
    if (!ok) return;
  }
  for (auto _ : state) {
    a.mutable_grad() = torch::Tensor();
    bb.mutable_grad() = torch::Tensor();
    x.mutable_grad() = torch::Tensor();
    forward(0.1).backward(dy);
    benchmark::DoNotOptimize(x.grad().data_ptr());
  }
  gea_bench::set_counters(state, n, kLoraFlops);
}

// ratio = exp(step log-prob - old), the step's log-prob the sum of its two
// tokens'; the clipped surrogate's mean, differentiated back to the tokens.
void ppo_torch(benchmark::State& state, Index) {
  const PpoData& d = PpoData::get();
  const double clip = ppo_options().clip;
  torch::Tensor lp = to_torch(d.token_log_probs).reshape({kPpoTokens}).requires_grad_(true);
  const torch::Tensor old_lp = to_torch(d.old_log_probs).reshape({kPpoSteps});
  const torch::Tensor adv_raw = to_torch(d.advantages).reshape({kPpoSteps});
  auto loss_of = [&] {
    const torch::Tensor adv = (adv_raw - adv_raw.mean()) / (adv_raw.std() + gea::advantage_norm_eps);
    const torch::Tensor ratio = (lp.view({kPpoSteps, kTokensPerStep}).sum(1) - old_lp).exp();
    return torch::max(-adv * ratio, -adv * ratio.clamp(1.0 - clip, 1.0 + clip)).mean();
  };
  {
    PpoGea g;
    g.batch.old_log_probs = d.old_log_probs;
    g.batch.advantages = d.advantages;
    g.run(d);
    const torch::Tensor loss = loss_of();
    loss.backward();
    const double loss_gap = std::abs(loss.item<double>() - g.result.loss) / std::abs(g.result.loss);
    if (!agree(state, "the PPO loss", loss_gap, 1e-5) ||
        !agree(state, "the PPO gradient", relative_gap(lp.grad(), g.d_tokens), 1e-5))
      return;
  }
  for (auto _ : state) {
    lp.mutable_grad() = torch::Tensor();
    loss_of().backward();
    benchmark::DoNotOptimize(lp.grad().data_ptr());
  }
  state.SetItemsProcessed(state.iterations() * kPpoTokens);
  gea_bench::set_bandwidth(state, kPpoBytes);
}

// The same recursion, backwards over T, each step vector ops over the E environments.
void gae_torch(benchmark::State& state, Index) {
  const GaeData& d = GaeData::get();
  torch::NoGradGuard ng;
  const torch::Tensor rewards = to_torch(d.rewards), values = to_torch(d.values),
                      next_values = to_torch(d.next_values);
  const torch::Tensor terminated = to_torch(d.terminated.cast<float>()).to(torch::kBool),
                      truncated = to_torch(d.truncated.cast<float>()).to(torch::kBool);
  torch::Tensor advantages = torch::empty({kGaeT, kGaeE}), returns;
  auto run = [&] {
    const torch::Tensor not_terminated = (~terminated).to(torch::kFloat32);
    const torch::Tensor not_done = (~(terminated | truncated)).to(torch::kFloat32);
    torch::Tensor last = torch::zeros({kGaeE});
    for (Index t = kGaeT - 1; t >= 0; --t) {
      const torch::Tensor delta = rewards[t] + kGamma * next_values[t] * not_terminated[t] - values[t];
      last = delta + (kGamma * kLambda) * not_done[t] * last;
      advantages[t].copy_(last);
    }
    returns = advantages + values;
  };
  {
    run();
    const gea::GaeResult g = gea::gae(d.rewards, d.values, d.next_values, d.terminated, d.truncated,
                                      gea::GaeOptions{kGamma, kLambda});
    if (!agree(state, "the advantages", relative_gap(advantages, g.advantages), 1e-5) ||
        !agree(state, "the returns", relative_gap(returns, g.returns), 1e-5))
      return;
  }
  for (auto _ : state) {
    run();
    benchmark::DoNotOptimize(returns.data_ptr());
  }
  state.SetItemsProcessed(state.iterations() * kGaeT * kGaeE);
  gea_bench::set_bandwidth(state, kGaeBytes);
}

// The vocabulary mask of a head case, N x V, true at the allowed ids.
torch::Tensor allowed_mask(const HeadCase& c) {
  torch::Tensor mask = torch::zeros({1, c.vocab}, torch::kBool);
  for (std::int32_t id : c.ids()) mask[0][id - c.first_id] = true;
  return mask.expand({c.rows, c.vocab}).contiguous();
}

torch::Tensor taken_columns(const HeadCase& c) {
  const gea::TokenIdVector t = c.taken();
  std::vector<std::int64_t> cols(t.data(), t.data() + t.size());
  for (auto& col : cols) col -= c.first_id;
  return torch::tensor(cols).reshape({c.rows, 1});
}

void token_head_torch(benchmark::State& state, Index n) {
  const HeadCase c = full_vocab(n);
  torch::NoGradGuard ng;
  const torch::Tensor not_allowed = ~allowed_mask(c), taken = taken_columns(c);
  const Matrix logits_g = c.logits();
  const torch::Tensor logits = to_torch(logits_g);
  torch::Tensor logp, lp;
  auto run = [&] {
    logp = torch::log_softmax(logits.masked_fill(not_allowed, -INFINITY), -1);
    lp = logp.gather(1, taken);
  };
  {
    run();
    const gea::AllowedTokens allowed = c.allowed_tokens();
    gea::TokenPolicyHead head(c.first_id);
    head.evaluate(logits_g, allowed, 0, c.taken());
    // Compared at the allowed ids; both hold -inf elsewhere.
    const std::vector<std::int32_t> ids = c.ids();
    const torch::Tensor cols = torch::tensor(std::vector<std::int64_t>(ids.begin(), ids.end()));
    Matrix head_allowed(n, c.allowed);
    for (Index k = 0; k < c.allowed; ++k) head_allowed.col(k) = head.log_softmax().col(ids[std::size_t(k)]);
    const bool neg_inf_outside =
        (head.log_softmax().array() == -std::numeric_limits<float>::infinity()).count() ==
        n * (c.vocab - c.allowed);
    if (!agree(state, "the log-probs", relative_gap(lp, head.log_probs()), 1e-5) ||
        !agree(state, "the log-softmax", relative_gap(logp.index_select(1, cols), head_allowed), 1e-5) ||
        !agree(state, "the -inf outside the allowed ids", neg_inf_outside ? 0.0 : 1.0, 0.0))
      return;
  }
  for (auto _ : state) {
    run();
    benchmark::DoNotOptimize(lp.data_ptr());
  }
  state.SetItemsProcessed(state.iterations() * n);
  gea_bench::set_bandwidth(state, head_bytes(c));
}

void token_head_grad_torch(benchmark::State& state, Index n) {
  const HeadCase c = action_slice(n);
  const torch::Tensor not_allowed = ~allowed_mask(c), taken = taken_columns(c);
  torch::Tensor logits = to_torch(c.logits()).requires_grad_(true);
  auto run = [&] {
    logits.mutable_grad() = torch::Tensor();
    const torch::Tensor logp = torch::log_softmax(logits.masked_fill(not_allowed, -INFINITY), -1);
    const torch::Tensor lp = logp.gather(1, taken).squeeze(1);
    const torch::Tensor entropy = -(logp.exp() * logp.masked_fill(not_allowed, 0.0)).sum(-1);
    (kLogProbGrad * lp.sum() + kEntropyGrad * entropy.sum()).backward();
  };
  {
    run();
    HeadGradGea g{c};
    g.run();
    if (!agree(state, "the logits' gradient", relative_gap(logits.grad(), g.d_logits), 1e-5)) return;
  }
  for (auto _ : state) {
    run();
    benchmark::DoNotOptimize(logits.grad().data_ptr());
  }
  state.SetItemsProcessed(state.iterations() * n);
}

#endif  // GEA_BENCH_HAVE_TORCH

const bool registered = [] {
  using benchmark::kMicrosecond;
  gea_bench::add("lora_forward_backward", "gea", {1, 32, 256}, lora_gea);
  gea_bench::add("ppo_loss", "gea", {kPpoTokens}, ppo_gea);
  gea_bench::add("gae", "gea", {kGaeT * kGaeE}, gae_gea);
  gea_bench::add("token_head", "gea", {64}, token_head_gea, kMicrosecond);
  gea_bench::add("token_head_grad", "gea", {64, 1024}, token_head_grad_gea, kMicrosecond);
#ifdef GEA_BENCH_HAVE_TORCH
  gea_bench::add("lora_forward_backward", "torch", {1, 32, 256}, lora_torch);
  gea_bench::add("ppo_loss", "torch", {kPpoTokens}, ppo_torch);
  gea_bench::add("gae", "torch", {kGaeT * kGaeE}, gae_torch);
  gea_bench::add("token_head", "torch", {64}, token_head_torch, kMicrosecond);
  gea_bench::add("token_head_grad", "torch", {64, 1024}, token_head_grad_torch, kMicrosecond);
#endif
  return true;
}();

}  // namespace
