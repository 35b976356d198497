#include <catch2/catch.hpp>

#include <gea/ppo.hpp>
#include <gea/safetensors.hpp>

#include <set>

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
  head.evaluate(logits, fx.allowed, gea::IdVector(f.vector<std::int32_t>("row_sets")),
                f.vector<std::int32_t>("taken"));
  CHECK(masked_rel_err(head.log_softmax(), f.matrix<double>("log_softmax")) < tol);
  CHECK(gea_test::rel_err(head.log_probs(), f.vector<double>("token_log_probs")) < tol);
  CHECK(gea_test::rel_err(head.entropies(), f.vector<double>("token_entropies")) < tol);
  gea::PpoBatchT<S> batch;
  batch.log_probs = fx.steps.sum(head.log_probs());
  batch.entropies = fx.steps.sum(head.entropies());
  CHECK(gea_test::rel_err(batch.log_probs, f.vector<double>("step_log_probs")) < tol);
  CHECK(gea_test::rel_err(batch.entropies, f.vector<double>("step_entropies")) < tol);
  batch.old_log_probs = f.vector<S>("old_log_probs");
  batch.advantages = f.vector<S>("advantages");
  batch.returns = f.vector<S>("returns");
  batch.values = f.vector<S>("values");
  batch.old_values = f.vector<S>("old_values");
  for (const char* mode : {"none", "mse", "clipped_max", "clipped_prediction"})
    for (bool norm : {true, false}) {
      const std::string tag = std::string(mode) + (norm ? ".norm" : ".raw");
      INFO("case " << tag);
      gea::PpoOptions o;
      o.clip = fx.meta("clip");
      o.value_loss = gea::value_loss_from_string(mode);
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
  gea::PpoBatchT<double> b;
  b.old_log_probs = gea::Vector<double>::Zero(4);
  b.log_probs.resize(4);
  b.log_probs << std::log(1.5), std::log(1.5), std::log(0.5), std::log(1.1);
  b.advantages.resize(4);
  b.advantages << 2.0, -2.0, -1.0, 3.0;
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
  REQUIRE(same.policy_loss == Approx(-b.advantages.mean()));
}

TEST_CASE("PPO options default to GEA's clip and reject bad values", "[ppo][errors]") {
  const gea::PpoOptions o;
  REQUIRE(o.clip == 0.2);
  REQUIRE(o.normalize_advantages);
  REQUIRE_THROWS_AS(gea::value_loss_from_string("huber"), gea::value_error);
  for (auto v : {gea::ValueLoss::none, gea::ValueLoss::mse, gea::ValueLoss::clipped_max,
                 gea::ValueLoss::clipped_prediction})
    REQUIRE(gea::value_loss_from_string(gea::to_string(v)) == v);
  gea::PpoBatchT<double> b;
  b.log_probs = gea::Vector<double>::Zero(3);
  b.old_log_probs = gea::Vector<double>::Zero(3);
  b.advantages = gea::Vector<double>::Ones(3);
  b.returns = gea::Vector<double>::Ones(3);
  b.values = gea::Vector<double>::Zero(3);
  REQUIRE_NOTHROW(gea::ppo_loss(b));
  gea::PpoOptions bad;
  bad.clip = -0.1;
  REQUIRE_THROWS_AS(gea::ppo_loss(b, bad), gea::value_error);
  bad = {};
  bad.entropy_coef = std::nan("");
  REQUIRE_THROWS_AS(gea::ppo_loss(b, bad), gea::value_error);
}

TEST_CASE("PPO loss rejects bad minibatches", "[ppo][errors]") {
  gea::PpoBatchT<float> b;
  b.log_probs = gea::Vector<float>::Zero(4);
  b.old_log_probs = gea::Vector<float>::Zero(4);
  b.advantages = gea::Vector<float>::LinSpaced(4, -1, 1);
  b.returns = gea::Vector<float>::Ones(4);
  b.values = gea::Vector<float>::Zero(4);
  REQUIRE_NOTHROW(gea::ppo_loss(b));
  auto with = [&](auto change) {
    gea::PpoBatchT<float> c = b;
    change(c);
    return c;
  };
  GEA_REQUIRE_THROWS(gea::ppo_loss(with([](auto& c) { c.old_log_probs.resize(3); })), gea::shape_error,
                     Catch::Contains("gea::ppo_loss()") && Catch::Contains("old_log_probs has 3 entries, expected 4"));
  REQUIRE_THROWS_AS(gea::ppo_loss(with([](auto& c) { c.returns.resize(0); })), gea::shape_error);
  GEA_REQUIRE_THROWS(gea::ppo_loss(with([](auto& c) { c.values(2) = NAN; })), gea::value_error,
                     Catch::Contains("values has a non-finite value"));
  REQUIRE_THROWS_AS(gea::ppo_loss(with([](auto& c) { c.advantages(0) = INFINITY; })), gea::value_error);
  REQUIRE_THROWS_AS(gea::ppo_loss(with([](auto& c) { c.log_probs(1) = NAN; })), gea::value_error);
  REQUIRE_THROWS_AS(gea::ppo_loss(gea::PpoBatchT<float>{}), gea::shape_error);
  gea::PpoOptions clipped;
  clipped.value_loss = gea::ValueLoss::clipped_max;
  GEA_REQUIRE_THROWS(gea::ppo_loss(b, clipped), gea::shape_error, Catch::Contains("old_values has 0 entries"));
  gea::PpoOptions ent;
  ent.entropy_coef = 0.01;
  REQUIRE_THROWS_AS(gea::ppo_loss(b, ent), gea::shape_error);
  // Normalising one advantage would divide by a zero-sample std.
  auto one = with([](auto& c) {
    for (auto* v : {&c.log_probs, &c.old_log_probs, &c.advantages, &c.returns, &c.values}) v->conservativeResize(1);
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
}

TEST_CASE("Token head: log-softmax, log-probs and entropy over the allowed set", "[ppo][head]") {
  gea::AllowedTokens allowed;
  const auto range = allowed.add_range(10, 13);
  const auto list = allowed.add({15, 11, 15, 10});
  REQUIRE(allowed.is_range(range));
  REQUIRE(!allowed.is_range(list));
  REQUIRE(allowed.ids(list) == std::vector<std::int32_t>{10, 11, 15});
  REQUIRE(allowed.is_range(allowed.add({4, 3, 5})));  // a contiguous list is kept as a range
  M<double> logits(2, 6);  // ids 10..15
  logits << 1, 2, 3, 50, 50, 50, 0.5, -1, 9, 9, 9, 2;
  gea::IdVector rows(2), taken(2);
  rows << std::int32_t(range), std::int32_t(list);
  taken << 12, 15;
  gea::TokenPolicyHeadT<double> head(10);
  head.evaluate(logits, allowed, rows, taken);
  const double lse0 = std::log(std::exp(1.0) + std::exp(2.0) + std::exp(3.0));
  REQUIRE(head.log_softmax()(0, 2) == Approx(3.0 - lse0));
  REQUIRE(std::isinf(head.log_softmax()(0, 3)));
  const double lse1 = std::log(std::exp(0.5) + std::exp(-1.0) + std::exp(2.0));
  REQUIRE(head.log_probs()(1) == Approx(2.0 - lse1));
  REQUIRE(std::isinf(head.log_softmax()(1, 2)));
  double h0 = 0;
  for (double z : {1.0, 2.0, 3.0}) h0 -= std::exp(z - lse0) * (z - lse0);
  REQUIRE(head.entropies()(0) == Approx(h0));
  // Uniform logits: entropy log(n).
  head.evaluate(M<double>::Zero(1, 6), allowed, std::int32_t(list), gea::IdVector::Constant(1, 11));
  REQUIRE(head.entropies()(0) == Approx(std::log(3.0)));
  // A -inf logit inside the allowed set has probability 0 and no NaN.
  M<double> masked = M<double>::Zero(1, 6);
  masked(0, 1) = -INFINITY;
  head.evaluate(masked, allowed, std::int32_t(range), gea::IdVector::Constant(1, 10));
  REQUIRE(head.entropies()(0) == Approx(std::log(2.0)));
  M<double> d = M<double>::Zero(1, 6);
  head.add_gradient(gea::Vector<double>::Ones(1), gea::Vector<double>::Ones(1), d);
  REQUIRE(d.allFinite());
  REQUIRE(d(0, 1) == 0.0);
}

TEST_CASE("Token head gradients equal finite differences in double", "[ppo][head][gradcheck]") {
  gea::AllowedTokens allowed;
  allowed.add_range(3, 9);
  allowed.add({2, 5, 7, 10});
  gea::Rng rng(3);
  const gea::Index n = 5, v = 9;  // ids 2..10
  M<double> logits(n, v), g_soft(n, v);
  for (gea::Index i = 0; i < logits.size(); ++i) {
    logits.data()[i] = 2 * rng.normal();
    g_soft.data()[i] = rng.normal();
  }
  gea::IdVector rows(n), taken(n);
  rows << 0, 1, 1, 0, 1;
  taken << 4, 10, 2, 8, 7;
  gea::Vector<double> a(n), b(n);
  for (gea::Index i = 0; i < n; ++i) {
    a(i) = rng.normal();
    b(i) = rng.normal();
  }
  gea::TokenPolicyHeadT<double> head(2);
  // L = sum a log p(taken) + b H + sum over allowed entries of G .* log_softmax
  auto loss = [&](const M<double>& z) {
    head.evaluate(z, allowed, rows, taken);
    double l = a.dot(head.log_probs()) + b.dot(head.entropies());
    for (gea::Index i = 0; i < n; ++i)
      for (gea::Index j = 0; j < v; ++j)
        if (!std::isinf(head.log_softmax()(i, j))) l += g_soft(i, j) * head.log_softmax()(i, j);
    return l;
  };
  loss(logits);
  M<double> grad = M<double>::Zero(n, v);
  head.add_gradient(a, b, grad);
  head.add_log_softmax_gradient(g_soft, grad);
  const double h = 1e-6;
  for (gea::Index i = 0; i < logits.size(); ++i) {
    M<double> up = logits, down = logits;
    up.data()[i] += h;
    down.data()[i] -= h;
    const double fd = (loss(up) - loss(down)) / (2 * h);
    INFO("entry " << i);
    REQUIRE(std::abs(fd - grad.data()[i]) < 1e-7 * (1 + std::abs(fd)));
  }
}

TEST_CASE("Token head samples from the masked softmax with a seeded generator", "[ppo][head]") {
  gea::AllowedTokens allowed;
  allowed.add({0, 2, 3});
  const gea::Index n = 20000;
  M<float> logits(n, 5);
  logits.rowwise() = Eigen::RowVector<float, 5>(1.0f, 5.0f, 0.0f, -INFINITY, 5.0f);
  gea::TokenPolicyHead head;
  gea::Rng rng(42);
  const gea::IdVector draws = head.sample(logits, allowed, 0, rng);
  int counts[5] = {0, 0, 0, 0, 0};
  for (gea::Index i = 0; i < n; ++i) counts[draws(i)]++;
  REQUIRE(counts[1] == 0);  // not allowed
  REQUIRE(counts[3] == 0);  // allowed, probability 0
  REQUIRE(counts[4] == 0);  // not allowed
  const double p0 = std::exp(1.0) / (std::exp(1.0) + 1.0);
  REQUIRE(std::abs(counts[0] / double(n) - p0) < 0.015);
  REQUIRE(head.log_probs()(0) == Approx(draws(0) == 0 ? std::log(p0) : std::log(1 - p0)).epsilon(1e-5));
  gea::Rng again(42);
  REQUIRE(head.sample(logits, allowed, 0, again) == draws);
  gea::Rng other(43);
  REQUIRE(head.sample(logits, allowed, 0, other) != draws);
  // Greedy takes the most probable allowed id.
  REQUIRE(head.greedy(logits.topRows(2), allowed, 0) == gea::IdVector::Constant(2, 0));
}

TEST_CASE("Token head rejects bad input", "[ppo][head][errors]") {
  gea::AllowedTokens allowed;
  allowed.add_range(100, 104);
  allowed.add({100, 103});
  gea::TokenPolicyHead head(100);
  M<float> logits = M<float>::Zero(2, 4);
  const gea::IdVector taken = (gea::IdVector(2) << 101, 103).finished();
  REQUIRE_NOTHROW(head.evaluate(logits, allowed, 0, taken));
  GEA_REQUIRE_THROWS(head.evaluate(logits, allowed, 1, taken), gea::value_error,
                     Catch::Contains("taken id 101 at row 0 is not in the row's allowed set 1"));
  REQUIRE_THROWS_AS(head.evaluate(logits, allowed, 0, (gea::IdVector(2) << 99, 100).finished()), gea::value_error);
  REQUIRE_THROWS_AS(head.evaluate(logits, allowed, 0, gea::IdVector::Constant(3, 100)), gea::shape_error);
  REQUIRE_THROWS_AS(head.evaluate(logits, allowed, 2, taken), gea::value_error);
  REQUIRE_THROWS_AS(head.evaluate(logits, allowed, gea::IdVector::Zero(3), taken), gea::shape_error);
  GEA_REQUIRE_THROWS(head.evaluate(M<float>::Zero(2, 3), allowed, 0, taken), gea::value_error,
                     Catch::Contains("outside the logits' ids [100, 103)"));
  REQUIRE_THROWS_AS(head.evaluate(M<float>::Zero(0, 4), allowed, 0, gea::IdVector()), gea::shape_error);
  logits(1, 2) = NAN;
  GEA_REQUIRE_THROWS(head.evaluate(logits, allowed, 0, taken), gea::value_error, Catch::Contains("logits row 1"));
  logits(1, 2) = -INFINITY;
  REQUIRE_THROWS_AS(head.evaluate(logits, allowed, 0, (gea::IdVector(2) << 101, 102).finished()), gea::value_error);
  REQUIRE_THROWS_AS(allowed.add({}), gea::value_error);
  REQUIRE_THROWS_AS(allowed.add_range(5, 5), gea::value_error);
  REQUIRE_THROWS_AS(allowed.add({-1, 3}), gea::value_error);
  gea::TokenPolicyHead fresh;
  M<float> d = M<float>::Zero(2, 4);
  REQUIRE_THROWS_AS(fresh.add_gradient(gea::Vector<float>::Ones(2), gea::Vector<float>(), d), gea::logic_error);
  head.evaluate(M<float>::Zero(2, 4), allowed, 0, taken);
  REQUIRE_THROWS_AS(head.add_gradient(gea::Vector<float>::Ones(3), gea::Vector<float>(), d), gea::shape_error);
  M<float> wrong = M<float>::Zero(2, 5);
  REQUIRE_THROWS_AS(head.add_gradient(gea::Vector<float>::Ones(2), gea::Vector<float>(), wrong), gea::shape_error);
}

TEST_CASE("Allowed sets from a TokenMap", "[ppo][head]") {
  gea::TokenMap map;
  map.layout = gea::TokenLayout::per_level;
  gea::AllowedTokens allowed;
  const auto l0 = allowed.add_level(map, 0), l1 = allowed.add_level(map, 1);
  REQUIRE(allowed.size(l0) == 512);
  REQUIRE(allowed.ids(l1) == map.allowed_ids(1));
  REQUIRE_THROWS_AS(allowed.add_level(map, 2), gea::value_error);
}

TEST_CASE("StepTokens sums tokens into steps and spreads gradients back", "[ppo]") {
  const auto steps = gea::StepTokens::from_counts({2, 1, 3});
  REQUIRE(steps.steps() == 3);
  REQUIRE(steps.tokens() == 6);
  gea::Vector<double> tok(6);
  tok << 1, 2, 3, 4, 5, 6;
  REQUIRE(steps.sum(tok) == (gea::Vector<double>(3) << 3, 3, 15).finished());
  REQUIRE(steps.spread(gea::Vector<double>::LinSpaced(3, 1, 3)) ==
          (gea::Vector<double>(6) << 1, 1, 2, 3, 3, 3).finished());
  REQUIRE(gea::StepTokens::uniform(4, 2).tokens() == 8);
  REQUIRE_THROWS_AS(steps.sum(gea::Vector<double>::Ones(5)), gea::shape_error);
  REQUIRE_THROWS_AS(gea::StepTokens::from_counts({2, 0, 1}), gea::value_error);
  REQUIRE_THROWS_AS(gea::StepTokens({1, 2}), gea::value_error);
  REQUIRE_THROWS_AS(gea::StepTokens::uniform(3, 0), gea::value_error);
}

TEST_CASE("SFT term matches torch cross_entropy with ignore_index -100", "[ppo][sft][golden]") {
  const auto f = gea::SafetensorsFile::load(gea_test::data("sft_loss.safetensors"));
  const std::int32_t first = std::stoi(f.metadata().at("first_id"));
  const gea::IdVector labels = f.vector<std::int32_t>("labels");
  {
    gea::SftLossT<double> sft(first);
    const M<double> logits = f.matrix<double>("logits");
    REQUIRE(sft.forward(logits, labels) == Approx(f.vector<double>("loss")(0)).epsilon(1e-13));
    REQUIRE(sft.count() == 6);
    M<double> d = M<double>::Zero(logits.rows(), logits.cols());
    sft.add_gradient(d);
    REQUIRE(gea_test::rel_err(d, f.matrix<double>("d_logits")) < 1e-13);
    // PPO + 0.1 SFT: gradients accumulate with the weight.
    M<double> both = d;
    sft.add_gradient(both, gea::SftLossT<double>::gea_weight);
    REQUIRE(gea_test::rel_err(both, 1.1 * f.matrix<double>("d_logits")) < 1e-13);
  }
  gea::SftLoss sft(first);
  REQUIRE(sft.forward(f.matrix<float>("logits"), labels) == Approx(f.vector<double>("loss")(0)).epsilon(1e-6));
  M<float> d = M<float>::Zero(labels.size(), f.matrix<float>("logits").cols());
  sft.add_gradient(d);
  REQUIRE(gea_test::rel_err(d, f.matrix<double>("d_logits")) < 1e-5);
}

TEST_CASE("SFT term rejects bad labels", "[ppo][sft][errors]") {
  gea::SftLoss sft(100);
  M<float> logits = M<float>::Zero(3, 4);
  REQUIRE_THROWS_AS(sft.forward(logits, gea::IdVector::Constant(3, -100)), gea::value_error);
  GEA_REQUIRE_THROWS(sft.forward(logits, (gea::IdVector(3) << 100, 104, -100).finished()), gea::value_error,
                     Catch::Contains("label 104 at row 1"));
  REQUIRE_THROWS_AS(sft.forward(logits, gea::IdVector::Constant(2, 100)), gea::shape_error);
  M<float> d = M<float>::Zero(3, 4);
  REQUIRE_THROWS_AS(sft.add_gradient(d), gea::logic_error);
  logits(2, 1) = NAN;
  REQUIRE_THROWS_AS(sft.forward(logits, gea::IdVector::Constant(3, 101)), gea::value_error);
}

TEST_CASE("Minibatches over samples partition the rollout each epoch", "[ppo][minibatch]") {
  const gea::Index t = 7, e = 6;  // 42 samples into 6 minibatches of 7
  gea::MinibatchSampler sampler(t, e, {2, 5, gea::MinibatchOver::samples, 9});
  const auto schedule = sampler.schedule();
  REQUIRE(schedule.size() == 10);
  for (int epoch = 0; epoch < 2; ++epoch) {
    std::vector<int> seen(t * e, 0);
    for (int k = 0; k < 5; ++k) {
      const auto& mb = schedule[std::size_t(epoch * 5 + k)];
      REQUIRE((mb.size() == 8 || mb.size() == 9));  // 42 / 5
      for (auto i : mb) seen[std::size_t(i)]++;
    }
    REQUIRE(std::all_of(seen.begin(), seen.end(), [](int c) { return c == 1; }));
  }
  REQUIRE(schedule[0] != schedule[5]);  // reshuffled each epoch
  gea::MinibatchSampler same(t, e, {2, 5, gea::MinibatchOver::samples, 9});
  REQUIRE(same.schedule() == schedule);
  gea::MinibatchSampler other(t, e, {2, 5, gea::MinibatchOver::samples, 10});
  REQUIRE(other.schedule() != schedule);
  const gea::MinibatchOptions gea_default;
  REQUIRE(gea_default.epochs == 2);
  REQUIRE(gea_default.minibatches == 6);
}

TEST_CASE("Minibatches over environments keep each environment's steps together", "[ppo][minibatch]") {
  const gea::Index t = 5, e = 6;
  gea::MinibatchSampler sampler(t, e, {2, 3, gea::MinibatchOver::environments, 1});
  std::set<gea::Index> envs_seen;
  for (const auto& mb : sampler.next_epoch()) {
    REQUIRE(mb.size() == std::size_t(2 * t));
    for (std::size_t j = 0; j < mb.size(); j += std::size_t(t)) {
      const gea::Index env = mb[j] % e;
      envs_seen.insert(env);
      for (gea::Index s = 0; s < t; ++s) REQUIRE(mb[j + std::size_t(s)] == s * e + env);  // time order
    }
  }
  REQUIRE(envs_seen.size() == 6);
  REQUIRE_THROWS_AS(gea::MinibatchSampler(t, e, {2, 7, gea::MinibatchOver::environments, 1}), gea::value_error);
  REQUIRE_THROWS_AS(gea::MinibatchSampler(0, e), gea::shape_error);
  REQUIRE_THROWS_AS(gea::MinibatchSampler(t, e, {0, 6, gea::MinibatchOver::samples, 0}), gea::value_error);
}

TEST_CASE("PopArt keeps unnormalised predictions when its statistics move", "[ppo][popart]") {
  gea::Mlp value({3, 16, 1}, gea::Activation::tanh, 4);
  gea::PopArt popart;
  M<float> x = M<float>::Random(8, 3);
  gea::Vector<float> g1(6), g2(4);
  g1 << 10, 12, 9, 11, 30, 8;
  g2 << -5, 40, 3, 7;
  const gea::Vector<float> before = popart.denormalize(value.forward(x));
  popart.update(g1, value);
  REQUIRE(gea_test::rel_err(popart.denormalize(value.forward(x)), before) < 1e-5);
  popart.update(g2, value);
  REQUIRE(gea_test::rel_err(popart.denormalize(value.forward(x)), before) < 1e-5);
  // beta = 0: the exact mean and (population) std of all returns seen.
  Eigen::ArrayXd all(10);
  all << 10, 12, 9, 11, 30, 8, -5, 40, 3, 7;
  REQUIRE(popart.count() == 10);
  REQUIRE(popart.mean() == Approx(all.mean()));
  REQUIRE(popart.stddev() == Approx(std::sqrt((all - all.mean()).square().mean())));
  REQUIRE(popart.normalize(g2)(1) == Approx((40 - all.mean()) / popart.stddev()).epsilon(1e-5));
  // An exponential moving average with beta.
  gea::PopArtT<double> ema({0.5});
  ema.update_statistics(gea::Vector<double>::Constant(3, 4.0));
  REQUIRE(ema.mean() == Approx(2.0));  // 0.5 * 0 + 0.5 * 4
  REQUIRE(ema.stddev() == Approx(std::sqrt(0.5 * 1 + 0.5 * 16 - 4.0)));
  REQUIRE_THROWS_AS(popart.update_statistics(gea::Vector<float>()), gea::shape_error);
  REQUIRE_THROWS_AS(popart.update_statistics(gea::Vector<float>::Constant(2, NAN)), gea::value_error);
  REQUIRE_THROWS_AS(gea::PopArt({2.0}), gea::value_error);
  REQUIRE_THROWS_AS(gea::PopArt({0.0, 0.0}), gea::value_error);
}

TEST_CASE("Value head input concatenates pooled visual tokens, LLM activation, task state", "[ppo][value]") {
  const gea::ValueHeadInput in{2, 3, 1};
  M<double> visual(4, 2);  // two observations of two tokens
  visual << 1, 2, 3, 4, 10, 20, 30, 40;
  M<double> llm(2, 3);
  llm << 7, 8, 9, 17, 18, 19;
  M<double> state(2, 1);
  state << -1, -2;
  const M<double> x = in.assemble(visual, 2, llm, state);
  M<double> expected(2, 6);
  expected << 2, 3, 7, 8, 9, -1, 20, 30, 17, 18, 19, -2;
  REQUIRE(x == expected);
  const gea::ValueHeadInput no_state{2, 3, 0};
  REQUIRE(no_state.assemble(visual, 2, llm) == expected.leftCols(5));
  const auto mlp = gea::ValueHeadInput{8, 8, 4}.make_mlp<float>(gea::Activation::relu, 0, 16);
  REQUIRE(mlp.widths() == std::vector<gea::Index>{20, 16, 16, 16, 1});
  REQUIRE_THROWS_AS(in.assemble(visual, 3, llm, state), gea::shape_error);
  REQUIRE_THROWS_AS(in.assemble(visual, 2, llm), gea::shape_error);
  REQUIRE_THROWS_AS(in.assemble(visual, 0, llm, state), gea::value_error);
  REQUIRE_THROWS_AS(gea::ValueHeadInput{}.make_mlp(), gea::value_error);
}

TEST_CASE("GEA's value head is {in, 2048, 2048, 2048, 1}", "[ppo][value][large]") {
  const gea::ValueHeadInput in{896, 896, 0};
  auto mlp = in.make_mlp();
  REQUIRE(mlp.widths() == std::vector<gea::Index>{1792, 2048, 2048, 2048, 1});
  REQUIRE(mlp.forward(M<float>::Zero(2, 1792)).rows() == 2);
}
