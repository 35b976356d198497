// The PyTorch twin of the tokenizer (tools/torch/gea_tokenizer.py) and gea
// read each other's checkpoints: tools/golden/torch_roundtrip.py writes the
// fixtures and, given this binary, runs the "[torch]" test with
// GEA_TORCH_ROUNDTRIP_OUT set to load gea's re-saved file back in PyTorch.
#include <catch2/catch.hpp>

#include <cstdio>
#include <cstdlib>
#include <gea/tokenizer.hpp>

#include "gea_test.hpp"

namespace {

const char* const embodiments[] = {"arm7", "nav2", "grid3"};

}  // namespace

TEST_CASE("a PyTorch-trained tokenizer saved with save_gea() reproduces PyTorch in gea", "[torch]") {
  auto tok = gea::ActionTokenizer::load(gea_test::data("torch_tokenizer.safetensors"));
  const auto expected = gea::SafetensorsFile::load(gea_test::data("torch_tokenizer_expected.safetensors"));
  REQUIRE(tok.config().activation == gea::Activation::silu);
  REQUIRE(tok.config().rvq.beta == 0.5);
  for (const std::string name : embodiments) {
    const gea::Index d = tok.config().embodiments.get(name).dim;
    const auto actions = expected.matrix<float>(name + ".actions", 9, d);
    const auto ids = expected.matrix<std::int32_t>(name + ".ids", 9, 2);
    CAPTURE(name);
    REQUIRE(tok.encode(actions, name) == ids);
    REQUIRE(gea_test::rel_err(tok.decode(ids, name), expected.matrix<float>(name + ".decoded", 9, d)) < 1e-5);
  }

  // gea's own save keeps every tensor bit for bit, EMA state included.
  const std::string path = gea_test::temp_path("torch_resaved.safetensors");
  tok.save(path);
  const auto a = gea::SafetensorsFile::load(gea_test::data("torch_tokenizer.safetensors"));
  const auto b = gea::SafetensorsFile::load(path);
  REQUIRE(a.names() == b.names());
  for (const auto& n : a.names()) {
    CAPTURE(n);
    REQUIRE(a.tensor<float>(n) == b.tensor<float>(n));
  }
  std::remove(path.c_str());
  if (const char* out = std::getenv("GEA_TORCH_ROUNDTRIP_OUT")) tok.save(out);
}
