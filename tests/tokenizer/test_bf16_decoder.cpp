// gea/tokenizer/decoder_bf16.hpp: decoding through a bfloat16 copy of the decoder.
#include <catch2/catch.hpp>

#include <gea/tokenizer/decoder_bf16.hpp>
#include <gea/tokenizer/training.hpp>

#include "gea_test.hpp"

namespace {

gea::ActionTokenizer bf16_tokenizer() {
  gea::TokenizerConfig c;
  c.hidden = 96;
  c.latent = 24;
  c.rvq.codebook_size = 16;
  c.rvq.init = gea::CodebookInit::random;
  c.embodiments.add({"arm7", 7, gea::Normalizer::min_max(gea::Vector<double>::Constant(7, -2),
                                                         gea::Vector<double>::Constant(7, 2))});
  c.embodiments.add({"nav2", 2});
  gea::ActionTokenizer t(c, 4);
  gea::ActionBatch b;
  b.add("arm7", gea::RowMatrix<float>::Random(32, 7));
  t.init_codebooks(b);
  return t;
}

}  // namespace

// Against the float32 model whose decoder holds the same rounded weights: the
// same decode up to float summation order; and against the float32 weights,
// within bfloat16's rounding.
TEST_CASE("TokenizerDecoderBf16 decodes as the model with bfloat16-rounded weights", "[tokenizer][bf16]") {
  const gea::ActionTokenizer t = bf16_tokenizer();
  const gea::TokenizerDecoderBf16 d(t);
  gea::ActionTokenizer rounded = t;
  gea::Mlp decoder = rounded.decoder();
  for (gea::Index l = 0; l < decoder.num_layers(); ++l) decoder.weight(l) = d.decoder().weight(l);
  rounded.set_decoder(decoder);
  const gea::RowMatrix<float> a = gea::RowMatrix<float>::Random(9, 7);
  const gea::IndexMatrix ids = t.encode(a, "arm7");
  const gea::RowMatrix<float> got = d.decode(ids, "arm7");
  REQUIRE(gea_test::rel_err(got, rounded.decode(ids, "arm7").cast<double>()) < 1e-5);
  const double err = gea_test::rel_err(got, t.decode(ids, "arm7").cast<double>());
  REQUIRE(err > 0);  // the weights did change
  REQUIRE(err < 0.02);
  // The workspace overload, the flat run and another embodiment.
  gea::TokenizerDecoderBf16::Workspace ws;
  gea::RowMatrix<float> out(9, 7);
  d.decode_into(ids, "arm7", out, ws);
  REQUIRE(out == got);
  d.decode_into(ids, "arm7", out, ws);
  REQUIRE(out == got);
  const std::vector<std::int32_t> run(ids.data(), ids.data() + ids.size());
  REQUIRE(d.decode(run, "arm7") == got);
  REQUIRE(d.decode(ids, "nav2").cols() == 2);
}

TEST_CASE("TokenizerDecoderBf16 rejects bad ids, embodiments and shapes", "[tokenizer][bf16]") {
  const gea::ActionTokenizer t = bf16_tokenizer();
  const gea::TokenizerDecoderBf16 d(t);
  gea::IndexMatrix ids(1, 2);
  ids << 30000, 29999;
  REQUIRE_THROWS_AS(d.decode(ids, "arm7"), gea::value_error);
  ids << 30000, 30001;
  REQUIRE_THROWS_WITH(d.decode(ids, "arm9"), Catch::Contains("arm9"));
  gea::TokenizerDecoderBf16::Workspace ws;
  gea::RowMatrix<float> wrong(1, 6);
  REQUIRE_THROWS_AS(d.decode_into(ids, "arm7", wrong, ws), gea::shape_error);
  REQUIRE_THROWS_AS(d.decode(std::vector<std::int32_t>{30000, 30001, 30002}, "arm7"), gea::value_error);
  gea::TokenizerConfig c;
  c.hidden = 8;
  c.latent = 4;
  c.rvq.codebook_size = 4;
  const gea::TokenizerModel blank(c, 0);
  REQUIRE_THROWS_WITH(gea::TokenizerDecoderBf16(blank), Catch::Contains("codebooks are not initialised"));
}
