// gea/tokenizer/encoder_bf16.hpp: encoding through a bfloat16 copy of the encoder.
#include <catch2/catch.hpp>

#include <gea/tokenizer/encoder_bf16.hpp>
#include <gea/tokenizer/training.hpp>

#include <limits>

#include "gea_test.hpp"

namespace {

gea::ActionTokenizer bf16_tokenizer() {
  gea::TokenizerConfig c;
  c.hidden = 96;
  c.latent = 24;
  c.rvq.codebook_size = 16;
  c.embodiments.add({"arm7", 7, gea::Normalizer::min_max(gea::Vector<double>::Constant(7, -2),
                                                         gea::Vector<double>::Constant(7, 2))});
  c.embodiments.add({"nav2", 2});
  gea::ActionTokenizer t(c, 5);
  gea::ActionBatch b;
  b.add("arm7", gea::RowMatrix<float>::Random(64, 7));
  b.add("nav2", gea::RowMatrix<float>::Random(64, 2));
  t.init_codebooks(b);  // k-means on encodings: the codes sit among the latents
  return t;
}

// The model with its encoder's weights rounded to bfloat16 as `e` holds them.
gea::ActionTokenizer rounded_encoder(const gea::ActionTokenizer& t, const gea::TokenizerEncoderBf16& e) {
  gea::ActionTokenizer rounded = t;
  gea::Mlp encoder = rounded.encoder();
  for (gea::Index l = 0; l < encoder.num_layers(); ++l) encoder.weight(l) = e.encoder().weight(l);
  rounded.set_encoder(encoder);
  return rounded;
}

}  // namespace

// Against the float32 model whose encoder holds the same rounded weights: the
// latent up to float summation order, and the same ids.
TEST_CASE("TokenizerEncoderBf16 encodes as the model with bfloat16-rounded weights", "[tokenizer][bf16]") {
  const gea::ActionTokenizer t = bf16_tokenizer();
  const gea::TokenizerEncoderBf16 e(t);
  const gea::ActionTokenizer rounded = rounded_encoder(t, e);
  // 37 rows: the kernel's tiles of four input rows and a remainder.
  const gea::RowMatrix<float> a = gea::RowMatrix<float>::Random(37, 7) * 2.5f;  // some past the bounds: clipped
  gea::RowMatrix<float> padded = gea::RowMatrix<float>::Zero(a.rows(), t.config().padded_dim);
  t.embodiments().get("arm7").normalizer.normalize_into(a, padded.leftCols(7));
  const gea::RowMatrix<float> latent = e.encoder().predict(padded);
  REQUIRE(gea_test::rel_err(latent, rounded.encoder().predict(padded).cast<double>()) < 1e-5);
  REQUIRE(gea_test::rel_err(latent, t.encoder().predict(padded).cast<double>()) > 0);  // the weights did change
  const gea::IndexMatrix ids = e.encode(a, "arm7");
  REQUIRE(ids == rounded.encode(a, "arm7"));
  REQUIRE(e.encode_codes(a, "arm7") == rounded.encode_codes(a, "arm7"));
  // The workspace overload, again with the same workspace, and another embodiment.
  gea::TokenizerEncoderBf16::Workspace ws;
  gea::IndexMatrix out(37, 2);
  e.encode_into(a, "arm7", out, ws);
  REQUIRE(out == ids);
  e.encode_into(a, "arm7", out, ws);
  REQUIRE(out == ids);
  const gea::RowMatrix<float> nav = gea::RowMatrix<float>::Random(5, 2);
  REQUIRE(e.encode(nav, "nav2") == rounded.encode(nav, "nav2"));
  // And the round trip through the float32 model's decoder.
  REQUIRE(t.decode(ids, "arm7").rows() == 37);
}

TEST_CASE("TokenizerEncoderBf16 rejects what TokenizerModel::encode() rejects", "[tokenizer][bf16]") {
  const gea::ActionTokenizer t = bf16_tokenizer();
  const gea::TokenizerEncoderBf16 e(t);
  const gea::TokenizerModel& m = t;
  const gea::RowMatrix<float> a = gea::RowMatrix<float>::Random(3, 7);
  // Unknown embodiment: the registry's error, for both.
  REQUIRE_THROWS_AS(e.encode(a, "arm9"), gea::value_error);
  REQUIRE_THROWS_WITH(e.encode(a, "arm9"), Catch::Contains("unknown embodiment 'arm9'"));
  REQUIRE_THROWS_WITH(m.encode(a, "arm9"), Catch::Contains("unknown embodiment 'arm9'"));
  // Wrong action width.
  const gea::RowMatrix<float> wide = gea::RowMatrix<float>::Random(3, 8);
  REQUIRE_THROWS_AS(e.encode(wide, "arm7"), gea::shape_error);
  REQUIRE_THROWS_AS(m.encode(wide, "arm7"), gea::shape_error);
  REQUIRE_THROWS_WITH(e.encode(wide, "arm7"),
                      Catch::Contains("gea::TokenizerEncoderBf16::encode(): embodiment 'arm7' has 7-d actions, got 3 x 8"));
  // Non-finite actions.
  gea::RowMatrix<float> bad = a;
  bad(1, 4) = std::numeric_limits<float>::quiet_NaN();
  REQUIRE_THROWS_AS(e.encode(bad, "arm7"), gea::value_error);
  REQUIRE_THROWS_AS(m.encode(bad, "arm7"), gea::value_error);
  bad(1, 4) = std::numeric_limits<float>::infinity();
  REQUIRE_THROWS_AS(e.encode(bad, "arm7"), gea::value_error);
  // Output of the wrong shape.
  gea::TokenizerEncoderBf16::Workspace ws;
  gea::IndexMatrix wrong(3, 3);
  REQUIRE_THROWS_AS(e.encode_into(a, "arm7", wrong, ws), gea::shape_error);
  gea::IndexMatrix codes(2, 2);
  REQUIRE_THROWS_AS(e.encode_codes_into(a, "arm7", codes, ws), gea::shape_error);
  // A model without codebooks.
  gea::TokenizerConfig c;
  c.hidden = 8;
  c.latent = 4;
  c.rvq.codebook_size = 4;
  const gea::TokenizerModel blank(c, 0);
  REQUIRE_THROWS_WITH(gea::TokenizerEncoderBf16(blank), Catch::Contains("codebooks are not initialised"));
}
