// TokenizerTrainStats::times: every part of a training step is measured, and
// the parts fit inside the whole call.
#include <catch2/catch.hpp>

#include <gea/tokenizer/training.hpp>

#include "gea_test.hpp"

TEST_CASE("train_step reports the time of each part", "[tokenizer][training]") {
  gea::TokenizerConfig c;
  c.hidden = 16;
  c.layers = 2;
  c.latent = 8;
  c.rvq.codebook_size = 4;
  c.rvq.init = gea::CodebookInit::random;
  c.embodiments.add({"arm", 7});
  gea::ActionTokenizer t(c, 1);
  gea::Rng rng(2);
  gea::RowMatrix<float> a(16, 7);
  for (gea::Index i = 0; i < a.size(); ++i) a.data()[i] = float(rng.uniform(-1, 1));
  gea::ActionBatch batch;
  batch.add("arm", a);
  for (int step = 0; step < 2; ++step) {
    const gea::TokenizerTrainStats st = t.train_step(batch);
    const gea::TokenizerTrainTimes& tm = st.times;
    CHECK(tm.forward > 0);
    CHECK(tm.rvq > 0);
    CHECK(tm.backward > 0);
    CHECK(tm.optimiser > 0);
    CHECK(tm.forward + tm.rvq + tm.backward + tm.optimiser <= tm.total);
  }
}
