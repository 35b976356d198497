// The row-major rule for the RL entry points that take a list of values: a
// vector (a column or a row) is read in its order; a matrix is a shape_error,
// where binding it to an Eigen::Ref of a vector would have read its first
// column (column-major storage) or its memory order, silently.
#include <catch2/catch.hpp>

#include <gea/rl/allowed_tokens.hpp>
#include <gea/rl/popart.hpp>
#include <gea/rl/sft_loss.hpp>
#include <gea/rl/step_tokens.hpp>
#include <gea/rl/token_head.hpp>

#include "gea_test.hpp"

namespace {

template <class S>
using M = gea::RowMatrix<S>;

}  // namespace

TEST_CASE("TokenPolicyHead refuses a matrix where it means a list", "[rl][token_head][errors]") {
  gea::AllowedTokens allowed;
  allowed.add_range(0, 3);
  gea::TokenPolicyHead head;
  const M<float> logits = M<float>::Random(6, 3);
  const Eigen::Matrix<std::int32_t, 2, 3> taken_matrix = Eigen::Matrix<std::int32_t, 2, 3>::Zero();
  GEA_REQUIRE_THROWS(head.evaluate(logits, allowed, 0, taken_matrix), gea::shape_error,
                     Catch::Contains("gea::TokenPolicyHead::evaluate(): taken must be a vector (one row or one column), got 2 x 3"));
  const gea::TokenIdVector taken = (gea::TokenIdVector(6) << 0, 1, 2, 0, 1, 2).finished();
  head.evaluate(logits, allowed, 0, taken);
  // A row vector of ids reads as the column.
  gea::TokenPolicyHead by_row;
  by_row.evaluate(logits, allowed, 0, taken.transpose());
  REQUIRE(by_row.log_probs() == head.log_probs());

  M<float> d = M<float>::Zero(6, 3);
  const Eigen::MatrixXf grid = Eigen::MatrixXf::Ones(2, 3);  // 6 entries, column-major
  GEA_REQUIRE_THROWS(head.add_gradient(grid, gea::Vector<float>(), d), gea::shape_error,
                     Catch::Contains("d_log_probs must be a vector"));
  GEA_REQUIRE_THROWS(head.add_gradient(gea::Vector<float>::Ones(6), grid, d), gea::shape_error,
                     Catch::Contains("d_entropies must be a vector"));
  const gea::StepTokens steps = gea::StepTokens::uniform(3, 2);  // 3 steps of 2 tokens
  const M<float> per_step = M<float>::Ones(1, 3);  // a row vector of 3 steps is fine
  head.add_gradient(steps, per_step, gea::Vector<float>(), d);
  GEA_REQUIRE_THROWS(head.add_gradient(steps, M<float>::Ones(3, 2), gea::Vector<float>(), d), gea::shape_error,
                     Catch::Contains("d_step_log_probs must be a vector"));
}

TEST_CASE("SftLoss and RowSets refuse a matrix where they mean a list", "[rl][sft][errors]") {
  gea::SftLoss sft;
  const M<float> logits = M<float>::Random(4, 5);
  const M<std::int32_t> labels = (M<std::int32_t>(2, 2) << 0, 1, 2, 3).finished();
  GEA_REQUIRE_THROWS(sft.forward(logits, labels), gea::shape_error,
                     Catch::Contains("gea::SftLoss::forward(): labels must be a vector"));
  const gea::TokenIdVector flat = (gea::TokenIdVector(4) << 0, 1, 2, 3).finished();
  const double loss = sft.forward(logits, flat);
  REQUIRE(sft.forward(logits, flat.transpose()) == loss);
  GEA_REQUIRE_THROWS(gea::RowSets(labels), gea::shape_error, Catch::Contains("gea::RowSets::RowSets(): per_row must be a vector"));
  const gea::RowSets sets(flat.transpose());
  REQUIRE(sets.size() == 4);
  REQUIRE(sets[2] == 2);
}

TEST_CASE("PopArt refuses a matrix as the output layer's bias", "[rl][popart][errors]") {
  gea::PopArt popart;
  M<float> weight = M<float>::Ones(2, 3);
  // Two bias columns of 2: Eigen::Ref would take the first one, which has the
  // right size, and leave the second as it is.
  Eigen::MatrixXf bias = Eigen::MatrixXf::Zero(2, 2);
  const gea::Vector<float> returns = gea::Vector<float>::LinSpaced(8, 1, 8);
  REQUIRE_THROWS_AS(popart.update(returns, weight, bias), gea::shape_error);
  REQUIRE(popart.count() == 0);
}
