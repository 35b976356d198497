#include <catch2/catch.hpp>

#include <cstdio>
#include <fstream>
#include <gea/tokenizer.hpp>

#include "gea_test.hpp"

namespace {

// The small configuration of tools/golden/tokenizer.py.
gea::TokenizerConfig golden_config() {
  gea::TokenizerConfig c;
  c.hidden = 32;
  c.latent = 16;
  c.rvq.codebook_size = 8;
  c.rvq.init = gea::CodebookInit::random;
  gea::Vector<double> lo4 = gea::Vector<double>::Constant(4, -1), hi4 = gea::Vector<double>::Constant(4, 1);
  gea::Vector<double> lo7(7), hi7(7);
  lo7 << -0.5, -0.5, -0.5, -1, -1, -1, -1;
  hi7 = -lo7;
  c.embodiments.add({"arm4", 4, gea::Normalizer::min_max(lo4, hi4)});
  c.embodiments.add({"arm7", 7, gea::Normalizer::min_max(lo7, hi7)});
  return c;
}

gea::Mlp load_mlp(gea::Mlp mlp, const gea::SafetensorsFile& f, const std::string& prefix) {
  for (gea::Index l = 0; l < mlp.num_layers(); ++l) {
    mlp.weight(l) = f.matrix<float>(prefix + ".layers." + std::to_string(l) + ".weight");
    mlp.bias(l) = f.vector<float>(prefix + ".layers." + std::to_string(l) + ".bias");
  }
  return mlp;
}

double mlp_err(const gea::Mlp& mlp, const gea::SafetensorsFile& f, const std::string& prefix) {
  double err = 0;
  for (gea::Index l = 0; l < mlp.num_layers(); ++l) {
    err = std::max(err, gea_test::rel_err(mlp.weight(l), f.matrix<float>(prefix + ".layers." + std::to_string(l) + ".weight")));
    err = std::max(err, gea_test::rel_err(mlp.bias(l), f.vector<float>(prefix + ".layers." + std::to_string(l) + ".bias")));
  }
  return err;
}

gea::Vector<float> flat(const gea::SafetensorsFile& f, const std::string& name) {
  const auto v = f.tensor<float>(name);
  return Eigen::Map<const gea::Vector<float>>(v.data(), gea::Index(v.size()));
}

// A small trained-looking tokenizer for the behaviour tests.
gea::ActionTokenizer small_tokenizer(std::uint64_t seed = 0) {
  gea::TokenizerConfig c = golden_config();
  c.rvq.init = gea::CodebookInit::random;
  gea::ActionTokenizer t(c, seed);
  gea::ActionBatch b;
  b.add("arm4", gea::RowMatrix<float>::Random(16, 4));
  t.init_codebooks(b);
  return t;
}

// Every (c1, c2) of small_tokenizer()'s 8 x 8 codes, in order.
gea::IndexMatrix all_code_pairs() {
  gea::IndexMatrix all(64, 2);
  for (int i = 0; i < 64; ++i) {
    all(i, 0) = i / 8;
    all(i, 1) = i % 8;
  }
  return all;
}

}  // namespace

TEST_CASE("three training steps match PyTorch parameter by parameter", "[tokenizer][golden]") {
  const auto f = gea::SafetensorsFile::load(gea_test::data("tokenizer_train.safetensors"));
  gea::ActionTokenizer t(golden_config());
  t.set_encoder(load_mlp(t.encoder(), f, "init.encoder"));
  t.set_decoder(load_mlp(t.decoder(), f, "init.decoder"));
  t.set_codebooks(flat(f, "init.rvq.codebooks"));
  t.set_ema_state(flat(f, "init.rvq.ema_counts"), flat(f, "init.rvq.ema_sums"));
  gea::TokenizerTrainOptions opt;
  opt.peak_lr = 1e-2;
  opt.total_steps = 10;
  opt.warmup_fraction = 0.2;
  opt.adamw.weight_decay = 0.01;
  t.set_train_options(opt);
  const auto losses = f.matrix<double>("losses");
  for (int step = 0; step < 3; ++step) {
    INFO("step " << step);
    const std::string s = "step" + std::to_string(step);
    gea::ActionBatch batch;
    batch.add("arm4", f.matrix<float>(s + ".actions.arm4"));
    batch.add("arm7", f.matrix<float>(s + ".actions.arm7"));
    const gea::TokenizerTrainStats st = t.train_step(batch);
    CHECK(st.loss == Approx(losses(step, 0)).epsilon(1e-5));
    CHECK(st.reconstruction_mse == Approx(losses(step, 1)).epsilon(1e-5));
    CHECK(st.commitment_loss == Approx(losses(step, 2)).epsilon(1e-5));
    CHECK(st.lr == Approx(losses(step, 3)).epsilon(1e-12));
    CHECK(t.rvq().last_codes() == f.matrix<std::int32_t>(s + ".codes"));
    CHECK(mlp_err(t.encoder(), f, s + ".encoder") < 1e-5);
    CHECK(mlp_err(t.decoder(), f, s + ".decoder") < 1e-5);
    CHECK(gea_test::rel_err(t.rvq().codebooks(), flat(f, s + ".rvq.codebooks")) < 1e-5);
    CHECK(gea_test::rel_err(t.rvq().ema_counts(), flat(f, s + ".rvq.ema_counts")) < 1e-5);
    CHECK(gea_test::rel_err(t.rvq().ema_sums(), flat(f, s + ".rvq.ema_sums")) < 1e-5);
  }
}

TEST_CASE("a checkpoint saved from a PyTorch module loads and reproduces its forward", "[tokenizer][golden]") {
  auto t = gea::ActionTokenizer::load(gea_test::data("tokenizer_torch_checkpoint.safetensors"));
  const auto f = gea::SafetensorsFile::load(gea_test::data("tokenizer_torch_forward.safetensors"));
  for (const char* name : {"arm4", "arm7"}) {
    INFO(name);
    const auto actions = f.matrix<float>(std::string(name) + ".actions");
    const gea::Embodiment& e = t.embodiments().get(name);
    const auto x = gea::pad_actions(e.normalizer.normalize(actions), 21);
    REQUIRE(gea_test::rel_err(t.encoder().predict(x), f.matrix<float>(std::string(name) + ".latent")) < 1e-5);
    const gea::IndexMatrix ids = t.encode(actions, name);
    REQUIRE(ids == f.matrix<std::int32_t>(std::string(name) + ".ids"));
    REQUIRE(gea_test::rel_err(t.decode(ids, name), f.matrix<float>(std::string(name) + ".decoded")) < 1e-5);
  }
}

TEST_CASE("save then load gives the same tokenizer", "[tokenizer]") {
  auto t = small_tokenizer(3);
  const std::string path = gea_test::temp_path("tok.safetensors");
  t.save(path);
  auto u = gea::ActionTokenizer::load(path);
  std::remove(path.c_str());
  REQUIRE(u.encoder().parameters() == t.encoder().parameters());
  REQUIRE(u.decoder().parameters() == t.decoder().parameters());
  REQUIRE(u.rvq().codebooks() == t.rvq().codebooks());
  REQUIRE(u.rvq().ema_counts() == t.rvq().ema_counts());
  REQUIRE(u.embodiments().names() == t.embodiments().names());
  const gea::RowMatrix<float> a = gea::RowMatrix<float>::Random(5, 7) * 0.4f;
  REQUIRE(u.encode(a, "arm7") == t.encode(a, "arm7"));
  REQUIRE(u.decode(t.encode(a, "arm7"), "arm7") == t.decode(t.encode(a, "arm7"), "arm7"));
}

TEST_CASE("ids decode through codes, sums of codes and the decoder", "[tokenizer]") {
  auto t = small_tokenizer(4);
  const gea::RowMatrix<float> a = gea::RowMatrix<float>::Random(6, 4) * 0.9f;
  const gea::IndexMatrix codes = t.encode_codes(a, "arm4");
  const gea::IndexMatrix ids = t.encode(a, "arm4");
  REQUIRE(ids == t.token_map().to_ids(codes));
  REQUIRE((ids.array() >= 30000).all());
  REQUIRE((ids.array() < 30008).all());
  // decode == decoder(sum of codes), truncated to 4 dims and denormalised
  const gea::RowMatrix<float> padded = t.decoder().predict(t.rvq().decode(codes));
  const gea::RowMatrix<float> expected =
      t.embodiments().get("arm4").normalizer.denormalize(gea::truncate_actions(padded, 4));
  REQUIRE(t.decode(ids, "arm4") == expected);
  // The flat form (as an LLM emits them) equals the matrix form.
  std::vector<std::int32_t> run(ids.data(), ids.data() + ids.size());
  REQUIRE(t.decode(run, "arm4") == expected);
}

TEST_CASE("the compiled detokenizer equals the MLP path", "[tokenizer]") {
  auto t = small_tokenizer(5);
  const gea::IndexMatrix all = all_code_pairs();
  const gea::RowMatrix<float> mlp = t.decode_codes(all, "arm7");
  t.compile_detokenizer(7);  // a chunk that does not divide 64
  REQUIRE(t.detokenizer_compiled());
  REQUIRE(gea_test::rel_err(t.decode_codes(all, "arm7"), mlp) < 1e-6);
  gea::IndexMatrix bad(1, 2);
  bad << 0, 8;
  REQUIRE_THROWS_AS(t.decode_codes(bad, "arm7"), gea::value_error);
  gea::ActionBatch b;
  b.add("arm4", gea::RowMatrix<float>::Random(8, 4));
  t.train_step(b);  // training invalidates the table
  REQUIRE_FALSE(t.detokenizer_compiled());
}

// b1 + W1 c1 + W1 c2 against W1 (c1 + c2) + b1: the same sum in another
// order, so equal up to float rounding, on every code pair and at batch 1.
TEST_CASE("the precomputed first decoder layer equals the MLP path", "[tokenizer]") {
  auto t = small_tokenizer(5);
  const gea::IndexMatrix all = all_code_pairs();
  const gea::RowMatrix<float> mlp = t.decode_codes(all, "arm7");
  REQUIRE_FALSE(t.decoder_input_compiled());
  t.compile_decoder_input();
  REQUIRE(t.decoder_input_compiled());
  const gea::RowMatrix<float> fast = t.decode_codes(all, "arm7");
  REQUIRE(gea_test::rel_err(fast, mlp) < 1e-5);
  // One row alone (the matrix-vector path) against the batch (blocked GEMM):
  // the same sums in another order.
  REQUIRE(gea_test::rel_err(t.decode_codes(all.row(9), "arm7"), fast.row(9).cast<double>()) < 1e-6);
  gea::TokenizerWorkspace ws;
  gea::RowMatrix<float> one(1, 7);
  t.decode_codes_into(all.row(63), "arm7", one, ws);
  REQUIRE(gea_test::rel_err(one, fast.row(63).cast<double>()) < 1e-6);
  for (int bad_code : {-1, 8}) {
    gea::IndexMatrix bad(2, 2);
    bad << 0, 1, bad_code, 2;
    REQUIRE_THROWS_WITH(t.decode_codes(bad, "arm7"),
                        Catch::Contains("code " + std::to_string(bad_code) + " at row 1, level 0 is outside [0, 8)"));
  }
  gea::ActionBatch b;
  b.add("arm4", gea::RowMatrix<float>::Random(8, 4));
  t.train_step(b);  // training invalidates the precomputed layer
  REQUIRE_FALSE(t.decoder_input_compiled());
  t.compile_decoder_input();
  t.clear_detokenizer();
  REQUIRE_FALSE(t.decoder_input_compiled());
}

TEST_CASE("Mlp::predict_from_into runs the later layers on a given input", "[tokenizer][mlp]") {
  const gea::Mlp mlp({3, 5, 4, 2}, gea::Activation::gelu, 7);
  const gea::RowMatrix<float> x = gea::RowMatrix<float>::Random(6, 3);
  gea::Mlp::Workspace ws2;
  const gea::RowMatrix<float> full = mlp.predict(x);
  gea::RowMatrix<float> out(6, 2);
  mlp.predict_from_into(0, x, out, ws2);
  REQUIRE(out == full);
  gea::RowMatrix<float> h = (x * mlp.weight(0).transpose()).rowwise() + mlp.bias(0).transpose();
  gea::RowMatrix<float> act(h.rows(), h.cols());
  gea::detail::activate(gea::Activation::gelu, h.data(), act.data(), h.size());
  mlp.predict_from_into(1, act, out, ws2);
  REQUIRE(gea_test::rel_err(out, full.cast<double>()) < 1e-6);
  REQUIRE_THROWS_WITH(mlp.predict_from_into(3, act, out, ws2), Catch::Contains("first layer 3 is outside [0, 3)"));
  REQUIRE_THROWS_WITH(mlp.predict_from_into(1, x, out, ws2),
                      Catch::Contains("gea::Mlp::predict_from_into(): input must have 5 columns"));
}

TEST_CASE("training reduces the reconstruction error and keeps codes in use", "[tokenizer]") {
  gea::TokenizerConfig c = golden_config();
  c.rvq.init = gea::CodebookInit::kmeans;
  gea::ActionTokenizer t(c, 1);
  gea::TokenizerTrainOptions o;
  o.peak_lr = 3e-3;
  o.total_steps = 300;
  t.set_train_options(o);
  gea::Rng rng(9);
  auto batch_of = [&](gea::Index n) {
    gea::ActionBatch b;
    gea::RowMatrix<float> a4(n, 4), a7(n, 7);
    for (gea::Index i = 0; i < a4.size(); ++i) a4.data()[i] = float(rng.uniform(-1, 1));
    for (gea::Index i = 0; i < a7.size(); ++i) a7.data()[i] = float(rng.uniform(-0.5, 0.5));
    b.add("arm4", a4);
    b.add("arm7", a7);
    return b;
  };
  const auto val = batch_of(64);
  double first = 0, last = 0;
  for (int s = 0; s < 300; ++s) {
    const auto st = t.train_step(batch_of(32));
    REQUIRE(std::isfinite(st.loss));
    if (s == 0) first = st.reconstruction_mse;
    last = st.reconstruction_mse;
  }
  REQUIRE(last < 0.7 * first);
  const auto v = t.validation_mse(val);
  REQUIRE(v.size() == 2);
  REQUIRE(v.at("arm4") < first);
}

TEST_CASE("reconstruction MSE ignores padding unless asked", "[tokenizer]") {
  // With a zero decoder the reconstruction is 0, so the MSE is the mean of x^2
  // over each sample's own dims (or over all 21 with mse_includes_padding).
  for (bool pad : {false, true}) {
    gea::TokenizerConfig c = golden_config();
    c.mse_includes_padding = pad;
    gea::ActionTokenizer t(c, 2);
    gea::ActionBatch init;
    init.add("arm4", gea::RowMatrix<float>::Random(8, 4));
    t.init_codebooks(init);
    gea::Mlp zero = t.decoder();
    zero.parameters().setZero();
    t.set_decoder(zero);
    gea::RowMatrix<float> a(2, 4);
    a << 0.5f, -0.5f, 1.0f, 0.0f, 1.0f, 1.0f, 1.0f, 1.0f;
    gea::ActionBatch b;
    b.add("arm4", a);
    const double expected = pad ? (1.5 + 4.0) / 21.0 / 2.0 : (1.5 / 4.0 + 1.0) / 2.0;
    REQUIRE(t.train_step(b).reconstruction_mse == Approx(expected));
  }
}

TEST_CASE("the tokenizer rejects bad input with a gea::error", "[tokenizer][errors]") {
  auto t = small_tokenizer(6);
  gea::RowMatrix<float> a = gea::RowMatrix<float>::Zero(2, 4);
  a(1, 2) = std::nanf("");
  GEA_REQUIRE_THROWS(t.encode(a, "arm4"), gea::value_error, Catch::Contains("non-finite"));
  a(1, 2) = std::numeric_limits<float>::infinity();
  REQUIRE_THROWS_AS(t.encode(a, "arm4"), gea::value_error);
  GEA_REQUIRE_THROWS(t.encode(gea::RowMatrix<float>::Zero(2, 5), "arm4"), gea::shape_error,
                     Catch::Contains("4-d actions"));
  GEA_REQUIRE_THROWS(t.encode(gea::RowMatrix<float>::Zero(2, 4), "franka"), gea::value_error,
                     Catch::Contains("unknown embodiment 'franka'"));
  GEA_REQUIRE_THROWS(t.decode(std::vector<std::int32_t>{30000, 30517}, "arm4"), gea::value_error,
                     Catch::Contains("token 30517 at position 1"));
  GEA_REQUIRE_THROWS(t.decode(std::vector<std::int32_t>{30000, 30001, 30002}, "arm4"), gea::value_error,
                     Catch::Contains("multiple"));
  gea::ActionBatch empty;
  REQUIRE_THROWS_AS(t.train_step(empty), gea::value_error);
  gea::TokenizerConfig c = golden_config();
  c.rvq.init = gea::CodebookInit::kmeans;
  gea::ActionTokenizer fresh(c);
  gea::ActionBatch few;
  few.add("arm4", gea::RowMatrix<float>::Zero(3, 4));
  GEA_REQUIRE_THROWS(fresh.train_step(few), gea::value_error, Catch::Contains("init_codebooks"));
  REQUIRE_THROWS_AS(fresh.encode(gea::RowMatrix<float>::Zero(1, 4), "arm4"), gea::logic_error);
  gea::TokenizerConfig bad = golden_config();
  bad.layers = 0;
  REQUIRE_THROWS_AS(gea::ActionTokenizer(bad), gea::value_error);
  gea::TokenizerTrainOptions o;
  o.total_steps = 0;
  REQUIRE_THROWS_AS(t.set_train_options(o), gea::value_error);
}

namespace {

// Writes `t` to a file, lets `mutate` change the safetensors pieces, returns the path.
std::string write_modified(const gea::ActionTokenizer& t, const std::string& name,
                           const std::function<void(gea::SafetensorsWriter&, nlohmann::json&, const gea::SafetensorsFile&)>& mutate) {
  const std::string base = gea_test::temp_path(name + ".base");
  t.save(base);
  const auto f = gea::SafetensorsFile::load(base);
  std::remove(base.c_str());
  nlohmann::json config = nlohmann::json::parse(f.metadata().at("gea.config"));
  gea::SafetensorsWriter w;
  mutate(w, config, f);
  w.set_metadata("gea.config", config.dump());
  const std::string path = gea_test::temp_path(name);
  w.save(path);
  return path;
}

void copy_all_but(gea::SafetensorsWriter& w, const gea::SafetensorsFile& f, const std::string& skip) {
  for (const auto& n : f.names()) {
    if (n == skip) continue;
    std::vector<std::int64_t> shape = f.shape(n);
    const auto v = f.tensor<float>(n);
    w.add_tensor<float>(n, shape, v.data());
  }
}

}  // namespace

TEST_CASE("loading rejects bad checkpoints and builds nothing", "[tokenizer][errors]") {
  const auto t = small_tokenizer(8);
  auto expect = [](const std::string& path, const std::string& fragment) {
    INFO(fragment);
    GEA_REQUIRE_THROWS(gea::ActionTokenizer::load(path), gea::format_error, Catch::Contains(fragment));
    std::remove(path.c_str());
  };
  expect(write_modified(t, "missing.st", [](gea::SafetensorsWriter& w, nlohmann::json&, const gea::SafetensorsFile& f) { copy_all_but(w, f, "decoder.layers.2.bias"); }),
         "'decoder.layers.2.bias' is missing");
  expect(write_modified(t, "shape.st", [](gea::SafetensorsWriter& w, nlohmann::json& c, const gea::SafetensorsFile& f) {
           copy_all_but(w, f, "");
           c["hidden"] = 64;  // contradicts every hidden tensor
         }),
         "expected [64, 21]");
  expect(write_modified(t, "config.st", [](gea::SafetensorsWriter& w, nlohmann::json& c, const gea::SafetensorsFile& f) {
           copy_all_but(w, f, "");
           c["rvq"]["levels"] = "two";
         }),
         "/rvq/levels: expected an integer");
  expect(write_modified(t, "activation.st", [](gea::SafetensorsWriter& w, nlohmann::json& c, const gea::SafetensorsFile& f) {
           copy_all_but(w, f, "");
           c["activation"] = "swish";
         }),
         "/activation");
  expect(write_modified(t, "embodiment.st", [](gea::SafetensorsWriter& w, nlohmann::json& c, const gea::SafetensorsFile& f) {
           copy_all_but(w, f, "");
           c["embodiments"][0]["dim"] = 30;
         }),
         "/embodiments/0");
  expect(write_modified(t, "unknown.st", [](gea::SafetensorsWriter& w, nlohmann::json& c, const gea::SafetensorsFile& f) {
           copy_all_but(w, f, "");
           c["rvq"]["ema_decy"] = 0.9;  // a misspelt key is an error, not a default
         }),
         "/rvq/ema_decy: unknown key (expected one of: levels, codebook_size");
  expect(write_modified(t, "unknown_norm.st", [](gea::SafetensorsWriter& w, nlohmann::json& c, const gea::SafetensorsFile& f) {
           copy_all_but(w, f, "");
           c["embodiments"][0]["normalizer"]["mean"] = {0.0};  // not a min_max field
         }),
         "/embodiments/0/normalizer/mean: unknown key");
  expect(write_modified(t, "offset.st", [](gea::SafetensorsWriter& w, nlohmann::json& c, const gea::SafetensorsFile& f) {
           copy_all_but(w, f, "");
           c["tokens"]["offset"] = -1;
         }),
         "/tokens/offset: expected an integer in [0, 2147483647], got -1");
  expect(write_modified(t, "pass.st", [](gea::SafetensorsWriter& w, nlohmann::json& c, const gea::SafetensorsFile& f) {
           copy_all_but(w, f, "");
           c["embodiments"][0]["normalizer"]["passthrough"] = {0, 9};
         }),
         "/embodiments/0/normalizer/passthrough/1: expected an integer in [0, 3], got 9");
  expect(write_modified(t, "nan.st", [](gea::SafetensorsWriter& w, nlohmann::json&, const gea::SafetensorsFile& f) {
           for (const auto& n : f.names()) {
             auto v = f.tensor<float>(n);
             if (n == "encoder.layers.1.weight") v[3] = std::nanf("");
             w.add_tensor<float>(n, f.shape(n), v.data());
           }
         }),
         "non-finite");
  // A truncated file.
  const std::string path = gea_test::temp_path("truncated.st");
  t.save(path);
  {
    std::ifstream in(path, std::ios::binary);
    std::vector<char> bytes((std::istreambuf_iterator<char>(in)), {});
    bytes.resize(bytes.size() - 100);
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(bytes.data(), std::streamsize(bytes.size()));
  }
  expect(path, "past the end");
  REQUIRE_THROWS_AS(gea::ActionTokenizer::load("/nonexistent.st"), gea::io_error);
}

TEST_CASE("the GEA-size tokenizer encodes, decodes and trains a step", "[tokenizer][large]") {
  gea::TokenizerConfig c;  // GEA: 21 -> 4096 x 3 -> 1024, 2 x 512 codes
  c.rvq.init = gea::CodebookInit::random;
  c.embodiments.add({"calvin", 7});
  gea::ActionTokenizer t(c, 0);
  REQUIRE(t.encoder().widths() == std::vector<gea::Index>{21, 4096, 4096, 4096, 1024});
  REQUIRE(t.decoder().widths() == std::vector<gea::Index>{1024, 4096, 4096, 4096, 21});
  REQUIRE(t.rvq().codebooks().size() == 2 * 512 * 1024);
  gea::ActionBatch b;
  b.add("calvin", gea::RowMatrix<float>::Random(64, 7));
  t.init_codebooks(b);
  const auto st = t.train_step(b);
  REQUIRE(std::isfinite(st.loss));
  const gea::IndexMatrix ids = t.encode(gea::RowMatrix<float>::Random(4, 7), "calvin");
  REQUIRE(ids.cols() == 2);
  REQUIRE((ids.array() >= 30000).all());
  REQUIRE((ids.array() < 30512).all());
  REQUIRE(t.decode(ids, "calvin").cols() == 7);
}

TEST_CASE("sizes past gea's limits are errors before anything is allocated", "[tokenizer][errors][limits]") {
  auto expect_config = [](auto change, const std::string& fragment) {
    INFO(fragment);
    gea::TokenizerConfig c;
    change(c);
    GEA_REQUIRE_THROWS(gea::TokenizerModel(c), gea::value_error, Catch::Contains(fragment));
  };
  expect_config([](gea::TokenizerConfig& c) { c.hidden = gea::Index(1) << 20; },
                "hidden must be in [1, 65536], got 1048576 (gea::max_tokenizer_width)");
  expect_config([](gea::TokenizerConfig& c) { c.layers = 100000; },
                "layers must be in [1, 64], got 100000 (gea::max_tokenizer_layers)");
  expect_config([](gea::TokenizerConfig& c) { c.padded_dim = 0; }, "padded_dim must be in [1, 65536], got 0");
  expect_config([](gea::TokenizerConfig& c) { c.latent = -5; }, "latent must be in [1, 65536], got -5");
  expect_config([](gea::TokenizerConfig& c) { c.hidden = 65536; }, "(gea::max_tokenizer_parameters)");
  expect_config([](gea::TokenizerConfig& c) { c.rvq.codebook_size = gea::Index(1) << 21; },
                "codebook_size must be in [1, 1048576], got 2097152 (gea::max_codebook_size)");
  expect_config([](gea::TokenizerConfig& c) { c.rvq.levels = 1000; }, "(gea::max_codebook_levels)");
  expect_config([](gea::TokenizerConfig& c) { c.rvq.codebook_size = gea::Index(1) << 19; },
                "(gea::max_codebook_values)");
  expect_config(
      [](gea::TokenizerConfig& c) {
        c.rvq.codebook_size = 1 << 16;
        c.hidden = 64;
        c.latent = 4;
        c.rvq.levels = 64;
        c.token_layout = gea::TokenLayout::per_level;
        c.token_offset = 2147000000;
      },
      "token ids run past int32: offset 2147000000 + 4194304 ids");
  // Q x K in 64 bits: 4096 x 2^20 ids wrapped to 0 in int32 and passed.
  const gea::TokenMap wide{0, 1 << 20, 4096, gea::TokenLayout::per_level};
  REQUIRE(wide.id_count64() == std::int64_t(1) << 32);
  GEA_REQUIRE_THROWS(wide.validate("check"), gea::value_error, Catch::Contains("ids run past int32"));

  // The same sizes from a checkpoint's gea.config: format_errors naming the
  // JSON pointer, raised before a normaliser or a layer list is sized by them.
  const auto t = small_tokenizer(3);
  auto expect_file = [&](const char* name, auto change, const std::string& fragment) {
    INFO(fragment);
    const std::string path = write_modified(t, name, [&](gea::SafetensorsWriter& w, nlohmann::json& c, const gea::SafetensorsFile& f) {
      copy_all_but(w, f, "");
      change(c);
    });
    GEA_REQUIRE_THROWS(gea::TokenizerModel::load(path), gea::format_error, Catch::Contains(fragment));
    std::remove(path.c_str());
  };
  expect_file("layers.st", [](nlohmann::json& c) { c["layers"] = 1000000000; },
              "/layers: expected an integer in [1, 64], got 1000000000");
  expect_file("hidden.st", [](nlohmann::json& c) { c["hidden"] = 2147483647; },
              "/hidden: expected an integer in [1, 65536], got 2147483647");
  expect_file("dim.st", [](nlohmann::json& c) { c["embodiments"][0]["dim"] = 2147483647; },
              "/embodiments/0/dim: expected an integer in [1, 21], got 2147483647");
  expect_file("levels.st", [](nlohmann::json& c) { c["rvq"]["levels"] = 0; },
              "/rvq/levels: expected an integer in [1, 64], got 0");
  expect_file("codes.st", [](nlohmann::json& c) { c["rvq"]["codebook_size"] = 1099511627776; },
              "/rvq/codebook_size: expected an integer in [1, 1048576]");
}

TEST_CASE("a checkpoint loads from bytes in memory", "[tokenizer]") {
  const auto t = small_tokenizer(4);
  const std::string path = gea_test::temp_path("bytes.st");
  t.save(path);
  std::ifstream in(path, std::ios::binary);
  std::vector<unsigned char> bytes((std::istreambuf_iterator<char>(in)), {});
  std::remove(path.c_str());
  const auto f = gea::SafetensorsFile::parse(bytes, "tokenizer bytes");
  const auto m = gea::TokenizerModel::load(f);
  REQUIRE(m.rvq().codebooks() == t.rvq().codebooks());
  REQUIRE(m.decoder().parameters() == t.decoder().parameters());
  const gea::TokenizerConfig c = t.config();
  REQUIRE(gea::ActionTokenizer::load(f, c).encoder().parameters() == t.encoder().parameters());
  bytes.resize(bytes.size() / 2);
  GEA_REQUIRE_THROWS(gea::TokenizerModel::load(gea::SafetensorsFile::parse(bytes, "half")), gea::format_error,
                     Catch::Contains("half"));
}
