// The RL stage's layers allocate nothing after the first call at a size.
#include "noalloc.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <vector>

#include <gea/random.hpp>
#include <gea/nn/lora.hpp>
#include <gea/rl/minibatch.hpp>
#include <gea/rl/ppo_batch.hpp>
#include <gea/rl/ppo_loss.hpp>
#include <gea/rl/step_tokens.hpp>
#include <gea/rl/sft_loss.hpp>
#include <gea/rl/token_head.hpp>

using gea_test::without_malloc;

TEST_CASE("LoraLinear forward and backward allocate nothing after the first call", "[noalloc][lora]") {
  for (double dropout : {0.0, 0.2}) {
    INFO("dropout " << dropout);
    gea::LoraLinear layer(48, 40, {8, 16.0, dropout}, 1);
    const gea::RowMatrix<float> x = gea::RowMatrix<float>::Random(9, 48);
    const gea::RowMatrix<float> dy = gea::RowMatrix<float>::Random(9, 40);
    layer.forward(x);
    layer.backward(dy);
    REQUIRE_NOTHROW(without_malloc([&] {
      for (int i = 0; i < 3; ++i) {
        layer.zero_grad();
        layer.forward(x);
        layer.backward(dy, i != 1);
      }
    }));
  }
}

TEST_CASE("TokenPolicyHead evaluate and gradient allocate nothing after the first call", "[noalloc][ppo]") {
  gea::AllowedTokens allowed;
  allowed.add_range(100, 116);
  allowed.add({101, 103, 110});
  const gea::RowSets rows(gea::TokenIdVector((gea::TokenIdVector(4) << 0, 1, 0, 1).finished()));
  const gea::TokenIdVector taken = (gea::TokenIdVector(4) << 105, 110, 100, 101).finished();
  const gea::RowMatrix<float> logits = gea::RowMatrix<float>::Random(4, 16);
  const gea::Vector<float> d_lp = gea::Vector<float>::Ones(4), d_h = gea::Vector<float>::Constant(4, 0.1f);
  gea::RowMatrix<float> d_logits = gea::RowMatrix<float>::Zero(4, 16);
  gea::TokenPolicyHead head(100);
  head.evaluate(logits, allowed, rows, taken);
  const gea::StepTokens steps = gea::StepTokens::uniform(2, 2);
  const gea::Vector<float> d_step = gea::Vector<float>::Constant(2, 0.5f);
  REQUIRE_NOTHROW(without_malloc([&] {
    for (int i = 0; i < 3; ++i) {
      head.evaluate(logits, allowed, rows, taken);
      head.add_gradient(d_lp, d_h, d_logits);
      head.add_gradient(steps, d_step, d_step, d_logits);  // per-step, spread without a temporary
    }
  }));
  gea::Rng rng(3);
  head.sample(logits, allowed, rows, rng);
  REQUIRE_NOTHROW(without_malloc([&] {
    for (int i = 0; i < 3; ++i) head.sample(logits, allowed, rows, rng);
  }));
}

TEST_CASE("SftLoss forward and gradient allocate nothing after the first call", "[noalloc][ppo]") {
  const gea::RowMatrix<float> logits = gea::RowMatrix<float>::Random(5, 12);
  const gea::TokenIdVector labels = (gea::TokenIdVector(5) << 203, -100, 200, 211, 205).finished();
  gea::RowMatrix<float> d_logits = gea::RowMatrix<float>::Zero(5, 12);
  gea::SftLoss sft(200);
  sft.forward(logits, labels);
  REQUIRE_NOTHROW(without_malloc([&] {
    for (int i = 0; i < 3; ++i) {
      sft.forward(logits, labels);
      sft.add_gradient(d_logits, 0.1);
    }
  }));
}

// A PPO minibatch: the steps' log-probs summed from the tokens', the rollout's
// entries gathered, the loss with every term, the gradient spread back.
TEST_CASE("A PPO minibatch allocates nothing after the first at its size", "[noalloc][ppo]") {
  const gea::Index t = 8, e = 4, n = 8;  // 4 minibatches of 8 steps, 2 tokens each
  gea::RowMatrix<float> adv(t, e), ret(t, e), old_v(t, e), old_lp(t, e);
  adv.setRandom();
  ret.setRandom();
  old_v.setRandom();
  old_lp = gea::RowMatrix<float>::Constant(t, e, -1.0f);
  const gea::Vector<float> max_h = gea::Vector<float>::Constant(t * e, 2.0f);
  gea::PpoBatch rollout;
  rollout.advantages = adv;
  rollout.returns = ret;
  rollout.old_values = old_v;
  rollout.old_log_probs = old_lp;
  rollout.max_entropies = max_h;
  const gea::StepTokens steps = gea::StepTokens::uniform(n, 2);
  const gea::Vector<float> token_lp = gea::Vector<float>::Constant(2 * n, -0.45f);
  const gea::Vector<float> token_h = gea::Vector<float>::Constant(2 * n, 0.7f);
  const gea::Vector<float> values = gea::Vector<float>::LinSpaced(n, -1, 1);
  gea::PpoOptions o;
  o.value_loss = gea::ValueLoss::clipped_max;
  o.entropy_coef = 1e-4;
  o.entropy_normalization = gea::EntropyNormalization::max_entropy;
  const gea::MinibatchSampler sampler(t, e, {1, 4, gea::MinibatchOver::samples});
  gea::Rng rng(5);
  const auto schedule = sampler.schedule(rng);
  gea::Vector<float> step_lp, step_h, d_tokens;
  gea::PpoBatch batch;
  gea::PpoBatchBuffers buffers;
  gea::PpoResult r;
  gea::PpoLossWorkspace ws;
  auto minibatch = [&](const std::vector<gea::Index>& idx) {
    steps.sum_into(token_lp, step_lp);
    steps.sum_into(token_h, step_h);
    batch.log_probs = step_lp;
    batch.entropies = step_h;
    batch.values = values;
    gea::gather_ppo_batch_into(rollout, idx, batch, buffers);
    gea::ppo_loss_into(batch, o, r, ws);
    steps.spread_into(r.d_log_probs, d_tokens);
  };
  minibatch(schedule.front());
  REQUIRE_NOTHROW(without_malloc([&] {
    for (const auto& idx : schedule) minibatch(idx);
  }));
  REQUIRE(std::isfinite(r.loss));
  REQUIRE(std::isfinite(r.explained_variance));
}
