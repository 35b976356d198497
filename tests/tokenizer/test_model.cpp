// TokenizerModel: const inference with caller workspaces, and loading for
// inference without gradient or optimiser memory.
#include <catch2/catch.hpp>

#include <cstdio>
#include <gea/tokenizer.hpp>

#include "gea_test.hpp"

namespace {

gea::ActionTokenizer trained_tokenizer() {
  gea::TokenizerConfig c;
  c.hidden = 32;
  c.latent = 16;
  c.rvq.codebook_size = 8;
  c.rvq.init = gea::CodebookInit::kmeans;
  gea::Vector<double> lo = gea::Vector<double>::Constant(4, -2), hi = gea::Vector<double>::Constant(4, 2);
  c.embodiments.add({"arm4", 4, gea::Normalizer::min_max(lo, hi)});
  c.embodiments.add({"nav2", 2});
  gea::ActionTokenizer t(c, 1);
  gea::ActionBatch b;
  b.add("arm4", gea::RowMatrix<float>::Random(24, 4));
  b.add("nav2", gea::RowMatrix<float>::Random(8, 2));
  t.init_codebooks(b);
  t.train_step(b);
  return t;
}

}  // namespace

TEST_CASE("encode and decode with a workspace equal the per-call overloads", "[tokenizer][model]") {
  const gea::ActionTokenizer t = trained_tokenizer();
  const gea::TokenizerModel& model = t;
  gea::TokenizerWorkspace ws;
  for (gea::Index rows : {1, 9, 3}) {  // one workspace across batch sizes and embodiments
    for (const auto& [name, dim] : {std::pair<const char*, gea::Index>{"arm4", 4}, {"nav2", 2}}) {
      INFO(name << ", " << rows << " rows");
      const gea::RowMatrix<float> a = gea::RowMatrix<float>::Random(rows, dim);
      gea::IndexMatrix ids(rows, 2), codes(rows, 2);
      model.encode_into(a, name, ids, ws);
      model.encode_codes_into(a, name, codes, ws);
      REQUIRE(ids == model.encode(a, name));
      REQUIRE(codes == model.encode_codes(a, name));
      REQUIRE(ids == model.token_map().to_ids(codes));
      gea::RowMatrix<float> back(rows, dim), back_codes(rows, dim), padded(rows, 21);
      model.decode_into(ids, name, back, ws);
      model.decode_codes_into(codes, name, back_codes, ws);
      model.decode_padded_into(codes, padded, ws);
      REQUIRE(back == model.decode(ids, name));
      REQUIRE(back_codes == back);
      REQUIRE(padded == model.decode_padded(codes));
    }
  }
  gea::IndexMatrix wrong(2, 2);
  GEA_REQUIRE_THROWS(model.encode_into(gea::RowMatrix<float>::Zero(3, 4), "arm4", wrong, ws), gea::shape_error,
                     Catch::Contains("3 x 2"));
  gea::RowMatrix<float> out(1, 3);
  GEA_REQUIRE_THROWS(model.decode_into(gea::IndexMatrix::Constant(1, 2, 30000), "arm4", out, ws), gea::shape_error,
                     Catch::Contains("1 x 4"));
}

TEST_CASE("TokenizerModel::load reads a checkpoint for inference only", "[tokenizer][model]") {
  gea::ActionTokenizer t = trained_tokenizer();
  const std::string path = gea_test::temp_path("model.safetensors");
  t.save(path);
  const gea::TokenizerModel m = gea::TokenizerModel::load(path);
  const gea::ActionTokenizer again = gea::ActionTokenizer::load(path);
  std::remove(path.c_str());
  // The training tokenizer has gradient buffers; the loaded model has none.
  REQUIRE(t.encoder().gradients().size() == t.encoder().num_parameters());
  REQUIRE(m.encoder().gradients().size() == 0);
  REQUIRE(m.decoder().gradients().size() == 0);
  REQUIRE(m.rvq().codebook_gradients().size() == 0);
  REQUIRE(again.encoder().gradients().size() == 0);  // until it trains
  REQUIRE(m.encoder().parameters() == t.encoder().parameters());
  REQUIRE(m.decoder().parameters() == t.decoder().parameters());
  REQUIRE(m.rvq().codebooks() == t.rvq().codebooks());
  REQUIRE(m.rvq().ema_counts() == t.rvq().ema_counts());
  const gea::RowMatrix<float> a = gea::RowMatrix<float>::Random(5, 4);
  REQUIRE(m.encode(a, "arm4") == t.encode(a, "arm4"));
  REQUIRE(m.decode(t.encode(a, "arm4"), "arm4") == t.decode(t.encode(a, "arm4"), "arm4"));
  // A model saved from the inference type loads back the same.
  const std::string path2 = gea_test::temp_path("model2.safetensors");
  m.save(path2);
  const gea::TokenizerModel m2 = gea::TokenizerModel::load(path2);
  std::remove(path2.c_str());
  REQUIRE(m2.rvq().ema_sums() == t.rvq().ema_sums());
  REQUIRE(m2.encode(a, "arm4") == m.encode(a, "arm4"));
}
