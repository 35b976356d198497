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

TEST_CASE("save_checkpoint() refuses train options JSON cannot hold", "[tokenizer][save][errors]") {
  const gea::TokenizerModel good(tiny_config(), 1);
  gea::ActionTokenizer t(tiny_config(), 1);
  gea::TokenizerTrainOptions o;
  o.max_value = std::numeric_limits<double>::infinity();  // accepted by validate(), not writable as JSON
  t.set_train_options(o);
  require_refused_atomically("inf_option.safetensors", good, [&](const std::string& p) { t.save_checkpoint(p); },
                             "gea.train /options/max_value: the number inf is not finite");
}
