// Proves the "no allocation after the first call at a batch size" promise:
// this executable is built with Eigen's runtime malloc check, and any heap
// allocation by Eigen while it is disallowed throws.
#include "noalloc.hpp"

#include <catch2/catch.hpp>

#include <gea/nn/mlp.hpp>
#include <gea/tokenizer.hpp>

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

TEST_CASE("Mlp::predict_into allocates nothing after the first call", "[noalloc]") {
  const gea::Mlp mlp({21, 96, 80, 16}, gea::Activation::relu, 2);
  gea::Mlp::Workspace ws;
  for (gea::Index batch : {1, 7, 64}) {
    INFO("batch " << batch);
    const gea::RowMatrix<float> x = gea::RowMatrix<float>::Random(batch, 21);
    gea::RowMatrix<float> y(batch, 16);
    mlp.predict_into(x, y, ws);
    REQUIRE_NOTHROW(without_malloc([&] {
      for (int i = 0; i < 3; ++i) mlp.predict_into(x, y, ws);
    }));
  }
}

TEST_CASE("TokenizerModel encode and decode with a workspace allocate nothing after the first call",
          "[noalloc][tokenizer]") {
  gea::TokenizerConfig c;
  c.hidden = 48;
  c.latent = 16;
  c.rvq.codebook_size = 16;
  c.rvq.init = gea::CodebookInit::random;
  gea::Vector<double> lo = gea::Vector<double>::Constant(7, -1), hi = gea::Vector<double>::Constant(7, 1);
  c.embodiments.add({"arm7", 7, gea::Normalizer::min_max(lo, hi)});
  gea::ActionTokenizer tok(c, 3);
  gea::ActionBatch b;
  b.add("arm7", gea::RowMatrix<float>::Random(16, 7));
  tok.init_codebooks(b);
  const std::string arm7 = "arm7";
  for (int path : {0, 1, 2}) {
    if (path == 1) tok.compile_decoder_input();
    if (path == 2) tok.compile_detokenizer();
    const gea::TokenizerModel& model = tok;
    for (gea::Index batch : {1, 12}) {
      INFO((path == 0 ? "MLP" : path == 1 ? "first layer precomputed" : "table") << ", batch " << batch);
      const gea::RowMatrix<float> a = gea::RowMatrix<float>::Random(batch, 7);
      gea::IndexMatrix ids(batch, 2);
      gea::RowMatrix<float> back(batch, 7);
      gea::TokenizerWorkspace ws;
      model.encode_into(a, arm7, ids, ws);
      model.decode_into(ids, arm7, back, ws);
      REQUIRE_NOTHROW(without_malloc([&] {
        for (int i = 0; i < 3; ++i) {
          model.encode_into(a, arm7, ids, ws);
          model.decode_into(ids, arm7, back, ws);
        }
      }));
    }
  }
}
