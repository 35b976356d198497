#include <catch2/catch.hpp>

#include <gea/rl/ppo_loss.hpp>
#include <gea/rl/step_tokens.hpp>
#include <gea/rl/token_head.hpp>
#include <gea/io/safetensors.hpp>

#include "gea_test.hpp"

namespace {

template <class S>
using M = gea::RowMatrix<S>;

struct PpoFixture {
  gea::SafetensorsFile file;
  gea::AllowedTokens allowed;
  gea::StepTokens steps;
  std::int32_t first_id = 0;

  PpoFixture() : file(gea::SafetensorsFile::load(gea_test::data("ppo_loss.safetensors"))) {
    const auto& meta = file.metadata();
    first_id = std::stoi(meta.at("first_id"));
    allowed.add_range(std::stoi(meta.at("range_first")), std::stoi(meta.at("range_end")));
    allowed.add(file.tensor<std::int32_t>("list_set"));
    std::vector<gea::Index> counts;
    for (auto c : file.tensor<std::int64_t>("counts")) counts.push_back(gea::Index(c));
    steps = gea::StepTokens::from_counts(counts);
  }
  double meta(const char* key) const { return std::stod(file.metadata().at(key)); }
};

// Compares two log-softmax matrices: the same -inf pattern, close finite entries.
template <class A, class B>
double masked_rel_err(const A& a, const B& b) {
  double worst = 0;
  for (gea::Index i = 0; i < b.rows(); ++i)
    for (gea::Index j = 0; j < b.cols(); ++j) {
      if (std::isinf(double(b(i, j))) != std::isinf(double(a(i, j)))) return INFINITY;
      if (!std::isinf(double(b(i, j))))
        worst = std::max(worst, std::abs(double(a(i, j)) - double(b(i, j))) / (1 + std::abs(double(b(i, j)))));
    }
  return worst;
}

template <class S>
void check_ppo_against_torch(double tol) {
  PpoFixture fx;
  const auto& f = fx.file;
  gea::TokenPolicyHeadT<S> head(fx.first_id);
  const M<S> logits = f.matrix<S>("logits");
  head.evaluate(logits, fx.allowed, gea::TokenIdVector(f.vector<std::int32_t>("row_sets")),
                f.vector<std::int32_t>("taken"));
  CHECK(masked_rel_err(head.log_softmax(), f.matrix<double>("log_softmax")) < tol);
  CHECK(gea_test::rel_err(head.log_probs(), f.vector<double>("token_log_probs")) < tol);
  CHECK(gea_test::rel_err(head.entropies(), f.vector<double>("token_entropies")) < tol);
  const gea::Vector<S> step_log_probs = fx.steps.sum(head.log_probs());
  const gea::Vector<S> step_entropies = fx.steps.sum(head.entropies());
  CHECK(gea_test::rel_err(step_log_probs, f.vector<double>("step_log_probs")) < tol);
  CHECK(gea_test::rel_err(step_entropies, f.vector<double>("step_entropies")) < tol);
  const gea::Vector<S> old_log_probs = f.vector<S>("old_log_probs"), advantages = f.vector<S>("advantages"),
                       returns = f.vector<S>("returns"), values = f.vector<S>("values"),
                       old_values = f.vector<S>("old_values");
  gea::PpoBatchT<S> batch;
  batch.log_probs = step_log_probs;
  batch.entropies = step_entropies;
  batch.old_log_probs = old_log_probs;
  batch.advantages = advantages;
  batch.returns = returns;
  batch.values = values;
  batch.old_values = old_values;
  for (const char* mode : {"none", "mse", "clipped_max", "clipped_prediction"})
    for (bool norm : {true, false}) {
      const std::string tag = std::string(mode) + (norm ? ".norm" : ".raw");
      INFO("case " << tag);
      gea::PpoOptions o;
      o.clip = fx.meta("clip");
      o.value_loss = gea::from_string<gea::ValueLoss>(mode);
      o.value_clip = fx.meta("value_clip");
      o.value_coef = fx.meta("value_coef");
      o.entropy_coef = fx.meta("entropy_coef");
      o.normalize_advantages = norm;
      const auto r = gea::ppo_loss(batch, o);
      const auto s = f.vector<double>(tag + ".scalars");
      const double got[] = {r.loss, r.policy_loss, r.value_loss, r.entropy, r.approx_kl_k1, r.approx_kl_k3,
                            r.clip_fraction, r.explained_variance};
      for (int k = 0; k < 8; ++k) {
        INFO("scalar " << k);
        CHECK(std::abs(got[k] - s(k)) < tol * (1 + std::abs(s(k))));
      }
      CHECK(gea_test::rel_err(r.d_log_probs, f.vector<double>(tag + ".d_step_log_probs")) < tol);
      if (o.value_loss != gea::ValueLoss::none) {
        CHECK(gea_test::rel_err(r.d_values, f.vector<double>(tag + ".d_values")) < tol);
      } else {
        CHECK(r.d_values.size() == 0);
      }
      M<S> d_logits = M<S>::Zero(logits.rows(), logits.cols());
      head.add_gradient(fx.steps, r.d_log_probs, r.d_entropies, d_logits);
      CHECK(gea_test::rel_err(d_logits, f.matrix<double>(tag + ".d_logits")) < tol);
    }
}

}  // namespace

TEST_CASE("PPO loss, parts and gradients match PyTorch autograd", "[ppo][golden]") {
  check_ppo_against_torch<double>(1e-12);
  check_ppo_against_torch<float>(2e-5);
}

TEST_CASE("PPO policy gradient follows the clipping rule", "[ppo]") {
  // One step per case: A > 0 clips above 1 + clip, A < 0 below 1 - clip.
  gea::PpoOptions o;
  o.value_loss = gea::ValueLoss::none;
  o.normalize_advantages = false;
  const gea::Vector<double> zero = gea::Vector<double>::Zero(4);
  const gea::Vector<double> log_probs =
      (gea::Vector<double>(4) << std::log(1.5), std::log(1.5), std::log(0.5), std::log(1.1)).finished();
  const gea::Vector<double> advantages = (gea::Vector<double>(4) << 2.0, -2.0, -1.0, 3.0).finished();
  gea::PpoBatchT<double> b;
  b.old_log_probs = zero;
  b.log_probs = log_probs;
  b.advantages = advantages;
  const auto r = gea::ppo_loss(b, o);
  // d/dlogp = -A r / N where the unclipped term is the max, else 0.
  REQUIRE(r.d_log_probs(0) == 0.0);
  REQUIRE(r.d_log_probs(1) == Approx(2.0 * 1.5 / 4));
  REQUIRE(r.d_log_probs(2) == 0.0);
  REQUIRE(r.d_log_probs(3) == Approx(-3.0 * 1.1 / 4));
  REQUIRE(r.clip_fraction == 0.75);
  REQUIRE(r.policy_loss == Approx((-2.0 * 1.2 + 2.0 * 1.5 + 1.0 * 0.8 - 3.0 * 1.1) / 4));
  // At ratio 1 everywhere the KL estimates are 0 and nothing clips.
  b.log_probs = b.old_log_probs;
  const auto same = gea::ppo_loss(b, o);
  REQUIRE(same.approx_kl_k1 == 0.0);
  REQUIRE(same.approx_kl_k3 == 0.0);
  REQUIRE(same.clip_fraction == 0.0);
  REQUIRE(same.policy_loss == Approx(-advantages.mean()));
}

TEST_CASE("PPO options default to GEA's clip and reject bad values", "[ppo][errors]") {
  const gea::PpoOptions o;
  REQUIRE(o.clip == 0.2);
  REQUIRE(o.normalize_advantages);
  REQUIRE_THROWS_AS(gea::from_string<gea::ValueLoss>("huber"), gea::value_error);
  for (auto v : {gea::ValueLoss::none, gea::ValueLoss::mse, gea::ValueLoss::clipped_max,
                 gea::ValueLoss::clipped_prediction})
    REQUIRE(gea::from_string<gea::ValueLoss>(gea::to_string(v)) == v);
  const gea::Vector<double> zeros = gea::Vector<double>::Zero(3), ones = gea::Vector<double>::Ones(3);
  gea::PpoBatchT<double> b;
  b.log_probs = zeros;
  b.old_log_probs = zeros;
  b.advantages = ones;
  b.returns = ones;
  b.values = zeros;
  REQUIRE_NOTHROW(gea::ppo_loss(b));
  gea::PpoOptions bad;
  bad.clip = -0.1;
  REQUIRE_THROWS_AS(gea::ppo_loss(b, bad), gea::value_error);
  bad = {};
  bad.entropy_coef = std::nan("");
  REQUIRE_THROWS_AS(gea::ppo_loss(b, bad), gea::value_error);
}

TEST_CASE("PpoOptions::validate() names the field, the rule and the value", "[ppo][errors]") {
  REQUIRE_NOTHROW(gea::PpoOptions{}.validate());
  gea::PpoOptions o;
  o.value_clip = -1;
  GEA_REQUIRE_THROWS(o.validate(), gea::value_error,
                     Catch::Contains("gea::PpoOptions::validate(): value_clip must be finite and >= 0, got -1"));
  o = {};
  o.value_coef = INFINITY;
  GEA_REQUIRE_THROWS(o.validate(), gea::value_error, Catch::Contains("value_coef must be finite and >= 0, got inf"));
  o = {};
  o.value_loss = gea::ValueLoss(9);
  GEA_REQUIRE_THROWS(o.validate(), gea::value_error, Catch::Contains("value_loss must be one of"));
  o = {};
  o.entropy_normalization = gea::EntropyNormalization(5);
  GEA_REQUIRE_THROWS(o.validate(), gea::value_error,
                     Catch::Contains("entropy_normalization must be none or max_entropy"));
  // ppo_loss() calls it first.
  o = {};
  o.clip = -0.5;
  GEA_REQUIRE_THROWS(gea::ppo_loss(gea::PpoBatch{}, o), gea::value_error,
                     Catch::Contains("gea::PpoOptions::validate(): clip must be finite and >= 0, got -0.5"));
}

namespace {
// A minibatch that owns its numbers, for tests that change one of them.
struct OwnedBatch {
  gea::Vector<float> log_probs = gea::Vector<float>::Zero(4), old_log_probs = gea::Vector<float>::Zero(4),
                     advantages = gea::Vector<float>::LinSpaced(4, -1, 1), returns = gea::Vector<float>::Ones(4),
                     values = gea::Vector<float>::Zero(4);
  gea::PpoBatch view() const {
    gea::PpoBatch b;
    b.log_probs = log_probs;
    b.old_log_probs = old_log_probs;
    b.advantages = advantages;
    b.returns = returns;
    b.values = values;
    return b;
  }
};
}  // namespace

TEST_CASE("PPO loss rejects bad minibatches", "[ppo][errors]") {
  const OwnedBatch owned;
  const gea::PpoBatch b = owned.view();
  REQUIRE_NOTHROW(gea::ppo_loss(b));
  OwnedBatch c;
  auto with = [&](auto change) {
    c = owned;
    gea::PpoBatch v = c.view();
    change(c, v);
    return v;
  };
  GEA_REQUIRE_THROWS(gea::ppo_loss(with([](auto& o, auto& v) { v.old_log_probs = {o.old_log_probs.data(), 3}; })),
                     gea::shape_error,
                     Catch::Contains("gea::ppo_loss()") && Catch::Contains("old_log_probs has 3 entries, expected 4"));
  REQUIRE_THROWS_AS(gea::ppo_loss(with([](auto&, auto& v) { v.returns = {}; })), gea::shape_error);
  GEA_REQUIRE_THROWS(gea::ppo_loss(with([](auto& o, auto&) { o.values(2) = NAN; })), gea::value_error,
                     Catch::Contains("values has a non-finite value"));
  REQUIRE_THROWS_AS(gea::ppo_loss(with([](auto& o, auto&) { o.advantages(0) = INFINITY; })), gea::value_error);
  REQUIRE_THROWS_AS(gea::ppo_loss(with([](auto& o, auto&) { o.log_probs(1) = NAN; })), gea::value_error);
  REQUIRE_THROWS_AS(gea::ppo_loss(gea::PpoBatchT<float>{}), gea::shape_error);
  gea::PpoOptions clipped;
  clipped.value_loss = gea::ValueLoss::clipped_max;
  GEA_REQUIRE_THROWS(gea::ppo_loss(b, clipped), gea::shape_error, Catch::Contains("old_values has 0 entries"));
  gea::PpoOptions ent;
  ent.entropy_coef = 0.01;
  REQUIRE_THROWS_AS(gea::ppo_loss(b, ent), gea::shape_error);
  // Normalising one advantage would divide by a zero-sample std.
  const gea::PpoBatch one = with([](auto&, auto& v) {
    for (auto* f : {&v.log_probs, &v.old_log_probs, &v.advantages, &v.returns, &v.values}) *f = {f->data(), 1};
  });
  REQUIRE_THROWS_AS(gea::ppo_loss(one), gea::value_error);
  gea::PpoOptions raw;
  raw.normalize_advantages = false;
  REQUIRE_NOTHROW(gea::ppo_loss(one, raw));
}

TEST_CASE("Explained variance", "[ppo]") {
  gea::Vector<double> y(4), p(4);
  y << 1, 2, 3, 4;
  p << 1, 2, 3, 4;
  REQUIRE(gea::explained_variance(p, y) == 1.0);
  p.setConstant(2.5);
  REQUIRE(gea::explained_variance(p, y) == Approx(0.0).margin(1e-15));
  REQUIRE(std::isnan(gea::explained_variance(p, gea::Vector<double>::Ones(4))));
  REQUIRE_THROWS_AS(gea::explained_variance(p, gea::Vector<double>::Ones(3)), gea::shape_error);
  // A NaN input is an error, not a NaN that reads as "constant target".
  gea::Vector<double> bad = y;
  bad(2) = NAN;
  GEA_REQUIRE_THROWS(gea::explained_variance(bad, y), gea::value_error,
                     Catch::Contains("gea::explained_variance(): prediction has a non-finite value") &&
                         Catch::Contains("row 2"));
  GEA_REQUIRE_THROWS(gea::explained_variance(y, bad), gea::value_error, Catch::Contains("target has a non-finite"));
}

// A T x E matrix is read row by row, so a vector in t * E + e order pairs with
// it entry by entry (a column-major reading would pair (0, 1) with entry 2).
TEST_CASE("Explained variance reads a T x E matrix in row-major order", "[ppo]") {
  const gea::RowMatrix<double> target = (gea::RowMatrix<double>(3, 2) << 1, 2, 3, 5, 8, 13).finished();
  const gea::Vector<double> flat = (gea::Vector<double>(6) << 1, 2, 3, 5, 8, 13).finished();
  const gea::Vector<double> near = (gea::Vector<double>(6) << 1.5, 2, 3, 5, 8, 12).finished();
  REQUIRE(gea::explained_variance(flat, target) == 1.0);
  const double expected = gea::explained_variance(near, flat);
  REQUIRE(expected < 1.0);
  REQUIRE(gea::explained_variance(near, target) == expected);
  REQUIRE(gea::explained_variance(target, near) == gea::explained_variance(flat, near));
  const Eigen::MatrixXd col_major = target;  // the same matrix in the other storage order
  REQUIRE(gea::explained_variance(near, col_major) == expected);
  REQUIRE(gea::explained_variance(near.transpose(), target) == expected);
}

// ppo_loss_into() reuses the caller's result and gives what ppo_loss() gives,
// also after a call with other options left buffers behind.
TEST_CASE("ppo_loss_into equals ppo_loss and resets every field", "[rl][ppo]") {
  gea::Rng rng(3);
  const gea::Index n = 1500;  // more than one block of steps
  gea::Vector<float> log_probs(n), old_log_probs(n), advantages(n), returns(n), values(n), entropies(n);
  for (gea::Index i = 0; i < n; ++i) {
    log_probs(i) = float(rng.normal() * 0.3 - 2);
    old_log_probs(i) = log_probs(i) + float(rng.normal() * 0.2);
    advantages(i) = float(rng.normal());
    returns(i) = float(rng.normal());
    values(i) = float(rng.normal());
    entropies(i) = float(rng.uniform(0, 2));
  }
  gea::PpoBatch b;
  b.log_probs = log_probs;
  b.old_log_probs = old_log_probs;
  b.advantages = advantages;
  b.returns = returns;
  b.values = values;
  b.entropies = entropies;
  gea::PpoOptions with_value;
  with_value.value_loss = gea::ValueLoss::mse;
  with_value.entropy_coef = 0.01;
  gea::PpoOptions policy_only;
  policy_only.value_loss = gea::ValueLoss::none;
  policy_only.entropy_coef = 0.0;
  gea::PpoResult r;
  gea::PpoLossWorkspace ws;
  gea::ppo_loss_into(b, with_value, r, ws);
  REQUIRE(r.d_values.size() == n);
  gea::ppo_loss_into(b, policy_only, r, ws);
  const gea::PpoResult fresh = gea::ppo_loss(b, policy_only);
  REQUIRE(r.loss == fresh.loss);
  REQUIRE(r.policy_loss == fresh.policy_loss);
  REQUIRE(r.value_loss == 0);
  REQUIRE(r.entropy == fresh.entropy);  // reported when entropies are given
  REQUIRE(r.clip_fraction == fresh.clip_fraction);
  REQUIRE(r.d_log_probs == fresh.d_log_probs);
  REQUIRE(r.d_values.size() == 0);
  REQUIRE(r.d_entropies == fresh.d_entropies);
  b.entropies = {};
  gea::ppo_loss_into(b, policy_only, r, ws);
  REQUIRE(r.entropy == 0);
  REQUIRE(r.d_entropies.size() == 0);
  REQUIRE(std::isnan(r.explained_variance) == std::isnan(fresh.explained_variance));
}
