// Every tokenizer writer refuses what its loader would refuse or JSON cannot
// hold, with a gea::value_error naming the entry point, and writes nothing:
// the file already at the path is left as it was.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <gea/tokenizer.hpp>
#include <iterator>
#include <limits>
#include <string>

#include "gea_test.hpp"

using Catch::Contains;

namespace {

gea::TokenizerConfig tiny_config() {
  gea::TokenizerConfig c;
  c.padded_dim = 4;
  c.hidden = 8;
  c.layers = 2;
  c.latent = 4;
  c.rvq.levels = 2;
  c.rvq.codebook_size = 4;
  c.rvq.dim = c.latent;
  c.embodiments.add({"arm3", 3}, c.padded_dim);
  return c;
}

std::string bytes_of(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// Saves a good file at `name`, runs `bad_save(path)`, which must throw a
// value_error containing `message`, and checks the good file is untouched.
template <class F>
void require_refused_atomically(const std::string& name, const gea::TokenizerModel& good, F bad_save,
                                const std::string& message) {
  const std::string path = gea_test::temp_path(name);
  good.save(path);
  const std::string before = bytes_of(path);
  GEA_REQUIRE_THROWS(bad_save(path), gea::value_error, Contains(message));
  REQUIRE(bytes_of(path) == before);
  REQUIRE_NOTHROW(gea::TokenizerModel::load(path));
  std::remove(path.c_str());
}

}  // namespace

TEST_CASE("save() refuses an embodiment name that is not UTF-8, naming the entry point", "[tokenizer][save][errors]") {
  const gea::TokenizerModel good(tiny_config(), 1);
  gea::TokenizerModel bad(tiny_config(), 1);
  bad.add_embodiment({"arm\xff", 2});
  require_refused_atomically("bad_name.safetensors", good, [&](const std::string& p) { bad.save(p); },
                             "gea::TokenizerModel::save(): the embodiment name 'arm\\xff' is not valid UTF-8 (byte 3)");
  gea::ActionTokenizer trainer(tiny_config(), 1);
  trainer.add_embodiment({"\xc0\x80", 2});  // an overlong NUL
  require_refused_atomically("bad_name_checkpoint.safetensors", good,
                             [&](const std::string& p) { trainer.save_checkpoint(p); },
                             "gea::ActionTokenizer::save_checkpoint(): the embodiment name");
}

TEST_CASE("save() refuses an embodiment changed in place so that it would not load", "[tokenizer][save][errors]") {
  const gea::TokenizerModel good(tiny_config(), 1);
  gea::TokenizerModel renamed(tiny_config(), 1);
  renamed.embodiments().get("arm3").name = "arm9";
  require_refused_atomically("renamed.safetensors", good, [&](const std::string& p) { renamed.save(p); },
                             "embodiment 'arm3' holds the name 'arm9'");
  gea::TokenizerModel widened(tiny_config(), 1);
  widened.embodiments().get("arm3").dim = 2;
  require_refused_atomically("widened.safetensors", good, [&](const std::string& p) { widened.save(p); },
                             "embodiment 'arm3' has dim 2 and a normaliser of 3 dims");
}

TEST_CASE("save() refuses a self-check that JSON cannot hold (decoded actions overflow to Inf)", "[tokenizer][save][errors]") {
  const gea::TokenizerModel good(tiny_config(), 1);
  gea::TokenizerModel huge(tiny_config(), 1);
  gea::MlpT<float> decoder(huge.config().decoder_widths(), huge.config().activation, 5);
  decoder.parameters().setConstant(3e38f);  // finite weights whose products overflow float
  huge.set_decoder(decoder);
  // Initialised codebooks, so that save() writes a self-check.
  const gea::Index codes = huge.config().rvq.levels * huge.config().rvq.codebook_size * huge.config().rvq.dim;
  huge.set_codebooks(gea::Vector<float>::LinSpaced(codes, 0.5f, 1.5f));
  require_refused_atomically("overflow.safetensors", good, [&](const std::string& path) { huge.save(path); },
                             "gea::TokenizerModel::save(): gea.self_check /embodiments/0/decoded/");
}

TEST_CASE("Train options a checkpoint cannot hold are refused when set", "[tokenizer][save][errors]") {
  gea::ActionTokenizer t(tiny_config(), 1);
  gea::TokenizerTrainOptions o;
  o.max_value = std::numeric_limits<double>::infinity();  // JSON holds no infinity
  GEA_REQUIRE_THROWS(t.set_train_options(o), gea::value_error,
                     Contains("gea::TokenizerTrainOptions::validate(): max_value must be finite and > 0, got inf"));
  o = gea::TokenizerTrainOptions{};
  o.max_grad_norm = std::numeric_limits<double>::infinity();
  GEA_REQUIRE_THROWS(t.set_train_options(o), gea::value_error,
                     Contains("max_grad_norm must be finite and >= 0 (0: no clipping), got inf"));
}

TEST_CASE("A normaliser's formula and zero dims survive save() and load()", "[tokenizer][save]") {
  // OpenVLA's formula with a degenerate dim (q01 == q99), a dim it zeroes
  // (min == max) and a passthrough dim: loaded back with gea's formula, the
  // first would give 0 instead of -1 / +1 and the second x instead of 0.
  gea::Vector<double> low(3), high(3);
  low << -1.0, 0.5, 0.0;
  high << 1.0, 0.5, 1.0;
  gea::Normalizer norm = gea::Normalizer::min_max(low, high, gea::OutOfRange::clip, gea::NormFormula::openvla);
  norm.set_zero(2).set_passthrough(0);
  gea::TokenizerConfig c = tiny_config();
  c.embodiments.add({"openvla3", 3, norm}, c.padded_dim);
  const gea::TokenizerModel model(c, 1);
  const std::string path = gea_test::temp_path("openvla_norm.safetensors");
  model.save(path);
  const gea::TokenizerModel back = gea::TokenizerModel::load(path);
  const gea::Normalizer& got = back.embodiments().get("openvla3").normalizer;
  REQUIRE(got.formula() == gea::NormFormula::openvla);
  REQUIRE(got.zero(2));
  REQUIRE_FALSE(got.zero(1));
  REQUIRE(got.passthrough(0));
  gea::RowMatrix<float> x(2, 3);
  x << 0.25f, 0.4f, 0.7f, -3.0f, 0.6f, 0.1f;
  REQUIRE(got.normalize(x) == norm.normalize(x));
  REQUIRE(norm.normalize(x)(0, 1) == -1.0f);  // the degenerate dim below its bound
  REQUIRE(norm.normalize(x)(0, 2) == 0.0f);   // the zeroed dim
  // The arm3 embodiment, with gea's formula and no zero dims, is saved as before (no new keys).
  REQUIRE(back.embodiments().get("arm3").normalizer.formula() == gea::NormFormula::gea);
  std::remove(path.c_str());
}
