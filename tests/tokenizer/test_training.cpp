// ActionTokenizerT<double>: the gradients of one training step against finite
// differences of the whole tokenizer loss.
#include <catch2/catch.hpp>

#include <gea/tokenizer/training.hpp>

#include "gea_test.hpp"

namespace {

using Mat = gea::RowMatrix<double>;

// Tiny: 21 -> 6 -> 4 encoder, 4 -> 6 -> 21 decoder, 2 x 4 codes; tanh so that
// the loss is smooth where finite differences probe it.
gea::TokenizerConfig tiny_config(gea::CodebookUpdate update) {
  gea::TokenizerConfig c;
  c.hidden = 6;
  c.layers = 2;
  c.latent = 4;
  c.activation = gea::Activation::tanh;
  c.rvq.codebook_size = 4;
  c.rvq.init = gea::CodebookInit::kmeans;
  c.rvq.update = update;
  c.rvq.beta = 0.7;  // not 1, so that a missing factor shows
  c.embodiments.add({"arm3", 3});
  c.embodiments.add({"arm5", 5});
  return c;
}

// The loss train_step() differentiates, written out with the codes and the
// straight-through offset sg(quantized - z) held at their values in the step:
//   MSE(decoder(z + offset)) over each sample's own dims
//   + beta * sum_q mean((z - sum_{j<=q} sg(e_j))^2)
//   + in gradient mode sum_q mean((e_q - sg(r_q))^2),
// sg(.) meaning the value at the step, as torch's detach().
struct FixedCodesLoss {
  gea::TokenizerConfig config;
  Mat x;                   // normalised, padded actions
  std::vector<gea::Index> dims;
  gea::IndexMatrix codes;  // N x Q
  Mat offset;              // quantized - z at the step
  std::vector<Mat> residuals;  // r_q at the step
  gea::Vector<double> step_books;  // the codes at the step: sg(e) in the commitment loss

  double operator()(const gea::MlpD& enc, const gea::MlpD& dec, const gea::Vector<double>& books) const {
    const gea::Index N = x.rows(), D = config.latent, K = config.rvq.codebook_size, Q = config.rvq.levels;
    gea::MlpD e = enc, d = dec;
    const Mat z = e.forward(x);
    const Mat xhat = d.forward(z + offset);
    double recon = 0;
    for (gea::Index i = 0; i < N; ++i) {
      const gea::Index n = dims[std::size_t(i)];
      recon += (xhat.row(i).head(n) - x.row(i).head(n)).squaredNorm() / double(n);
    }
    recon /= double(N);
    double commit = 0, book = 0;
    Mat r = z;
    for (gea::Index q = 0; q < Q; ++q) {
      for (gea::Index i = 0; i < N; ++i) {
        const gea::Index at = (q * K + codes(i, q)) * D;
        r.row(i) -= step_books.segment(at, D).transpose();
        book += (books.segment(at, D).transpose() - residuals[std::size_t(q)].row(i)).squaredNorm();
      }
      commit += r.squaredNorm();
    }
    commit *= config.rvq.beta / double(N * D);
    book /= double(N * D);
    return recon + commit + (config.rvq.update == gea::CodebookUpdate::gradient ? book : 0.0);
  }
};

double max_rel_fd_error(const FixedCodesLoss& loss, gea::MlpD enc, gea::MlpD dec, gea::Vector<double> books,
                        const gea::Vector<double>& g_enc, const gea::Vector<double>& g_dec,
                        const gea::Vector<double>* g_books) {
  const double h = 1e-6;
  double worst = 0;
  auto probe = [&](gea::Vector<double>& p, const gea::Vector<double>& g) {
    for (gea::Index i = 0; i < p.size(); ++i) {
      const double keep = p(i);
      p(i) = keep + h;
      const double up = loss(enc, dec, books);
      p(i) = keep - h;
      const double down = loss(enc, dec, books);
      p(i) = keep;
      const double fd = (up - down) / (2 * h);
      worst = std::max(worst, std::abs(fd - g(i)) / std::max(1.0, std::abs(fd)));
    }
  };
  probe(enc.parameters(), g_enc);
  probe(dec.parameters(), g_dec);
  if (g_books) probe(books, *g_books);
  return worst;
}

}  // namespace

TEST_CASE("the tokenizer's gradients equal finite differences of its loss in double", "[tokenizer][gradcheck]") {
  for (auto update : {gea::CodebookUpdate::ema, gea::CodebookUpdate::gradient}) {
    INFO(gea::to_string(update));
    const gea::TokenizerConfig config = tiny_config(update);
    gea::ActionTokenizerT<double> t(config, 3);
    gea::Rng rng(4);
    Mat a3(4, 3), a5(3, 5);
    for (gea::Index i = 0; i < a3.size(); ++i) a3.data()[i] = rng.uniform(-1, 1);
    for (gea::Index i = 0; i < a5.size(); ++i) a5.data()[i] = rng.uniform(-1, 1);
    gea::ActionBatchT<double> batch;
    batch.add("arm3", a3);
    batch.add("arm5", a5);
    t.init_codebooks(batch);
    gea::TokenizerTrainOptions opt;
    opt.peak_lr = 0;  // AdamW at rate 0 leaves every parameter as it was
    t.set_train_options(opt);
    const gea::MlpD enc = t.encoder(), dec = t.decoder();
    const gea::Vector<double> books = t.rvq().codebooks();

    const gea::TokenizerTrainStats st = t.train_step(batch);

    FixedCodesLoss loss{config, Mat::Zero(7, 21), {3, 3, 3, 3, 5, 5, 5}, t.rvq().last_codes(), {}, {}, books};
    loss.x.topLeftCorner(4, 3) = a3;
    loss.x.bottomLeftCorner(3, 5) = a5;
    gea::MlpD e = enc;
    const Mat z = e.forward(loss.x);
    Mat quantized = Mat::Zero(7, config.latent), r = z;
    for (gea::Index q = 0; q < 2; ++q) {
      loss.residuals.push_back(r);
      for (gea::Index i = 0; i < 7; ++i) {
        const auto e_q = books.segment((q * 4 + loss.codes(i, q)) * 4, 4).transpose();
        quantized.row(i) += e_q;
        r.row(i) -= e_q;
      }
    }
    loss.offset = quantized - z;
    REQUIRE(loss(enc, dec, books) == Approx(st.loss).epsilon(1e-12));
    REQUIRE(t.encoder().parameters() == enc.parameters());
    REQUIRE(t.decoder().parameters() == dec.parameters());
    const bool by_gradient = update == gea::CodebookUpdate::gradient;
    const double err = max_rel_fd_error(loss, enc, dec, books, t.encoder().gradients(), t.decoder().gradients(),
                                        by_gradient ? &t.rvq().codebook_gradients() : nullptr);
    INFO("loss " << st.loss << ", worst error " << err);
    REQUIRE(err < 1e-7);
    // Several codes in use, so the check covers more than one row per codebook.
    REQUIRE(st.distinct_tuples > 1);
  }
}

TEST_CASE("ActionTokenizerT<double> and <float> train to the same numbers closely", "[tokenizer]") {
  gea::TokenizerConfig c = tiny_config(gea::CodebookUpdate::ema);
  gea::ActionTokenizerT<double> td(c, 2);
  gea::ActionTokenizer tf(c, 2);
  gea::Rng rng(5);
  Mat a(16, 5);
  for (gea::Index i = 0; i < a.size(); ++i) a.data()[i] = rng.uniform(-1, 1);
  gea::ActionBatchT<double> bd;
  bd.add("arm5", a);
  gea::ActionBatch bf;
  bf.add("arm5", a.cast<float>());
  td.init_codebooks(bd);
  tf.init_codebooks(bf);
  for (int s = 0; s < 3; ++s) {
    const auto sd = td.train_step(bd), sf = tf.train_step(bf);
    REQUIRE(sf.loss == Approx(sd.loss).epsilon(1e-4));
  }
  REQUIRE(gea_test::rel_err(tf.encoder().parameters(), td.encoder().parameters()) < 1e-4);
  REQUIRE(tf.encode(a.cast<float>(), "arm5") == td.encode(a, "arm5"));
}

namespace {

// Everything a training step may change, to compare before and after.
struct TrainedState {
  gea::Vector<float> encoder, decoder, codebooks, counts, sums;
  std::int64_t steps;
  bool operator==(const TrainedState& o) const {
    return encoder == o.encoder && decoder == o.decoder && codebooks == o.codebooks && counts == o.counts &&
           sums == o.sums && steps == o.steps;
  }
};

TrainedState state_of(const gea::ActionTokenizer& t) {
  return {t.encoder().parameters(), t.decoder().parameters(), t.rvq().codebooks(), t.rvq().ema_counts(),
          t.rvq().ema_sums(), t.steps_done()};
}

gea::ActionTokenizer trained_small(gea::CodebookUpdate update) {
  gea::TokenizerConfig c;
  c.hidden = 16;
  c.latent = 8;
  c.rvq.codebook_size = 4;
  c.rvq.update = update;
  c.rvq.init = gea::CodebookInit::kmeans;
  c.embodiments.add({"arm4", 4});
  gea::ActionTokenizer t(c, 2);
  gea::ActionBatch b;
  b.add("arm4", gea::RowMatrix<float>::Random(16, 4));
  for (int i = 0; i < 3; ++i) t.train_step(b);
  return t;
}

}  // namespace

TEST_CASE("a step that would train a parameter to an absurd or non-finite value changes nothing",
          "[tokenizer][errors]") {
  for (auto update : {gea::CodebookUpdate::ema, gea::CodebookUpdate::gradient}) {
    INFO(gea::to_string(update));
    gea::ActionTokenizer t = trained_small(update);
    gea::ActionBatch huge;  // finite, but 1e12 left unnormalised
    huge.add("arm4", gea::RowMatrix<float>::Constant(16, 4, 1e12f));
    const TrainedState before = state_of(t);
    GEA_REQUIRE_THROWS(t.train_step(huge), gea::value_error,
                       Catch::Contains("step 3 refused: ") && Catch::Contains("state are unchanged"));
    REQUIRE(state_of(t) == before);
    if (update == gea::CodebookUpdate::ema) {
      // Finite gradients and a sane MLP update, but the EMA would move a code
      // to about 1e9 in this one step.
      gea::ActionBatch large;
      large.add("arm4", gea::RowMatrix<float>::Constant(16, 4, 1e9f));
      GEA_REQUIRE_THROWS(t.train_step(large), gea::value_error,
                         Catch::Contains("step 3 refused: the update would leave a code at |") &&
                             Catch::Contains("gea::max_tokenizer_value"));
      REQUIRE(state_of(t) == before);
    }
    // An absurd learning rate: every finite gradient gives a parameter near 1e30.
    gea::TokenizerTrainOptions o = t.train_options();
    o.peak_lr = 1e30;
    o.warmup_fraction = 0;
    t.set_train_options(o);
    gea::ActionBatch ok;
    ok.add("arm4", gea::RowMatrix<float>::Random(8, 4));
    const TrainedState reset = state_of(t);
    GEA_REQUIRE_THROWS(t.train_step(ok), gea::value_error,
                       Catch::Contains("refused: the update would leave an encoder or decoder parameter"));
    REQUIRE(state_of(t) == reset);
    // Opting into skipped steps: the same refusal, reported in the stats.
    o.skip_bad_steps = true;
    t.set_train_options(o);
    const gea::TokenizerTrainStats s = t.train_step(ok);
    REQUIRE(s.skipped);
    REQUIRE_THAT(s.skip_reason, Catch::Contains("encoder or decoder parameter"));
    REQUIRE(state_of(t) == reset);
    // Non-finite gradients: actions near float's limit overflow the backward pass.
    gea::ActionBatch overflow;
    overflow.add("arm4", gea::RowMatrix<float>::Constant(4, 4, 3e38f));
    const gea::TokenizerTrainStats s2 = t.train_step(overflow);
    REQUIRE(s2.skipped);
    REQUIRE_THAT(s2.skip_reason, Catch::Contains("not finite") || Catch::Contains("is inf") ||
                                     Catch::Contains("is nan") || Catch::Contains("gea::max_tokenizer_value"));
    REQUIRE(state_of(t) == reset);
    // A good step still trains.
    o.peak_lr = 1e-3;
    t.set_train_options(o);
    REQUIRE_FALSE(t.train_step(ok).skipped);
    REQUIRE_FALSE(state_of(t) == reset);
  }
}

TEST_CASE("a refused first step leaves the codebooks uninitialised", "[tokenizer][errors]") {
  gea::TokenizerConfig c;
  c.hidden = 16;
  c.latent = 8;
  c.rvq.codebook_size = 4;
  c.rvq.init = gea::CodebookInit::kmeans;
  c.embodiments.add({"arm4", 4});
  gea::ActionTokenizer t(c, 2);
  gea::ActionBatch huge;
  huge.add("arm4", gea::RowMatrix<float>::Constant(8, 4, 1e12f));
  REQUIRE_THROWS_AS(t.train_step(huge), gea::value_error);
  REQUIRE_FALSE(t.rvq().initialized());
  REQUIRE(t.rvq().codebooks().isZero());
}
