// Per-task statistics for multi-task RL: PPO's advantages normalised per task
// and multi-task PopArt, each against a direct computation.
#include <catch2/catch.hpp>

#include <gea/nn/mlp.hpp>
#include <gea/rl/popart.hpp>
#include <gea/rl/ppo_batch.hpp>
#include <gea/rl/ppo_loss.hpp>

#include <cmath>
#include <cstdint>
#include <vector>

#include "gea_test.hpp"

namespace {

// The mean and (N - 1) standard deviation of the entries of `x` whose task is `k`.
struct Direct {
  double mean = 0, std = 0, count = 0;
};
Direct direct(const gea::Vector<double>& x, const gea::TaskIdVector& ids, std::int32_t k) {
  Direct d;
  for (gea::Index i = 0; i < x.size(); ++i)
    if (ids(i) == k) {
      d.mean += x(i);
      d.count += 1;
    }
  if (d.count == 0) return d;
  d.mean /= d.count;
  double sq = 0;
  for (gea::Index i = 0; i < x.size(); ++i)
    if (ids(i) == k) sq += (x(i) - d.mean) * (x(i) - d.mean);
  d.std = d.count > 1 ? std::sqrt(sq / (d.count - 1)) : 0.0;
  return d;
}

// Tasks 0 and 2 with 4 steps each on scales 100 and 0.01, task 3 with one
// step, task 1 absent (of 4).
struct TaskBatch {
  gea::Vector<double> adv = (gea::Vector<double>(9) << 120, 0.01, -80, 0.03, 300, -0.02, 5, 10, 0.00).finished();
  gea::TaskIdVector ids = (gea::TaskIdVector(9) << 0, 2, 0, 2, 0, 2, 3, 0, 2).finished();
  gea::Vector<double> log_probs = gea::Vector<double>::Constant(9, -0.7);

  // The minibatch of these steps with ratio 1 and no value loss; task ids when asked.
  gea::PpoBatchD batch(bool with_tasks) const {
    gea::PpoBatchD b;
    b.log_probs = log_probs;
    b.old_log_probs = log_probs;
    b.advantages = adv;
    if (with_tasks) b.task_ids = ids;
    return b;
  }
  static gea::PpoOptions options(std::int32_t num_tasks) {
    gea::PpoOptions o;
    o.value_loss = gea::ValueLoss::none;
    o.num_tasks = num_tasks;
    return o;
  }
};

}  // namespace

// With the new and old log-probs equal (ratio 1), the gradient of each step's
// log-prob is -A_norm / N: it shows the normalised advantages themselves.
TEST_CASE("ppo_loss() normalises the advantages per task with num_tasks", "[rl][ppo][tasks]") {
  const TaskBatch t;
  gea::PpoBatchD b = t.batch(true);
  const gea::PpoOptions o = TaskBatch::options(4);
  const gea::PpoResultD r = gea::ppo_loss(b, o);
  double policy = 0;
  for (gea::Index i = 0; i < 9; ++i) {
    const Direct d = direct(t.adv, t.ids, t.ids(i));
    const double expected = d.count > 1 ? (t.adv(i) - d.mean) / (d.std + gea::advantage_norm_eps) : 0.0;
    REQUIRE(r.d_log_probs(i) == Approx(-expected / 9).margin(1e-15));
    policy -= expected / 9;
  }
  REQUIRE(r.policy_loss == Approx(policy).margin(1e-15));
  // Within task 2, the normalised advantages differ by about 1 per task;
  // pooled with task 0's, their differences are almost nothing.
  const Direct d2 = direct(t.adv, t.ids, 2);
  const double spread = (r.d_log_probs(3) - r.d_log_probs(5)) * -9;  // steps 3 and 5: task 2's 0.03 and -0.02
  REQUIRE(spread == Approx(0.05 / (d2.std + gea::advantage_norm_eps)).epsilon(1e-12));
  REQUIRE(spread > 1.0);
  gea::PpoOptions pooled = o;
  pooled.num_tasks = 0;
  b.task_ids = {};
  const gea::PpoResultD p = gea::ppo_loss(b, pooled);
  REQUIRE((p.d_log_probs(3) - p.d_log_probs(5)) * -9 < 1e-3);
  // ppo_loss_into() computes the same, twice in one workspace.
  b.task_ids = t.ids;
  gea::PpoResultD into;
  gea::PpoLossWorkspace ws;
  gea::ppo_loss_into(b, o, into, ws);
  gea::ppo_loss_into(b, o, into, ws);
  REQUIRE(into.d_log_probs == r.d_log_probs);
}

TEST_CASE("task_advantage_moments() per task, a task absent or alone", "[rl][ppo][tasks]") {
  const TaskBatch t;
  const std::vector<gea::AdvantageMoments> m = gea::task_advantage_moments(t.adv, t.ids, 5);
  REQUIRE(m.size() == 5);
  for (std::int32_t k = 0; k < 5; ++k) {
    const Direct d = direct(t.adv, t.ids, k);
    REQUIRE(m[std::size_t(k)].count == d.count);
    REQUIRE(m[std::size_t(k)].mean == Approx(d.mean).margin(1e-14));
    REQUIRE(m[std::size_t(k)].std == Approx(d.std).margin(1e-14));
  }
  REQUIRE(m[1].count == 0);  // absent
  REQUIRE(m[3].std == 0);    // one step
  // A 3 x 3 row-major matrix of advantages with a matrix of ids: t * E + e.
  const gea::RowMatrix<double> adv = Eigen::Map<const gea::RowMatrix<double>>(t.adv.data(), 3, 3);
  const gea::RowMatrix<std::int32_t> ids = Eigen::Map<const gea::RowMatrix<std::int32_t>>(t.ids.data(), 3, 3);
  const auto from_matrix = gea::task_advantage_moments(adv, ids, 5);
  for (std::size_t k = 0; k < 5; ++k) REQUIRE(from_matrix[k].mean == m[k].mean);
  GEA_REQUIRE_THROWS(gea::task_advantage_moments(t.adv, t.ids, 3), gea::value_error,
                     Catch::Contains("task id 3 at flat index 6 is outside [0, 3)"));
  GEA_REQUIRE_THROWS(gea::task_advantage_moments(t.adv, gea::TaskIdVector(4), 5), gea::shape_error,
                     Catch::Contains("expected one size"));
}

TEST_CASE("ppo_loss() refuses task ids that do not fit num_tasks", "[rl][ppo][tasks][errors]") {
  const TaskBatch t;
  gea::PpoBatchD b = t.batch(false);
  gea::PpoOptions o = TaskBatch::options(-1);
  GEA_REQUIRE_THROWS(o.validate(), gea::value_error,
                     Catch::Equals("gea::PpoOptions::validate(): num_tasks must be >= 0, got -1"));
  o.num_tasks = 4;  // per task, but no ids
  GEA_REQUIRE_THROWS(gea::ppo_loss(b, o), gea::shape_error, Catch::Contains("task_ids has 0 entries, expected 9"));
  o.num_tasks = 0;  // ids, but one pool asked for
  b.task_ids = t.ids;
  GEA_REQUIRE_THROWS(gea::ppo_loss(b, o), gea::value_error, Catch::Contains("PpoOptions::num_tasks is 0"));
  o.num_tasks = 3;
  GEA_REQUIRE_THROWS(gea::ppo_loss(b, o), gea::value_error,
                     Catch::Contains("task id 3 at step 6 is outside [0, 3)"));
}

TEST_CASE("gather_ppo_batch_into() gathers the task ids", "[rl][ppo][tasks]") {
  const TaskBatch t;
  gea::PpoBatchD rollout, batch;
  rollout.advantages = t.adv;
  rollout.task_ids = t.ids;
  gea::PpoBatchBuffersD buffers;
  gea::gather_ppo_batch_into(rollout, {6, 1, 4}, batch, buffers);
  REQUIRE(batch.task_ids.size() == 3);
  REQUIRE(batch.task_ids(0) == 3);
  REQUIRE(batch.task_ids(1) == 2);
  REQUIRE(batch.task_ids(2) == 0);
  REQUIRE(batch.advantages(0) == 5);
  const gea::TaskIdVector short_ids = t.ids.head(4);
  rollout.task_ids = short_ids;
  GEA_REQUIRE_THROWS(gea::gather_ppo_batch_into(rollout, {0}, batch, buffers), gea::shape_error,
                     Catch::Contains("task_ids 4"));
}

// Hessel et al. (2019): each task's statistics come from its own returns, and
// the update rescales its own output so that sigma_k V_k + mu_k does not move.
TEST_CASE("MultiTaskPopArt keeps one mean and scale per task and preserves each task's outputs",
          "[rl][popart][tasks]") {
  constexpr std::int32_t K = 3;
  gea::MlpT<double> value({3, 8, K}, gea::Activation::tanh, 5);
  gea::MultiTaskPopArtD popart(K);
  const gea::RowMatrix<double> x = gea::RowMatrix<double>::Random(7, 3);
  auto unnormalised = [&](const gea::MultiTaskPopArtD& p) {
    const gea::RowMatrix<double> out = value.forward(x);
    gea::RowMatrix<double> u(out.rows(), K);
    for (gea::Index k = 0; k < K; ++k) u.col(k) = out.col(k).array() * p.stddev(k) + p.mean(k);
    return u;
  };
  const gea::RowMatrix<double> before = unnormalised(popart);
  const gea::Index last = value.num_layers() - 1;
  const gea::RowMatrix<double> row2 = value.weight(last).row(2);
  const double bias2 = value.bias(last)(2);

  // Task 0 with returns near 1000, task 1 near 0.1, task 2 absent.
  const gea::Vector<double> g1 = (gea::Vector<double>(6) << 1000, 0.1, 1200, 0.3, 900, 0.2).finished();
  const gea::TaskIdVector t1 = (gea::TaskIdVector(6) << 0, 1, 0, 1, 0, 1).finished();
  const std::vector<gea::PopArtStats> recorded = popart.stats();
  const gea::RowMatrix<double> old_out = value.forward(x);
  popart.update(g1, t1, value);
  for (std::int32_t k = 0; k < 2; ++k) {
    const Direct d = direct(g1, t1, k);
    const double population_std = std::sqrt(d.std * d.std * (d.count - 1) / d.count);
    REQUIRE(popart.mean(k) == Approx(d.mean).epsilon(1e-12));
    REQUIRE(popart.stddev(k) == Approx(population_std).epsilon(1e-10));
    REQUIRE(popart.count(k) == 3);
  }
  REQUIRE(popart.count(2) == 0);
  REQUIRE(popart.mean(2) == 0);
  REQUIRE(popart.stddev(2) == 1);
  REQUIRE(gea::RowMatrix<double>(value.weight(last).row(2)) == row2);  // the absent task's output is untouched
  REQUIRE(value.bias(last)(2) == bias2);
  REQUIRE(gea_test::rel_err(unnormalised(popart), before) < 1e-9);  // outputs near 1 become near 1000: 1e-13 of that
  // Each task's normalised targets are of size 1, the small task's too.
  const gea::Vector<double> n1 = popart.normalize(g1, t1);
  REQUIRE(std::abs(n1(1)) > 0.5);
  REQUIRE(gea_test::rel_err(popart.denormalize(n1, t1), g1) < 1e-12);

  // A second batch with all three tasks, then the rollout's old outputs in
  // the new units equal what the rescaled head gives, per task.
  const gea::RowMatrix<double> g2 = (gea::RowMatrix<double>(2, 3) << 500, 0.9, -3, 800, 0.5, 4).finished();
  const gea::RowMatrix<std::int32_t> t2 = (gea::RowMatrix<std::int32_t>(2, 3) << 0, 1, 2, 0, 1, 2).finished();
  popart.update(g2, t2, value);
  REQUIRE(popart.count(2) == 2);
  REQUIRE(popart.mean(2) == Approx(0.5));
  REQUIRE(gea_test::rel_err(unnormalised(popart), before) < 1e-9);
  const gea::TaskIdVector step_tasks = (gea::TaskIdVector(7) << 0, 1, 2, 2, 1, 0, 1).finished();
  const gea::Vector<double> old_selected = popart.task_outputs(old_out, step_tasks);
  const gea::Vector<double> now = popart.task_outputs(value.forward(x), step_tasks);
  REQUIRE(gea_test::rel_err(popart.renormalize(old_selected, step_tasks, recorded), now) < 1e-12);
  // The matrix of targets is read row by row, as its ids.
  const gea::Vector<double> n2 = popart.normalize(g2, t2);
  REQUIRE(n2(2) == Approx((-3 - popart.mean(2)) / popart.stddev(2)));

  // The gradient of each step's own output goes back to its column alone.
  const gea::Vector<double> d = gea::Vector<double>::LinSpaced(7, 1, 7);
  const gea::RowMatrix<double> d_out = popart.task_outputs_gradient(d, step_tasks);
  REQUIRE(d_out.rows() == 7);
  REQUIRE(d_out.cols() == K);
  REQUIRE(d_out(2, 2) == 3);
  REQUIRE(d_out.row(2).sum() == 3);
  REQUIRE(d_out.sum() == d.sum());
}

TEST_CASE("MultiTaskPopArt refuses bad tasks and layers", "[rl][popart][tasks][errors]") {
  GEA_REQUIRE_THROWS(gea::MultiTaskPopArt(0), gea::value_error, Catch::Contains("num_tasks must be >= 1, got 0"));
  gea::MultiTaskPopArtD popart(2);
  gea::MlpT<double> one_output({3, 4, 1}, gea::Activation::tanh, 1);
  const gea::Vector<double> g = gea::Vector<double>::Constant(2, 1.0);
  const gea::TaskIdVector ids = (gea::TaskIdVector(2) << 0, 1).finished();
  GEA_REQUIRE_THROWS(popart.update(g, ids, one_output), gea::shape_error, Catch::Contains("one output per task (2)"));
  const gea::TaskIdVector bad = (gea::TaskIdVector(2) << 0, 2).finished();
  gea::MlpT<double> two({3, 4, 2}, gea::Activation::tanh, 1);
  GEA_REQUIRE_THROWS(popart.update(g, bad, two), gea::value_error, Catch::Contains("task id 2 at flat index 1"));
  gea::Vector<double> nan = g;
  nan(0) = std::nan("");
  GEA_REQUIRE_THROWS(popart.update(nan, ids, two), gea::value_error, Catch::Contains("returns has a non-finite"));
  GEA_REQUIRE_THROWS(popart.renormalize(g, ids, {gea::PopArtStats{}}), gea::shape_error,
                     Catch::Contains("statistics of 1 tasks, expected 2"));
  GEA_REQUIRE_THROWS(popart.mean(5), gea::value_error, Catch::Contains("task 5 is outside [0, 2)"));
  const gea::RowMatrix<double> d(2, 2);
  GEA_REQUIRE_THROWS(popart.task_outputs_gradient(d, ids), gea::shape_error, Catch::Contains("must be a vector"));
}
