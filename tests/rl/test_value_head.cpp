#include <catch2/catch.hpp>

#include <gea/rl/value_head.hpp>
#include <gea/vision/visual_tokens.hpp>

#include "gea_test.hpp"

namespace {

template <class S>
using M = gea::RowMatrix<S>;

}  // namespace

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

TEST_CASE("Value head input pools visual tokens as mean_pool_tokens does", "[ppo][value]") {
  const gea::Index n = 3, k = 7, c = 13;  // odd widths: the pooled block starts unaligned in each row
  const M<float> visual = M<float>::Random(n * k, c);
  const M<float> llm = M<float>::Random(n, 5);
  const M<float> x = gea::ValueHeadInput{c, 5, 0}.assemble(visual, k, llm);
  const M<float> pooled = gea::mean_pool_tokens(visual, k);
  REQUIRE(x.leftCols(c) == pooled);  // one implementation: equal to the bit
  REQUIRE(x.rightCols(5) == llm);
}
