// The RL stage's layers allocate nothing after the first call at a size.
#include "noalloc.hpp"

#include <catch2/catch.hpp>

#include <gea/random.hpp>
#include <gea/nn/lora.hpp>
#include <gea/rl/sft_loss.hpp>
#include <gea/rl/token_head.hpp>

using gea_test::without_malloc;

TEST_CASE("LoraLinear forward and backward allocate nothing after the first call", "[noalloc][lora]") {
  for (double dropout : {0.0, 0.2}) {
    INFO("dropout " << dropout);
    gea::LoraLinear layer(48, 40, {8, 16.0, dropout}, 1);
    const gea::RowMatrix<float> x = gea::RowMatrix<float>::Random(9, 48);
    const gea::RowMatrix<float> dy = gea::RowMatrix<float>::Random(9, 40);
    layer.forward(x);
    layer.backward(dy);
    REQUIRE_NOTHROW(without_malloc([&] {
      for (int i = 0; i < 3; ++i) {
        layer.zero_grad();
        layer.forward(x);
        layer.backward(dy, i != 1);
      }
    }));
  }
}

TEST_CASE("TokenPolicyHead evaluate and gradient allocate nothing after the first call", "[noalloc][ppo]") {
  gea::AllowedTokens allowed;
  allowed.add_range(100, 116);
  allowed.add({101, 103, 110});
  const gea::RowSets rows(gea::IdVector((gea::IdVector(4) << 0, 1, 0, 1).finished()));
  const gea::IdVector taken = (gea::IdVector(4) << 105, 110, 100, 101).finished();
  const gea::RowMatrix<float> logits = gea::RowMatrix<float>::Random(4, 16);
  const gea::Vector<float> d_lp = gea::Vector<float>::Ones(4), d_h = gea::Vector<float>::Constant(4, 0.1f);
  gea::RowMatrix<float> d_logits = gea::RowMatrix<float>::Zero(4, 16);
  gea::TokenPolicyHead head(100);
  head.evaluate(logits, allowed, rows, taken);
  REQUIRE_NOTHROW(without_malloc([&] {
    for (int i = 0; i < 3; ++i) {
      head.evaluate(logits, allowed, rows, taken);
      head.add_gradient(d_lp, d_h, d_logits);
    }
  }));
  gea::Rng rng(3);
  head.sample(logits, allowed, rows, rng);
  REQUIRE_NOTHROW(without_malloc([&] {
    for (int i = 0; i < 3; ++i) head.sample(logits, allowed, rows, rng);
  }));
}

TEST_CASE("SftLoss forward and gradient allocate nothing after the first call", "[noalloc][ppo]") {
  const gea::RowMatrix<float> logits = gea::RowMatrix<float>::Random(5, 12);
  const gea::IdVector labels = (gea::IdVector(5) << 203, -100, 200, 211, 205).finished();
  gea::RowMatrix<float> d_logits = gea::RowMatrix<float>::Zero(5, 12);
  gea::SftLoss sft(200);
  sft.forward(logits, labels);
  REQUIRE_NOTHROW(without_malloc([&] {
    for (int i = 0; i < 3; ++i) {
      sft.forward(logits, labels);
      sft.add_gradient(d_logits, 0.1);
    }
  }));
}
