#include <catch2/catch.hpp>

#include <gea/rl/step_tokens.hpp>

#include "gea_test.hpp"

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
