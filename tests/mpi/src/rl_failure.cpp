// The RL stage's collectives under the rank-failure protocol, as a Catch2
// session on each of 2 ranks: rank 1 passes a NaN, and both ranks must leave
// the call with an error (rank 1 its own, rank 0 a value_error naming the
// entry point) instead of rank 0 waiting forever in a collective that rank 1
// never makes. After each failure the communicator still works, so the next
// case runs on the same job; CTest's timeout (30 s) catches a hang.
#define CATCH_CONFIG_RUNNER
#include <catch2/catch.hpp>

#include <gea/distributed/communicator.hpp>
#include <gea/distributed/mpi.hpp>
#include <gea/nn/mlp.hpp>
#include <gea/rl/distributed.hpp>
#include <gea/rl/popart.hpp>
#include <gea/rl/ppo_loss.hpp>

#include <cmath>
#include <string>

#include "equivalence.hpp"

using gea_mpi_test::world;

namespace {

constexpr gea::Index kSteps = 8;

// Rank 1's values have a NaN at step 3 when `poison`; rank 0's are finite.
gea::Vector<float> values(bool poison) {
  gea::Vector<float> v = gea::Vector<float>::LinSpaced(kSteps, -1.0f, 2.0f);
  if (poison && world->rank() == 1) v(3) = std::nanf("");
  return v;
}

// Both ranks leave `f` with an error: rank 1 with `own` in its message, rank 0
// with the value_error of the protocol naming `where`. Then one more
// collective shows that nobody is stuck.
template <class F>
void both_ranks_fail(F f, const std::string& where, const std::string& own) {
  std::string message;
  bool value_error = false;
  try {
    f();
  } catch (const gea::value_error& e) {
    value_error = true;
    message = e.what();
  } catch (const std::exception& e) {
    message = e.what();
  }
  INFO("rank " << world->rank() << ": " << message);
  REQUIRE(value_error);
  if (world->rank() == 1) {
    REQUIRE_THAT(message, Catch::Contains(own));
  } else {
    REQUIRE_THAT(message, Catch::StartsWith(where + ": 1 other rank(s) failed"));
  }
  double alive = 1;
  world->all_reduce_sum(&alive, 1, "test.alive");
  REQUIRE(alive == world->size());
}

gea::TaskIdVector task_ids() {
  gea::TaskIdVector t(kSteps);
  for (gea::Index i = 0; i < kSteps; ++i) t(i) = std::int32_t(i % 2);
  return t;
}

}  // namespace

TEST_CASE("A NaN in one rank's advantages stops ppo_loss(comm) on every rank", "[mpi][rl][failure]") {
  const gea::Vector<float> adv = values(true), logp = gea::Vector<float>::Constant(kSteps, -0.5f);
  gea::PpoBatch batch;
  batch.log_probs = logp;
  batch.old_log_probs = logp;
  batch.advantages = adv;
  gea::PpoOptions o;
  o.value_loss = gea::ValueLoss::none;
  both_ranks_fail([&] { gea::ppo_loss(*world, batch, o); }, "gea::ppo_loss()",
                  "gea::ppo_loss(): advantages has a non-finite value");
  // Per task as well, and without normalisation (the check still travels).
  const gea::TaskIdVector tasks = task_ids();
  batch.task_ids = tasks;
  o.num_tasks = 2;
  both_ranks_fail([&] { gea::ppo_loss(*world, batch, o); }, "gea::ppo_loss()", "advantages has a non-finite value");
  o.normalize_advantages = false;
  both_ranks_fail([&] { gea::ppo_loss(*world, batch, o); }, "gea::ppo_loss()", "advantages has a non-finite value");
  // A shape error on one rank (a task id outside [0, 2)) is its own error too.
  o.normalize_advantages = true;
  gea::TaskIdVector bad = tasks;
  if (world->rank() == 1) bad(0) = 7;
  const gea::Vector<float> finite = values(false);
  batch.advantages = finite;
  batch.task_ids = bad;
  both_ranks_fail([&] { gea::ppo_loss(*world, batch, o); }, "gea::ppo_loss()", "task id 7 at step 0");
  // And with good inputs everywhere the call passes on both ranks.
  batch.task_ids = tasks;
  REQUIRE(std::isfinite(gea::ppo_loss(*world, batch, o).loss));
}

TEST_CASE("A NaN in one rank's advantages stops advantage_moments() on every rank", "[mpi][rl][failure]") {
  const gea::Vector<float> adv = values(true);
  both_ranks_fail([&] { gea::advantage_moments(*world, adv); }, "gea::advantage_moments()",
                  "advantages has a non-finite value");
  both_ranks_fail([&] { gea::task_advantage_moments(*world, adv, task_ids(), 2); }, "gea::task_advantage_moments()",
                  "advantages has a non-finite value");
}

TEST_CASE("A NaN in one rank's returns stops popart_update() on every rank", "[mpi][rl][failure]") {
  const gea::Vector<float> returns = values(true);
  gea::Mlp value({3, 4, 1}, gea::Activation::tanh, 1);
  gea::PopArt popart;
  both_ranks_fail([&] { gea::popart_update(*world, popart, returns, value); }, "gea::popart_update()",
                  "returns has a non-finite value");
  REQUIRE(popart.count() == 0);  // nobody updated
  gea::Mlp two({3, 4, 2}, gea::Activation::tanh, 1);
  gea::MultiTaskPopArt task_popart(2);
  both_ranks_fail([&] { gea::popart_update(*world, task_popart, returns, task_ids(), two); }, "gea::popart_update()",
                  "returns has a non-finite value");
  REQUIRE(task_popart.count(0) == 0);
}

int main(int argc, char** argv) { return gea_mpi_test::run_session(argc, argv); }
