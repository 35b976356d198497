#include <catch2/catch.hpp>

#include <gea/rl/preset.hpp>
#include <gea/rl/token_head.hpp>
#include <gea/io/safetensors.hpp>

#include <cmath>

#include "gea_test.hpp"

namespace {

template <class S>
using M = gea::RowMatrix<S>;

// One minibatch of single-token steps in two environments (3 and 7 allowed
// ids), entropy weighted as mean(H / log K), against PyTorch autograd.
template <class S>
void check_entropy_normalisation(double tol) {
  const auto f = gea::SafetensorsFile::load(gea_test::data("ppo_entropy_norm.safetensors"));
  gea::AllowedTokens allowed;
  allowed.add_range(0, 3);
  allowed.add_range(0, 7);
  const M<S> logits = f.matrix<S>("logits");
  gea::TokenPolicyHeadT<S> head(0);
  head.evaluate(logits, allowed, gea::TokenIdVector(f.vector<std::int32_t>("env")), f.vector<std::int32_t>("taken"));
  const gea::Vector<S> old_log_probs = f.vector<S>("old_log_probs"), advantages = f.vector<S>("advantages"),
                       max_entropies = f.vector<S>("max_entropies");
  gea::PpoBatchT<S> b;
  b.log_probs = head.log_probs();
  b.entropies = head.entropies();
  b.old_log_probs = old_log_probs;
  b.advantages = advantages;
  b.max_entropies = max_entropies;
  gea::PpoOptions o = gea::RlPreset::gea().ppo;
  o.value_loss = gea::ValueLoss::none;
  o.entropy_coef = std::stod(f.metadata().at("entropy_coef"));
  const auto r = gea::ppo_loss(b, o);
  const auto s = f.vector<double>("scalars");
  CHECK(std::abs(r.loss - s(0)) < tol * (1 + std::abs(s(0))));
  CHECK(std::abs(r.policy_loss - s(1)) < tol * (1 + std::abs(s(1))));
  CHECK(std::abs(r.entropy - s(2)) < tol * (1 + std::abs(s(2))));
  M<S> d_logits = M<S>::Zero(logits.rows(), logits.cols());
  head.add_gradient(r.d_log_probs, r.d_entropies, d_logits);
  CHECK(gea_test::rel_err(d_logits, f.matrix<double>("d_logits")) < tol);
  // Unnormalised, the entropy term and the gradient differ: the fixture can tell.
  o.entropy_normalization = gea::EntropyNormalization::none;
  const auto plain = gea::ppo_loss(b, o);
  CHECK(std::abs(plain.entropy - s(2)) > 0.1);
}

}  // namespace

TEST_CASE("PPO with the entropy normalised per environment matches PyTorch autograd", "[ppo][golden]") {
  check_entropy_normalisation<double>(1e-12);
  check_entropy_normalisation<float>(2e-5);
}

TEST_CASE("The entropy normalisation needs a positive finite maximum per step", "[ppo][errors]") {
  const gea::Vector<double> zeros = gea::Vector<double>::Zero(3), advantages = gea::Vector<double>::LinSpaced(3, -1, 1),
                            entropies = gea::Vector<double>::Constant(3, 0.5);
  gea::Vector<double> max_entropies = gea::Vector<double>::Constant(3, std::log(4.0));
  gea::PpoBatchT<double> b;
  b.log_probs = zeros;
  b.old_log_probs = zeros;
  b.advantages = advantages;
  b.entropies = entropies;
  gea::PpoOptions o;
  o.value_loss = gea::ValueLoss::none;
  o.entropy_coef = 1e-4;
  o.entropy_normalization = gea::EntropyNormalization::max_entropy;
  GEA_REQUIRE_THROWS(gea::ppo_loss(b, o), gea::shape_error, Catch::Contains("max_entropies has 0 entries"));
  b.max_entropies = max_entropies;
  max_entropies(1) = 0.0;
  GEA_REQUIRE_THROWS(gea::ppo_loss(b, o), gea::value_error,
                     Catch::Contains("max_entropies must be > 0, got 0 at step 1"));
  max_entropies(1) = NAN;
  GEA_REQUIRE_THROWS(gea::ppo_loss(b, o), gea::value_error, Catch::Contains("max_entropies has a non-finite value"));
  max_entropies(1) = std::log(4.0);
  const auto r = gea::ppo_loss(b, o);
  CHECK(r.entropy == Approx(0.5 / std::log(4.0)));
  CHECK(r.d_entropies(2) == Approx(-1e-4 / 3 / std::log(4.0)));
  CHECK(gea::from_string<gea::EntropyNormalization>("max_entropy") == gea::EntropyNormalization::max_entropy);
}

TEST_CASE("RlPreset::gea() holds the paper's RL values", "[ppo][preset]") {
  const gea::RlPreset p = gea::RlPreset::gea();
  CHECK(p.rollout_steps == 128);
  CHECK(p.learning_rate == 3e-4);
  CHECK(p.value_learning_rate == 1.5e-4);
  CHECK(p.ppo.clip == 0.2);
  CHECK(p.ppo.entropy_coef == 1e-4);
  CHECK(p.ppo.entropy_normalization == gea::EntropyNormalization::max_entropy);
  CHECK(p.gae.gamma == 0.999);
  CHECK(p.gae.lambda == 0.95);
  CHECK(p.minibatches.epochs == 2);
  CHECK(p.minibatches.minibatches == 6);
  CHECK(p.sft_weight == 0.1);
  // The library's own defaults leave the entropy bonus off (the paper's value lives in the preset).
  CHECK(gea::PpoOptions{}.entropy_coef == 0.0);
  CHECK(gea::PpoOptions{}.entropy_normalization == gea::EntropyNormalization::none);
  REQUIRE_NOTHROW(p.validate());
}

TEST_CASE("RlPreset::validate() checks its own fields and its options'", "[ppo][preset][errors]") {
  gea::RlPreset p = gea::RlPreset::gea();
  p.rollout_steps = 0;
  GEA_REQUIRE_THROWS(p.validate(), gea::value_error,
                     Catch::Contains("gea::RlPreset::validate(): rollout_steps must be > 0, got 0"));
  p = gea::RlPreset::gea();
  p.learning_rate = -1e-3;
  GEA_REQUIRE_THROWS(p.validate(), gea::value_error,
                     Catch::Contains("learning_rate must be finite and > 0, got -0.001"));
  p = gea::RlPreset::gea();
  p.value_learning_rate = NAN;
  GEA_REQUIRE_THROWS(p.validate(), gea::value_error, Catch::Contains("value_learning_rate must be finite and > 0"));
  p = gea::RlPreset::gea();
  p.sft_weight = -0.1;
  GEA_REQUIRE_THROWS(p.validate(), gea::value_error, Catch::Contains("sft_weight must be finite and >= 0, got -0.1"));
  p = gea::RlPreset::gea();
  p.gae.gamma = 2;
  GEA_REQUIRE_THROWS(p.validate(), gea::value_error,
                     Catch::Contains("gea::GaeOptions::validate(): gamma must be in [0, 1], got 2"));
  p = gea::RlPreset::gea();
  p.minibatches.minibatches = 0;
  GEA_REQUIRE_THROWS(p.validate(), gea::value_error, Catch::Contains("gea::MinibatchOptions::validate()"));
  p = gea::RlPreset::gea();
  p.ppo.clip = NAN;
  GEA_REQUIRE_THROWS(p.validate(), gea::value_error, Catch::Contains("gea::PpoOptions::validate(): clip"));
}
