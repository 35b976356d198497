#include <catch2/catch.hpp>

#include <gea/mlp.hpp>
#include <gea/rl/popart.hpp>

#include "gea_test.hpp"

namespace {

template <class S>
using M = gea::RowMatrix<S>;

}  // namespace

TEST_CASE("PopArt keeps unnormalised predictions when its statistics move", "[ppo][popart]") {
  gea::Mlp value({3, 16, 1}, gea::Activation::tanh, 4);
  gea::PopArt popart;
  M<float> x = M<float>::Random(8, 3);
  gea::Vector<float> g1(6), g2(4);
  g1 << 10, 12, 9, 11, 30, 8;
  g2 << -5, 40, 3, 7;
  const gea::Vector<float> before = popart.denormalize(value.forward(x));
  popart.update(g1, value);
  REQUIRE(gea_test::rel_err(popart.denormalize(value.forward(x)), before) < 1e-5);
  popart.update(g2, value);
  REQUIRE(gea_test::rel_err(popart.denormalize(value.forward(x)), before) < 1e-5);
  // beta = 0: the exact mean and (population) std of all returns seen.
  Eigen::ArrayXd all(10);
  all << 10, 12, 9, 11, 30, 8, -5, 40, 3, 7;
  REQUIRE(popart.count() == 10);
  REQUIRE(popart.mean() == Approx(all.mean()));
  REQUIRE(popart.stddev() == Approx(std::sqrt((all - all.mean()).square().mean())));
  REQUIRE(popart.normalize(g2)(1) == Approx((40 - all.mean()) / popart.stddev()).epsilon(1e-5));
  // An exponential moving average with beta.
  gea::PopArtT<double> ema({0.5});
  ema.update_statistics(gea::Vector<double>::Constant(3, 4.0));
  REQUIRE(ema.mean() == Approx(2.0));  // 0.5 * 0 + 0.5 * 4
  REQUIRE(ema.stddev() == Approx(std::sqrt(0.5 * 1 + 0.5 * 16 - 4.0)));
  REQUIRE_THROWS_AS(popart.update_statistics(gea::Vector<float>()), gea::shape_error);
  REQUIRE_THROWS_AS(popart.update_statistics(gea::Vector<float>::Constant(2, NAN)), gea::value_error);
  REQUIRE_THROWS_AS(gea::PopArt({2.0}), gea::value_error);
  REQUIRE_THROWS_AS(gea::PopArt({0.0, 0.0}), gea::value_error);
}
