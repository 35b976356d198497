// One const tokenizer shared by several threads, each with its own workspace:
// the results equal the serial ones. tools/check.sh also runs this executable
// under ThreadSanitizer, which reports any data race on the shared model.
#include <catch2/catch.hpp>

#include <gea/tokenizer.hpp>
#include <thread>
#include <vector>

namespace {

constexpr int kThreads = 4;

// Small enough for ThreadSanitizer: hidden 64, latent 16, 2 x 16 codes.
gea::ActionTokenizer small_tokenizer() {
  gea::TokenizerConfig c;
  c.hidden = 64;
  c.latent = 16;
  c.rvq.codebook_size = 16;
  c.rvq.init = gea::CodebookInit::kmeans;
  c.rvq.kmeans_iters = 3;
  c.embodiments.add({"arm7", 7});
  c.embodiments.add({"nav2", 2});
  gea::ActionTokenizer t(c, 5);
  gea::Rng rng(6);
  gea::RowMatrix<float> a(64, 7);
  for (gea::Index i = 0; i < a.size(); ++i) a.data()[i] = float(rng.uniform(-1, 1));
  gea::ActionBatch b;
  b.add("arm7", a);
  t.init_codebooks(b);
  return t;
}

struct Job {
  std::string embodiment;
  gea::RowMatrix<float> actions;
};

// Batches on both sides of ResidualVQ::small_batch_rows, two embodiments.
std::vector<Job> jobs() {
  gea::Rng rng(7);
  std::vector<Job> out;
  for (gea::Index rows : {1, 5, 8, 9, 33}) {
    for (const auto& [name, dim] : {std::pair<const char*, gea::Index>{"arm7", 7}, {"nav2", 2}}) {
      gea::RowMatrix<float> a(rows, dim);
      for (gea::Index i = 0; i < a.size(); ++i) a.data()[i] = float(rng.uniform(-1, 1));
      out.push_back({name, a});
    }
  }
  return out;
}

struct Result {
  gea::IndexMatrix ids;
  gea::RowMatrix<float> decoded;
};

// Encodes and decodes every job `rounds` times with one workspace.
std::vector<Result> run(const gea::TokenizerModel& model, const std::vector<Job>& work, int rounds) {
  gea::TokenizerWorkspace ws;
  std::vector<Result> out(work.size());
  for (int r = 0; r < rounds; ++r)
    for (std::size_t j = 0; j < work.size(); ++j) {
      const Job& job = work[j];
      Result& res = out[j];
      res.ids.resize(job.actions.rows(), 2);
      res.decoded.resize(job.actions.rows(), job.actions.cols());
      model.encode_into(job.actions, job.embodiment, res.ids, ws);
      model.decode_into(res.ids, job.embodiment, res.decoded, ws);
    }
  return out;
}

void require_shared_equals_serial(const gea::TokenizerModel& model) {
  const std::vector<Job> work = jobs();
  const std::vector<Result> serial = run(model, work, 1);
  std::vector<std::vector<Result>> parallel(kThreads);
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t)
    threads.emplace_back([&, t] { parallel[std::size_t(t)] = run(model, work, 3); });
  for (auto& th : threads) th.join();
  for (int t = 0; t < kThreads; ++t)
    for (std::size_t j = 0; j < work.size(); ++j) {
      INFO("thread " << t << ", job " << j);
      REQUIRE(parallel[std::size_t(t)][j].ids == serial[j].ids);
      REQUIRE(parallel[std::size_t(t)][j].decoded == serial[j].decoded);
    }
  // The per-call overloads give the same numbers.
  for (std::size_t j = 0; j < work.size(); ++j) {
    REQUIRE(model.encode(work[j].actions, work[j].embodiment) == serial[j].ids);
    REQUIRE(model.decode(serial[j].ids, work[j].embodiment) == serial[j].decoded);
  }
}

}  // namespace

TEST_CASE("threads share one const tokenizer through the MLP path", "[concurrency][tokenizer]") {
  const gea::ActionTokenizer tok = small_tokenizer();
  require_shared_equals_serial(tok);
}

TEST_CASE("threads share one const tokenizer through the compiled table", "[concurrency][tokenizer]") {
  gea::ActionTokenizer tok = small_tokenizer();
  tok.compile_detokenizer();
  REQUIRE(tok.detokenizer_compiled());
  const gea::TokenizerModel& shared = tok;
  require_shared_equals_serial(shared);
}

TEST_CASE("threads share one const quantiser for greedy and beam encoding", "[concurrency][rvq]") {
  const gea::ActionTokenizer tok = small_tokenizer();
  const gea::ResidualVQ& rvq = tok.rvq();
  gea::Rng rng(8);
  gea::RowMatrix<float> z(20, 16);
  for (gea::Index i = 0; i < z.size(); ++i) z.data()[i] = float(rng.normal());
  for (gea::Index beam : {1, 4}) {
    INFO("beam " << beam);
    const gea::IndexMatrix serial = rvq.encode(z, beam);
    std::vector<gea::IndexMatrix> got(kThreads, gea::IndexMatrix(z.rows(), 2));
    std::vector<std::thread> threads;
    for (int t = 0; t < kThreads; ++t)
      threads.emplace_back([&, t] {
        gea::ResidualVQ::Workspace ws;
        for (int r = 0; r < 3; ++r) rvq.encode_into(z, beam, got[std::size_t(t)], ws);
      });
    for (auto& th : threads) th.join();
    for (const auto& g : got) REQUIRE(g == serial);
  }
}

// The latency mode's workers (gea/threads.hpp): several threads decoding with
// one model and one executor at once. The first caller's products go to the
// executor's worker; a caller that finds it busy runs its own in its own
// thread. Layers of 512 x 512 are cut into slices at two threads, so the
// hand-off to the worker really happens.
TEST_CASE("threads share one model and one InferenceExecutor", "[concurrency][latency]") {
  gea::TokenizerConfig c;
  c.hidden = 512;
  c.latent = 512;
  c.rvq.codebook_size = 16;
  c.embodiments.add({"arm7", 7});
  gea::TokenizerModel model(c, 9);
  gea::Rng rng(10);
  gea::Vector<float> codebooks(2 * 16 * 512);
  for (gea::Index i = 0; i < codebooks.size(); ++i) codebooks[i] = float(0.1 * rng.normal());
  model.set_codebooks(codebooks);
  const gea::TokenizerDecoderBf16 bf(model);
  gea::IndexMatrix ids(8, 2);
  for (gea::Index i = 0; i < ids.rows(); ++i)
    for (std::int32_t q = 0; q < 2; ++q) ids(i, q) = model.token_map().id(q, std::int32_t(rng.below(16)));
  const gea::RowMatrix<float> serial = model.decode(ids, "arm7"), serial_bf = bf.decode(ids, "arm7");
  const gea::InferenceExecutor executor;  // one worker
  std::vector<int> ok(kThreads, 0);
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t)
    threads.emplace_back([&, t] {
      gea::TokenizerWorkspace ws;
      gea::TokenizerDecoderBf16::Workspace bws;
      gea::RowMatrix<float> one(1, 7);
      bool same = true;
      for (int r = 0; r < 4; ++r)
        for (gea::Index i = 0; i < ids.rows(); ++i) {
          model.decode_into(ids.middleRows(i, 1), "arm7", one, ws, executor);
          same = same && one == serial.row(i);
          bf.decode_into(ids.middleRows(i, 1), "arm7", one, bws, executor);
          same = same && one == serial_bf.row(i);
        }
      ok[std::size_t(t)] = same;
    });
  for (auto& th : threads) th.join();
  for (int t = 0; t < kThreads; ++t) REQUIRE(ok[std::size_t(t)] == 1);
}
