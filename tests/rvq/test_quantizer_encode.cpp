#include "rvq_test.hpp"

#include <gea/io/safetensors.hpp>
#include <gea/threads.hpp>

#include <cstring>

using gea::Index;
using gea::IndexMatrix;
using rvq_test::Mat;

namespace {


template <class S>
void check_greedy_sizes(double tol) {
  const gea::RvqOptions o = rvq_test::options(3, 37, 19);
  auto rvq = rvq_test::random_rvq<S>(o, 7);
  gea::Rng rng(8);
  rvq_test::GreedyCheck total;
  // Both distance paths: code by code up to small_batch_rows rows, GEMM above.
  for (Index n : {Index(1), Index(5), gea::ResidualVQT<S>::small_batch_rows,
                  gea::ResidualVQT<S>::small_batch_rows + 1, Index(40), Index(130)}) {
    INFO("batch " << n);
    const Mat<S> z = rvq_test::normal<S>(n, o.dim, rng);
    const IndexMatrix codes = rvq.encode(z);
    REQUIRE(codes.rows() == n);
    REQUIRE(codes.cols() == 3);
    const rvq_test::GreedyCheck c = rvq_test::check_greedy(rvq, z, codes, tol);
    total.decisions += c.decisions;
    total.clear += c.clear;
    // A sample's codes do not depend on the batch around it (away from near-ties).
    const IndexMatrix alone = rvq.encode(z.row(n / 2));
    rvq_test::check_greedy(rvq, Mat<S>(z.row(n / 2)), alone, tol);
  }
  // The margin test decided almost every choice, so the check has teeth.
  REQUIRE(total.clear >= total.decisions * 95 / 100);
}

}  // namespace

TEST_CASE("greedy encode equals a brute-force nearest search", "[rvq][encode]") {
  SECTION("double") { check_greedy_sizes<double>(1e-12); }
  SECTION("float") { check_greedy_sizes<float>(1e-5); }
}

TEST_CASE("greedy encode breaks ties to the lowest index", "[rvq][encode]") {
  // Small integers: every distance is exact in float, so the ties are real.
  gea::ResidualVQ rvq(rvq_test::options(2, 4, 2));
  rvq.codebook(0) << 1, 0, 0, 1, -1, 0, 1, 0;  // code 3 duplicates code 0
  rvq.codebook(1) << 0, 0, 0, 0, 1, 1, 0, 0;   // codes 0, 1 and 3 coincide
  rvq.set_initialized(true);
  Mat<float> z(6, 2);
  z << 0, 0, 1, 0, 0.5f, 0.5f, -0.5f, 0.5f, 0, -1, 2, 1;
  // Level 0: (0,0) is 1 from codes 0-3 -> 0; (1,0) is codes 0 and 3 -> 0;
  // (.5,.5) ties 0, 1, 3 -> 0; (-.5,.5) ties 1 and 2 -> 1; (0,-1) ties 0, 2, 3 -> 0;
  // (2,1) ties 0 and 3 -> 0. Level 1 sees (-1,0), (0,0), (-.5,.5), (-.5,-.5),
  // (-1,-1), where the zero codes 0, 1, 3 tie -> 0, and (1,1) -> 2.
  IndexMatrix expected(6, 2);
  expected << 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 2;
  SECTION("code by code (one row at a time)") {
    for (Index n = 0; n < 6; ++n) REQUIRE(rvq.encode(z.row(n)) == expected.row(n));
  }
  SECTION("by GEMM (a batch above small_batch_rows)") {
    Mat<float> big = z.replicate(4, 1);
    REQUIRE(big.rows() > gea::ResidualVQ::small_batch_rows);
    REQUIRE(rvq.encode(big) == expected.replicate(4, 1));
  }
  // Equal total errors keep the lower-ranked beam, then the lower code.
  SECTION("by beam search") { REQUIRE(rvq.encode(z, 3) == expected); }
}

TEST_CASE("decode sums the chosen codes, partially for the first levels", "[rvq][decode]") {
  const Index Q = 3, K = 6, D = 4, N = 9;
  const auto rvq = rvq_test::random_rvq<double>(rvq_test::options(Q, K, D), 3);
  gea::Rng rng(4);
  IndexMatrix codes(N, Q);
  for (Index i = 0; i < codes.size(); ++i) codes.data()[i] = std::int32_t(rng.below(K));
  for (Index levels : {0, 1, 2, 3}) {
    INFO("levels " << levels);
    Mat<double> manual = Mat<double>::Zero(N, D);
    for (Index n = 0; n < N; ++n)
      for (Index q = 0; q < levels; ++q) manual.row(n) += rvq.codebook(q).row(codes(n, q));
    REQUIRE(rvq.decode(codes, levels) == manual);
    REQUIRE(rvq.decode(codes.leftCols(levels), levels) == manual);  // only the levels used
    Mat<double> wide = Mat<double>::Constant(N, D + 3, 7.0);
    rvq.decode_into(codes, wide.leftCols(D), levels);
    REQUIRE(wide.leftCols(D) == manual);
    REQUIRE((wide.rightCols(3).array() == 7.0).all());
  }
  REQUIRE(rvq.decode(codes) == rvq.decode(codes, Q));
  REQUIRE(rvq.decode(IndexMatrix(0, Q)).rows() == 0);
}

TEST_CASE("a batch decode cut over the pool gives the one-thread bits", "[rvq][decode]") {
  // 600 x 2 x 512 added values: above two slices' worth, so two threads split the rows.
  const Index Q = 2, K = 16, D = 512, N = 600;
  const auto rvq = rvq_test::random_rvq<float>(rvq_test::options(Q, K, D), 5);
  gea::Rng rng(6);
  IndexMatrix codes(N, Q);
  for (Index i = 0; i < codes.size(); ++i) codes.data()[i] = std::int32_t(rng.below(K));
  const int before = gea::num_threads();
  gea::set_num_threads(1);
  const Mat<float> one = rvq.decode(codes);
  gea::set_num_threads(2);
  const Mat<float> two = rvq.decode(codes);
  gea::set_num_threads(before);
  REQUIRE(std::memcmp(one.data(), two.data(), sizeof(float) * std::size_t(one.size())) == 0);
  for (Index n : {Index(0), N / 2, N - 1})
    REQUIRE(one.row(n) == rvq.codebook(0).row(codes(n, 0)) + rvq.codebook(1).row(codes(n, 1)));
}

TEST_CASE("encode then decode leaves exactly the quantisation error", "[rvq][decode]") {
  const Index Q = 2, K = 16, D = 8, N = 50;
  auto rvq = rvq_test::random_rvq<double>(rvq_test::options(Q, K, D), 5);
  gea::Rng rng(6);
  const Mat<double> z = rvq_test::normal<double>(N, D, rng);
  const Mat<double> quantized = rvq.forward_train(z);
  const IndexMatrix codes = rvq.encode(z);
  REQUIRE(codes == rvq.last_codes());
  REQUIRE(gea_test::rel_err(quantized, rvq.decode(codes)) < 1e-14);
  // With beta = 1 the commitment loss is sum_q ||r_{q+1}||^2 / (N D), where
  // r_{q+1} = z - decode(first q + 1 levels): the error left after each level.
  double left = 0.0;
  for (Index q = 1; q <= Q; ++q) left += (z - rvq.decode(codes, q)).squaredNorm();
  REQUIRE(rvq.commitment_loss() == Approx(left / double(N * D)).epsilon(1e-12));
  // And the whole code's error is below the first level's alone.
  REQUIRE((z - rvq.decode(codes)).squaredNorm() < (z - rvq.decode(codes, 1)).squaredNorm());
}

TEST_CASE("options and names are validated", "[rvq][errors]") {
  REQUIRE(gea::from_string<gea::CodebookUpdate>("ema") == gea::CodebookUpdate::ema);
  REQUIRE(gea::from_string<gea::CodebookUpdate>(gea::to_string(gea::CodebookUpdate::gradient)) ==
          gea::CodebookUpdate::gradient);
  REQUIRE(gea::from_string<gea::CodebookInit>("kmeans") == gea::CodebookInit::kmeans);
  REQUIRE(gea::from_string<gea::CodebookInit>(gea::to_string(gea::CodebookInit::random)) ==
          gea::CodebookInit::random);
  GEA_REQUIRE_THROWS(gea::from_string<gea::CodebookUpdate>("adam"), gea::value_error,
                     Catch::Contains("gea::from_string<gea::CodebookUpdate>(): 'adam' is not one of ema, gradient"));
  GEA_REQUIRE_THROWS(gea::from_string<gea::CodebookInit>("zeros"), gea::value_error,
                     Catch::Contains("gea::from_string<gea::CodebookInit>(): 'zeros' is not one of kmeans, random"));

  const gea::RvqOptions good = rvq_test::options(2, 8, 4);
  REQUIRE_NOTHROW(good.validate());
  auto rejects = [&](auto change, const char* field) {
    gea::RvqOptions o = good;
    change(o);
    INFO(field);
    GEA_REQUIRE_THROWS(gea::ResidualVQ(o), gea::value_error,
                       Catch::Contains("gea::RvqOptions::validate(): ") && Catch::Contains(field));
  };
  rejects([](gea::RvqOptions& o) { o.levels = 0; }, "levels");
  rejects([](gea::RvqOptions& o) { o.codebook_size = 0; }, "codebook_size");
  rejects([](gea::RvqOptions& o) { o.codebook_size = Index(1) << 31; }, "codebook_size");
  rejects([](gea::RvqOptions& o) { o.dim = -1; }, "dim");
  rejects([](gea::RvqOptions& o) { o.beta = -0.5; }, "beta");
  rejects([](gea::RvqOptions& o) { o.beta = NAN; }, "beta");
  rejects([](gea::RvqOptions& o) { o.ema_decay = 1.0; }, "ema_decay");
  rejects([](gea::RvqOptions& o) { o.ema_eps = 0.0; }, "ema_eps");
  rejects([](gea::RvqOptions& o) { o.dead_code_threshold = INFINITY; }, "dead_code_threshold");
  rejects([](gea::RvqOptions& o) { o.kmeans_iters = -1; }, "kmeans_iters");
  rejects([](gea::RvqOptions& o) { o.update = static_cast<gea::CodebookUpdate>(7); }, "update");
  rejects([](gea::RvqOptions& o) { o.init = static_cast<gea::CodebookInit>(7); }, "init");
}

TEST_CASE("encode and decode reject bad input", "[rvq][errors]") {
  const gea::RvqOptions o = rvq_test::options(2, 8, 4);
  gea::ResidualVQ fresh(o);
  GEA_REQUIRE_THROWS(fresh.encode(Mat<float>::Zero(2, 4)), gea::logic_error,
                     Catch::Contains("gea::ResidualVQ::encode()") && Catch::Contains("not initialised"));
  GEA_REQUIRE_THROWS(fresh.decode(IndexMatrix::Zero(2, 2)), gea::logic_error,
                     Catch::Contains("gea::ResidualVQ::decode()"));

  auto rvq = rvq_test::random_rvq<float>(o, 1);
  GEA_REQUIRE_THROWS(rvq.encode(Mat<float>::Zero(2, 5)), gea::shape_error,
                     Catch::Contains("gea::ResidualVQ::encode()") && Catch::Contains("4 columns"));
  Mat<float> z = Mat<float>::Zero(3, 4);
  z(1, 2) = NAN;
  GEA_REQUIRE_THROWS(rvq.encode(z), gea::value_error,
                     Catch::Contains("gea::ResidualVQ::encode()") && Catch::Contains("row 1, column 2"));
  z(1, 2) = INFINITY;
  REQUIRE_THROWS_AS(rvq.encode(z), gea::value_error);
  z(1, 2) = 0;
  GEA_REQUIRE_THROWS(rvq.encode(z, 0), gea::value_error, Catch::Contains("beam must be >= 1, got 0"));
  IndexMatrix codes(2, 2);
  gea::ResidualVQ::Workspace ws;
  GEA_REQUIRE_THROWS(rvq.encode_into(z, codes, ws), gea::shape_error,
                     Catch::Contains("gea::ResidualVQ::encode_into()") && Catch::Contains("codes must be 3 x 2"));
  REQUIRE(rvq.encode(Mat<float>(0, 4)).rows() == 0);

  // Codes out of range, wrong shapes, bad level counts.
  IndexMatrix bad = IndexMatrix::Zero(3, 2);
  bad(1, 1) = 8;
  GEA_REQUIRE_THROWS(rvq.decode(bad), gea::value_error,
                     Catch::Contains("gea::ResidualVQ::decode()") &&
                         Catch::Contains("code 8 at row 1, level 1 is outside [0, 8)"));
  bad(1, 1) = -1;
  REQUIRE_THROWS_AS(rvq.decode(bad), gea::value_error);
  REQUIRE_NOTHROW(rvq.decode(bad, 1));  // level 1 is not read
  GEA_REQUIRE_THROWS(rvq.decode(IndexMatrix::Zero(3, 3)), gea::shape_error,
                     Catch::Contains("codes must have 2 columns"));
  GEA_REQUIRE_THROWS(rvq.decode(IndexMatrix::Zero(3, 1)), gea::shape_error, Catch::Contains("2 columns"));
  GEA_REQUIRE_THROWS(rvq.decode(IndexMatrix::Zero(3, 2), 3), gea::value_error,
                     Catch::Contains("levels must be -1 (all) or in [0, 2], got 3"));
  REQUIRE_THROWS_AS(rvq.decode(IndexMatrix::Zero(3, 2), -2), gea::value_error);
  Mat<float> out(3, 5);
  GEA_REQUIRE_THROWS(rvq.decode_into(IndexMatrix::Zero(3, 2), out), gea::shape_error,
                     Catch::Contains("gea::ResidualVQ::decode_into()") && Catch::Contains("output must be 3 x 4"));
  GEA_REQUIRE_THROWS(rvq.codebook(2), gea::value_error, Catch::Contains("level 2 is outside [0, 2)"));

  // Codebooks that cannot give distances: non-finite, or so large they overflow.
  auto broken = rvq;
  broken.codebook(1)(5, 0) = NAN;
  GEA_REQUIRE_THROWS(broken.encode(z), gea::value_error, Catch::Contains("code 5 of level 1 is not finite"));
  broken = rvq;
  broken.codebook(0).row(3).setConstant(1e20f);
  REQUIRE_THROWS_AS(broken.encode(z), gea::value_error);
  broken = rvq;
  broken.codebook(0).setConstant(1e18f);
  GEA_REQUIRE_THROWS(broken.encode(Mat<float>::Constant(20, 4, -1e20f)), gea::value_error,
                     Catch::Contains("overflowed"));

  // The buffers are public: a caller who resizes one gets an error, not a stray read.
  broken = rvq;
  broken.codebooks().resize(10);
  GEA_REQUIRE_THROWS(broken.encode(z), gea::shape_error,
                     Catch::Contains("codebooks must hold Q*K*D = 64 values, got 10"));
  broken = rvq;
  broken.ema_counts().resize(3);
  GEA_REQUIRE_THROWS(broken.decode(IndexMatrix::Zero(1, 2)), gea::shape_error, Catch::Contains("EMA counts"));
}
