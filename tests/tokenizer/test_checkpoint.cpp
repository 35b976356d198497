// Training checkpoints (save_checkpoint / load resume exactly), weights-only
// files as the start of a new run, and the setters that keep the compiled
// tables in step with the weights.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cstdio>
#include <gea/tokenizer.hpp>
#include <nlohmann/json.hpp>

#include "gea_test.hpp"

namespace {

using Mat = gea::RowMatrix<float>;

gea::TokenizerConfig small_config(gea::CodebookUpdate update) {
  gea::TokenizerConfig c;
  c.hidden = 16;
  c.latent = 8;
  c.rvq.codebook_size = 8;
  c.rvq.update = update;
  c.rvq.init = gea::CodebookInit::kmeans;
  c.rvq.dead_code_threshold = 0.5;  // restarts draw from the tokenizer's Rng
  c.embodiments.add({"arm4", 4, gea::Normalizer::min_max(gea::Vector<double>::Constant(4, -1),
                                                        gea::Vector<double>::Constant(4, 1))});
  c.embodiments.add({"nav2", 2});
  return c;
}

gea::TokenizerTrainOptions small_options() {
  gea::TokenizerTrainOptions o;
  o.peak_lr = 3e-3;
  o.total_steps = 8;
  o.warmup_fraction = 0.25;
  o.max_grad_norm = 1.0;
  return o;
}

// The batch of step `i`, the same whichever tokenizer asks.
gea::ActionBatch batch(int i) {
  gea::Rng rng(std::uint64_t(100 + i));
  const auto draw = [&](gea::Index rows, gea::Index cols) {
    Mat m(rows, cols);
    for (gea::Index k = 0; k < m.size(); ++k) m.data()[k] = float(rng.uniform(-1, 1));
    return m;
  };
  gea::ActionBatch b;
  b.add("arm4", draw(12, 4));
  b.add("nav2", draw(4, 2));
  return b;
}

void train(gea::ActionTokenizer& t, int from, int to) {
  for (int i = from; i < to; ++i) t.train_step(batch(i));
}

void require_same_state(const gea::ActionTokenizer& a, const gea::ActionTokenizer& b) {
  REQUIRE(a.steps_done() == b.steps_done());
  REQUIRE(a.encoder().parameters() == b.encoder().parameters());
  REQUIRE(a.decoder().parameters() == b.decoder().parameters());
  REQUIRE(a.rvq().codebooks() == b.rvq().codebooks());
  REQUIRE(a.rvq().ema_counts() == b.rvq().ema_counts());
  REQUIRE(a.rvq().ema_sums() == b.rvq().ema_sums());
}

// `t` written by save_checkpoint() (or save(), for weights only) and loaded back.
gea::ActionTokenizer reload(const gea::ActionTokenizer& t, bool checkpoint, gea::TokenizerLoadReport* report = nullptr) {
  const std::string path = gea_test::temp_path(checkpoint ? "resume.safetensors" : "weights.safetensors");
  checkpoint ? t.save_checkpoint(path) : t.save(path);
  gea::ActionTokenizer back = gea::ActionTokenizer::load(path, report);
  std::remove(path.c_str());
  return back;
}

// Saves `t` as a training checkpoint, lets `mutate` rewrite its pieces, returns the path.
std::string rewrite_checkpoint(const gea::ActionTokenizer& t, const std::string& name,
                               const std::function<void(gea::SafetensorsWriter&, const gea::SafetensorsFile&,
                                                        std::map<std::string, std::string>&)>& mutate) {
  const std::string base = gea_test::temp_path(name + ".base");
  t.save_checkpoint(base);
  const auto f = gea::SafetensorsFile::load(base);
  std::remove(base.c_str());
  std::map<std::string, std::string> meta = f.metadata();
  gea::SafetensorsWriter w;
  mutate(w, f, meta);
  for (const auto& kv : meta) w.set_metadata(kv.first, kv.second);
  const std::string path = gea_test::temp_path(name);
  w.save(path);
  return path;
}

void copy_tensor(gea::SafetensorsWriter& w, const gea::SafetensorsFile& f, const std::string& n) {
  const auto v = f.tensor<float>(n);
  w.add_tensor<float>(n, f.shape(n), v.data());
}

}  // namespace

TEST_CASE("training N steps, saving, loading and training M more equals N + M steps", "[tokenizer][checkpoint]") {
  for (auto update : {gea::CodebookUpdate::ema, gea::CodebookUpdate::gradient}) {
    INFO(gea::to_string(update));
    gea::ActionTokenizer straight(small_config(update), 4);
    straight.set_train_options(small_options());
    train(straight, 0, 7);

    gea::ActionTokenizer first(small_config(update), 4);
    first.set_train_options(small_options());
    train(first, 0, 3);
    gea::TokenizerLoadReport report;
    gea::ActionTokenizer resumed = reload(first, true, &report);
    REQUIRE(report.training_state);
    REQUIRE(resumed.steps_done() == 3);
    REQUIRE(resumed.train_options().max_grad_norm == 1.0);
    REQUIRE(resumed.schedule().lr(3) == straight.schedule().lr(3));
    train(resumed, 3, 7);
    require_same_state(resumed, straight);

    // A training checkpoint loads for inference.
    const std::string path = gea_test::temp_path("inference.safetensors");
    first.save_checkpoint(path);
    const gea::TokenizerModel model = gea::TokenizerModel::load(path);
    std::remove(path.c_str());
    const Mat a = Mat::Random(5, 4) * 0.5f;
    REQUIRE(model.encode(a, "arm4") == first.encode(a, "arm4"));
  }
}

TEST_CASE("a checkpoint taken before the first step resumes as a fresh run", "[tokenizer][checkpoint]") {
  gea::ActionTokenizer straight(small_config(gea::CodebookUpdate::ema), 9);
  gea::ActionTokenizer saved(small_config(gea::CodebookUpdate::ema), 9);
  saved.init_codebooks(batch(0));  // draws from the Rng, whose state the checkpoint keeps
  straight.init_codebooks(batch(0));
  gea::ActionTokenizer resumed = reload(saved, true);
  train(resumed, 0, 3);
  train(straight, 0, 3);
  require_same_state(resumed, straight);
}

TEST_CASE("a weights file starts a new run from its weights", "[tokenizer][checkpoint]") {
  gea::ActionTokenizer trained(small_config(gea::CodebookUpdate::ema), 4);
  trained.set_train_options(small_options());
  train(trained, 0, 3);
  gea::TokenizerLoadReport report;
  gea::ActionTokenizer loaded = reload(trained, false, &report);
  REQUIRE_FALSE(report.training_state);
  REQUIRE(loaded.steps_done() == 0);
  REQUIRE(loaded.train_options().total_steps == gea::TokenizerTrainOptions{}.total_steps);

  // The stated rule: as a tokenizer of seed 0 given the same weights and EMA state.
  gea::ActionTokenizer fresh(small_config(gea::CodebookUpdate::ema), 0);
  fresh.set_encoder(trained.encoder());
  fresh.set_decoder(trained.decoder());
  fresh.set_codebooks(trained.rvq().codebooks());
  fresh.set_ema_state(trained.rvq().ema_counts(), trained.rvq().ema_sums());
  loaded.set_train_options(small_options());
  fresh.set_train_options(small_options());
  train(loaded, 3, 6);
  train(fresh, 3, 6);
  require_same_state(loaded, fresh);
}

TEST_CASE("a checkpoint with a missing or misshapen training tensor is a format_error", "[tokenizer][checkpoint][errors]") {
  gea::ActionTokenizer t(small_config(gea::CodebookUpdate::gradient), 4);
  t.set_train_options(small_options());
  train(t, 0, 2);
  const auto expect = [](const std::string& path, const std::string& fragment) {
    INFO(fragment);
    GEA_REQUIRE_THROWS(gea::ActionTokenizer::load(path), gea::format_error, Catch::Contains(fragment));
    std::remove(path.c_str());
  };
  using Meta = std::map<std::string, std::string>;
  const auto all_but = [](const std::string& skip) {
    return [skip](gea::SafetensorsWriter& w, const gea::SafetensorsFile& f, Meta&) {
      for (const auto& n : f.names())
        if (n != skip) copy_tensor(w, f, n);
    };
  };
  expect(rewrite_checkpoint(t, "no_m.st", all_but("train.encoder.exp_avg")), "'train.encoder.exp_avg'");
  expect(rewrite_checkpoint(t, "no_v.st", all_but("train.codebooks.exp_avg_sq")), "'train.codebooks.exp_avg_sq'");
  // Every tensor copied, `name` rewritten by `edit` (its values and shape).
  const auto with_tensor = [](const std::string& name,
                              const std::function<void(std::vector<float>&, std::vector<std::int64_t>&)>& edit) {
    return [name, edit](gea::SafetensorsWriter& w, const gea::SafetensorsFile& f, Meta&) {
      for (const auto& n : f.names()) {
        if (n != name) {
          copy_tensor(w, f, n);
          continue;
        }
        auto v = f.tensor<float>(n);
        auto shape = f.shape(n);
        edit(v, shape);
        w.add_tensor<float>(n, shape, v.data());
      }
    };
  };
  expect(rewrite_checkpoint(t, "short_m.st", with_tensor("train.decoder.exp_avg",
                                                         [](std::vector<float>&, std::vector<std::int64_t>& shape) {
                                                           shape[0] -= 1;
                                                         })),
         "'train.decoder.exp_avg' has shape");
  expect(rewrite_checkpoint(t, "neg_v.st", with_tensor("train.encoder.exp_avg_sq",
                                                       [](std::vector<float>& v, std::vector<std::int64_t>&) {
                                                         v[3] = -1.0f;
                                                       })),
         "negative value");
  const auto with_train = [](const std::function<void(nlohmann::json&)>& edit) {
    return [edit](gea::SafetensorsWriter& w, const gea::SafetensorsFile& f, Meta& meta) {
      for (const auto& n : f.names()) copy_tensor(w, f, n);
      nlohmann::json j = nlohmann::json::parse(meta.at("gea.train"));
      edit(j);
      meta["gea.train"] = j.dump();
    };
  };
  expect(rewrite_checkpoint(t, "no_step.st", with_train([](nlohmann::json& j) { j.erase("step"); })), "/step: is missing");
  expect(rewrite_checkpoint(t, "zero_rng.st", with_train([](nlohmann::json& j) {
           j["rng"]["words"] = {"0000000000000000", "0000000000000000", "0000000000000000", "0000000000000000"};
         })),
         "must not all be 0");
  expect(rewrite_checkpoint(t, "bad_lr.st", with_train([](nlohmann::json& j) { j["options"]["peak_lr"] = -1; })),
         "peak_lr must be finite and >= 0, got -1");
  expect(rewrite_checkpoint(t, "no_train.st",
                            [](gea::SafetensorsWriter& w, const gea::SafetensorsFile& f, Meta& meta) {
                              for (const auto& n : f.names()) copy_tensor(w, f, n);
                              meta.erase("gea.train");
                            }),
         "needs the metadata 'gea.train'");
  expect(rewrite_checkpoint(t, "format.st",
                            [](gea::SafetensorsWriter& w, const gea::SafetensorsFile& f, Meta& meta) {
                              for (const auto& n : f.names()) copy_tensor(w, f, n);
                              meta["format"] = "gea.action_tokenizer.v9";
                            }),
         "metadata format 'gea.action_tokenizer.v9'");
}

TEST_CASE("changing weights through the setters drops the compiled tables", "[tokenizer][stale]") {
  gea::ActionTokenizer t(small_config(gea::CodebookUpdate::ema), 2);
  train(t, 0, 1);
  gea::ActionTokenizer other(small_config(gea::CodebookUpdate::ema), 5);
  train(other, 0, 2);
  gea::IndexMatrix codes(64, 2);
  for (int i = 0; i < 64; ++i) codes(i, 0) = i / 8, codes(i, 1) = i % 8;

  // Each setter, after each compiled path, decodes with the new weights.
  for (int compiled = 0; compiled < 2; ++compiled) {
    INFO((compiled ? "compiled table" : "precomputed first layer"));
    gea::ActionTokenizer u = t;
    const auto compile = [&] { compiled ? u.compile_detokenizer() : u.compile_decoder_input(); };
    compile();
    u.set_decoder(other.decoder());
    REQUIRE_FALSE(u.detokenizer_compiled());
    REQUIRE_FALSE(u.decoder_input_compiled());
    gea::ActionTokenizer expected = t;
    expected.set_decoder(other.decoder());
    REQUIRE(gea_test::rel_err(u.decode_padded(codes), expected.decode_padded(codes)) == 0);
    compile();
    u.set_codebooks(other.rvq().codebooks());
    expected.set_codebooks(other.rvq().codebooks());
    REQUIRE(gea_test::rel_err(u.decode_padded(codes), expected.decode_padded(codes)) == 0);
    compile();
    u.set_encoder(other.encoder());
    REQUIRE_FALSE(u.detokenizer_compiled());
    REQUIRE_FALSE(u.decoder_input_compiled());
  }

  // Codebook initialisation, random or k-means, drops them too.
  for (auto init : {gea::CodebookInit::random, gea::CodebookInit::kmeans}) {
    gea::TokenizerConfig c = small_config(gea::CodebookUpdate::ema);
    c.rvq.init = init;
    gea::ActionTokenizer v(c, 3);
    v.init_codebooks(batch(0));
    v.compile_detokenizer();
    v.compile_decoder_input();
    v.init_codebooks(batch(1));
    REQUIRE_FALSE(v.detokenizer_compiled());
    REQUIRE_FALSE(v.decoder_input_compiled());
  }
}

TEST_CASE("the weight setters reject what does not fit the config", "[tokenizer][errors]") {
  gea::ActionTokenizer t(small_config(gea::CodebookUpdate::ema), 2);
  GEA_REQUIRE_THROWS(t.set_encoder(gea::Mlp({4, 16, 8}, gea::Activation::relu, 1)), gea::shape_error,
                     Catch::Contains("gea::TokenizerModel::set_encoder()") && Catch::Contains("expected an MLP of widths [21, 16, 16, 16, 8], got [4, 16, 8]"));
  GEA_REQUIRE_THROWS(t.set_decoder(gea::Mlp(t.decoder().widths(), gea::Activation::tanh, 1)), gea::value_error,
                     Catch::Contains("expected activation"));
  gea::Mlp nan_decoder = t.decoder();
  nan_decoder.parameters()(2) = NAN;
  REQUIRE_THROWS_AS(t.set_decoder(nan_decoder), gea::value_error);
  GEA_REQUIRE_THROWS(t.set_codebooks(gea::Vector<float>::Zero(5)), gea::shape_error,
                     Catch::Contains("gea::ResidualVQ::set_codebooks()") && Catch::Contains("got 5"));
  gea::Vector<float> books = gea::Vector<float>::Zero(t.rvq().codebooks().size());
  books(1) = INFINITY;
  REQUIRE_THROWS_AS(t.set_codebooks(books), gea::value_error);
  REQUIRE_FALSE(t.rvq().initialized());
  books(1) = 0;
  t.set_codebooks(books);
  REQUIRE(t.rvq().initialized());
  REQUIRE_THROWS_AS(t.set_ema_state((-t.rvq().ema_counts().array() - 1).matrix(), t.rvq().ema_sums()), gea::value_error);
}

TEST_CASE("TokenizerTrainOptions::validate and max_value", "[tokenizer][errors]") {
  gea::TokenizerTrainOptions o;
  o.max_value = 0;
  GEA_REQUIRE_THROWS(o.validate(), gea::value_error,
                     Catch::Contains("gea::TokenizerTrainOptions::validate(): max_value must be finite and > 0, got 0"));
  gea::ActionTokenizer t(small_config(gea::CodebookUpdate::ema), 2);
  REQUIRE_THROWS_AS(t.set_train_options(o), gea::value_error);
  o.max_value = 1e-3;  // every weight of a fresh MLP is larger
  o.skip_bad_steps = true;
  t.set_train_options(o);
  const gea::TokenizerTrainStats st = t.train_step(batch(0));
  REQUIRE(st.skipped);
  REQUIRE_THAT(st.skip_reason, Catch::Contains("TokenizerTrainOptions::max_value = 0.001"));
  REQUIRE(t.steps_done() == 0);
}

TEST_CASE("max_value refuses exactly the steps that would cross it", "[tokenizer][errors]") {
  gea::ActionTokenizer base(small_config(gea::CodebookUpdate::ema), 6);
  base.set_train_options(small_options());
  train(base, 0, 2);
  gea::ActionTokenizer free_step = base;
  train(free_step, 2, 3);
  const double after = std::max({double(free_step.encoder().parameters().cwiseAbs().maxCoeff()),
                                 double(free_step.decoder().parameters().cwiseAbs().maxCoeff()),
                                 double(free_step.rvq().codebooks().cwiseAbs().maxCoeff())});
  for (double factor : {1.0001, 0.9999}) {
    INFO("max_value = " << factor << " x the largest value after the step");
    // The checkpoint's options changed in place: set_train_options() would reset the moments.
    const std::string path = rewrite_checkpoint(
        base, "limit.st",
        [&](gea::SafetensorsWriter& w, const gea::SafetensorsFile& f, std::map<std::string, std::string>& meta) {
          for (const auto& n : f.names()) copy_tensor(w, f, n);
          nlohmann::json j = nlohmann::json::parse(meta.at("gea.train"));
          j["options"]["max_value"] = after * factor;
          j["options"]["skip_bad_steps"] = true;
          meta["gea.train"] = j.dump();
        });
    gea::ActionTokenizer limited = gea::ActionTokenizer::load(path);
    std::remove(path.c_str());
    const gea::TokenizerTrainStats st = limited.train_step(batch(2));
    REQUIRE(st.skipped == (factor < 1));
    if (factor > 1) require_same_state(limited, free_step);
  }
}
