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

namespace {

gea::ActionBatch mixed_batch(const gea::SafetensorsFile& expected, const gea::ActionTokenizer& tok) {
  gea::ActionBatch batch;
  for (const std::string name : embodiments)
    batch.add(name, expected.matrix<float>(name + ".actions", 9, tok.config().embodiments.get(name).dim));
  return batch;
}

}  // namespace

TEST_CASE("a plain state_dict loads with the caller's config; a fresh EMA state keeps the codes", "[torch][tokenizer]") {
  const auto expected = gea::SafetensorsFile::load(gea_test::data("torch_tokenizer_expected.safetensors"));
  const gea::TokenizerConfig config = gea::ActionTokenizer::load(gea_test::data("torch_tokenizer.safetensors")).config();
  GEA_REQUIRE_THROWS(gea::ActionTokenizer::load(gea_test::data("torch_state_dict.safetensors")), gea::format_error,
                     Catch::Contains("no 'gea.config'") && Catch::Contains("load(path, config)"));
  gea::TokenizerLoadReport report;
  auto tok = gea::ActionTokenizer::load(gea_test::data("torch_state_dict.safetensors"), config, &report);
  REQUIRE_FALSE(report.config_from_file);
  REQUIRE(report.fresh_ema_state);
  REQUIRE(report.summary() == "config given by the caller; fresh EMA state (counts 1, sums = codes)");
  REQUIRE((tok.rvq().ema_counts().array() == 1.0f).all());
  REQUIRE(tok.rvq().ema_sums() == tok.rvq().codebooks());
  for (const std::string name : embodiments) {
    const gea::Index d = config.embodiments.get(name).dim;
    REQUIRE(tok.encode(expected.matrix<float>(name + ".actions", 9, d), name) ==
            expected.matrix<std::int32_t>(name + ".ids", 9, 2));
  }

  // A config whose sizes disagree with the tensors names the tensor.
  gea::TokenizerConfig wider = config;
  wider.hidden = 33;
  GEA_REQUIRE_THROWS(gea::ActionTokenizer::load(gea_test::data("torch_state_dict.safetensors"), wider),
                     gea::format_error, Catch::Contains("encoder.layers.0.weight") && Catch::Contains("[33, 21]"));

  // The first EMA update after loading: a code no row picks moves by its decay
  // share only (with counts 0 it would become zero).
  const gea::Vector<float> before = tok.rvq().codebooks();
  gea::TokenizerTrainOptions opt;
  opt.peak_lr = 0;  // only the EMA moves the codes
  tok.set_train_options(opt);
  gea::ActionBatch small;
  small.add("grid3", expected.matrix<float>("grid3.actions", 9, 3).topRows(2));
  const gea::IndexMatrix used = tok.encode(small);
  tok.train_step(small);
  const gea::Index k = config.rvq.codebook_size, dd = config.rvq.dim;
  gea::Index unused = 0;
  for (gea::Index q = 0; q < config.rvq.levels; ++q)
    for (gea::Index c = 0; c < k; ++c) {
      if ((used.col(q).array() == std::int32_t(30000 + c)).any()) continue;
      ++unused;
      const gea::Vector<float> b = before.segment((q * k + c) * dd, dd);
      const gea::Vector<float> a = tok.rvq().codebooks().segment((q * k + c) * dd, dd);
      REQUIRE(b.norm() > 0);
      REQUIRE((a - b).norm() <= 1e-3 * b.norm());
    }
  REQUIRE(unused >= 2 * k - 4);
}

TEST_CASE("a gea.config with missing fields takes GEA's defaults and says which", "[torch][tokenizer]") {
  gea::TokenizerLoadReport report;
  auto tok = gea::ActionTokenizer::load(gea_test::data("torch_partial_config.safetensors"), &report);
  REQUIRE(report.config_from_file);
  REQUIRE(report.defaulted == std::vector<std::string>{"/padded_dim", "/rvq/levels", "/rvq/update", "/rvq/ema_decay",
                                                       "/rvq/ema_eps", "/rvq/dead_code_threshold", "/rvq/init",
                                                       "/rvq/kmeans_iters", "/tokens/offset", "/tokens/layout",
                                                       "/mse_includes_padding"});
  REQUIRE_THAT(report.summary(), Catch::StartsWith("config from the file; GEA's defaults for /padded_dim, /rvq/levels"));
  REQUIRE(tok.config().padded_dim == 21);
  REQUIRE(tok.config().rvq.levels == 2);
  REQUIRE(tok.config().token_offset == 30000);
  REQUIRE(tok.config().rvq.beta == 0.5);  // given in the file
  const auto expected = gea::SafetensorsFile::load(gea_test::data("torch_tokenizer_expected.safetensors"));
  REQUIRE(tok.encode(expected.matrix<float>("nav2.actions", 9, 2), "nav2") ==
          expected.matrix<std::int32_t>("nav2.ids", 9, 2));
}

TEST_CASE("mixed-embodiment batches: encode, decode, MSE and commitment in one call", "[torch][tokenizer]") {
  auto tok = gea::ActionTokenizer::load(gea_test::data("torch_tokenizer.safetensors"));
  const auto expected = gea::SafetensorsFile::load(gea_test::data("torch_tokenizer_expected.safetensors"));
  const gea::ActionBatch batch = mixed_batch(expected, tok);
  const gea::IndexMatrix ids = tok.encode(batch);
  REQUIRE(ids.rows() == 27);
  for (std::size_t p = 0; p < 3; ++p)
    REQUIRE(ids.middleRows(gea::Index(p) * 9, 9) == expected.matrix<std::int32_t>(std::string(embodiments[p]) + ".ids", 9, 2));
  const gea::ActionBatch back = tok.decode(ids, batch);
  REQUIRE(back.parts().size() == 3);
  for (std::size_t p = 0; p < 3; ++p) {
    const std::string name = embodiments[p];
    REQUIRE(back.parts()[p].embodiment == name);
    REQUIRE(gea_test::rel_err(back.parts()[p].actions,
                              expected.matrix<float>(name + ".decoded", 9, back.parts()[p].actions.cols())) < 1e-5);
  }
  // PyTorch's loss() on the same batch.
  const gea::EvalStats st = tok.evaluate(batch);
  REQUIRE(st.reconstruction_mse == Approx(expected.vector<double>("mixed.reconstruction_mse", 1)(0)).epsilon(1e-5));
  REQUIRE(st.commitment_loss == Approx(expected.vector<double>("mixed.commitment", 1)(0)).epsilon(1e-5));
  REQUIRE(tok.commitment_loss(batch) == st.commitment_loss);
  REQUIRE(st.mse_per_embodiment.size() == 3);
  double weighted = 0;
  for (const auto& [name, m] : st.mse_per_embodiment) weighted += m / 3.0;  // 9 rows each
  REQUIRE(weighted == Approx(st.reconstruction_mse).epsilon(1e-6));  // validation_mse sums in float
  GEA_REQUIRE_THROWS(tok.decode(ids.topRows(26), batch), gea::shape_error, Catch::Contains("26 rows of ids for a batch of 27"));
}
