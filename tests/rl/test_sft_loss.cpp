#include <catch2/catch.hpp>

#include <gea/rl/sft_loss.hpp>
#include <gea/io/safetensors.hpp>

#include "gea_test.hpp"

namespace {

template <class S>
using M = gea::RowMatrix<S>;

}  // namespace

TEST_CASE("SFT term matches torch cross_entropy with ignore_index -100", "[ppo][sft][golden]") {
  const auto f = gea::SafetensorsFile::load(gea_test::data("sft_loss.safetensors"));
  const std::int32_t first = std::stoi(f.metadata().at("first_id"));
  const gea::TokenIdVector labels = f.vector<std::int32_t>("labels");
  {
    gea::SftLossT<double> sft(first);
    const M<double> logits = f.matrix<double>("logits");
    REQUIRE(sft.forward(logits, labels) == Approx(f.vector<double>("loss")(0)).epsilon(1e-13));
    REQUIRE(sft.count() == 6);
    M<double> d = M<double>::Zero(logits.rows(), logits.cols());
    sft.add_gradient(d);
    REQUIRE(gea_test::rel_err(d, f.matrix<double>("d_logits")) < 1e-13);
    // PPO + 0.1 SFT: gradients accumulate with the weight.
    M<double> both = d;
    sft.add_gradient(both, gea::SftLossT<double>::gea_weight);
    REQUIRE(gea_test::rel_err(both, 1.1 * f.matrix<double>("d_logits")) < 1e-13);
  }
  gea::SftLoss sft(first);
  REQUIRE(sft.forward(f.matrix<float>("logits"), labels) == Approx(f.vector<double>("loss")(0)).epsilon(1e-6));
  M<float> d = M<float>::Zero(labels.size(), f.matrix<float>("logits").cols());
  sft.add_gradient(d);
  REQUIRE(gea_test::rel_err(d, f.matrix<double>("d_logits")) < 1e-5);
}

TEST_CASE("SFT term rejects bad labels", "[ppo][sft][errors]") {
  gea::SftLoss sft(100);
  M<float> logits = M<float>::Zero(3, 4);
  REQUIRE_THROWS_AS(sft.forward(logits, gea::TokenIdVector::Constant(3, -100)), gea::value_error);
  GEA_REQUIRE_THROWS(sft.forward(logits, (gea::TokenIdVector(3) << 100, 104, -100).finished()), gea::value_error,
                     Catch::Contains("label 104 at row 1"));
  REQUIRE_THROWS_AS(sft.forward(logits, gea::TokenIdVector::Constant(2, 100)), gea::shape_error);
  M<float> d = M<float>::Zero(3, 4);
  REQUIRE_THROWS_AS(sft.add_gradient(d), gea::logic_error);
  logits(2, 1) = NAN;
  REQUIRE_THROWS_AS(sft.forward(logits, gea::TokenIdVector::Constant(3, 101)), gea::value_error);
}
