#include "rvq_test.hpp"

#include <gea/io/safetensors.hpp>
#include <set>

using gea::Index;
using gea::IndexMatrix;
using rvq_test::Mat;

namespace {

template <class S>
gea::Vector<S> flat(const gea::SafetensorsFile& f, const std::string& name) {
  const std::vector<S> v = f.tensor<S>(name);
  return Eigen::Map<const gea::Vector<S>>(v.data(), Index(v.size()));
}

template <class S>
void check_fixture(const std::string& name, gea::CodebookUpdate update, double fwd_tol, double grad_tol) {
  const auto f = gea::SafetensorsFile::load(gea_test::data(name + ".safetensors"));
  const auto& meta = f.metadata();
  gea::RvqOptions o = rvq_test::options(std::stol(meta.at("levels")), std::stol(meta.at("codebook_size")),
                                        std::stol(meta.at("dim")));
  o.beta = std::stod(meta.at("beta"));
  o.ema_decay = std::stod(meta.at("ema_decay"));
  o.ema_eps = std::stod(meta.at("ema_eps"));
  o.update = update;
  gea::ResidualVQT<S> rvq(o);
  rvq.codebooks() = flat<S>(f, "codebooks");
  rvq.ema_counts() = flat<S>(f, "ema_counts");
  rvq.ema_sums() = flat<S>(f, "ema_sums");
  rvq.set_initialized(true);
  const gea::Vector<S> books_before = rvq.codebooks(), sums_before = rvq.ema_sums();

  const Mat<S> z = f.matrix<S>("z"), w = f.matrix<S>("w");
  const Mat<S> zq = rvq.forward_train(z);
  REQUIRE(rvq.last_codes() == f.matrix<std::int32_t>("codes"));
  CHECK(gea_test::rel_err(zq, f.matrix<double>("quantized")) < fwd_tol);
  CHECK(rvq.commitment_loss() == Approx(f.vector<double>("commitment_loss")(0)).epsilon(fwd_tol));
  CHECK(rvq.codebook_loss() == Approx(f.vector<double>("codebook_loss")(0)).epsilon(fwd_tol));

  // Autograd of sum(w * z_q) + commitment (+ codebook loss in gradient mode).
  rvq.zero_grad();
  const Mat<S> dz = rvq.backward(w);
  CHECK(gea_test::rel_err(dz, f.matrix<double>("grad_z")) < grad_tol);
  if (update == gea::CodebookUpdate::gradient)
    CHECK(gea_test::rel_err(rvq.codebook_gradients(), flat<double>(f, "grad_codebooks")) < grad_tol);
  else
    CHECK(rvq.codebook_gradients().isZero(0));

  REQUIRE(rvq.update_codebooks(rvq_test::Seeded(0)) == 0);
  CHECK(gea_test::rel_err(rvq.ema_counts(), flat<double>(f, "ema_counts_after")) < fwd_tol);
  if (update == gea::CodebookUpdate::ema) {
    CHECK(gea_test::rel_err(rvq.ema_sums(), flat<double>(f, "ema_sums_after")) < fwd_tol);
    CHECK(gea_test::rel_err(rvq.codebooks(), flat<double>(f, "codebooks_after")) < fwd_tol);
  } else {  // gradient mode tracks usage only; the optimiser moves the codes
    CHECK(rvq.codebooks() == books_before);
    CHECK(rvq.ema_sums() == sums_before);
  }
}

template <class S>
void check_commitment_gradient(double h, double tol) {
  const Index Q = 3, K = 6, D = 5, N = 7;
  auto rvq = rvq_test::random_rvq<S>(rvq_test::options(Q, K, D), 41);
  gea::Rng rng(42);
  const Mat<S> z = rvq_test::normal<S>(N, D, rng), w = rvq_test::normal<S>(N, D, rng);
  rvq.forward_train(z);
  const IndexMatrix codes = rvq.last_codes();
  const Mat<S> commit = rvq.backward(Mat<S>::Zero(N, D), 1.0, 0.0);
  REQUIRE(rvq.backward(w, 0.0, 0.0) == w);  // straight through: dL/dz = dL/dz_q
  REQUIRE(gea_test::rel_err(rvq.backward(w), w + commit) < 1e-6);
  REQUIRE(gea_test::rel_err(rvq.backward(Mat<S>::Zero(N, D), 2.5, 0.0), S(2.5) * commit) < 1e-6);
  for (Index i = 0; i < z.size(); ++i) {
    Mat<S> zp = z, zm = z;
    zp.data()[i] += S(h);
    zm.data()[i] -= S(h);
    rvq.forward_train(zp);
    REQUIRE(rvq.last_codes() == codes);  // the step stays inside one assignment
    const double up = rvq.commitment_loss();
    rvq.forward_train(zm);
    REQUIRE(rvq.last_codes() == codes);
    const double fd = (up - rvq.commitment_loss()) / (2 * h);
    INFO("entry " << i);
    REQUIRE(std::abs(fd - double(commit.data()[i])) < tol * (1 + std::abs(fd)));
  }
}

}  // namespace

TEST_CASE("forward, backward and one EMA step match PyTorch", "[rvq][golden]") {
  for (const char* name : {"rvq_small", "rvq_three_levels"}) {
    for (auto update : {gea::CodebookUpdate::ema, gea::CodebookUpdate::gradient}) {
      INFO(name << ", " << gea::to_string(update));
      check_fixture<double>(name, update, 1e-12, 1e-12);
      check_fixture<float>(name, update, 1e-5, 1e-5);
    }
  }
}

TEST_CASE("commitment gradient equals finite differences", "[rvq][gradcheck]") {
  SECTION("double") { check_commitment_gradient<double>(1e-6, 1e-7); }
  SECTION("float") { check_commitment_gradient<float>(2e-3, 2e-3); }
}

TEST_CASE("codebook gradient equals finite differences", "[rvq][gradcheck]") {
  // The codebook loss stops gradients at the residuals, so a finite difference
  // equals the analytic gradient for codes no later level's residual depends
  // on: those of the last level (and of a single level).
  for (Index Q : {1, 3}) {
    INFO("levels " << Q);
    gea::RvqOptions o = rvq_test::options(Q, 5, 4);
    o.update = gea::CodebookUpdate::gradient;
    auto rvq = rvq_test::random_rvq<double>(o, 51);
    gea::Rng rng(52);
    const Mat<double> z = rvq_test::normal<double>(9, 4, rng);
    rvq.forward_train(z);
    const IndexMatrix codes = rvq.last_codes();
    rvq.zero_grad();
    rvq.backward(Mat<double>::Zero(9, 4), 0.0, 1.0);
    const gea::Vector<double> grads = rvq.codebook_gradients();
    REQUIRE(grads.squaredNorm() > 0);
    // Weighting scales it; calls accumulate until zero_grad().
    rvq.backward(Mat<double>::Zero(9, 4), 0.0, 2.0);
    REQUIRE(gea_test::rel_err(rvq.codebook_gradients(), 3.0 * grads) < 1e-14);
    const double h = 1e-6;
    const Index first = (Q - 1) * 5 * 4;
    for (Index i = first; i < rvq.codebooks().size(); ++i) {
      const double keep = rvq.codebooks()(i);
      rvq.codebooks()(i) = keep + h;
      rvq.forward_train(z);
      REQUIRE(rvq.last_codes() == codes);
      const double up = rvq.codebook_loss();
      rvq.codebooks()(i) = keep - h;
      rvq.forward_train(z);
      REQUIRE(rvq.last_codes() == codes);
      const double down = rvq.codebook_loss();
      rvq.codebooks()(i) = keep;
      INFO("entry " << i);
      REQUIRE(std::abs((up - down) / (2 * h) - grads(i)) < 1e-7 * (1 + std::abs(grads(i))));
    }
  }
  // EMA mode leaves the gradients alone.
  auto ema = rvq_test::random_rvq<double>(rvq_test::options(2, 5, 4), 53);
  ema.forward_train(Mat<double>::Ones(3, 4));
  ema.backward(Mat<double>::Ones(3, 4));
  REQUIRE(ema.codebook_gradients().isZero(0));
}

TEST_CASE("EMA update equals a hand computation", "[rvq][ema]") {
  gea::RvqOptions o = rvq_test::options(1, 2, 1);
  o.ema_decay = 0.5;
  gea::ResidualVQD rvq(o);
  rvq.codebooks() << 0, 10;
  rvq.ema_counts() << 1, 1;
  rvq.ema_sums() << 0, 10;
  rvq.set_initialized(true);
  Mat<double> z(3, 1);
  z << 1, 3, 9;  // codes 0, 0, 1: n = (2, 1), residual sums s = (4, 9)
  rvq.forward_train(z);
  REQUIRE(rvq.update_codebooks(rvq_test::Seeded(0)) == 0);
  // N = 0.5 * 1 + 0.5 * n = (1.5, 1.0), total 2.5; m = 0.5 * (0, 10) + 0.5 * s = (2, 9.5)
  REQUIRE(rvq.ema_counts()(0) == 1.5);
  REQUIRE(rvq.ema_counts()(1) == 1.0);
  REQUIRE(rvq.ema_sums()(0) == 2.0);
  REQUIRE(rvq.ema_sums()(1) == 9.5);
  // e_k = m_k / N'_k, N'_k = (N_k + eps) / (2.5 + 2 eps) * 2.5
  const double eps = 1e-5;
  REQUIRE(rvq.codebooks()(0) == Approx(2.0 / ((1.5 + eps) / (2.5 + 2 * eps) * 2.5)).epsilon(1e-15));
  REQUIRE(rvq.codebooks()(1) == Approx(9.5 / ((1.0 + eps) / (2.5 + 2 * eps) * 2.5)).epsilon(1e-15));
  REQUIRE(rvq.codebooks()(0) == Approx(4.0 / 3.0).epsilon(1e-5));  // smoothing barely moves it
  // The assignments are applied once per forward_train().
  GEA_REQUIRE_THROWS(rvq.update_codebooks(rvq_test::Seeded(0)), gea::logic_error,
                     Catch::Contains("gea::ResidualVQ::update_codebooks()") && Catch::Contains("already applied"));
}

TEST_CASE("dead codes restart at residuals of the current batch", "[rvq][ema][restart]") {
  gea::RvqOptions o = rvq_test::options(2, 4, 2);
  o.ema_decay = 0.5;
  o.dead_code_threshold = 0.3;
  gea::ResidualVQD rvq(o);
  rvq.codebook(0) << 0, 0, 10, 0, 0, 10, 100, 100;  // code 3 is far from the data
  rvq.codebook(1) << 0, 0, 0.5, 0, 0, 0.5, 50, 50;  // and so is this one
  rvq.ema_counts().setOnes();
  rvq.ema_sums() = rvq.codebooks();
  rvq.set_initialized(true);
  const gea::Vector<double> initial = rvq.codebooks();
  Mat<double> z(6, 2);
  z << 0.1, 0, 10, 0.6, 0.1, 10.4, 0.6, 0.1, 9.9, 0, 0, 10.1;
  rvq.forward_train(z);
  REQUIRE(rvq.update_codebooks(rvq_test::Seeded(1)) == 0);  // the unused codes' counts fell to 0.5 >= 0.3
  REQUIRE(rvq.ema_counts()(3) == 0.5);
  REQUIRE(rvq.ema_counts()(4 + 3) == 0.5);

  rvq.forward_train(z);
  for (Index q = 0; q < 2; ++q) REQUIRE((rvq.last_codes().col(q).array() != 3).all());
  const Mat<double> r0 = z, r1 = z - rvq.decode(rvq.last_codes(), 1);
  const gea::ResidualVQD before = rvq;
  REQUIRE(rvq.update_codebooks(rvq_test::Seeded(7)) == 2);  // 0.25 < 0.3: one code per level restarts
  const Mat<double>* residuals[] = {&r0, &r1};
  for (Index q = 0; q < 2; ++q) {
    INFO("level " << q);
    bool found = false;
    for (Index n = 0; n < 6; ++n) found = found || rvq.codebook(q).row(3) == residuals[q]->row(n);
    REQUIRE(found);
    REQUIRE(rvq.ema_counts()(q * 4 + 3) == 0.3);  // N_k = threshold, m_k = threshold * e_k
    REQUIRE(gea_test::rel_err(Eigen::Map<const Mat<double>>(rvq.ema_sums().data() + q * 8 + 6, 1, 2),
                              0.3 * rvq.codebook(q).row(3)) < 1e-15);
    for (Index k = 0; k < 3; ++k) REQUIRE(rvq.ema_counts()(q * 4 + k) > 0.3);
  }
  // The seed decides the rows, reproducibly.
  std::set<double> picks;
  for (std::uint64_t seed = 0; seed < 10; ++seed) {
    gea::ResidualVQD other = before;
    REQUIRE(other.update_codebooks(rvq_test::Seeded(seed)) == 2);
    if (seed == 7) REQUIRE(other.codebooks() == rvq.codebooks());
    picks.insert(other.codebook(0)(3, 0));
  }
  REQUIRE(picks.size() >= 2);

  SECTION("threshold 0 disables restarts") {
    gea::RvqOptions off = o;
    off.dead_code_threshold = 0;
    gea::ResidualVQD never(off);
    never.codebooks() = initial;
    never.set_initialized(true);
    never.forward_train(z);
    REQUIRE(never.update_codebooks(rvq_test::Seeded(0)) == 0);  // counts start at 0 and stay there
    REQUIRE(never.ema_counts()(3) == 0.0);
  }
  SECTION("more dead codes than rows: each restarts at a different row") {
    gea::RvqOptions many = o;
    many.codebook_size = 8;
    gea::ResidualVQD rvq8(many);
    rvq8.set_initialized(true);  // all codes zero, counts zero: every code but 0 is dead
    const Mat<double> z3 = (Mat<double>(3, 2) << 1, 2, 3, 4, 5, 6).finished();
    rvq8.forward_train(z3);
    REQUIRE(rvq8.update_codebooks(rvq_test::Seeded(3)) == 6);  // 3 rows per level
    for (Index q = 0; q < 2; ++q) {
      std::set<std::pair<double, double>> rows;
      for (Index k = 0; k < 8; ++k)
        if (rvq8.ema_counts()(q * 8 + k) == 0.3) rows.insert({rvq8.codebook(q)(k, 0), rvq8.codebook(q)(k, 1)});
      REQUIRE(rows.size() == 3);
    }
  }
  SECTION("gradient mode tracks counts and restarts, leaving the rest to the optimiser") {
    gea::RvqOptions grad = o;
    grad.update = gea::CodebookUpdate::gradient;
    gea::ResidualVQD g(grad);
    g.codebooks() = initial;
    g.ema_counts().setConstant(0.5);
    g.set_initialized(true);
    g.forward_train(z);
    const gea::Vector<double> before = g.codebooks();
    REQUIRE(g.update_codebooks(rvq_test::Seeded(0)) == 2);  // code 3 of each level: 0.25 < 0.3
    for (Index i = 0; i < before.size(); ++i)
      if (i % 8 < 6) REQUIRE(g.codebooks()(i) == before(i));
    REQUIRE(g.ema_counts()(0) == Approx(0.25 + 0.5 * 2));
  }
}

TEST_CASE("metrics describe the last batch", "[rvq][metrics]") {
  gea::ResidualVQ rvq(rvq_test::options(2, 4, 2));
  rvq.codebook(0) << 0, 0, 10, 0, 20, 0, 30, 0;
  rvq.codebook(1) << 0, 0, 0, 1, 0, 2, 0, 3;
  rvq.set_initialized(true);
  GEA_REQUIRE_THROWS(rvq.level_stats(), gea::logic_error, Catch::Contains("call forward_train() first"));
  REQUIRE_THROWS_AS(rvq.distinct_tuples(), gea::logic_error);
  Mat<float> z(5, 2);
  z << 0, 0, 0, 1, 10, 0, 10, 1, 0, 0;
  rvq.forward_train(z);
  IndexMatrix expected(5, 2);
  expected << 0, 0, 0, 1, 1, 0, 1, 1, 0, 0;
  REQUIRE(rvq.last_codes() == expected);
  REQUIRE(rvq.distinct_tuples() == 4);
  const auto stats = rvq.level_stats();
  REQUIRE(stats.size() == 2);
  const double h = -(0.6 * std::log(0.6) + 0.4 * std::log(0.4));  // counts (3, 2) at both levels
  for (const auto& s : stats) {
    REQUIRE(s.perplexity == Approx(std::exp(h)).epsilon(1e-12));
    REQUIRE(s.usage == 0.5);
  }
  rvq.forward_train(Mat<float>::Zero(3, 2));
  REQUIRE(rvq.distinct_tuples() == 1);
  REQUIRE(rvq.level_stats()[0].perplexity == 1.0);
  REQUIRE(rvq.level_stats()[1].usage == 0.25);
}

TEST_CASE("random init and forward_train's automatic init", "[rvq][init]") {
  gea::RvqOptions o = rvq_test::options(2, 8, 5);
  o.init = gea::CodebookInit::random;
  gea::ResidualVQ rvq(o, 9);
  REQUIRE(!rvq.initialized());
  REQUIRE(rvq.codebooks().isZero(0));
  rvq.init_random(rvq_test::Seeded(9));
  REQUIRE(rvq.initialized());
  REQUIRE(rvq.codebooks().maxCoeff() < 1.0f / 8);
  REQUIRE(rvq.codebooks().minCoeff() >= -1.0f / 8);
  REQUIRE(rvq.codebooks().cwiseAbs().maxCoeff() > 0.9f / 8);
  REQUIRE(rvq.ema_counts() == gea::Vector<float>::Ones(16));
  REQUIRE(rvq.ema_sums() == rvq.codebooks());

  gea::Rng rng(10);
  const Mat<float> z = rvq_test::normal<float>(40, 5, rng);
  gea::ResidualVQ lazy(o, 9);
  lazy.forward_train(z);  // initialises with the constructor's seed
  REQUIRE(lazy.initialized());
  REQUIRE(lazy.codebooks() == rvq.codebooks());

  gea::RvqOptions km = o;
  km.init = gea::CodebookInit::kmeans;
  gea::ResidualVQ auto_km(km, 11), manual(km);
  auto_km.forward_train(z);
  manual.init_kmeans(z, rvq_test::Seeded(11));
  REQUIRE(auto_km.codebooks() == manual.codebooks());
  REQUIRE(auto_km.ema_counts() == manual.ema_counts());
  gea::ResidualVQ later(km, 11);  // loaded codebooks are not overwritten
  later.codebooks().setOnes();
  later.set_initialized(true);
  later.forward_train(z);
  REQUIRE(later.codebooks().isOnes(0));
}

TEST_CASE("training calls reject bad input and misuse", "[rvq][errors]") {
  auto rvq = rvq_test::random_rvq<float>(rvq_test::options(2, 8, 4), 1);
  GEA_REQUIRE_THROWS(rvq.backward(Mat<float>::Zero(2, 4)), gea::logic_error,
                     Catch::Contains("gea::ResidualVQ::backward()") && Catch::Contains("forward_train() first"));
  REQUIRE_THROWS_AS(rvq.update_codebooks(rvq_test::Seeded(0)), gea::logic_error);
  REQUIRE_THROWS_AS(rvq.last_codes(), gea::logic_error);
  REQUIRE_THROWS_AS(rvq.commitment_loss(), gea::logic_error);
  REQUIRE_THROWS_AS(rvq.codebook_loss(), gea::logic_error);
  GEA_REQUIRE_THROWS(rvq.forward_train(Mat<float>::Zero(2, 3)), gea::shape_error,
                     Catch::Contains("gea::ResidualVQ::forward_train()") && Catch::Contains("4 columns"));
  GEA_REQUIRE_THROWS(rvq.forward_train(Mat<float>(0, 4)), gea::value_error, Catch::Contains("at least one row"));
  Mat<float> z = Mat<float>::Ones(3, 4);
  z(2, 0) = -INFINITY;
  REQUIRE_THROWS_AS(rvq.forward_train(z), gea::value_error);
  z(2, 0) = 1;
  rvq.forward_train(z);
  GEA_REQUIRE_THROWS(rvq.backward(Mat<float>::Zero(2, 4)), gea::shape_error, Catch::Contains("d_quantized must be 3 x 4"));
  Mat<float> dq = Mat<float>::Zero(3, 4);
  dq(0, 1) = NAN;
  REQUIRE_THROWS_AS(rvq.backward(dq), gea::value_error);
  dq(0, 1) = 0;
  GEA_REQUIRE_THROWS(rvq.backward(dq, -1.0), gea::value_error, Catch::Contains("commit_weight"));
  GEA_REQUIRE_THROWS(rvq.backward(dq, 1.0, NAN), gea::value_error, Catch::Contains("codebook_weight"));
  auto resized = rvq;
  resized.codebook_gradients().resize(1);
  GEA_REQUIRE_THROWS(resized.backward(dq), gea::shape_error, Catch::Contains("codebook gradients"));
  GEA_REQUIRE_THROWS(rvq.init_kmeans(Mat<float>(0, 4), rvq_test::Seeded(0)), gea::value_error,
                     Catch::Contains("gea::ResidualVQ::init_kmeans()"));
  GEA_REQUIRE_THROWS(rvq.init_kmeans(Mat<float>::Constant(3, 4, NAN), rvq_test::Seeded(0)), gea::value_error,
                     Catch::Contains("non-finite"));
  // Counts that cannot be smoothed (negative, from a bad checkpoint).
  rvq.ema_counts().setConstant(-10);
  GEA_REQUIRE_THROWS(rvq.update_codebooks(rvq_test::Seeded(0)), gea::value_error, Catch::Contains("EMA counts would sum to"));
  rvq.ema_counts().setOnes();  // nothing was applied: the update can still run
  REQUIRE(rvq.update_codebooks(rvq_test::Seeded(0)) == 0);
}

TEST_CASE("GEA-size quantiser: 2 x 512 x 1024 at batch 256", "[rvq][large]") {
  gea::RvqOptions o;  // GEA's sizes are the defaults
  REQUIRE(o.levels == 2);
  REQUIRE(o.codebook_size == 512);
  REQUIRE(o.dim == 1024);
  o.kmeans_iters = 3;
  o.dead_code_threshold = 1e-3;
  gea::ResidualVQ rvq(o, 0);
  gea::Rng rng(71);
  // Structured data: a sum of two random "codes" plus noise, like a trained encoder's output.
  const Mat<float> a = rvq_test::normal<float>(64, 1024, rng), b = rvq_test::normal<float>(64, 1024, rng, 0.3);
  auto sample = [&](Index n) {
    Mat<float> out(n, 1024);
    for (Index i = 0; i < n; ++i)
      out.row(i) = a.row(Index(rng.below(64))) + b.row(Index(rng.below(64))) +
                   rvq_test::normal<float>(1, 1024, rng, 0.1);
    return out;
  };
  rvq.init_kmeans(sample(1024), rvq_test::Seeded(1));  // the first few batches
  const Mat<float> z = sample(256);
  const IndexMatrix codes = rvq.encode(z);
  const rvq_test::GreedyCheck check = rvq_test::check_greedy(rvq, Mat<float>(z.topRows(16)), codes.topRows(16), 1e-5);
  REQUIRE(check.clear >= check.decisions * 9 / 10);
  const Mat<float> zq = rvq.forward_train(z);
  REQUIRE(rvq.last_codes() == codes);
  REQUIRE(gea_test::rel_err(zq, rvq.decode(codes)) < 1e-5);
  REQUIRE(rvq.commitment_loss() ==
          Approx(((z - rvq.decode(codes, 1)).squaredNorm() + (z - zq).squaredNorm()) / (256.0 * 1024)).epsilon(1e-3));
  const Mat<float> dz = rvq.backward(Mat<float>::Ones(256, 1024));
  REQUIRE(dz.allFinite());
  rvq.update_codebooks(rvq_test::Seeded(2));
  REQUIRE(rvq.codebooks().allFinite());
  REQUIRE(rvq.level_stats()[0].usage > 0.05);
  REQUIRE(rvq.distinct_tuples() > 32);
}

TEST_CASE("set_codebooks validates, initialises and keeps what forward_train would draw", "[rvq][init]") {
  gea::RvqOptions o = rvq_test::options(2, 4, 3);
  gea::ResidualVQ rvq(o, 5);
  GEA_REQUIRE_THROWS(rvq.set_codebooks(gea::Vector<float>::Zero(23)), gea::shape_error,
                     Catch::Contains("gea::ResidualVQ::set_codebooks()") && Catch::Contains("24 values, got 23"));
  gea::Vector<float> books = gea::Vector<float>::LinSpaced(24, -1, 1);
  books(7) = NAN;
  GEA_REQUIRE_THROWS(rvq.set_codebooks(books), gea::value_error, Catch::Contains("codebooks"));
  REQUIRE_FALSE(rvq.initialized());
  books(7) = 0;
  rvq.set_codebooks(books);
  REQUIRE(rvq.initialized());
  REQUIRE(rvq.codebooks() == books);
  GEA_REQUIRE_THROWS(rvq.set_ema_state(gea::Vector<float>::Ones(7), gea::Vector<float>::Zero(24)), gea::shape_error,
                     Catch::Contains("gea::ResidualVQ::set_ema_state()"));
  REQUIRE_THROWS_AS(rvq.set_ema_state(-gea::Vector<float>::Ones(8), gea::Vector<float>::Zero(24)), gea::value_error);
  rvq.set_ema_state(gea::Vector<float>::Constant(8, 2), books);
  REQUIRE(rvq.ema_counts() == gea::Vector<float>::Constant(8, 2));

  // The owned Rng: its state, set on another quantiser, makes the same automatic init.
  o.init = gea::CodebookInit::random;
  gea::ResidualVQ a(o, 5), b(o, 6);
  b.set_rng_state(a.rng_state());
  gea::Rng rng(1);
  const Mat<float> z = rvq_test::normal<float>(10, 3, rng);
  a.forward_train(z);
  b.forward_train(z);
  REQUIRE(a.codebooks() == b.codebooks());
}

TEST_CASE("DeadCodes::keep applies the EMA update without restarting", "[rvq][ema][restart]") {
  gea::RvqOptions o = rvq_test::options(1, 8, 2);
  o.dead_code_threshold = 0.3;
  gea::ResidualVQ a(o, 1), b(o, 1);
  gea::Rng rng(3);
  const Mat<float> z = rvq_test::normal<float>(6, 2, rng);
  a.init_random(rvq_test::Seeded(2));
  b.init_random(rvq_test::Seeded(2));
  a.ema_counts().setZero();  // every code the batch leaves unused is dead
  b.ema_counts().setZero();
  a.forward_train(z);
  b.forward_train(z);
  gea::Vector<float> stats;
  a.batch_statistics(stats);
  gea::Rng ra(4), rb(4);
  REQUIRE(a.update_codebooks(stats, ra, gea::DeadCodes::keep) == 0);
  REQUIRE(b.update_codebooks(stats, rb, gea::DeadCodes::restart) > 0);
  REQUIRE(ra.next_u64() != rb.next_u64());  // only the restart drew
  REQUIRE(gea::to_string(gea::DeadCodes::keep) == std::string("keep"));
  REQUIRE(gea::from_string<gea::DeadCodes>("restart") == gea::DeadCodes::restart);
}
