// One PPO update data-parallel against one process on the same data, as a
// Catch2 session on each of 2 ranks: every rank also runs the one-process
// reference itself and compares.
#define CATCH_CONFIG_RUNNER
#include <catch2/catch.hpp>

#include <gea/distributed/communicator.hpp>
#include <gea/nn/mlp.hpp>
#include <gea/distributed/mpi.hpp>
#include <gea/nn/optim.hpp>
#include <gea/random.hpp>
#include <gea/rl/allowed_tokens.hpp>
#include <gea/rl/distributed.hpp>
#include <gea/rl/popart.hpp>
#include <gea/rl/ppo_loss.hpp>
#include <gea/rl/token_head.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numeric>
#include <utility>
#include <vector>

#include "equivalence.hpp"

using gea_mpi_test::Matrix;
using gea_mpi_test::max_abs_diff;
using gea_mpi_test::world;

// One PPO update (2 epochs x 3 minibatches, GEA's clip 0.2, PopArt, joint
// gradient clipping) on rollout data of 2 x 48 steps: rank r holds steps
// [48 r, 48 (r + 1)), and the one-process minibatch j is the union of the
// ranks' minibatches j. Tolerance: as for the tokenizer
// (equivalence_tokenizer.cpp), the runs differ in the order of float sums
// only, and AdamW's steps of lr 1e-3 keep that near lr x float epsilon.
TEST_CASE("2 ranks run one PPO update as 1 process on all the steps", "[mpi][ppo]") {
  const int rank = world->rank(), ranks = world->size();
  constexpr gea::Index b = 48, minibatches = 3, m = b / minibatches;
  const gea::Index n = b * ranks;
  gea::Rng data(77);
  Matrix obs(n, 4);
  for (gea::Index i = 0; i < obs.size(); ++i) obs.data()[i] = float(data.normal());
  gea::TokenIdVector taken(n);
  gea::Vector<float> adv(n), returns(n);
  for (gea::Index i = 0; i < n; ++i) {
    taken(i) = std::int32_t(data.below(2));
    adv(i) = float(data.normal(0.3, 2.0));
    returns(i) = float(data.normal(20.0, 5.0));
  }

  gea::AllowedTokens allowed;
  allowed.add_range(0, 2);
  struct Agent {
    gea::Mlp policy{{4, 32, 2}, gea::Activation::tanh, 11}, value{{4, 32, 1}, gea::Activation::tanh, 12};
    gea::AdamW policy_opt{policy.num_parameters()}, value_opt{value.num_parameters()};
    gea::PopArt popart;
    gea::TokenPolicyHead head;
  } one, mine;
  one.head.evaluate(one.policy.forward(obs), allowed, 0, taken);
  const gea::Vector<float> old_logp = one.head.log_probs();
  const gea::Vector<float> old_values = one.value.forward(obs).col(0);

  const gea::Vector<float> my_returns = returns.segment(rank * b, b);
  one.popart.update(returns, one.value);
  gea::popart_update(*world, mine.popart, my_returns, mine.value);
  REQUIRE(mine.popart.mean() == Approx(one.popart.mean()).epsilon(1e-12));
  REQUIRE(mine.popart.stddev() == Approx(one.popart.stddev()).epsilon(1e-12));

  gea::PpoOptions ppo;
  ppo.value_loss = gea::ValueLoss::clipped_max;
  gea::PpoOptions local = ppo;
  local.normalize_advantages = false;  // normalize_advantages() over the ranks instead
  auto update = [&](Agent& agent, const std::vector<gea::Index>& idx, bool distributed) {
    const Matrix x = obs(idx, Eigen::all);
    agent.head.evaluate(agent.policy.forward(x), allowed, 0, taken(idx));
    const gea::Vector<float> targets = agent.popart.normalize(returns);
    gea::PpoBatch rollout, batch;
    rollout.old_log_probs = old_logp;
    rollout.advantages = adv;
    rollout.returns = targets;
    rollout.old_values = old_values;
    batch.log_probs = agent.head.log_probs();
    batch.values = agent.value.forward(x).col(0);
    gea::PpoBatchBuffers buffers;
    gea::gather_ppo_batch_into(rollout, idx, batch, buffers);
    if (distributed) gea::normalize_advantages(*world, buffers.advantages);
    const gea::PpoResult r = gea::ppo_loss(batch, distributed ? local : ppo);
    Matrix d_logits = Matrix::Zero(x.rows(), 2);
    agent.head.add_gradient(r.d_log_probs, r.d_entropies, d_logits);
    agent.policy.zero_grad();
    agent.policy.backward(d_logits);
    agent.value.zero_grad();
    agent.value.backward(r.d_values);
    if (distributed)
      gea::average_gradients<float>(*world, {&agent.policy.gradients(), &agent.value.gradients()}, double(x.rows()));
    gea::clip_grad_norm<float>({&agent.policy.gradients(), &agent.value.gradients()}, 0.5);
    agent.policy_opt.step(agent.policy.parameters(), agent.policy.gradients(), 1e-3);
    agent.value_opt.step(agent.value.parameters(), agent.value.gradients(), 1e-3);
  };

  gea::Rng shuffle(4);
  for (int epoch = 0; epoch < 2; ++epoch) {
    std::vector<gea::Index> perm(static_cast<std::size_t>(b));
    std::iota(perm.begin(), perm.end(), gea::Index(0));
    for (gea::Index i = b - 1; i > 0; --i) std::swap(perm[std::size_t(i)], perm[shuffle.below(std::uint64_t(i + 1))]);
    for (gea::Index j = 0; j < minibatches; ++j) {
      std::vector<gea::Index> all, own;
      for (int r = 0; r < ranks; ++r)
        for (gea::Index k = 0; k < m; ++k) all.push_back(r * b + perm[std::size_t(j * m + k)]);
      for (gea::Index k = 0; k < m; ++k) own.push_back(rank * b + perm[std::size_t(j * m + k)]);
      update(one, all, false);
      update(mine, own, true);
    }
  }
  const double policy = max_abs_diff(one.policy.parameters(), mine.policy.parameters());
  const double value = max_abs_diff(one.value.parameters(), mine.value.parameters());
  if (rank == 0) std::printf("PPO, one update: max |diff| policy %.3g, value %.3g\n", policy, value);
  REQUIRE(policy < 1e-6);  // measured 1.5e-8
  REQUIRE(value < 1e-6);
  gea::check_replicas<float>(*world, {&mine.policy.parameters(), &mine.value.parameters()}, "agent", 1);
}

int main(int argc, char** argv) { return gea_mpi_test::run_session(argc, argv); }
