#include <catch2/catch.hpp>

#include <gea/rl/gae.hpp>
#include <gea/io/safetensors.hpp>

#include "gea_test.hpp"

namespace {

using M = gea::RowMatrix<double>;
using F = gea::StepFlagMatrix;

// One environment, five steps, gamma = lambda = 0.5 (so gamma * lambda = 0.25)
// and numbers that keep the arithmetic exact. next_values(t) = values(t + 1)
// except at t = 2, where it is the value (9) of an episode's final observation.
M col(std::initializer_list<double> v) {
  M m(gea::Index(v.size()), 1);
  gea::Index i = 0;
  for (double x : v) m(i++, 0) = x;
  return m;
}
F flags(std::initializer_list<int> v) {
  F f(gea::Index(v.size()), 1);
  gea::Index i = 0;
  for (int x : v) f(i++, 0) = x != 0;
  return f;
}
const M kRewards = col({1, 2, 3, 4, 5});
const M kValues = col({0.5, 1, 1.5, 2, 2.5});
const M kNext = col({1, 1.5, 9, 2.5, 3});
const gea::GaeOptions kHalf{0.5, 0.5};

}  // namespace

TEST_CASE("GAE: a termination in the middle cuts the trace and ignores the next value", "[gae]") {
  // delta = [1, 1.75, 1.5, 3.25, 4]; A4 = 4, A3 = 3.25 + 0.25 * 4, A2 = 1.5 (terminated),
  // A1 = 1.75 + 0.25 * 1.5, A0 = 1 + 0.25 * 2.125.
  const auto g = gea::gae(kRewards, kValues, kNext, flags({0, 0, 1, 0, 0}), flags({0, 0, 0, 0, 0}), kHalf);
  REQUIRE(g.advantages == col({1.53125, 2.125, 1.5, 4.25, 4.0}));
  REQUIRE(g.returns == col({2.03125, 3.125, 3.0, 6.25, 6.5}));
}

TEST_CASE("GAE: a truncation in the middle bootstraps from the final observation", "[gae]") {
  // delta2 = 3 + 0.5 * 9 - 1.5 = 6, and the trace is still cut after it.
  const auto g = gea::gae(kRewards, kValues, kNext, flags({0, 0, 0, 0, 0}), flags({0, 0, 1, 0, 0}), kHalf);
  REQUIRE(g.advantages == col({1.8125, 3.25, 6.0, 4.25, 4.0}));
  // Terminated wins when both flags are set.
  const auto both = gea::gae(kRewards, kValues, kNext, flags({0, 0, 1, 0, 0}), flags({0, 0, 1, 0, 0}), kHalf);
  REQUIRE(both.advantages == col({1.53125, 2.125, 1.5, 4.25, 4.0}));
}

TEST_CASE("GAE: the last step terminating drops its bootstrap", "[gae]") {
  const M next = col({1, 1.5, 2, 2.5, 3});
  // delta = [1, 1.75, 2.5, 3.25, 2.5]
  const auto g = gea::gae(kRewards, kValues, next, flags({0, 0, 0, 0, 1}), flags({0, 0, 0, 0, 0}), kHalf);
  REQUIRE(g.advantages == col({1.654296875, 2.6171875, 3.46875, 3.875, 2.5}));
  // Truncating (or not flagging) the last step bootstraps from next_values(4) = 3: delta4 = 4.
  const auto cut = gea::gae(kRewards, kValues, next, flags({0, 0, 0, 0, 0}), flags({0, 0, 0, 0, 1}), kHalf);
  const auto open = gea::gae(kRewards, kValues, next, flags({0, 0, 0, 0, 0}), flags({0, 0, 0, 0, 0}), kHalf);
  REQUIRE(cut.advantages(4, 0) == 4.0);
  REQUIRE(cut.advantages == open.advantages);
}

TEST_CASE("GAE with gamma = lambda = 1 gives the reward-to-go", "[gae]") {
  // Episodes end (terminated) at t = 1 and t = 4: returns are the sums of the
  // rewards left in each episode, whatever the values.
  const M values = col({0.3, -7, 2.5, 11, 0.25});
  const auto g = gea::gae(kRewards, values, col({-7, 4, 11, 0.25, 5}), flags({0, 1, 0, 0, 1}),
                          flags({0, 0, 0, 0, 0}), {1.0, 1.0});
  REQUIRE(g.returns == col({3, 2, 12, 9, 5}));
  REQUIRE(g.advantages == col({3, 2, 12, 9, 5}) - values);
}

TEST_CASE("GAE runs several environments at once, each on its own", "[gae]") {
  M r(5, 3), v(5, 3), nv(5, 3);
  F term(5, 3), trunc(5, 3);
  r << kRewards, kRewards * 2, kRewards;
  v << kValues, kValues, kValues * -1;
  nv << kNext, kNext, kNext * -1;
  term << flags({0, 0, 1, 0, 0}), flags({0, 0, 0, 0, 0}), flags({0, 0, 0, 0, 1});
  trunc << flags({0, 0, 0, 0, 0}), flags({0, 0, 1, 0, 0}), flags({0, 1, 0, 0, 0});
  const auto all = gea::gae(r, v, nv, term, trunc, kHalf);
  for (gea::Index e = 0; e < 3; ++e) {
    const auto one = gea::gae(M(r.col(e)), M(v.col(e)), M(nv.col(e)), F(term.col(e)), F(trunc.col(e)), kHalf);
    REQUIRE(all.advantages.col(e) == one.advantages);
    REQUIRE(all.returns.col(e) == one.returns);
  }
  REQUIRE(all.advantages.col(0) == col({1.53125, 2.125, 1.5, 4.25, 4.0}));
}

TEST_CASE("GAE matches an independent loop on random flags", "[gae][golden]") {
  const auto f = gea::SafetensorsFile::load(gea_test::data("gae.safetensors"));
  const gea::GaeOptions o{std::stod(f.metadata().at("gamma")), std::stod(f.metadata().at("lambda"))};
  const F term = f.matrix<std::uint8_t>("terminated").cast<bool>();
  const F trunc = f.matrix<std::uint8_t>("truncated").cast<bool>();
  REQUIRE(term.count() > 0);
  REQUIRE(trunc.count() > 0);
  const auto g = gea::gae(f.matrix<double>("rewards"), f.matrix<double>("values"), f.matrix<double>("next_values"),
                          term, trunc, o);
  REQUIRE(gea_test::rel_err(g.advantages, f.matrix<double>("advantages")) < 1e-14);
  REQUIRE(gea_test::rel_err(g.returns, f.matrix<double>("returns")) < 1e-14);
  // float inputs give the same to float precision
  const auto gf = gea::gae(f.matrix<float>("rewards"), f.matrix<float>("values"), f.matrix<float>("next_values"),
                           term, trunc, o);
  REQUIRE(gea_test::rel_err(gf.advantages, f.matrix<double>("advantages")) < 1e-6);
}

TEST_CASE("GAE defaults are GEA's", "[gae]") {
  const gea::GaeOptions o;
  REQUIRE(o.gamma == 0.999);
  REQUIRE(o.lambda == 0.95);
}

TEST_CASE("GAE rejects bad input", "[gae][errors]") {
  const F none = flags({0, 0, 0, 0, 0});
  GEA_REQUIRE_THROWS(gea::gae(kRewards, col({1, 2, 3}), kNext, none, none), gea::shape_error,
                     Catch::Contains("gea::gae()") && Catch::Contains("values must be 5 x 1"));
  REQUIRE_THROWS_AS(gea::gae(kRewards, kValues, kNext, flags({0, 0}), none), gea::shape_error);
  REQUIRE_THROWS_AS(gea::gae(kRewards, kValues, kNext, none, flags({0})), gea::shape_error);
  M bad = kRewards;
  bad(3, 0) = std::nan("");
  GEA_REQUIRE_THROWS(gea::gae(bad, kValues, kNext, none, none), gea::value_error,
                     Catch::Contains("rewards has a non-finite value") && Catch::Contains("row 3"));
  bad = kValues;
  bad(1, 0) = INFINITY;
  REQUIRE_THROWS_AS(gea::gae(kRewards, bad, kNext, none, none), gea::value_error);
  REQUIRE_THROWS_AS(gea::gae(kRewards, kValues, bad, none, none), gea::value_error);
  REQUIRE_THROWS_AS(gea::gae(M(0, 2), M(0, 2), M(0, 2), F(0, 2), F(0, 2)), gea::shape_error);
  REQUIRE_THROWS_AS(gea::gae(kRewards, kValues, kNext, none, none, {1.5, 0.95}), gea::value_error);
  REQUIRE_THROWS_AS(gea::gae(kRewards, kValues, kNext, none, none, {0.99, -0.1}), gea::value_error);
  GEA_REQUIRE_THROWS(gea::gae(kRewards, kValues, kNext, none, none, {1.5, 0.95}), gea::value_error,
                     Catch::Contains("gea::GaeOptions::validate(): gamma must be in [0, 1], got 1.5"));
  GEA_REQUIRE_THROWS((gea::GaeOptions{0.99, NAN}.validate()), gea::value_error,
                     Catch::Contains("gea::GaeOptions::validate(): lambda must be in [0, 1], got nan"));
}
