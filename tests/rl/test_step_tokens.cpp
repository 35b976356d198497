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

// Two tokens per step (the vectorised path) and a mixed layout with the same
// token count (the general loop) both sum and spread as written out by hand.
TEST_CASE("StepTokens sum_into / spread_into on pairs and on mixed counts", "[rl][step_tokens]") {
  const gea::Vector<float> tok = (gea::Vector<float>(6) << 1, 2, 3, 4, 5, 6).finished();
  gea::Vector<float> out;
  gea::StepTokens::uniform(3, 2).sum_into(tok, out);
  REQUIRE(out == (gea::Vector<float>(3) << 3, 7, 11).finished());
  const gea::StepTokens mixed = gea::StepTokens::from_counts({2, 1, 3});
  mixed.sum_into(tok, out);
  REQUIRE(out == (gea::Vector<float>(3) << 3, 3, 15).finished());
  gea::Vector<float> spread;
  mixed.spread_into(out, spread);
  REQUIRE(spread == (gea::Vector<float>(6) << 3, 3, 3, 15, 15, 15).finished());
  gea::StepTokens::uniform(3, 2).spread_into((gea::Vector<float>(3) << 1, 2, 3).finished(), spread);
  REQUIRE(spread == (gea::Vector<float>(6) << 1, 1, 2, 2, 3, 3).finished());
  REQUIRE_THROWS_AS(mixed.sum_into(gea::Vector<float>::Zero(5), out), gea::shape_error);
}

// A matrix of per-token (or per-step) values is read row by row, t * E + e,
// as every RL header flattens T x E: a 3 x 2 row-major [[1, 2], [3, 4], [5, 6]]
// of two-token steps sums to [3, 7, 11], not the column-major [4, 7, 10].
TEST_CASE("StepTokens reads a matrix of values in row-major order", "[rl][step_tokens]") {
  const gea::RowMatrix<float> tok = (gea::RowMatrix<float>(3, 2) << 1, 2, 3, 4, 5, 6).finished();
  const gea::Vector<float> pairs = (gea::Vector<float>(3) << 3, 7, 11).finished();
  REQUIRE(gea::StepTokens::uniform(3, 2).sum(tok) == pairs);
  gea::Vector<float> out;
  gea::StepTokens::uniform(3, 2).sum_into(tok, out);
  REQUIRE(out == pairs);
  const gea::StepTokens mixed = gea::StepTokens::from_counts({2, 1, 3});  // the general loop
  REQUIRE(mixed.sum(tok) == (gea::Vector<float>(3) << 3, 3, 15).finished());
  // A column-major matrix with the same entries reads the same.
  const Eigen::MatrixXf col_major = tok;
  REQUIRE(mixed.sum(col_major) == (gea::Vector<float>(3) << 3, 3, 15).finished());
  // Per-step values as 2 x 3 (T x E): step t * 3 + e.
  const gea::RowMatrix<float> per_step = (gea::RowMatrix<float>(2, 3) << 1, 2, 3, 4, 5, 6).finished();
  REQUIRE(gea::StepTokens::uniform(6, 2).spread(per_step) ==
          (gea::Vector<float>(12) << 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6).finished());
  gea::Vector<float> spread;
  gea::StepTokens::from_counts({1, 2, 1, 1, 1, 1}).spread_into(per_step, spread);
  REQUIRE(spread == (gea::Vector<float>(7) << 1, 2, 2, 3, 4, 5, 6).finished());
  // A row vector is a list like a column.
  REQUIRE(mixed.sum(gea::Vector<float>(tok.reshaped<Eigen::RowMajor>()).transpose()) ==
          (gea::Vector<float>(3) << 3, 3, 15).finished());
}
