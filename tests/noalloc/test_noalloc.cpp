// Proves the "no allocation after the first call at a batch size" promise:
// this executable is built with Eigen's runtime malloc check, and any heap
// allocation by Eigen while it is disallowed throws.
#include "noalloc.hpp"

#include <catch2/catch.hpp>

#include <gea/mlp.hpp>

using gea_test::without_malloc;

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
