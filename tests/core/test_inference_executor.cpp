// The latency mode (gea/threads.hpp): an InferenceExecutor's own workers, or
// the calling thread alone, give the same bits as the program's pool for the
// float32 and bfloat16 MLPs and the tokenizer's decode and encode, and bad
// options are refused. tests/concurrency shares one executor between threads.
#include <catch2/catch.hpp>

#include <gea/nn/mlp_bf16.hpp>
#include <gea/threads.hpp>
#include <gea/tokenizer.hpp>

#include <cmath>
#include <limits>
#include <vector>

#include "gea_test.hpp"

namespace {

struct ThreadCount {
  int saved = gea::num_threads();
  ~ThreadCount() { gea::set_num_threads(saved); }
};

// Every mode a test compares: single thread, one worker (the default), two
// workers, one worker pinned to a CPU this process may use, no spin.
std::vector<gea::InferenceOptions> modes() {
  std::vector<gea::InferenceOptions> out;
  out.push_back(gea::InferenceOptions::single_thread());
  out.push_back(gea::InferenceOptions{});
  gea::InferenceOptions two;
  two.workers = 2;
  out.push_back(two);
  gea::InferenceOptions pinned;
  for (int cpu = 0; cpu < 1024; ++cpu)
    if (gea::detail::cpu_allowed(cpu)) {
      pinned.cpus = {cpu};
      break;
    }
  if (!pinned.cpus.empty()) out.push_back(pinned);
  gea::InferenceOptions no_spin;
  no_spin.spin_us = 0;
  out.push_back(no_spin);
  return out;
}

gea::RowMatrix<float> random(gea::Index rows, gea::Index cols, std::uint64_t seed) {
  gea::Rng rng(seed);
  gea::RowMatrix<float> m(rows, cols);
  for (gea::Index i = 0; i < m.size(); ++i) m.data()[i] = float(rng.normal());
  return m;
}

}  // namespace

// 512 x 512 layers are cut into slices at 2 threads on every path (one row,
// a few rows, the blocked GEMM), so the modes really split differently.
TEST_CASE("the latency mode gives the MLPs' bits of the default mode", "[threads][latency]") {
  ThreadCount restore;
  gea::set_num_threads(2);
  const gea::Mlp mlp({512, 512, 512, 7}, gea::Activation::gelu, 3);
  const gea::MlpBf16 bf(mlp);
  for (gea::Index batch : {1, 3, 40}) {
    const gea::RowMatrix<float> x = random(batch, 512, 4);
    gea::Mlp::Workspace ws;
    gea::MlpBf16::Workspace bws;
    gea::RowMatrix<float> ref(batch, 7), bref(batch, 7), got(batch, 7), bgot(batch, 7);
    mlp.predict_into(x, ref, ws);
    bf.predict_into(x, bref, bws);
    for (const gea::InferenceOptions& o : modes()) {
      INFO("batch " << batch << ", workers " << o.workers << ", pinned " << o.cpus.size() << ", spin " << o.spin_us);
      gea::InferenceExecutor ex(o);
      for (int round = 0; round < 3; ++round) {
        mlp.predict_into(x, got, ws, ex);
        bf.predict_into(x, bgot, bws, ex);
        REQUIRE((got.array() == ref.array()).all());
        REQUIRE((bgot.array() == bref.array()).all());
      }
    }
  }
}

TEST_CASE("the latency mode gives the tokenizer's decode and encode of the default mode", "[threads][latency]") {
  ThreadCount restore;
  gea::set_num_threads(2);
  gea::TokenizerConfig c;
  c.hidden = 512;
  c.latent = 512;
  c.rvq.codebook_size = 16;
  c.embodiments.add({"arm7", 7});
  gea::TokenizerModel model(c, 5);
  model.set_codebooks(gea::Vector<float>(random(1, 2 * 16 * 512, 6).transpose()) * 0.1f);
  gea::TokenizerModel first_layer = model;
  first_layer.compile_decoder_input();
  const gea::TokenizerDecoderBf16 bf(model);
  const gea::RowMatrix<float> actions = random(3, 7, 7).cwiseMin(1.0f).cwiseMax(-1.0f);
  const gea::IndexMatrix ids = model.encode(actions, "arm7");
  for (const gea::InferenceOptions& o : modes()) {
    INFO("workers " << o.workers << ", pinned " << o.cpus.size() << ", spin " << o.spin_us);
    gea::InferenceExecutor ex(o);
    gea::TokenizerWorkspace ws;
    gea::TokenizerDecoderBf16::Workspace bws;
    for (gea::Index rows : {1, 3}) {
      const auto some = ids.topRows(rows);
      gea::RowMatrix<float> got(rows, 7);
      model.decode_into(some, "arm7", got, ws, ex);
      REQUIRE(got == model.decode(gea::IndexMatrix(some), "arm7"));
      first_layer.decode_into(some, "arm7", got, ws, ex);
      REQUIRE(got == first_layer.decode(gea::IndexMatrix(some), "arm7"));
      bf.decode_into(some, "arm7", got, bws, ex);
      REQUIRE(got == bf.decode(gea::IndexMatrix(some), "arm7"));
      gea::IndexMatrix got_ids(rows, 2);
      model.encode_into(actions.topRows(rows), "arm7", got_ids, ws, ex);
      REQUIRE(got_ids == ids.topRows(rows));
    }
  }
}

TEST_CASE("gea::InferenceExecutor refuses bad options", "[threads][latency]") {
  auto with = [](int workers, double spin, std::vector<int> cpus) {
    gea::InferenceOptions o;
    o.workers = workers;
    o.spin_us = spin;
    o.cpus = std::move(cpus);
    return o;
  };
  const char* where = "gea::InferenceExecutor::InferenceExecutor()";
  GEA_REQUIRE_THROWS(gea::InferenceExecutor(with(-1, 10, {})), gea::value_error,
                     Catch::Contains(where) && Catch::Contains("workers must be in [0, 255], got -1"));
  GEA_REQUIRE_THROWS(gea::InferenceExecutor(with(256, 10, {})), gea::value_error,
                     Catch::Contains("workers must be in [0, 255], got 256"));
  GEA_REQUIRE_THROWS(gea::InferenceExecutor(with(1, -1, {})), gea::value_error,
                     Catch::Contains("spin_us must be in [0, 1e6] microseconds, got -1"));
  GEA_REQUIRE_THROWS(gea::InferenceExecutor(with(1, std::numeric_limits<double>::quiet_NaN(), {})),
                     gea::value_error, Catch::Contains("spin_us must be in [0, 1e6]"));
  GEA_REQUIRE_THROWS(gea::InferenceExecutor(with(1, 2e6, {})), gea::value_error,
                     Catch::Contains("spin_us must be in [0, 1e6]"));
  GEA_REQUIRE_THROWS(gea::InferenceExecutor(with(2, 10, {0})), gea::value_error,
                     Catch::Contains("cpus must be empty or name one CPU per worker (2), got 1"));
  GEA_REQUIRE_THROWS(gea::InferenceExecutor(with(1, 10, {-1})), gea::value_error,
                     Catch::Contains("CPU -1 is not one this process may run on"));
  GEA_REQUIRE_THROWS(gea::InferenceExecutor(with(1, 10, {1 << 20})), gea::value_error,
                     Catch::Contains("is not one this process may run on"));
  for (int cpu = 0; cpu < 1024; ++cpu)
    if (gea::detail::cpu_allowed(cpu)) {
      GEA_REQUIRE_THROWS(gea::InferenceExecutor(with(2, 10, {cpu, cpu})), gea::value_error,
                         Catch::Contains("is named twice in cpus (workers 0 and 1)"));
      break;
    }

  gea::InferenceExecutor ex;
  REQUIRE(ex.threads() == 2);
  gea::InferenceExecutor moved(std::move(ex));
  REQUIRE(moved.threads() == 2);
  const gea::Mlp mlp({4, 3});
  gea::Mlp::Workspace ws;
  gea::RowMatrix<float> y(1, 3);
  GEA_REQUIRE_THROWS(mlp.predict_into(gea::RowMatrix<float>::Zero(1, 4), y, ws, ex), gea::logic_error,
                     Catch::Contains("gea::InferenceExecutor: used after it was moved from"));
  mlp.predict_into(gea::RowMatrix<float>::Zero(1, 4), y, ws, moved);
  REQUIRE(y == mlp.predict(gea::RowMatrix<float>::Zero(1, 4)));
}
