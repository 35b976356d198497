#include <catch2/catch.hpp>

#include <gea/rl/token_head.hpp>
#include <gea/random.hpp>

#include <type_traits>
#include <utility>

#include "gea_test.hpp"

namespace {

template <class S>
using M = gea::RowMatrix<S>;

// Whether head.evaluate / sample / greedy accept an AllowedTokens of the given
// value category (A = AllowedTokens for an rvalue, AllowedTokens& for an lvalue).
template <class A, class = void>
struct can_evaluate : std::false_type {};
template <class A>
struct can_evaluate<A, std::void_t<decltype(std::declval<gea::TokenPolicyHead&>().evaluate(
                           std::declval<const M<float>&>(), std::declval<A>(), gea::RowSets(0),
                           std::declval<const gea::TokenIdVector&>()))>> : std::true_type {};
template <class A, class = void>
struct can_sample : std::false_type {};
template <class A>
struct can_sample<A, std::void_t<decltype(std::declval<gea::TokenPolicyHead&>().sample(
                         std::declval<const M<float>&>(), std::declval<A>(), gea::RowSets(0),
                         std::declval<gea::Rng&>()))>> : std::true_type {};
template <class A, class = void>
struct can_greedy : std::false_type {};
template <class A>
struct can_greedy<A, std::void_t<decltype(std::declval<gea::TokenPolicyHead&>().greedy(
                         std::declval<const M<float>&>(), std::declval<A>(), gea::RowSets(0)))>>
    : std::true_type {};

// The head keeps a pointer to its AllowedTokens: a temporary must not compile,
// nor a const rvalue (std::move of a const object, a function returning
// `const AllowedTokens`), which would otherwise bind to the const& overload.
static_assert(can_evaluate<gea::AllowedTokens&>::value && can_evaluate<const gea::AllowedTokens&>::value);
static_assert(!can_evaluate<gea::AllowedTokens>::value, "evaluate() must reject a temporary AllowedTokens");
static_assert(!can_evaluate<const gea::AllowedTokens>::value, "evaluate() must reject a const rvalue");
static_assert(!can_evaluate<const gea::AllowedTokens&&>::value, "evaluate() must reject std::move(const_obj)");
static_assert(can_sample<gea::AllowedTokens&>::value && can_sample<const gea::AllowedTokens&>::value);
static_assert(!can_sample<gea::AllowedTokens>::value && !can_sample<const gea::AllowedTokens>::value);
static_assert(!can_sample<const gea::AllowedTokens&&>::value);
static_assert(can_greedy<gea::AllowedTokens&>::value && can_greedy<const gea::AllowedTokens&>::value);
static_assert(!can_greedy<gea::AllowedTokens>::value && !can_greedy<const gea::AllowedTokens>::value);
static_assert(!can_greedy<const gea::AllowedTokens&&>::value);

}  // namespace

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
  gea::TokenIdVector rows(2), taken(2);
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
  head.evaluate(M<double>::Zero(1, 6), allowed, std::int32_t(list), gea::TokenIdVector::Constant(1, 11));
  REQUIRE(head.entropies()(0) == Approx(std::log(3.0)));
  // A -inf logit inside the allowed set has probability 0 and no NaN.
  M<double> masked = M<double>::Zero(1, 6);
  masked(0, 1) = -INFINITY;
  head.evaluate(masked, allowed, std::int32_t(range), gea::TokenIdVector::Constant(1, 10));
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
  gea::TokenIdVector rows(n), taken(n);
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
  const gea::TokenIdVector draws = head.sample(logits, allowed, 0, rng);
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
  REQUIRE(head.greedy(logits.topRows(2), allowed, 0) == gea::TokenIdVector::Constant(2, 0));
}

TEST_CASE("Token head rejects bad input", "[ppo][head][errors]") {
  gea::AllowedTokens allowed;
  allowed.add_range(100, 104);
  allowed.add({100, 103});
  gea::TokenPolicyHead head(100);
  M<float> logits = M<float>::Zero(2, 4);
  const gea::TokenIdVector taken = (gea::TokenIdVector(2) << 101, 103).finished();
  REQUIRE_NOTHROW(head.evaluate(logits, allowed, 0, taken));
  GEA_REQUIRE_THROWS(head.evaluate(logits, allowed, 1, taken), gea::value_error,
                     Catch::Contains("taken id 101 at row 0 is not in the row's allowed set 1"));
  REQUIRE_THROWS_AS(head.evaluate(logits, allowed, 0, (gea::TokenIdVector(2) << 99, 100).finished()), gea::value_error);
  REQUIRE_THROWS_AS(head.evaluate(logits, allowed, 0, gea::TokenIdVector::Constant(3, 100)), gea::shape_error);
  REQUIRE_THROWS_AS(head.evaluate(logits, allowed, 2, taken), gea::value_error);
  REQUIRE_THROWS_AS(head.evaluate(logits, allowed, gea::TokenIdVector::Zero(3), taken), gea::shape_error);
  GEA_REQUIRE_THROWS(head.evaluate(M<float>::Zero(2, 3), allowed, 0, taken), gea::value_error,
                     Catch::Contains("outside the logits' ids [100, 103)"));
  REQUIRE_THROWS_AS(head.evaluate(M<float>::Zero(0, 4), allowed, 0, gea::TokenIdVector()), gea::shape_error);
  logits(1, 2) = NAN;
  GEA_REQUIRE_THROWS(head.evaluate(logits, allowed, 0, taken), gea::value_error, Catch::Contains("logits row 1"));
  logits(1, 2) = -INFINITY;
  REQUIRE_THROWS_AS(head.evaluate(logits, allowed, 0, (gea::TokenIdVector(2) << 101, 102).finished()), gea::value_error);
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

// The per-step gradient is the per-row one of the spread values, bit for bit,
// on steps of one, two and three tokens; a gradient of the wrong length is a
// shape_error naming the entry point.
TEST_CASE("Token head: per-step gradients spread to each step's tokens", "[ppo][head]") {
  gea::AllowedTokens allowed;
  const auto range = allowed.add_range(0, 5);
  const auto list = allowed.add({0, 2, 4});
  gea::Rng rng(8);
  M<float> logits(6, 5);
  for (gea::Index i = 0; i < logits.size(); ++i) logits.data()[i] = float(rng.normal());
  const gea::TokenIdVector rows =
      (gea::TokenIdVector(6) << std::int32_t(range), std::int32_t(list), 0, 1, 0, 1).finished();
  const gea::TokenIdVector taken = (gea::TokenIdVector(6) << 3, 2, 1, 4, 0, 0).finished();
  gea::TokenPolicyHead head(0);
  head.evaluate(logits, allowed, rows, taken);
  const gea::StepTokens steps = gea::StepTokens::from_counts({1, 2, 3});
  const gea::Vector<float> d_lp = (gea::Vector<float>(3) << 0.5f, -1.25f, 2.0f).finished();
  const gea::Vector<float> d_h = (gea::Vector<float>(3) << 0.1f, 0.0f, -0.3f).finished();
  M<float> by_step = M<float>::Zero(6, 5), by_row = M<float>::Zero(6, 5);
  head.add_gradient(steps, d_lp, d_h, by_step);
  head.add_gradient(steps.spread(d_lp), steps.spread(d_h), by_row);
  REQUIRE(by_step == by_row);
  M<float> only_lp = M<float>::Zero(6, 5), only_lp_rows = M<float>::Zero(6, 5);
  head.add_gradient(steps, d_lp, gea::Vector<float>(), only_lp);
  head.add_gradient(steps.spread(d_lp), gea::Vector<float>(), only_lp_rows);
  REQUIRE(only_lp == only_lp_rows);
  GEA_REQUIRE_THROWS(head.add_gradient(steps, gea::Vector<float>::Zero(6), d_h, by_step), gea::shape_error,
                     Catch::Contains("gea::TokenPolicyHead::add_gradient(): a per-step gradient has 6 entries, "
                                     "expected 3 (or 0)"));
  GEA_REQUIRE_THROWS(head.add_gradient(gea::StepTokens::uniform(2, 2), d_lp.head(2), d_h.head(2), by_step),
                     gea::shape_error, Catch::Contains("the steps cover 4 tokens, the head holds 6 rows"));
  GEA_REQUIRE_THROWS(head.add_gradient(gea::Vector<float>::Zero(3), d_h, by_row), gea::shape_error,
                     Catch::Contains("a per-row gradient has 3 entries, expected 6 (or 0)"));
}
