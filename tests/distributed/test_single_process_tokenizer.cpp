// Data-parallel code paths on one process compute exactly what the plain
// ones compute.
#include <catch2/catch.hpp>

#include <gea/distributed/communicator.hpp>
#include <gea/random.hpp>
#include <gea/rvq/quantizer.hpp>
#include <gea/tokenizer/training.hpp>

#include <string>

namespace {

gea::TokenizerConfig small_config() {
  gea::TokenizerConfig c;
  c.hidden = 16;
  c.layers = 2;
  c.latent = 8;
  c.rvq.dim = 8;
  c.rvq.codebook_size = 8;
  c.rvq.dead_code_threshold = 6.0;  // above the ~5 rows a code gets: restarts every step
  c.embodiments.add({"arm3", 3});
  return c;
}

gea::ActionBatch batch(gea::Rng& rng, gea::Index rows) {
  gea::RowMatrix<float> a(rows, 3);
  for (gea::Index i = 0; i < a.size(); ++i) a.data()[i] = float(rng.uniform(-1, 1));
  gea::ActionBatch b;
  b.add("arm3", a);
  return b;
}

}  // namespace

TEST_CASE("A tokenizer on a SingleProcess trains bit for bit as one without", "[distributed][tokenizer]") {
  gea::SingleProcess one;
  gea::ActionTokenizer plain(small_config(), 5), with(small_config(), 5);
  with.set_communicator(&one, 1);
  REQUIRE(with.communicator() == &one);
  gea::Rng r1(9), r2(9);
  gea::Index restarted = 0;
  for (int step = 0; step < 12; ++step) {
    const gea::TokenizerTrainStats a = plain.train_step(batch(r1, 40));
    const gea::TokenizerTrainStats b = with.train_step(batch(r2, 40));
    REQUIRE(a.loss == b.loss);
    REQUIRE(a.grad_norm == b.grad_norm);
    REQUIRE(a.restarted_codes == b.restarted_codes);
    restarted += a.restarted_codes;
  }
  REQUIRE(restarted > 0);
  REQUIRE(plain.encoder().parameters() == with.encoder().parameters());
  REQUIRE(plain.decoder().parameters() == with.decoder().parameters());
  REQUIRE(plain.rvq().codebooks() == with.rvq().codebooks());
  REQUIRE(plain.rvq().ema_sums() == with.rvq().ema_sums());
  const gea::ActionBatch val = batch(r1, 30);
  REQUIRE(plain.validation_mse(val) == with.validation_mse(val));
  // The collective forms over one process are the local ones.
  REQUIRE(with.validation_mse(one, val) == plain.validation_mse(val));
  const gea::EvalStats local = plain.evaluate(val), all = with.evaluate(one, val);
  REQUIRE(all.reconstruction_mse == Approx(local.reconstruction_mse).epsilon(1e-12));
  REQUIRE(all.commitment_loss == Approx(local.commitment_loss).epsilon(1e-12));
  REQUIRE(all.mse_per_embodiment == local.mse_per_embodiment);
  gea::ActionBatch bad;
  bad.add("arm3", gea::RowMatrix<float>::Zero(2, 4));
  REQUIRE_THROWS_AS(with.validation_mse(one, bad), gea::shape_error);
  REQUIRE_THROWS_AS(with.evaluate(one, bad), gea::shape_error);
}

TEST_CASE("set_communicator on one process checks its interval and stays plain", "[distributed][tokenizer]") {
  gea::SingleProcess one;
  gea::ActionTokenizer tok(small_config(), 5);
  REQUIRE_THROWS_WITH(tok.set_communicator(&one, -1), Catch::Contains("interval must be >= 0, got -1"));
  tok.set_communicator(&one, 0);
  REQUIRE(tok.communicator() == &one);
}

TEST_CASE("ResidualVQ::update_codebooks from its own batch statistics is update_codebooks()", "[distributed][rvq]") {
  gea::RvqOptions o;
  o.levels = 2;
  o.codebook_size = 4;
  o.dim = 3;
  o.dead_code_threshold = 0.3;
  gea::ResidualVQ a(o, 1), b(o, 1);
  gea::Rng rng(2);
  gea::RowMatrix<float> z(20, 3);
  for (gea::Index i = 0; i < z.size(); ++i) z.data()[i] = float(rng.normal());
  a.forward_train(z);
  b.forward_train(z);
  gea::Vector<float> stats;
  b.batch_statistics(stats);
  REQUIRE(stats.size() == b.statistics_size());
  REQUIRE(stats.head(4).sum() == 20.0f);  // level 0 assigns every row once
  gea::Rng rng_a(11), rng_b(11);
  REQUIRE(a.update_codebooks(rng_a) == b.update_codebooks(stats, rng_b, gea::DeadCodes::restart));
  REQUIRE(a.codebooks() == b.codebooks());
  REQUIRE(a.ema_counts() == b.ema_counts());
  REQUIRE(a.ema_sums() == b.ema_sums());
  REQUIRE_THROWS_WITH(b.update_codebooks(stats, rng_b, gea::DeadCodes::restart), Catch::Contains("already applied"));
  b.forward_train(z);
  REQUIRE_THROWS_WITH(b.update_codebooks(gea::Vector<float>::Zero(3), rng_b, gea::DeadCodes::restart),
                      Catch::Contains("statistics must have " + std::to_string(b.statistics_size()) + " entries, got 3"));
}
