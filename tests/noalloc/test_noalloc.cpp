// Proves the "no allocation after the first call at a batch size" promise:
// this executable is built with Eigen's runtime malloc check, and any heap
// allocation by Eigen while it is disallowed throws.
#include <stdexcept>
#define EIGEN_RUNTIME_NO_MALLOC
#define eigen_assert(x)                                                        \
  do {                                                                         \
    if (!(x)) throw std::runtime_error("Eigen assertion failed: " #x);         \
  } while (0)

#include <catch2/catch.hpp>

#include <gea/lora.hpp>
#include <gea/mlp.hpp>
#include <gea/ppo.hpp>

namespace {

// Runs f with Eigen's heap allocation forbidden.
template <class F>
void without_malloc(F&& f) {
  Eigen::internal::set_is_malloc_allowed(false);
  try {
    f();
  } catch (...) {
    Eigen::internal::set_is_malloc_allowed(true);
    throw;
  }
  Eigen::internal::set_is_malloc_allowed(true);
}

}  // namespace

TEST_CASE("the malloc check is live in this executable", "[noalloc]") {
  REQUIRE_THROWS(without_malloc([] { Eigen::MatrixXf m(64, 64); (void)m; }));
}

TEST_CASE("Mlp forward and backward allocate nothing after the first call", "[noalloc]") {
  for (gea::Index batch : {1, 7, 64}) {
    INFO("batch " << batch);
    gea::Mlp mlp({21, 96, 80, 16}, gea::Activation::gelu, 1);
    const gea::RowMatrix<float> x = gea::RowMatrix<float>::Random(batch, 21);
    const gea::RowMatrix<float> dy = gea::RowMatrix<float>::Random(batch, 16);
    mlp.forward(x);
    mlp.backward(dy);
    REQUIRE_NOTHROW(without_malloc([&] {
      for (int i = 0; i < 3; ++i) {
        mlp.zero_grad();
        mlp.forward(x);
        mlp.backward(dy);
      }
    }));
  }
}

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
}
