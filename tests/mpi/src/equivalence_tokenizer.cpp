// Data-parallel tokenizer training against one process on the same data, as
// a Catch2 session on each of 2 ranks: every rank also runs the one-process
// reference itself and compares. Rank r's shard of a batch of 2b rows is
// rows [r b, (r + 1) b) of each embodiment's part.
#define CATCH_CONFIG_RUNNER
#include <catch2/catch.hpp>

#include <gea/distributed/communicator.hpp>
#include <gea/distributed/mpi.hpp>
#include <gea/random.hpp>
#include <gea/tokenizer/training.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <utility>

#include "equivalence.hpp"

using gea_mpi_test::Matrix;
using gea_mpi_test::max_abs_diff;
using gea_mpi_test::world;

namespace {

gea::TokenizerConfig small_config(double dead_code_threshold) {
  gea::TokenizerConfig c;
  c.hidden = 64;
  c.layers = 3;
  c.latent = 16;
  c.rvq.dim = 16;
  c.rvq.codebook_size = 32;
  c.rvq.dead_code_threshold = dead_code_threshold;
  c.embodiments.add({"arm4", 4});
  c.embodiments.add({"arm7", 7});
  return c;
}

// Smooth actions: a few random sinusoids per embodiment, 2b rows each.
Matrix actions(gea::Rng& rng, gea::Index rows, gea::Index dim) {
  Matrix a(rows, dim);
  for (gea::Index i = 0; i < rows; ++i) {
    const double t = rng.uniform(0, 6.28), phase = rng.uniform(0, 1);
    for (gea::Index j = 0; j < dim; ++j) a(i, j) = float(0.8 * std::sin(t * (1 + 0.3 * double(j)) + phase));
  }
  return a;
}

struct Batches {
  gea::ActionBatch full, shard;
};

// One step's batch: `per_rank` rows per embodiment on each rank.
Batches make_batch(gea::Rng& rng, gea::Index per_rank, int rank, int ranks) {
  Batches b;
  for (const auto& [name, dim] : {std::pair<const char*, gea::Index>{"arm4", 4}, {"arm7", 7}}) {
    const Matrix a = actions(rng, per_rank * ranks, dim);
    b.full.add(name, a);
    b.shard.add(name, a.middleRows(per_rank * rank, per_rank));
  }
  return b;
}

gea::TokenizerTrainOptions train_options() {
  gea::TokenizerTrainOptions o;
  o.peak_lr = 3e-3;
  o.total_steps = 20;
  o.max_grad_norm = 1.0;  // the clip must see the averaged gradient
  return o;
}

}  // namespace

// Tolerance: the two runs differ only in summation order (the gradient of a
// mean over 2b rows against the mean of two means over b rows, the EMA sums
// likewise), a relative 1e-7 or so per step in float; AdamW's step is about
// lr whatever the gradient's size, so such differences stay near lr times
// float epsilon. Measured: 3e-8 for the parameters after 20 steps. 1e-6
// leaves room for other compilers and BLAS orders, and is far below the
// 1e-3-scale differences of a rank that trained on its shard alone.
TEST_CASE("2 ranks at batch b train the tokenizer as 1 process at batch 2b", "[mpi][tokenizer]") {
  const int rank = world->rank(), ranks = world->size();
  constexpr gea::Index b = 48;
  gea::ActionTokenizer one(small_config(0.0), 7), many(small_config(0.0), 7);
  one.set_train_options(train_options());
  many.set_train_options(train_options());
  many.set_communicator(world, 5);

  gea::Rng data(123);  // the same stream on every rank
  const Batches init = make_batch(data, 64, rank, ranks);
  one.init_codebooks(init.full);
  many.init_codebooks(init.full);  // rank 0's batch decides
  REQUIRE(one.rvq().codebooks() == many.rvq().codebooks());

  double worst_loss = 0;
  for (int step = 0; step < 20; ++step) {
    const Batches batch = make_batch(data, b, rank, ranks);
    const gea::TokenizerTrainStats s1 = one.train_step(batch.full);
    const gea::TokenizerTrainStats sp = many.train_step(batch.shard);
    worst_loss = std::max(worst_loss, std::abs(s1.loss - sp.loss) / s1.loss);
    REQUIRE(sp.grad_norm == Approx(s1.grad_norm).epsilon(1e-4));
  }
  const double enc = max_abs_diff(one.encoder().parameters(), many.encoder().parameters());
  const double dec = max_abs_diff(one.decoder().parameters(), many.decoder().parameters());
  const double books = max_abs_diff(one.rvq().codebooks(), many.rvq().codebooks());
  const double counts = max_abs_diff(one.rvq().ema_counts(), many.rvq().ema_counts());
  if (rank == 0)
    std::printf("tokenizer, 20 steps: max |diff| encoder %.3g, decoder %.3g, codebooks %.3g, EMA counts %.3g; "
                "loss rel diff %.3g\n",
                enc, dec, books, counts, worst_loss);
  REQUIRE(enc < 1e-6);
  REQUIRE(dec < 1e-6);
  REQUIRE(books < 1e-6);
  REQUIRE(counts < 1e-4);  // counts are O(b): the same relative error
  REQUIRE(worst_loss < 1e-6);
  gea::check_replicas<float>(*world, {&many.encoder().parameters(), &many.rvq().codebooks()}, "tokenizer", 20);

  // Validation over the shards is the validation of the whole set.
  const Batches val = make_batch(data, 40, rank, ranks);
  const auto mse_shards = many.validation_mse(*world, val.shard);
  gea::SingleProcess self;
  gea::ActionTokenizer copy = many;
  copy.set_communicator(&self);
  const auto mse_full = copy.validation_mse(val.full);
  REQUIRE(mse_shards.size() == 2);
  // Float forward passes over 40 rows and over 80 need not round alike (the quantizer searches
  // small batches code by code, large ones by GEMM): the same within 1e-6.
  for (const auto& [name, value] : mse_full) REQUIRE(mse_shards.at(name) == Approx(value).epsilon(1e-6));

  // evaluate(comm, shard): every figure is the one-process figure of the union.
  const gea::EvalStats all = many.evaluate(*world, val.shard), one_process = copy.evaluate(val.full);
  REQUIRE(all.reconstruction_mse == Approx(one_process.reconstruction_mse).epsilon(1e-6));
  REQUIRE(all.commitment_loss == Approx(one_process.commitment_loss).epsilon(1e-6));
  for (const auto& [name, value] : one_process.mse_per_embodiment)
    REQUIRE(all.mse_per_embodiment.at(name) == Approx(value).epsilon(1e-6));

  // The local forms read this rank's shard only and talk to no other rank:
  // rank 0 may log them alone (a collective here would meet rank 1's barrier
  // and fail the call check, or wait forever without it).
  if (rank == 0) {
    gea::ActionTokenizer shard_only = many;
    shard_only.set_communicator(&self);
    const auto local = many.validation_mse(val.shard);
    REQUIRE(local == shard_only.validation_mse(val.shard));
    const gea::EvalStats st = many.evaluate(val.shard);
    REQUIRE(st.reconstruction_mse == shard_only.evaluate(val.shard).reconstruction_mse);
    REQUIRE(st.mse_per_embodiment == local);
    REQUIRE(many.commitment_loss(val.shard) == st.commitment_loss);
  }
  world->barrier("tokenizer.after_local_evaluation");
}

TEST_CASE("set_communicator refuses ranks whose tokenizers differ from rank 0's", "[mpi][tokenizer][mismatch]") {
  const int rank = world->rank();
  gea::Rng data(31 + std::uint64_t(rank));  // each rank its own data
  const Matrix mine = actions(data, 50, 4);

  SECTION("a normaliser fitted on this rank's own data") {
    gea::TokenizerConfig c = small_config(0.0);
    c.embodiments.add({"arm4", 4, gea::Normalizer::fit_min_max(mine)});
    gea::ActionTokenizer tok(c, 7);
    REQUIRE_THROWS_WITH(tok.set_communicator(world),
                        Catch::Contains("the ranks do not hold rank 0's tokenizer: rank 1 holds another normaliser "
                                        "for embodiment 'arm4'") &&
                            !Catch::Contains("arm7"));
    REQUIRE(tok.communicator() == nullptr);  // left as it was
  }
  SECTION("another size") {
    gea::TokenizerConfig c = small_config(0.0);
    if (rank == 1) c.hidden = 32;
    gea::ActionTokenizer tok(c, 7);
    REQUIRE_THROWS_AS(tok.set_communicator(world), gea::value_error);
    REQUIRE_THROWS_WITH(tok.set_communicator(world), Catch::Contains("rank 1 holds another tokenizer config (sizes, "
                                                                     "codebooks, token ids, embodiments' names or dims)"));
  }
  SECTION("other train options") {
    gea::ActionTokenizer tok(small_config(0.0), 7);
    gea::TokenizerTrainOptions o = train_options();
    if (rank == 1) o.peak_lr *= 2;
    tok.set_train_options(o);
    REQUIRE_THROWS_WITH(tok.set_communicator(world), Catch::Contains("rank 1 holds other train options"));
  }
  SECTION("the same tokenizer everywhere, normalisers fitted once") {
    gea::Rng shared(77);
    gea::TokenizerConfig c = small_config(0.0);
    c.embodiments.add({"arm4", 4, gea::Normalizer::fit_min_max(actions(shared, 50, 4))});
    gea::ActionTokenizer tok(c, 7);
    tok.set_communicator(world);
    REQUIRE(tok.communicator() == world);
  }
  REQUIRE_FALSE(world->failed());
}

TEST_CASE("Dead-code restarts are rank 0's and keep the codebooks equal", "[mpi][tokenizer]") {
  const int rank = world->rank(), ranks = world->size();
  gea::ActionTokenizer tok(small_config(2.0), 3);  // a high threshold: codes restart every step
  tok.set_train_options(train_options());
  tok.set_communicator(world, 1);  // the replica check after every step
  gea::Rng data(rank == 0 ? 5 : 99);  // each rank its own data
  gea::Index restarted = 0;
  for (int step = 0; step < 8; ++step) {
    const Batches batch = make_batch(data, 40, 0, 1);
    restarted += tok.train_step(batch.full).restarted_codes;
  }
  REQUIRE(restarted > 0);
  double total[1] = {double(restarted)};
  world->all_reduce_sum(total, 1);
  REQUIRE(total[0] == double(ranks) * double(restarted));  // every rank counted rank 0's restarts
}

TEST_CASE("A rank whose step fails makes every rank's step fail", "[mpi][tokenizer]") {
  const int rank = world->rank();
  gea::ActionTokenizer tok(small_config(0.0), 1);
  tok.set_communicator(world);
  gea::Rng data(8);
  // k-means on rank 0 needs 32 rows: with 10 on rank 0, every rank learns that it failed.
  const Batches small = make_batch(data, 5, 0, 1);
  if (rank == 0)
    REQUIRE_THROWS_WITH(tok.init_codebooks(small.full), Catch::Contains("k-means needs at least 32 actions"));
  else
    REQUIRE_THROWS_WITH(tok.init_codebooks(small.full), Catch::Contains("1 other rank(s) failed to initialise the codebooks"));
  const Batches init = make_batch(data, 32, 0, 1);
  tok.init_codebooks(init.full);
  gea::ActionBatch bad;
  bad.add("arm4", Matrix::Zero(3, rank == 1 ? 5 : 4));  // a wrong width on rank 1
  if (rank == 1)
    REQUIRE_THROWS_AS(tok.train_step(bad), gea::shape_error);
  else
    REQUIRE_THROWS_WITH(tok.train_step(bad), Catch::Contains("1 other rank(s) failed at step 0"));
  REQUIRE_FALSE(world->failed());
  const Batches good = make_batch(data, 8, 0, 1);
  REQUIRE(tok.train_step(good.full).step == 0);  // the ranks go on together
}

int main(int argc, char** argv) { return gea_mpi_test::run_session(argc, argv); }
