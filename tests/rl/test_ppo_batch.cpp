#include <catch2/catch.hpp>

#include <gea/rl/minibatch.hpp>
#include <gea/rl/ppo_batch.hpp>
#include <gea/rl/ppo_loss.hpp>
#include <gea/random.hpp>

#include <type_traits>
#include <utility>
#include <vector>

#include "gea_test.hpp"

namespace {

using View = gea::PpoBatch::View;

// A view keeps a pointer: it binds to storage that outlives it, never to a temporary.
static_assert(std::is_constructible_v<View, const gea::Vector<float>&>);
static_assert(std::is_constructible_v<View, gea::Vector<float>&>);
static_assert(std::is_constructible_v<View, const gea::RowMatrix<float>&>);
static_assert(std::is_constructible_v<View, Eigen::Map<const gea::Vector<float>>>);
static_assert(!std::is_constructible_v<View, gea::Vector<float>>, "a temporary vector would dangle");
static_assert(!std::is_constructible_v<View, const gea::Vector<float>>, "a const temporary would dangle");
static_assert(!std::is_constructible_v<View, const gea::Vector<float>&&>, "std::move(const_obj) would dangle");
static_assert(!std::is_constructible_v<View, gea::RowMatrix<float>>, "a temporary matrix would dangle");
static_assert(!std::is_constructible_v<View, const gea::RowMatrix<float>>);
// An expression has no storage to point at.
static_assert(!std::is_constructible_v<View, decltype(gea::Vector<float>() * 2.0f)>);

// The same through assignment, the way a batch is filled.
template <class T, class = void>
struct can_assign : std::false_type {};
template <class T>
struct can_assign<T, std::void_t<decltype(std::declval<gea::PpoBatch&>().log_probs = std::declval<T>())>>
    : std::true_type {};
static_assert(can_assign<const gea::Vector<float>&>::value);
static_assert(!can_assign<gea::Vector<float>>::value);
static_assert(!can_assign<const gea::Vector<float>>::value);

}  // namespace

TEST_CASE("PpoBatch views read the caller's storage in t * E + e order", "[ppo][batch]") {
  const gea::RowMatrix<float> rollout = (gea::RowMatrix<float>(2, 3) << 1, 2, 3, 4, 5, 6).finished();
  const View whole(rollout);
  REQUIRE(whole.size() == 6);
  REQUIRE(whole.data() == rollout.data());
  REQUIRE(whole(4) == 5);
  const gea::Vector<float> v = gea::Vector<float>::LinSpaced(5, 0, 4);
  const View segment(v.segment(1, 3));
  REQUIRE(segment.size() == 3);
  REQUIRE(segment(0) == 1);
  REQUIRE(View(Eigen::Map<const gea::Vector<float>>(v.data(), 2)).size() == 2);
  REQUIRE(View(rollout.row(1))(2) == 6);  // a row of a row-major matrix is contiguous
  REQUIRE(View(rollout.topRows(1)).size() == 3);
  // A column of a row-major T x E matrix is strided, a column-major matrix is out of t * E + e order.
  GEA_REQUIRE_THROWS(View(rollout.col(1)), gea::shape_error,
                     Catch::Contains("gea::PpoBatch::View::View(): a 2 x 1 block with strides (3, ") &&
                         Catch::Contains("is not a contiguous list in row-major order"));
  const Eigen::MatrixXf col_major = rollout;
  REQUIRE_THROWS_AS(View(Eigen::Map<const Eigen::MatrixXf>(col_major.data(), 2, 3)), gea::shape_error);
  REQUIRE_THROWS_AS(View(rollout.leftCols(2)), gea::shape_error);
  GEA_REQUIRE_THROWS(View(nullptr, 3), gea::value_error, Catch::Contains("need a non-null pointer for 3 values"));
  REQUIRE(View().empty());
}

TEST_CASE("gather_ppo_batch_into copies a minibatch's entries into reused buffers", "[ppo][batch]") {
  const gea::Index t = 4, e = 3;
  gea::RowMatrix<float> advantages(t, e), returns(t, e);
  gea::Vector<float> old_log_probs(t * e);
  for (gea::Index i = 0; i < t * e; ++i) {
    advantages(i / e, i % e) = float(i);
    returns(i / e, i % e) = float(100 + i);
    old_log_probs(i) = float(-i);
  }
  gea::PpoBatch rollout;
  rollout.advantages = advantages;
  rollout.returns = returns;
  rollout.old_log_probs = old_log_probs;
  const gea::Vector<float> current = gea::Vector<float>::Constant(3, -0.5f);
  gea::PpoBatch batch;
  batch.log_probs = current;  // the policy's own numbers: left alone
  gea::PpoBatchBuffers buffers;
  const std::vector<gea::Index> idx = {7, 2, 11};  // (2, 1), (0, 2), (3, 2)
  gea::gather_ppo_batch_into(rollout, idx, batch, buffers);
  REQUIRE(batch.log_probs.data() == current.data());
  REQUIRE(batch.advantages.map() == (gea::Vector<float>(3) << 7, 2, 11).finished());
  REQUIRE(batch.returns.map() == (gea::Vector<float>(3) << 107, 102, 111).finished());
  REQUIRE(batch.old_log_probs.map() == (gea::Vector<float>(3) << -7, -2, -11).finished());
  REQUIRE(batch.advantages.data() == buffers.advantages.data());
  REQUIRE(batch.values.empty());
  // The loss of the gathered batch is the loss of the same numbers copied by hand.
  gea::PpoOptions o;
  o.value_loss = gea::ValueLoss::none;
  const gea::Vector<float> adv = batch.advantages.map(), old = batch.old_log_probs.map();
  gea::PpoBatch by_hand;
  by_hand.log_probs = current;
  by_hand.advantages = adv;
  by_hand.old_log_probs = old;
  REQUIRE(gea::ppo_loss(batch, o).loss == gea::ppo_loss(by_hand, o).loss);
  // A second minibatch of the same size reuses the buffers.
  const float* before = buffers.advantages.data();
  gea::gather_ppo_batch_into(rollout, {0, 1, 2}, batch, buffers);
  REQUIRE(buffers.advantages.data() == before);
  REQUIRE(batch.advantages(2) == 2);
}

TEST_CASE("gather_ppo_batch_into rejects bad indices and rollouts", "[ppo][batch][errors]") {
  const gea::Vector<float> a = gea::Vector<float>::Zero(6), b = gea::Vector<float>::Zero(5);
  gea::PpoBatch rollout, batch;
  gea::PpoBatchBuffers buffers;
  GEA_REQUIRE_THROWS(gea::gather_ppo_batch_into(rollout, {0}, batch, buffers), gea::shape_error,
                     Catch::Contains("gea::gather_ppo_batch_into(): every field of the rollout is empty"));
  rollout.advantages = a;
  GEA_REQUIRE_THROWS(gea::gather_ppo_batch_into(rollout, {0, 6}, batch, buffers), gea::value_error,
                     Catch::Contains("index 6 at position 1 is outside the rollout's [0, 6)"));
  REQUIRE_THROWS_AS(gea::gather_ppo_batch_into(rollout, {-1}, batch, buffers), gea::value_error);
  rollout.returns = b;
  GEA_REQUIRE_THROWS(gea::gather_ppo_batch_into(rollout, {0}, batch, buffers), gea::shape_error,
                     Catch::Contains("the rollout's fields have 6 and 5 entries, expected one size"));
}

// Epochs of minibatches from the sampler, gathered from a T x E rollout, give
// the losses of minibatches copied out with Eigen's indexing (the old way).
TEST_CASE("Gathered minibatches give the losses of copied ones, bit for bit", "[ppo][batch]") {
  const gea::Index t = 16, e = 5;
  gea::Rng rng(11);
  gea::RowMatrix<float> adv(t, e), ret(t, e), old_values(t, e), old_lp(t, e);
  for (gea::Index i = 0; i < t; ++i)
    for (gea::Index j = 0; j < e; ++j) {
      adv(i, j) = float(rng.normal());
      ret(i, j) = float(rng.normal());
      old_values(i, j) = float(rng.normal());
      old_lp(i, j) = float(rng.normal() * 0.2 - 1);
    }
  gea::PpoBatch rollout;
  rollout.advantages = adv;
  rollout.returns = ret;
  rollout.old_values = old_values;
  rollout.old_log_probs = old_lp;
  const gea::MinibatchSampler sampler(t, e, {2, 4, gea::MinibatchOver::samples});
  gea::PpoOptions o;
  o.value_loss = gea::ValueLoss::clipped_max;
  gea::PpoBatch batch;
  gea::PpoBatchBuffers buffers;
  gea::PpoResult r;
  gea::PpoLossWorkspace ws;
  const Eigen::Map<const gea::Vector<float>> flat_adv(adv.data(), t * e), flat_ret(ret.data(), t * e),
      flat_old_v(old_values.data(), t * e), flat_old_lp(old_lp.data(), t * e);
  for (const auto& idx : sampler.schedule(rng)) {
    const gea::Index n = gea::Index(idx.size());
    gea::Vector<float> lp(n), v(n);
    for (gea::Index i = 0; i < n; ++i) {
      lp(i) = float(rng.normal() * 0.2 - 1);
      v(i) = float(rng.normal());
    }
    batch.log_probs = lp;
    batch.values = v;
    gea::gather_ppo_batch_into(rollout, idx, batch, buffers);
    gea::ppo_loss_into(batch, o, r, ws);
    const gea::Vector<float> c_adv = flat_adv(idx), c_ret = flat_ret(idx), c_ov = flat_old_v(idx),
                             c_olp = flat_old_lp(idx);
    gea::PpoBatch copied;
    copied.log_probs = lp;
    copied.values = v;
    copied.advantages = c_adv;
    copied.returns = c_ret;
    copied.old_values = c_ov;
    copied.old_log_probs = c_olp;
    const gea::PpoResult want = gea::ppo_loss(copied, o);
    REQUIRE(r.loss == want.loss);
    REQUIRE(r.value_loss == want.value_loss);
    REQUIRE(r.explained_variance == want.explained_variance);
    REQUIRE(r.d_log_probs == want.d_log_probs);
    REQUIRE(r.d_values == want.d_values);
  }
}
