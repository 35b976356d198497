// Visual-token pooling needs no OpenCV, so its tests live here with the other
// OpenCV-free half of the component.
#include <catch2/catch.hpp>

#include <gea/random.hpp>
#include <gea/io/safetensors.hpp>
#include <gea/vision/visual_tokens.hpp>
#include <gea_test.hpp>
#include <sstream>

using gea::BilinearTokenPool;
using gea::BilinearTokenPoolT;
using gea::Index;
using gea::RowMatrix;
using Catch::Contains;

namespace {

RowMatrix<float> random_tokens(Index rows, Index cols, std::uint64_t seed) {
  gea::Rng rng(seed);
  RowMatrix<float> m(rows, cols);
  for (Index i = 0; i < m.size(); ++i) m.data()[i] = float(rng.normal());
  return m;
}

double max_abs_diff(const RowMatrix<double>& a, const RowMatrix<double>& b) {
  REQUIRE(a.rows() == b.rows());
  REQUIRE(a.cols() == b.cols());
  return (a - b).cwiseAbs().maxCoeff();
}

}  // namespace

TEST_CASE("bilinear pooling matches torch's interpolate (align_corners=False)", "[gui][vision]") {
  const auto file = gea::SafetensorsFile::load(gea_test::data("vision_pool.safetensors"));
  const char* cases[] = {"siglip_27x27_to_14x14", "langr_27x27_to_4x8", "frames_27x27_to_14x14",
                         "nonsquare_12x20_to_5x7", "upsample_3x4_to_7x9", "same_5x6_to_5x6",
                         "one_row_1x9_to_1x4"};
  for (const char* name : cases) {
    INFO(name);
    std::istringstream sizes(file.metadata().at(name));
    Index frames = 0, H = 0, W = 0, h = 0, w = 0, C = 0;
    sizes >> frames >> H >> W >> h >> w >> C;
    REQUIRE(C > 0);
    const RowMatrix<float> in = file.matrix<float>(std::string(name) + ".in", frames * H * W, C);
    const RowMatrix<float> out32 = file.matrix<float>(std::string(name) + ".out32", frames * h * w, C);
    const RowMatrix<double> out64 = file.matrix<double>(std::string(name) + ".out64", frames * h * w, C);

    const BilinearTokenPool pool(H, W, h, w);
    REQUIRE(pool.in_tokens() == H * W);
    REQUIRE(pool.out_tokens() == h * w);
    const RowMatrix<float> got = pool(in);
    // torch rounds the ratio in / out to float for float tokens, as gea does,
    // so float results agree with torch's float results (both are about 2e-6
    // from the double results).
    REQUIRE(max_abs_diff(got.cast<double>(), out32.cast<double>()) < 1e-6);

    const RowMatrix<double> got64 = BilinearTokenPoolT<double>(H, W, h, w)(in.cast<double>());
    REQUIRE(max_abs_diff(got64, out64) < 1e-12);
  }
  // GEA's two settings: 196 and 32 tokens per image.
  REQUIRE(BilinearTokenPool(27, 27, 14, 14).out_tokens() == 196);
  REQUIRE(BilinearTokenPool(27, 27, 4, 8).out_tokens() == 32);
}

TEST_CASE("bilinear pooling: frames are independent, constants stay constant", "[gui][vision]") {
  const BilinearTokenPool pool(27, 27, 14, 14);
  const RowMatrix<float> a = random_tokens(729, 16, 1), b = random_tokens(729, 16, 2);
  RowMatrix<float> both(2 * 729, 16);
  both << a, b;
  const RowMatrix<float> pooled = pool(both);
  REQUIRE(pooled.rows() == 392);
  REQUIRE(pooled.topRows(196) == pool(a));
  REQUIRE(pooled.bottomRows(196) == pool(b));

  const RowMatrix<float> flat = RowMatrix<float>::Constant(729, 5, 2.5f);
  REQUIRE((pool(flat).array() - 2.5f).abs().maxCoeff() < 1e-6f);
  // The same sizes in and out are the identity.
  REQUIRE(BilinearTokenPool(27, 27, 27, 27)(a) == a);
}

TEST_CASE("bilinear pooling into existing storage, and from a strided block", "[gui][vision]") {
  const BilinearTokenPool pool(27, 27, 4, 8);
  const RowMatrix<float> big = random_tokens(729, 20, 3);
  RowMatrix<float> out(32, 12);
  pool.pool_into(big.leftCols(12), out);  // rows of the block are not contiguous with each other
  const RowMatrix<float> dense = big.leftCols(12);
  REQUIRE(out == pool(dense));
  REQUIRE(gea::resize_token_grid(dense, 27, 27, 4, 8) == out);

  RowMatrix<float> wrong(31, 12);
  GEA_REQUIRE_THROWS(pool.pool_into(dense, wrong), gea::shape_error,
                     Contains("gea::BilinearTokenPool::pool_into(): out must be 32 x 12, got 31 x 12"));
}

TEST_CASE("bilinear pooling rejects bad sizes", "[gui][vision]") {
  GEA_REQUIRE_THROWS(BilinearTokenPool(27, 0, 14, 14), gea::value_error,
                     Contains("gea::BilinearTokenPool: grid sizes must be positive, got 27 x 0 -> 14 x 14"));
  GEA_REQUIRE_THROWS(BilinearTokenPool(27, 27, 14, -1), gea::value_error, Contains("grid sizes must be positive"));
  const BilinearTokenPool pool(27, 27, 14, 14);
  GEA_REQUIRE_THROWS(pool(RowMatrix<float>::Zero(728, 4)), gea::shape_error,
                     Contains("gea::BilinearTokenPool::operator(): tokens must be (F*27*27) x C with C > 0, got 728 x 4"));
  GEA_REQUIRE_THROWS(pool(RowMatrix<float>::Zero(729, 0)), gea::shape_error, Contains("got 729 x 0"));
  // No frames at all is zero frames out.
  REQUIRE(pool(RowMatrix<float>::Zero(0, 4)).rows() == 0);
}

TEST_CASE("mean pooling of visual tokens, with and without a mask", "[gui][vision]") {
  const RowMatrix<float> t = random_tokens(2 * 196, 7, 4);
  const RowMatrix<float> m = gea::mean_pool_tokens(t, 196);
  REQUIRE(m.rows() == 2);
  REQUIRE(m.cols() == 7);
  for (Index i = 0; i < 2; ++i)
    for (Index c = 0; c < 7; ++c) {
      double s = 0;
      for (Index r = 0; r < 196; ++r) s += t(i * 196 + r, c);
      REQUIRE(m(i, c) == Approx(s / 196).margin(1e-6));
    }

  // A mask keeps the first 10 tokens of item 0 and every odd token of item 1.
  RowMatrix<float> mask = RowMatrix<float>::Zero(2, 196);
  mask.row(0).head(10).setOnes();
  for (Index r = 1; r < 196; r += 2) mask(1, r) = 1;
  const RowMatrix<float> mm = gea::mean_pool_tokens(t, 196, mask);
  REQUIRE(mm.row(0).isApprox(t.topRows(10).colwise().mean(), 1e-6f));
  RowMatrix<float> odd(98, 7);
  for (Index k = 0; k < 98; ++k) odd.row(k) = t.row(196 + 2 * k + 1);
  REQUIRE(mm.row(1).isApprox(odd.colwise().mean(), 1e-6f));

  // A bool mask of all true is the plain mean.
  const Eigen::Matrix<bool, Eigen::Dynamic, Eigen::Dynamic> all =
      Eigen::Matrix<bool, Eigen::Dynamic, Eigen::Dynamic>::Constant(2, 196, true);
  REQUIRE(gea::mean_pool_tokens(t, 196, all).isApprox(m, 1e-6f));
  // Double precision works the same way.
  REQUIRE(gea::mean_pool_tokens(t.cast<double>(), 196).cast<float>().isApprox(m, 1e-6f));
}

TEST_CASE("mean pooling rejects bad shapes and masks", "[gui][vision]") {
  const RowMatrix<float> t = random_tokens(10, 3, 5);
  GEA_REQUIRE_THROWS(gea::mean_pool_tokens(t, 4), gea::shape_error,
                     Contains("gea::mean_pool_tokens(): tokens must be (N*T) x C with T = 4 > 0 and N > 0, got 10 x 3"));
  GEA_REQUIRE_THROWS(gea::mean_pool_tokens(t, 0), gea::shape_error, Contains("T = 0"));
  GEA_REQUIRE_THROWS(gea::mean_pool_tokens(RowMatrix<float>(0, 3), 5), gea::shape_error, Contains("got 0 x 3"));
  GEA_REQUIRE_THROWS(gea::mean_pool_tokens(t, 5, RowMatrix<float>::Ones(2, 4)), gea::shape_error,
                     Contains("mask must be 2 x 5, got 2 x 4"));
  RowMatrix<float> half = RowMatrix<float>::Ones(2, 5);
  half(1, 3) = 0.5f;
  GEA_REQUIRE_THROWS(gea::mean_pool_tokens(t, 5, half), gea::value_error,
                     Contains("mask must hold 0 or 1, got 0.5 at item 1, token 3"));
  RowMatrix<float> none = RowMatrix<float>::Ones(2, 5);
  none.row(0).setZero();
  GEA_REQUIRE_THROWS(gea::mean_pool_tokens(t, 5, none), gea::value_error,
                     Contains("item 0 has no unmasked token"));
}
