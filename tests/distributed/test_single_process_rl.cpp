// PPO's data-parallel reductions on one process compute exactly what the
// one-process code computes.
#include <catch2/catch.hpp>

#include <gea/distributed/communicator.hpp>
#include <gea/nn/mlp.hpp>
#include <gea/random.hpp>
#include <gea/rl/distributed.hpp>
#include <gea/rl/popart.hpp>
#include <gea/rl/ppo_loss.hpp>

#include <cmath>
#include <cstdint>

#include "gea_test.hpp"

TEST_CASE("PPO's reductions on one process are the one-process computations", "[distributed][rl]") {
  gea::SingleProcess one;
  gea::Rng rng(3);
  gea::Vector<float> g(50);
  for (gea::Index i = 0; i < g.size(); ++i) g(i) = float(rng.normal(10, 4));

  // PopArt from reduced moments: exactly PopArt::update().
  gea::Mlp head_a({4, 6, 1}, gea::Activation::tanh, 1), head_b = head_a;
  gea::PopArt pa, pb;
  pa.update(g, head_a);
  gea::popart_update(one, pb, g, head_b);
  REQUIRE(pa.mean() == pb.mean());
  REQUIRE(pa.stddev() == pb.stddev());
  REQUIRE(head_a.parameters() == head_b.parameters());
  REQUIRE_THROWS_AS(gea::popart_update(one, pb, gea::Vector<float>(), head_b), gea::shape_error);
  REQUIRE_THROWS_AS(pb.update_statistics(1.0, -1.0, 3), gea::value_error);

  // Advantages normalised as ppo_loss() normalises them.
  const gea::AdvantageMoments m = gea::advantage_moments(one, g);
  const Eigen::ArrayXd d = g.cast<double>().array();
  REQUIRE(m.mean == Approx(d.mean()).epsilon(1e-14));
  REQUIRE(m.std == Approx(std::sqrt((d - d.mean()).square().sum() / 49.0)).epsilon(1e-14));
  REQUIRE(m.count == 50);
  gea::Vector<float> single(1);
  single(0) = 1.0f;
  REQUIRE_THROWS_WITH(gea::advantage_moments(one, single), Catch::Contains("at least 2 steps over all ranks, got 1"));

  // Gradients of one process are left alone.
  gea::Vector<float> grad = g, before = g;
  REQUIRE(gea::average_gradients<float>(one, {&grad}, 50) == 50);
  REQUIRE(grad == before);
  REQUIRE_THROWS_AS(gea::average_gradients<float>(one, {&grad}, -1), gea::value_error);
}

namespace {

// A minibatch of n steps over `tasks` tasks with a value loss and entropies.
struct Minibatch {
  gea::Vector<double> log_probs, old_log_probs, advantages, returns, values, entropies;
  gea::TaskIdVector tasks;
  explicit Minibatch(gea::Index n, std::int32_t num_tasks, std::uint64_t seed)
      : log_probs(n), old_log_probs(n), advantages(n), returns(n), values(n), entropies(n), tasks(n) {
    gea::Rng rng(seed);
    for (gea::Index i = 0; i < n; ++i) {
      old_log_probs(i) = -1.0 - rng.uniform01();
      log_probs(i) = old_log_probs(i) + 0.3 * rng.normal();
      tasks(i) = std::int32_t(rng.below(std::uint64_t(num_tasks)));
      advantages(i) = rng.normal(2.0 * tasks(i), 1.0 + 10.0 * tasks(i));
      returns(i) = rng.normal();
      values(i) = rng.normal();
      entropies(i) = rng.uniform01();
    }
  }
  gea::PpoBatchD batch(bool with_tasks) const {
    gea::PpoBatchD b;
    b.log_probs = log_probs;
    b.old_log_probs = old_log_probs;
    b.advantages = advantages;
    b.returns = returns;
    b.values = values;
    b.entropies = entropies;
    if (with_tasks) b.task_ids = tasks;
    return b;
  }
};

void require_same(const gea::PpoResultD& a, const gea::PpoResultD& b) {
  REQUIRE(a.loss == b.loss);
  REQUIRE(a.policy_loss == b.policy_loss);
  REQUIRE(a.value_loss == b.value_loss);
  REQUIRE(a.entropy == b.entropy);
  REQUIRE(a.d_log_probs == b.d_log_probs);
  REQUIRE(a.d_values == b.d_values);
  REQUIRE(a.d_entropies == b.d_entropies);
}

}  // namespace

// The collective loss on one process is the one-process loss, bit for bit,
// pooled and per task, normalised or not.
TEST_CASE("ppo_loss(comm) on one process is ppo_loss()", "[distributed][rl][ppo]") {
  gea::SingleProcess one;
  const Minibatch m(40, 3, 5);
  gea::PpoOptions o;
  o.entropy_coef = 0.01;
  for (const bool norm : {true, false}) {
    o.normalize_advantages = norm;
    o.num_tasks = 0;
    require_same(gea::ppo_loss(one, m.batch(false), o), gea::ppo_loss(m.batch(false), o));
    o.num_tasks = 3;
    require_same(gea::ppo_loss(one, m.batch(true), o), gea::ppo_loss(m.batch(true), o));
  }
  o.normalize_advantages = true;
  gea::PpoResultD into;
  gea::PpoLossWorkspace ws;
  gea::ppo_loss_into(one, m.batch(true), o, into, ws);
  require_same(into, gea::ppo_loss(m.batch(true), o));
  // A bad batch is its own error on one process too (nobody else to tell).
  gea::PpoBatchD bad = m.batch(false);
  GEA_REQUIRE_THROWS(gea::ppo_loss(one, bad, o), gea::shape_error, Catch::Contains("task_ids has 0 entries"));
  o.num_tasks = 0;
  gea::Vector<double> nan_adv = m.advantages;
  nan_adv(3) = std::nan("");
  bad.advantages = nan_adv;
  GEA_REQUIRE_THROWS(gea::ppo_loss(one, bad, o), gea::value_error, Catch::Contains("advantages has a non-finite"));
}

TEST_CASE("task_advantage_moments(comm) and popart_update(comm) per task on one process", "[distributed][rl][popart]") {
  gea::SingleProcess one;
  const Minibatch m(30, 4, 8);
  const auto local = gea::task_advantage_moments(m.advantages, m.tasks, 4);
  const auto reduced = gea::task_advantage_moments(one, m.advantages, m.tasks, 4);
  REQUIRE(local.size() == 4);
  REQUIRE(reduced.size() == 4);
  for (std::size_t k = 0; k < 4; ++k) {
    REQUIRE(local[k].mean == reduced[k].mean);
    REQUIRE(local[k].std == reduced[k].std);
    REQUIRE(local[k].count == reduced[k].count);
  }
  GEA_REQUIRE_THROWS(gea::task_advantage_moments(one, m.advantages, m.tasks, 0), gea::value_error,
                     Catch::Contains("num_tasks must be >= 1, got 0"));

  gea::MlpT<double> head_a({3, 5, 4}, gea::Activation::tanh, 2), head_b = head_a;
  gea::MultiTaskPopArtD pa(4), pb(4);
  pa.update(m.returns, m.tasks, head_a);
  gea::popart_update(one, pb, m.returns, m.tasks, head_b);
  for (gea::Index k = 0; k < 4; ++k) {
    REQUIRE(pa.mean(k) == pb.mean(k));
    REQUIRE(pa.stddev(k) == pb.stddev(k));
  }
  REQUIRE(head_a.parameters() == head_b.parameters());
  gea::MlpT<double> wrong({3, 5, 2}, gea::Activation::tanh, 2);
  GEA_REQUIRE_THROWS(gea::popart_update(one, pb, m.returns, m.tasks, wrong), gea::shape_error,
                     Catch::Contains("one per task (4)"));
}

// The collective reductions flatten a T x E matrix in t * E + e order, as
// the one-process ones: a 2 x 3 row-major matrix, its column-major copy and
// its flat vector give the same moments per task (read column by column, the
// values would pair with other tasks).
TEST_CASE("RL reductions read a T x E matrix row by row", "[distributed][rl]") {
  gea::SingleProcess one;
  const gea::RowMatrix<double> adv = (gea::RowMatrix<double>(2, 3) << 1, 2, 30, 4, 50, 6).finished();
  const gea::RowMatrix<std::int32_t> ids = (gea::RowMatrix<std::int32_t>(2, 3) << 0, 0, 1, 0, 1, 0).finished();
  const gea::Vector<double> flat = (gea::Vector<double>(6) << 1, 2, 30, 4, 50, 6).finished();
  const gea::TaskIdVector flat_ids = (gea::TaskIdVector(6) << 0, 0, 1, 0, 1, 0).finished();
  const Eigen::MatrixXd col_major = adv;
  const Eigen::Matrix<std::int32_t, Eigen::Dynamic, Eigen::Dynamic> col_ids = ids;
  for (const auto& got : {gea::task_advantage_moments(one, adv, ids, 2), gea::task_advantage_moments(one, col_major, col_ids, 2),
                          gea::task_advantage_moments(one, flat, flat_ids, 2)}) {
    REQUIRE(got[0].count == 4);
    REQUIRE(got[0].mean == Approx(13.0 / 4));
    REQUIRE(got[1].count == 2);
    REQUIRE(got[1].mean == Approx(40.0));
    REQUIRE(got[1].std == Approx(std::sqrt(200.0)));
  }
  REQUIRE(gea::advantage_moments(one, adv).mean == Approx(93.0 / 6));
  // PopArt from a T x E matrix of returns: what PopArt::update() does with it.
  gea::MlpT<double> head_a({2, 3, 1}, gea::Activation::tanh, 1), head_b = head_a;
  gea::PopArtD pa, pb;
  pa.update(adv, head_a);
  gea::popart_update(one, pb, adv, head_b);
  REQUIRE(pa.mean() == pb.mean());
  REQUIRE(pa.stddev() == pb.stddev());
}
