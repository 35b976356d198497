#include <catch2/catch.hpp>

#include <gea/nn/mlp.hpp>
#include <gea/rl/popart.hpp>
#include <gea/io/safetensors.hpp>

#include <string>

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

TEST_CASE("PopArt reads a T x E matrix in t * E + e order and takes it in update()", "[ppo][popart]") {
  gea::PopArtT<double> popart;
  popart.update_statistics(gea::Vector<double>::LinSpaced(4, 1.0, 4.0));  // mean 2.5
  M<double> returns(2, 3);  // T = 2, E = 3
  returns << 1, 2, 3, 4, 5, 6;
  const gea::Vector<double> n = popart.normalize(returns);
  const gea::Vector<double> d = popart.denormalize(returns);
  for (gea::Index t = 0; t < 2; ++t)
    for (gea::Index e = 0; e < 3; ++e) {
      REQUIRE(n(t * 3 + e) == Approx((returns(t, e) - popart.mean()) / popart.stddev()));
      REQUIRE(d(t * 3 + e) == Approx(returns(t, e) * popart.stddev() + popart.mean()));
    }
  // The matrix counts all of its entries, as the same numbers in a vector.
  gea::PopArtT<double> a, b;
  a.update_statistics(returns);
  b.update_statistics(Eigen::Map<const gea::Vector<double>>(returns.data(), 6));
  REQUIRE(a.count() == 6);
  REQUIRE(a.mean() == b.mean());
  REQUIRE(a.stddev() == b.stddev());
  gea::MlpT<double> value({3, 8, 1}, gea::Activation::tanh, 2);
  M<double> x = M<double>::Random(5, 3);
  const gea::Vector<double> before = a.denormalize(value.forward(x));
  a.update(returns * 3.0, value);
  REQUIRE(a.count() == 12);
  REQUIRE(gea_test::rel_err(a.denormalize(value.forward(x)), before) < 1e-12);
  M<double> bad = returns;
  bad(1, 2) = INFINITY;
  REQUIRE_THROWS_WITH(a.update_statistics(bad), Catch::Contains("flat index 5"));
  REQUIRE_THROWS_AS(a.normalize(bad), gea::value_error);
  REQUIRE_THROWS_AS(a.denormalize(bad), gea::value_error);
}

TEST_CASE("PopArt converts old values normalised before an update into the current units", "[ppo][popart]") {
  gea::MlpT<double> value({3, 8, 1}, gea::Activation::tanh, 5);
  gea::PopArtT<double> popart;
  popart.update_statistics(gea::Vector<double>::LinSpaced(5, -2.0, 7.0));
  M<double> x = M<double>::Random(6, 3);
  const gea::RowMatrix<double> old_values = value.forward(x);  // recorded at rollout
  const gea::PopArtStats recorded = popart.stats();             // with the units they are in
  gea::Vector<double> returns(6);
  returns << 30, -10, 12, 50, 8, 0;
  popart.update(returns, value);
  const gea::RowMatrix<double> now = value.forward(x);  // the rescaled head on the same inputs
  const gea::Vector<double> carried = popart.renormalize(old_values, recorded);
  REQUIRE(gea_test::rel_err(carried, gea::Vector<double>(now.col(0))) < 1e-12);
  // Without the conversion the old values are in other units.
  REQUIRE(gea_test::rel_err(gea::Vector<double>(old_values.col(0)), gea::Vector<double>(now.col(0))) > 0.1);
  REQUIRE(popart.previous_stddev() != popart.stddev());
  // Values in the current units come back as they are.
  REQUIRE(gea_test::rel_err(popart.renormalize(now, popart.stats()), gea::Vector<double>(now.col(0))) < 1e-15);
  GEA_REQUIRE_THROWS(popart.renormalize(now, gea::PopArtStats{0.0, 0.0}), gea::value_error,
                     Catch::Contains("gea::PopArt::renormalize(): the recorded statistics need"));
}

// Two updates between the rollout and its loss: converting from the last
// update's previous statistics would leave the values in stale units; the
// recorded statistics convert them exactly.
TEST_CASE("PopArt renormalises old values across two updates", "[ppo][popart]") {
  gea::MlpT<double> value({3, 8, 1}, gea::Activation::tanh, 7);
  gea::PopArtT<double> popart;
  popart.update_statistics(gea::Vector<double>::LinSpaced(5, -2.0, 7.0));
  const M<double> x = M<double>::Random(6, 3);
  const gea::RowMatrix<double> old_values = value.forward(x);
  const gea::PopArtStats recorded = popart.stats();
  popart.update(gea::Vector<double>::LinSpaced(6, 10.0, 60.0), value);
  popart.update(gea::Vector<double>::LinSpaced(6, -40.0, 5.0), value);
  const gea::RowMatrix<double> now = value.forward(x);
  REQUIRE(gea_test::rel_err(popart.renormalize(old_values, recorded), gea::Vector<double>(now.col(0))) < 1e-12);
  // The last update's previous statistics alone get it wrong.
  const gea::PopArtStats last{popart.previous_mean(), popart.previous_stddev()};
  REQUIRE(gea_test::rel_err(popart.renormalize(old_values, last), gea::Vector<double>(now.col(0))) > 0.01);
}

TEST_CASE("PopArtOptions::validate() names the field", "[ppo][popart][errors]") {
  gea::PopArtOptions o;
  REQUIRE_NOTHROW(o.validate());
  o.beta = 1.5;
  GEA_REQUIRE_THROWS(gea::PopArt(o).count(), gea::value_error,
                     Catch::Contains("gea::PopArtOptions::validate(): beta must be in [0, 1], got 1.5"));
  o = {};
  o.min_std = 0;
  GEA_REQUIRE_THROWS(o.validate(), gea::value_error, Catch::Contains("min_std must be finite and > 0, got 0"));
  o = {};
  o.max_std = 1e-5;
  GEA_REQUIRE_THROWS(o.validate(), gea::value_error, Catch::Contains("max_std must be finite and >= min_std"));
}

TEST_CASE("PopArt statistics, rescaled layer and preserved outputs match a PyTorch PopArt", "[ppo][popart][golden]") {
  const auto f = gea::SafetensorsFile::load(gea_test::data("popart.safetensors"));
  const M<double> h = f.matrix<double>("hidden");
  for (const auto& [tag, beta] : {std::pair<std::string, double>{"exact", 0.0}, {"ema", 0.3}}) {
    INFO("case " << tag);
    gea::PopArtT<double> popart({beta});
    M<double> w = f.matrix<double>("weight");
    gea::Vector<double> b = f.vector<double>("bias");
    auto unnormalised = [&] {
      M<double> y = h * w.transpose();
      y.rowwise() += b.transpose();
      return popart.denormalize(y);
    };
    CHECK(gea_test::rel_err(unnormalised(), f.vector<double>(tag + ".out0")) < 1e-14);
    for (int k = 1; k <= 2; ++k) {
      const std::string s = std::to_string(k);
      const M<double> returns = f.matrix<double>("returns" + s);  // T x E
      popart.update(returns, w, b);
      const auto stats = f.vector<double>(tag + ".stats" + s);
      CHECK(popart.mean() == Approx(stats(0)).epsilon(1e-13));
      CHECK(popart.stddev() == Approx(stats(1)).epsilon(1e-13));
      CHECK(gea_test::rel_err(w, f.matrix<double>(tag + ".weight" + s)) < 1e-13);
      CHECK(gea_test::rel_err(b, f.vector<double>(tag + ".bias" + s)) < 1e-13);
      CHECK(gea_test::rel_err(unnormalised(), f.vector<double>(tag + ".out" + s)) < 1e-13);
      CHECK(gea_test::rel_err(unnormalised(), f.vector<double>(tag + ".out0")) < 1e-13);  // preserved
      CHECK(gea_test::rel_err(popart.normalize(returns), f.vector<double>(tag + ".targets" + s)) < 1e-13);
    }
  }
}
