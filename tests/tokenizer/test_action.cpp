#include <catch2/catch.hpp>

#include <gea/tokenizer/action.hpp>

#include "gea_test.hpp"

TEST_CASE("pad_actions and truncate_actions", "[action]") {
  gea::RowMatrix<float> a(2, 4);
  a << 1, 2, 3, 4, 5, 6, 7, 8;
  const auto p = gea::pad_actions(a);
  REQUIRE(p.rows() == 2);
  REQUIRE(p.cols() == 21);
  REQUIRE(p.leftCols(4) == a);
  REQUIRE(p.rightCols(17).isZero());
  REQUIRE(gea::truncate_actions(p, 4) == a);
  REQUIRE(gea::pad_actions(a, 4) == a);
  GEA_REQUIRE_THROWS(gea::pad_actions(gea::RowMatrix<float>::Zero(1, 22)), gea::shape_error,
                     Catch::Contains("22 dims"));
  REQUIRE_THROWS_AS(gea::truncate_actions(p, 22), gea::shape_error);
  REQUIRE_THROWS_AS(gea::truncate_actions(p, -1), gea::shape_error);
}

TEST_CASE("min-max normalisation maps the bounds to [-1, 1] and back", "[action]") {
  gea::Vector<double> lo(3), hi(3);
  lo << -2, 0, 5;
  hi << 2, 10, 5;  // the last dim is constant
  const auto n = gea::Normalizer::min_max(lo, hi);
  gea::RowMatrix<double> x(3, 3);
  x << -2, 0, 5, 2, 10, 5, 0, 2.5, 5;
  const auto y = n.normalize(x);
  REQUIRE(y(0, 0) == -1.0);
  REQUIRE(y(1, 0) == 1.0);
  REQUIRE(y(2, 0) == 0.0);
  REQUIRE(y(2, 1) == Approx(-0.5));
  REQUIRE(y.col(2).isZero());  // constant dim -> 0
  REQUIRE(gea_test::rel_err(n.denormalize(y), x) < 1e-15);
}

TEST_CASE("values outside the range are clipped or extrapolated, as chosen", "[action]") {
  gea::Vector<double> lo(1), hi(1);
  lo << 0;
  hi << 1;
  gea::RowMatrix<double> x(2, 1);
  x << -1, 3;
  const auto clip = gea::Normalizer::min_max(lo, hi, gea::OutOfRange::clip);
  const auto ext = gea::Normalizer::min_max(lo, hi, gea::OutOfRange::extrapolate);
  const auto yc = clip.normalize(x);
  REQUIRE(yc(0, 0) == -1.0);
  REQUIRE(yc(1, 0) == 1.0);
  REQUIRE(clip.denormalize(yc)(1, 0) == 1.0);  // clipping loses what was outside
  const auto ye = ext.normalize(x);
  REQUIRE(ye(0, 0) == -3.0);
  REQUIRE(ye(1, 0) == 5.0);
  REQUIRE(ext.denormalize(ye) == x);
  // A decoder output beyond [-1, 1] is clipped back into the bounds on decode.
  gea::RowMatrix<double> wild(1, 1);
  wild << 1.7;
  REQUIRE(clip.denormalize(wild)(0, 0) == 1.0);
}

TEST_CASE("percentile fitting follows numpy's linear interpolation", "[action]") {
  gea::RowMatrix<double> data(101, 2);
  for (int i = 0; i <= 100; ++i) {
    data(i, 0) = i;          // 0..100: percentile p is p
    data(i, 1) = 100 - i;    // order does not matter
  }
  const auto n = gea::Normalizer::fit_min_max(data);
  REQUIRE(n.first()(0) == Approx(1.0));
  REQUIRE(n.second()(0) == Approx(99.0));
  REQUIRE(n.first()(1) == Approx(1.0));
  gea::RowMatrix<double> small(4, 1);
  small << 10, 0, 30, 20;
  // numpy.percentile([0, 10, 20, 30], 25) = 7.5
  gea::MinMaxFitOptions o;
  o.lo_pct = 25.0;
  o.hi_pct = 100.0;
  REQUIRE(gea::Normalizer::fit_min_max(small, o).first()(0) == Approx(7.5));
  o.lo_pct = 50.0;
  o.hi_pct = 10.0;
  REQUIRE_THROWS_AS(gea::Normalizer::fit_min_max(small, o), gea::value_error);
  REQUIRE_THROWS_AS(gea::Normalizer::fit_min_max(gea::RowMatrix<double>(0, 1)), gea::shape_error);
  small(0, 0) = std::nan("");
  REQUIRE_THROWS_AS(gea::Normalizer::fit_min_max(small), gea::value_error);
}

TEST_CASE("mean/std normalisation and passthrough dims", "[action]") {
  gea::RowMatrix<double> data(4, 2);
  data << 1, 1, 3, -1, 5, 1, 7, -1;
  auto n = gea::Normalizer::fit_mean_std(data);
  REQUIRE(n.first()(0) == Approx(4.0));
  REQUIRE(n.second()(0) == Approx(std::sqrt(5.0)));
  n.set_passthrough(1);
  const auto y = n.normalize(data);
  REQUIRE(y.col(1) == data.col(1));
  REQUIRE(std::abs(y.col(0).mean()) < 1e-12);
  REQUIRE(gea_test::rel_err(n.denormalize(y), data) < 1e-15);
  REQUIRE_THROWS_AS(n.set_passthrough(2), gea::value_error);
  REQUIRE_THROWS_AS(n.normalize(gea::RowMatrix<double>::Zero(1, 3)), gea::shape_error);
  gea::Vector<double> m(1), s(1);
  m << 0;
  s << -1;
  REQUIRE_THROWS_AS(gea::Normalizer::mean_std(m, s), gea::value_error);
}

TEST_CASE("the embodiment registry validates and names what it knows", "[action]") {
  gea::EmbodimentRegistry reg;
  reg.add({"meta_world", 4});
  reg.add({"calvin", 7});
  REQUIRE(reg.size() == 2);
  REQUIRE(reg.get("calvin").dim == 7);
  GEA_REQUIRE_THROWS(reg.get("franka"), gea::value_error,
                     Catch::Contains("'franka'") && Catch::Contains("calvin, meta_world"));
  REQUIRE_THROWS_AS(reg.add({"too_wide", 22}), gea::value_error);
  REQUIRE_THROWS_AS(reg.add({"", 3}), gea::value_error);
  REQUIRE_THROWS_AS(reg.add(gea::Embodiment{"mismatch", 3, gea::Normalizer::none(4)}), gea::shape_error);
}

TEST_CASE("a binary dim keeps both values through fitted min-max bounds", "[action]") {
  // A +-1 gripper closed in 0.5% of the rows, next to a continuous dim.
  gea::RowMatrix<double> data(1000, 2);
  for (int i = 0; i < 1000; ++i) {
    data(i, 0) = i < 5 ? -1.0 : 1.0;
    data(i, 1) = 0.01 * i;
  }
  const auto n = gea::Normalizer::fit_min_max(data);
  REQUIRE(n.first()(0) == -1.0);
  REQUIRE(n.second()(0) == 1.0);
  REQUIRE(n.first()(1) == Approx(0.0999));  // the continuous dim keeps its percentiles
  gea::RowMatrix<double> grip(2, 2);
  grip << -1.0, 5.0, 1.0, 5.0;
  const gea::RowMatrix<double> y = n.normalize(grip);
  REQUIRE(y(0, 0) == -1.0);
  REQUIRE(y(1, 0) == 1.0);
  const gea::RowMatrix<double> back = n.denormalize(y);
  REQUIRE(back(0, 0) == -1.0);
  REQUIRE(back(1, 0) == 1.0);
  // Two other values (0 / 1) map to -1 / +1 the same way.
  data.col(0) = (data.col(0).array() + 1.0) / 2.0;
  const auto n01 = gea::Normalizer::fit_min_max(data);
  REQUIRE(n01.first()(0) == 0.0);
  REQUIRE(n01.second()(0) == 1.0);
  // Opting out gives the percentiles: the dim collapses to the majority side.
  gea::MinMaxFitOptions percentiles;
  percentiles.keep_binary = false;
  const auto pct = gea::Normalizer::fit_min_max(data, percentiles);
  REQUIRE(pct.first()(0) == pct.second()(0));
  // A constant dim, and one of three values, keep the percentiles.
  gea::RowMatrix<double> three(200, 1);
  for (int i = 0; i < 200; ++i) three(i, 0) = i == 0 ? -1.0 : i == 1 ? 0.0 : 1.0;
  REQUIRE(gea::Normalizer::fit_min_max(three).first()(0) > -1.0);
  REQUIRE(gea::Normalizer::fit_min_max(gea::RowMatrix<double>::Ones(10, 1)).first()(0) == 1.0);
}

TEST_CASE("a binary dim stays binary with a stray third value", "[action]") {
  // A +-1 gripper closed in 0.4% of 1000 rows, with one sensor glitch at 0.
  gea::RowMatrix<double> data(1000, 1);
  for (int i = 0; i < 1000; ++i) data(i, 0) = i < 4 ? -1.0 : i == 500 ? 0.0 : 1.0;
  const auto n = gea::Normalizer::fit_min_max(data);
  REQUIRE(n.first()(0) == -1.0);
  REQUIRE(n.second()(0) == 1.0);
  gea::RowMatrix<double> x(3, 1);
  x << -1.0, 0.0, 1.0;
  REQUIRE(n.normalize(x) == x);  // the glitch maps between the two values
  REQUIRE(n.denormalize(n.normalize(x)) == x);
  // Half and half with the glitch: the same bounds.
  for (int i = 0; i < 1000; ++i) data(i, 0) = i == 500 ? 0.0 : i % 2 ? 1.0 : -1.0;
  REQUIRE(gea::Normalizer::fit_min_max(data).first()(0) == -1.0);
  REQUIRE(gea::Normalizer::fit_min_max(data).second()(0) == 1.0);
}

TEST_CASE("the binary rule looks at the mass of the two most frequent values", "[action]") {
  gea::MinMaxFitOptions o;
  REQUIRE(o.binary_mass == 0.99);
  SECTION("a continuous dim takes percentiles") {
    gea::RowMatrix<double> data(1000, 1);
    for (int i = 0; i < 1000; ++i) data(i, 0) = std::sin(0.37 * i);
    const auto n = gea::Normalizer::fit_min_max(data);
    REQUIRE(n.first()(0) > data.minCoeff());
    REQUIRE(n.second()(0) < data.maxCoeff());
    gea::MinMaxFitOptions percentiles;
    percentiles.keep_binary = false;
    REQUIRE(n.first() == gea::Normalizer::fit_min_max(data, percentiles).first());
    REQUIRE(n.second() == gea::Normalizer::fit_min_max(data, percentiles).second());
  }
  SECTION("a quantised dim with three busy levels takes percentiles") {
    gea::RowMatrix<double> data(300, 1);
    for (int i = 0; i < 300; ++i) data(i, 0) = double(i % 3) - 1.0;
    const auto n = gea::Normalizer::fit_min_max(data);
    REQUIRE(n.first()(0) == -1.0);  // the 1st percentile of a third of -1s
    REQUIRE(n.second()(0) == 1.0);
    gea::RowMatrix<double> mid(1, 1);
    mid << 0.0;
    REQUIRE(n.normalize(mid)(0, 0) == 0.0);
    o.binary_mass = 0.6;  // two thirds would be enough mass, but the second place is a tie: no pair
    REQUIRE(gea::Normalizer::fit_min_max(data, o).second()(0) == 1.0);
    for (int i = 0; i < 150; i += 3) data(i, 0) = 0.0;  // 50 -1s become 0: 150 0s, 100 +1s, 50 -1s
    REQUIRE(gea::Normalizer::fit_min_max(data).first()(0) == -1.0);
    REQUIRE(gea::Normalizer::fit_min_max(data, o).first()(0) == 0.0);  // 250 of 300 >= 0.6
  }
  SECTION("the threshold edge: at binary_mass the dim is binary, one row less it is not") {
    // 1000 rows: 5 at -1 (0.5%: percentiles would drop them), 985 at +1, 10 distinct glitches.
    gea::RowMatrix<double> data(1000, 1);
    for (int i = 0; i < 1000; ++i) data(i, 0) = i < 5 ? -1.0 : i < 990 ? 1.0 : 0.05 * (i - 989);
    REQUIRE(gea::Normalizer::fit_min_max(data).first()(0) == -1.0);  // 990 of 1000 = 0.99
    data(989, 0) = 0.55;                                               // 989 of 1000
    const auto n = gea::Normalizer::fit_min_max(data);
    REQUIRE(n.first()(0) > -1.0);
    REQUIRE(n.first()(0) < 0.5);
    o.binary_mass = 0.989;
    REQUIRE(gea::Normalizer::fit_min_max(data, o).first()(0) == -1.0);
    REQUIRE(gea::Normalizer::fit_min_max(data, o).second()(0) == 1.0);
  }
  SECTION("a tie for the second value keeps percentiles") {
    // A joint at 0 in 995 rows that moved to five different places once each.
    gea::RowMatrix<double> data(1000, 1);
    for (int i = 0; i < 1000; ++i) data(i, 0) = i < 5 ? 0.1 * (i + 1) : 0.0;
    const auto n = gea::Normalizer::fit_min_max(data);
    REQUIRE(n.first()(0) == 0.0);
    REQUIRE(n.second()(0) == 0.0);
  }
  SECTION("bad options") {
    gea::RowMatrix<double> data = gea::RowMatrix<double>::Ones(4, 1);
    o.binary_mass = 0.0;
    GEA_REQUIRE_THROWS(gea::Normalizer::fit_min_max(data, o), gea::value_error,
                       Catch::Contains("gea::MinMaxFitOptions::validate(): binary_mass must be in (0, 1], got 0"));
    o.binary_mass = std::nan("");
    REQUIRE_THROWS_AS(gea::Normalizer::fit_min_max(data, o), gea::value_error);
    o = {};
    o.lo_pct = -1;
    GEA_REQUIRE_THROWS(gea::Normalizer::fit_min_max(data, o), gea::value_error,
                       Catch::Contains("lo_pct must be in [0, 100), got -1"));
    o = {};
    o.hi_pct = 101;
    GEA_REQUIRE_THROWS(gea::Normalizer::fit_min_max(data, o), gea::value_error,
                       Catch::Contains("hi_pct must be in (lo_pct = 1, 100], got 101"));
  }
}

TEST_CASE("NormFormula::openvla: 1e-8 in the denominator, zeroed dims, an unclipped inverse", "[action]") {
  gea::Vector<double> low(3), high(3);
  low << -1.0, 0.5, 0.0;
  high << 1.0, 0.5, 2.0;
  auto n = gea::Normalizer::min_max(low, high, gea::OutOfRange::clip, gea::NormFormula::openvla);
  REQUIRE(n.formula() == gea::NormFormula::openvla);
  n.set_zero(2);
  REQUIRE(n.zero(2));
  REQUIRE_FALSE(n.zero(0));
  gea::RowMatrix<double> x(3, 3);
  x << 0.3, 0.5, 1.0,  //
      5.0, 0.7, 7.0,   //
      -5.0, 0.2, -7.0;
  const gea::RowMatrix<double> y = n.normalize(x);
  REQUIRE(y(0, 0) == 2 * (0.3 - -1.0) / (1.0 - -1.0 + 1e-8) - 1);
  REQUIRE(y(1, 0) == 1.0);  // clipped
  REQUIRE(y(2, 0) == -1.0);
  REQUIRE(y(0, 1) == -1.0);  // low == high: -1 at low, +1 above, -1 below
  REQUIRE(y(1, 1) == 1.0);
  REQUIRE(y(2, 1) == -1.0);
  REQUIRE(y.col(2).isZero(0.0));
  gea::RowMatrix<double> t(2, 3);
  t << 0.25, 0.5, -0.5,  //
      1.5, -1.0, 1.0;
  const gea::RowMatrix<double> back = n.denormalize(t);
  REQUIRE(back(0, 0) == 0.5 * (0.25 + 1) * (1.0 - -1.0) + -1.0);
  REQUIRE(back(1, 0) == 0.5 * (1.5 + 1) * 2.0 - 1.0);  // not clipped, as predict_action
  REQUIRE(back.col(1).isConstant(0.5, 0.0));
  REQUIRE(back(0, 2) == 0.5);  // a zeroed dim decodes through its bounds
  // The zero rule overrides passthrough; passthrough still decodes as is.
  n.set_passthrough(2);
  REQUIRE(n.normalize(x).col(2).isZero(0.0));
  REQUIRE(n.denormalize(t).col(2) == t.col(2));
  REQUIRE_THROWS_AS(n.set_zero(3), gea::value_error);
  // mean / std: std + 1e-8, no zeroing.
  gea::Vector<double> mean(1), sd(1);
  mean << 1.0;
  sd << 0.0;
  const auto m = gea::Normalizer::mean_std(mean, sd, gea::NormFormula::openvla);
  gea::RowMatrix<double> v(1, 1);
  v << 1.5;
  REQUIRE(m.normalize(v)(0, 0) == 0.5 / 1e-8);
  REQUIRE(m.denormalize(m.normalize(v))(0, 0) == Approx(1.5).epsilon(1e-15));
  REQUIRE(gea::Normalizer::mean_std(mean, sd).normalize(v)(0, 0) == 0.0);  // gea's: std 0 maps to 0
  REQUIRE(gea::to_string(gea::NormFormula::openvla) == std::string("openvla"));
  REQUIRE(gea::from_string<gea::NormFormula>("gea") == gea::NormFormula::gea);
}

TEST_CASE("Normalizer's statistics are lists: a matrix is a shape_error, a row vector a list", "[action]") {
  gea::RowMatrix<double> lo(2, 3);
  lo << 0, 1, 2, 3, 4, 5;
  const gea::RowMatrix<double> hi = lo.array() + 1.0;
  GEA_REQUIRE_THROWS(gea::Normalizer::min_max(lo, hi), gea::shape_error,
                     Catch::Contains("gea::Normalizer::min_max(): low must be a vector (one row or one column), got 2 x 3"));
  GEA_REQUIRE_THROWS(gea::Normalizer::mean_std(lo, hi), gea::shape_error,
                     Catch::Contains("gea::Normalizer::mean_std(): mean must be a vector"));
  const auto n = gea::Normalizer::min_max(lo.row(1), hi.row(1));
  REQUIRE(n.dim() == 3);
  REQUIRE(n.first() == lo.row(1).transpose());
  REQUIRE(n.second() == hi.row(1).transpose());
  REQUIRE(gea::Normalizer::mean_std(lo.col(2), hi.col(2)).first() == lo.col(2));
}
