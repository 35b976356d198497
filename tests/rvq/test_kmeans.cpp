// gea/rvq/kmeans.hpp, through ResidualVQ::init_kmeans().
#include "rvq_test.hpp"

using gea::Index;
using gea::IndexMatrix;
using rvq_test::Mat;

TEST_CASE("k-means init finds clusters level by level", "[rvq][init]") {
  gea::Rng rng(61);
  const Mat<double> coarse = (Mat<double>(4, 3) << 0, 0, 0, 10, 0, 0, 0, 10, 0, 0, 0, 10).finished();
  const Mat<double> fine = (Mat<double>(4, 3) << 1, 0, 0, -1, 0, 0, 0, 1, 0, 0, -1, 0).finished();
  const Index N = 400;
  Mat<double> z(N, 3);
  for (Index n = 0; n < N; ++n)
    z.row(n) = coarse.row(n % 4) + fine.row((n / 4) % 4) + rvq_test::normal<double>(1, 3, rng, 0.05);

  SECTION("one level: a code per cluster, EMA state consistent") {
    gea::RvqOptions o = rvq_test::options(1, 4, 3);
    gea::ResidualVQD rvq(o);
    rvq.init_kmeans(z, rvq_test::Seeded(1));
    REQUIRE(rvq.initialized());
    for (Index i = 0; i < 4; ++i) {  // each cluster mean (coarse + mean of fine) has one code
      const Eigen::RowVector3d mean = coarse.row(i);
      Index hits = 0;
      for (Index k = 0; k < 4; ++k) hits += (rvq.codebook(0).row(k) - mean).norm() < 0.05 ? 1 : 0;
      REQUIRE(hits == 1);
    }
    REQUIRE(rvq.ema_counts() == gea::Vector<double>::Constant(4, 100.0));
    for (Index k = 0; k < 4; ++k) {
      const double smoothed = (100.0 + o.ema_eps) / (400.0 + 4 * o.ema_eps) * 400.0;
      REQUIRE(gea_test::rel_err(Eigen::Map<const Mat<double>>(rvq.ema_sums().data() + 3 * k, 1, 3) / smoothed,
                                rvq.codebook(0).row(k)) < 1e-14);
    }
  }
  SECTION("two levels: the second clusters the first's residuals") {
    gea::ResidualVQD rvq(rvq_test::options(2, 4, 3));
    rvq.init_kmeans(z, rvq_test::Seeded(2));
    const IndexMatrix codes = rvq.encode(z);
    const double one = (z - rvq.decode(codes, 1)).squaredNorm(), two = (z - rvq.decode(codes)).squaredNorm();
    REQUIRE(two < 0.02 * one);
    REQUIRE(two / double(N) < 4 * 3 * 0.05 * 0.05);  // down to the noise
    REQUIRE(rvq.ema_counts().tail(4).sum() == 400.0);
  }
  SECTION("zero Lloyd iterations keep the k-means++ seeds, which are data points") {
    gea::RvqOptions o = rvq_test::options(1, 4, 3);
    o.kmeans_iters = 0;
    gea::ResidualVQD rvq(o);
    rvq.init_kmeans(z, rvq_test::Seeded(3));
    for (Index k = 0; k < 4; ++k) {
      bool found = false;
      for (Index n = 0; n < N && !found; ++n) found = rvq.codebook(0).row(k) == z.row(n);
      REQUIRE(found);
    }
  }
  SECTION("fewer points than codes: the rest are jittered copies, all distinct") {
    gea::ResidualVQD rvq(rvq_test::options(1, 16, 3));
    const Mat<double> few = z.topRows(5);
    rvq.init_kmeans(few, rvq_test::Seeded(4));
    REQUIRE(rvq.codebooks().allFinite());
    for (Index a = 0; a < 16; ++a)
      for (Index b = a + 1; b < 16; ++b) REQUIRE(rvq.codebook(0).row(a) != rvq.codebook(0).row(b));
    REQUIRE((few - rvq.decode(rvq.encode(few))).squaredNorm() == 0.0);  // every point is a code
    gea::ResidualVQD again(rvq_test::options(1, 16, 3)), other(rvq_test::options(1, 16, 3));
    again.init_kmeans(few, rvq_test::Seeded(4));
    other.init_kmeans(few, rvq_test::Seeded(5));
    REQUIRE(again.codebooks() == rvq.codebooks());
    REQUIRE(other.codebooks() != rvq.codebooks());
  }
}

TEST_CASE("kmeans_plus_plus is init_kmeans' seeding and picks each distinct point once", "[rvq][init]") {
  gea::Rng data(21);
  const Mat<double> x = rvq_test::normal<double>(6, 3, data);
  Mat<double> centres(6, 3);
  gea::Rng rng(4);
  gea::kmeans_plus_plus<double>(x, centres, rng);
  // Six distinct points, six centres: a point already chosen has weight 0.
  std::vector<int> picked(6, 0);
  for (Index k = 0; k < 6; ++k)
    for (Index i = 0; i < 6; ++i)
      if (centres.row(k) == x.row(i)) ++picked[std::size_t(i)];
  REQUIRE(picked == std::vector<int>(6, 1));
  // With no Lloyd iteration, level 0 of init_kmeans is exactly this seeding.
  gea::RvqOptions o = rvq_test::options(1, 6, 3);
  o.kmeans_iters = 0;
  gea::ResidualVQD rvq(o);
  rvq.init_kmeans(x, rvq_test::Seeded(4));
  REQUIRE(Mat<double>(rvq.codebook(0)) == centres);
}

TEST_CASE("lloyd_update moves each centre to its cluster's mean and keeps empty ones", "[rvq][init]") {
  Mat<double> x(4, 2), centres(3, 2), sums;
  x << 0, 0, 2, 0, 10, 10, 12, 14;
  centres << 1, 1, 5, 5, -7, 3;
  const std::vector<std::int32_t> assign{0, 0, 1, 1};
  gea::lloyd_update<double>(x, assign, centres, sums);
  Mat<double> expected(3, 2);
  expected << 1, 0, 11, 12, -7, 3;
  REQUIRE(centres == expected);
}
