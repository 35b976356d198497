// gea/tokenizer/decoder_bf16.hpp and encoder_bf16.hpp with MlpBf16Options:
// the option reaches the MlpBf16, the default stays the weights-only one.
#include <catch2/catch.hpp>

#include <gea/tokenizer/decoder_bf16.hpp>
#include <gea/tokenizer/encoder_bf16.hpp>
#include <gea/tokenizer/training.hpp>

#include "gea_test.hpp"

namespace {

gea::ActionTokenizer act_tokenizer() {
  gea::TokenizerConfig c;
  c.hidden = 96;
  c.latent = 24;
  c.rvq.codebook_size = 16;
  c.rvq.init = gea::CodebookInit::random;
  c.embodiments.add({"arm7", 7, gea::Normalizer::min_max(gea::Vector<double>::Constant(7, -2),
                                                         gea::Vector<double>::Constant(7, 2))});
  gea::ActionTokenizer t(c, 4);
  gea::ActionBatch b;
  b.add("arm7", gea::RowMatrix<float>::Random(32, 7));
  t.init_codebooks(b);
  return t;
}

constexpr gea::MlpBf16Options rounded{gea::Bf16Activations::round};

}  // namespace

TEST_CASE("TokenizerDecoderBf16 and TokenizerEncoderBf16 pass MlpBf16Options to their MLP", "[tokenizer][bf16]") {
  const gea::ActionTokenizer t = act_tokenizer();
  const gea::TokenizerDecoderBf16 plain(t), act(t, rounded);
  CHECK(plain.decoder().options().activations == gea::Bf16Activations::keep);
  CHECK(act.decoder().options().activations == gea::Bf16Activations::round);
  const gea::RowMatrix<float> a = gea::RowMatrix<float>::Random(9, 7);
  const gea::IndexMatrix ids = t.encode(a, "arm7");
  const gea::RowMatrix<float> got = act.decode(ids, "arm7");
  // Not the weights-only numbers, and within bfloat16's rounding of float32.
  CHECK(gea_test::rel_err(got, t.decode(ids, "arm7").cast<double>()) < 0.03);
  CHECK(got != plain.decode(ids, "arm7"));
  CHECK(gea::TokenizerDecoderBf16(t, gea::MlpBf16Options{}).decode(ids, "arm7") == plain.decode(ids, "arm7"));

  const gea::TokenizerEncoderBf16 eplain(t), eact(t, rounded);
  CHECK(eplain.encoder().options().activations == gea::Bf16Activations::keep);
  CHECK(eact.encoder().options().activations == gea::Bf16Activations::round);
  CHECK(eact.encode(a, "arm7").rows() == 9);
  CHECK(gea::TokenizerEncoderBf16(t, gea::MlpBf16Options{}).encode(a, "arm7") == eplain.encode(a, "arm7"));
  GEA_REQUIRE_THROWS(gea::TokenizerDecoderBf16(t, gea::MlpBf16Options{gea::Bf16Activations(2)}), gea::value_error,
                     Catch::Contains("options.activations is 2"));
}
