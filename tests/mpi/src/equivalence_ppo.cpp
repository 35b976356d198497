// One PPO update data-parallel against one process on the same data, as a
// Catch2 session on each of 2 ranks: every rank also runs the one-process
// reference itself and compares. Advantage normalisation is on in every case,
// through the collective ppo_loss(comm, ...).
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
#include <gea/rl/preset.hpp>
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

namespace {

// One PPO update (epochs x minibatches, PopArt, joint gradient clipping) on
// rollout data of 2 x 48 steps: rank r holds steps [48 r, 48 (r + 1)), and
// the one-process minibatch j is the union of the ranks' minibatches j. The
// advantages are normalised (ppo.normalize_advantages, the default): each
// rank calls the collective ppo_loss(comm, ...) on its share, one process
// ppo_loss() on the union. With `tasks` > 1, the steps belong to tasks (task
// 2 on rank 0's steps only), advantages are normalised per task and the value
// head has one output per task under MultiTaskPopArt. Tolerance: as for the
// tokenizer (equivalence_tokenizer.cpp), the runs differ in the order of
// float sums only, and AdamW's steps of lr 1e-3 keep that near lr x float
// epsilon.
void check_one_update(gea::PpoOptions ppo, int epochs, gea::Index minibatches, std::int32_t tasks) {
  const int rank = world->rank(), ranks = world->size();
  constexpr gea::Index b = 48;
  const gea::Index m = b / minibatches;
  const gea::Index n = b * ranks;
  const bool multitask = tasks > 1;
  ppo.num_tasks = multitask ? tasks : 0;
  gea::Rng data(77);
  Matrix obs(n, 4);
  for (gea::Index i = 0; i < obs.size(); ++i) obs.data()[i] = float(data.normal());
  gea::TokenIdVector taken(n);
  gea::TaskIdVector task(n);
  gea::Vector<float> adv(n), returns(n);
  for (gea::Index i = 0; i < n; ++i) {
    taken(i) = std::int32_t(data.below(2));
    task(i) = multitask ? std::int32_t(i < b ? i % tasks : i % (tasks - 1)) : 0;
    const double scale = 1.0 + 10.0 * task(i);
    adv(i) = float(data.normal(0.3 * scale, 2.0 * scale));
    returns(i) = float(data.normal(20.0 * scale, 5.0 * scale));
  }

  gea::AllowedTokens allowed;
  allowed.add_range(0, 2);
  // One task: a value head of one output, which task_outputs() and
  // task_outputs_gradient() of a one-task MultiTaskPopArt read as column 0.
  const gea::Index outputs = multitask ? tasks : 1;
  struct Agent {
    gea::Mlp policy, value;
    gea::AdamW policy_opt, value_opt;
    gea::PopArt popart;
    gea::MultiTaskPopArt task_popart;
    gea::TokenPolicyHead head;
    Agent(gea::Index outputs, std::int32_t tasks)
        : policy({4, 32, 2}, gea::Activation::tanh, 11),
          value({4, 32, outputs}, gea::Activation::tanh, 12),
          policy_opt(policy.num_parameters()),
          value_opt(value.num_parameters()),
          task_popart(tasks) {}
  } one(outputs, tasks), mine(outputs, tasks);
  one.head.evaluate(one.policy.forward(obs), allowed, 0, taken);
  const gea::Vector<float> old_logp = one.head.log_probs();
  const Matrix old_out = one.value.forward(obs);
  const gea::Vector<float> old_values = one.task_popart.task_outputs(old_out, multitask ? task : gea::TaskIdVector::Zero(n));
  const gea::Vector<float> max_entropies = gea::Vector<float>::Constant(n, float(std::log(2.0)));

  const gea::Vector<float> my_returns = returns.segment(rank * b, b);
  const gea::TaskIdVector my_tasks = task.segment(rank * b, b);
  if (multitask) {
    one.task_popart.update(returns, task, one.value);
    gea::popart_update(*world, mine.task_popart, my_returns, my_tasks, mine.value);
    for (gea::Index k = 0; k < tasks; ++k) {
      REQUIRE(mine.task_popart.mean(k) == Approx(one.task_popart.mean(k)).epsilon(1e-12));
      REQUIRE(mine.task_popart.stddev(k) == Approx(one.task_popart.stddev(k)).epsilon(1e-12));
    }
  } else {
    one.popart.update(returns, one.value);
    gea::popart_update(*world, mine.popart, my_returns, mine.value);
    REQUIRE(mine.popart.mean() == Approx(one.popart.mean()).epsilon(1e-12));
    REQUIRE(mine.popart.stddev() == Approx(one.popart.stddev()).epsilon(1e-12));
  }

  gea::PpoResult last_one, last_mine;
  auto update = [&](Agent& agent, const std::vector<gea::Index>& idx, bool distributed) {
    const Matrix x = obs(idx, Eigen::all);
    const gea::TaskIdVector step_tasks = task(idx);
    agent.head.evaluate(agent.policy.forward(x), allowed, 0, taken(idx));
    const gea::Vector<float> targets =
        multitask ? agent.task_popart.normalize(returns, task) : agent.popart.normalize(returns);
    gea::PpoBatch rollout, batch;
    rollout.old_log_probs = old_logp;
    rollout.advantages = adv;
    rollout.returns = targets;
    rollout.old_values = old_values;
    rollout.max_entropies = max_entropies;
    if (multitask) rollout.task_ids = task;
    const Matrix out = agent.value.forward(x);
    const gea::Vector<float> values = agent.task_popart.task_outputs(out, multitask ? step_tasks : gea::TaskIdVector::Zero(x.rows()));
    batch.log_probs = agent.head.log_probs();
    batch.entropies = agent.head.entropies();
    batch.values = values;
    gea::PpoBatchBuffers buffers;
    gea::gather_ppo_batch_into(rollout, idx, batch, buffers);
    const gea::PpoResult r = distributed ? gea::ppo_loss(*world, batch, ppo) : gea::ppo_loss(batch, ppo);
    (distributed ? last_mine : last_one) = r;
    Matrix d_logits = Matrix::Zero(x.rows(), 2);
    agent.head.add_gradient(r.d_log_probs, r.d_entropies, d_logits);
    agent.policy.zero_grad();
    agent.policy.backward(d_logits);
    agent.value.zero_grad();
    agent.value.backward(agent.task_popart.task_outputs_gradient(r.d_values, multitask ? step_tasks : gea::TaskIdVector::Zero(x.rows())));
    if (distributed)
      gea::average_gradients<float>(*world, {&agent.policy.gradients(), &agent.value.gradients()}, double(x.rows()));
    gea::clip_grad_norm<float>({&agent.policy.gradients(), &agent.value.gradients()}, 0.5);
    agent.policy_opt.step(agent.policy.parameters(), agent.policy.gradients(), 1e-3);
    agent.value_opt.step(agent.value.parameters(), agent.value.gradients(), 1e-3);
  };

  gea::Rng shuffle(4);
  for (int epoch = 0; epoch < epochs; ++epoch) {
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
  // The policy loss of the last minibatch: the rank's mean over its share of
  // advantages normalised with the union's moments, so the ranks' mean is the
  // union's (equal shares).
  double policy_loss = last_mine.policy_loss;
  world->all_reduce_sum(&policy_loss, 1, "test.policy_loss");
  REQUIRE(policy_loss / ranks == Approx(last_one.policy_loss).margin(1e-5));
  const double policy = max_abs_diff(one.policy.parameters(), mine.policy.parameters());
  const double value = max_abs_diff(one.value.parameters(), mine.value.parameters());
  if (rank == 0) std::printf("PPO, one update: max |diff| policy %.3g, value %.3g\n", policy, value);
  REQUIRE(policy < 1e-6);  // measured 1.5e-8
  REQUIRE(value < 1e-6);
  gea::check_replicas<float>(*world, {&mine.policy.parameters(), &mine.value.parameters()}, "agent", 1);
}

}  // namespace

TEST_CASE("2 ranks run one PPO update as 1 process on all the steps", "[mpi][ppo]") {
  gea::PpoOptions ppo;
  ppo.value_loss = gea::ValueLoss::clipped_max;
  REQUIRE(ppo.normalize_advantages);
  check_one_update(ppo, 2, 3, 1);
}

TEST_CASE("2 ranks run one PPO update of GEA's preset as 1 process", "[mpi][ppo]") {
  const gea::RlPreset preset = gea::RlPreset::gea();
  REQUIRE(preset.ppo.normalize_advantages);
  check_one_update(preset.ppo, preset.minibatches.epochs, preset.minibatches.minibatches, 1);
}

TEST_CASE("2 ranks run one multi-task PPO update as 1 process, a task on one rank only", "[mpi][ppo][tasks]") {
  gea::PpoOptions ppo;
  ppo.value_loss = gea::ValueLoss::clipped_max;
  check_one_update(ppo, 2, 3, 3);
}

int main(int argc, char** argv) { return gea_mpi_test::run_session(argc, argv); }
