#include <catch2/catch.hpp>

#include <gea/nn/lora.hpp>
#include <gea/io/safetensors.hpp>

#include <cstring>

#include "gea_test.hpp"

namespace {

template <class S>
using M = gea::RowMatrix<S>;

template <class S>
M<S> random_matrix(gea::Index rows, gea::Index cols, gea::Rng& rng, double scale = 1.0) {
  M<S> m(rows, cols);
  for (gea::Index i = 0; i < m.size(); ++i) m.data()[i] = S(scale * rng.normal());
  return m;
}

// A layer with a random base and a trained-looking (non-zero) adapter.
template <class S>
gea::LoraLinearT<S> make_layer(gea::Index in, gea::Index out, gea::LoraOptions o, std::uint64_t seed) {
  gea::LoraLinearT<S> layer(in, out, o, seed);
  gea::Rng rng(seed + 100);
  const double bound = 1.0 / std::sqrt(double(in));
  for (gea::Index i = 0; i < layer.weight().size(); ++i) layer.weight().data()[i] = S(rng.uniform(-bound, bound));
  for (gea::Index i = 0; i < out; ++i) layer.bias()(i) = S(rng.uniform(-bound, bound));
  layer.lora_b() = random_matrix<S>(out, o.rank, rng, 0.05);
  return layer;
}

}  // namespace

TEST_CASE("LoRA starts as the frozen Linear: A uniform in +-1/sqrt(in), B = 0", "[lora]") {
  gea::LoraLinear layer(64, 24, {8, 16.0, 0.1}, 3);
  REQUIRE(layer.scaling() == 2.0);
  REQUIRE(layer.lora_b().isZero());
  const float bound = 1.0f / 8.0f;
  REQUIRE(layer.lora_a().cwiseAbs().maxCoeff() <= bound);
  REQUIRE(layer.lora_a().cwiseAbs().maxCoeff() > 0.9f * bound);
  REQUIRE(layer.num_parameters() == 8 * 64 + 24 * 8);
  gea::Rng rng(1);
  layer.weight() = random_matrix<float>(24, 64, rng);
  layer.bias() = random_matrix<float>(24, 1, rng);
  const M<float> x = random_matrix<float>(5, 64, rng);
  M<float> plain = x * layer.weight().transpose();
  plain.rowwise() += layer.bias().transpose();
  REQUIRE(gea_test::rel_err(layer.forward(x), plain) < 1e-6);  // dropout or not, B = 0
  // GEA's setting: r 128, alpha 32 -> 0.25; rsLoRA alpha / sqrt(r).
  const gea::LoraOptions g;
  REQUIRE(g.rank == 128);
  REQUIRE(g.scaling() == 0.25);
  REQUIRE(g.dropout == 0.1);
  REQUIRE(gea::LoraOptions{128, 32.0, 0.1, true}.scaling() == Approx(32.0 / std::sqrt(128.0)));
}

TEST_CASE("LoRA forward is W x + b + s B A x in eval mode, and merged equals unmerged", "[lora]") {
  auto layer = make_layer<double>(40, 30, {6, 12.0, 0.1}, 5);
  gea::Rng rng(2);
  const M<double> x = random_matrix<double>(7, 40, rng);
  layer.set_training(false);
  M<double> expected = x * (layer.weight() + 2.0 * layer.lora_b() * layer.lora_a()).transpose();
  expected.rowwise() += layer.bias().transpose();
  const M<double> unmerged = layer.forward(x);
  REQUIRE(gea_test::rel_err(unmerged, expected) < 1e-13);
  layer.merge();
  REQUIRE(layer.merged());
  REQUIRE(gea_test::rel_err(layer.forward(x), unmerged) < 1e-13);
  layer.unmerge();
  REQUIRE(layer.forward(x) == unmerged);

  auto f = make_layer<float>(40, 30, {6, 12.0, 0.1}, 5);
  f.set_training(false);
  const M<float> xf = x.cast<float>();
  const M<float> before = f.forward(xf);
  f.merge();
  REQUIRE(gea_test::rel_err(f.forward(xf), before) < 1e-5);
}

TEST_CASE("LoRA unmerge restores W bit for bit", "[lora]") {
  // s B A about 2% of W's scale (a trained adapter), then larger than W.
  for (double b_scale : {0.004, 3.0}) {
    INFO("B scale " << b_scale);
    auto layer = make_layer<float>(96, 80, {16, 32.0, 0.0}, 11);
    gea::Rng rng(4);
    layer.lora_b() = random_matrix<float>(80, 16, rng, b_scale);
    const M<float> w = layer.weight();
    layer.merge();
    REQUIRE(layer.weight() != w);
    // Weights whose merged value moved up a binade lost low bits; merge() keeps them.
    REQUIRE(layer.restore_count() > 0);
    if (b_scale < 1) REQUIRE(layer.restore_count() < layer.weight().size() / 20);
    layer.unmerge();
    REQUIRE(std::memcmp(layer.weight().data(), w.data(), sizeof(float) * std::size_t(w.size())) == 0);
  }
  // Changing A or B while merged does not spoil the restore: the merged copies are used.
  auto layer = make_layer<double>(20, 10, {4, 8.0, 0.0}, 1);
  const M<double> w = layer.weight();
  layer.merge();
  layer.lora_b().setConstant(9.0);
  layer.unmerge();
  REQUIRE(layer.weight() == w);
}

TEST_CASE("LoRA gradients equal finite differences in double", "[lora][gradcheck]") {
  for (double p : {0.0, 0.3}) {
    INFO("dropout " << p);
    auto layer = make_layer<double>(9, 7, {3, 6.0, p}, 21);
    gea::Rng rng(8);
    const M<double> x = random_matrix<double>(5, 9, rng);
    const M<double> w = random_matrix<double>(5, 7, rng);
    // Row keys fix the dropout masks, so repeated forwards see the same ones.
    const std::vector<std::uint64_t> keys = {4, 8, 15, 16, 23};
    auto loss = [&](const M<double>& in) { return (layer.forward(in, keys).array() * w.array()).sum(); };
    layer.zero_grad();
    loss(x);
    const M<double> dx = layer.backward(w);
    const gea::Vector<double> grads = layer.gradients();
    REQUIRE(grads.tail(7 * 3).norm() > 0);
    const double h = 1e-6;
    for (gea::Index i = 0; i < layer.num_parameters(); ++i) {
      const double keep = layer.parameters()(i);
      layer.parameters()(i) = keep + h;
      const double up = loss(x);
      layer.parameters()(i) = keep - h;
      const double down = loss(x);
      layer.parameters()(i) = keep;
      REQUIRE(std::abs((up - down) / (2 * h) - grads(i)) < 1e-7 * (1 + std::abs(grads(i))));
    }
    for (gea::Index i = 0; i < x.size(); ++i) {
      M<double> xp = x, xm = x;
      xp.data()[i] += h;
      xm.data()[i] -= h;
      const double fd = (loss(xp) - loss(xm)) / (2 * h);
      REQUIRE(std::abs(fd - dx.data()[i]) < 1e-7 * (1 + std::abs(fd)));
    }
    // The base layer stays frozen: backward never touches W or b.
    const M<double> w_before = layer.weight();
    layer.backward(w);
    REQUIRE(layer.weight() == w_before);
  }
}

TEST_CASE("LoRA gradients in float agree with double", "[lora][gradcheck]") {
  auto d = make_layer<double>(33, 17, {5, 10.0, 0.0}, 2);
  auto f = make_layer<float>(33, 17, {5, 10.0, 0.0}, 2);
  gea::Rng rng(9);
  const M<double> x = random_matrix<double>(6, 33, rng), g = random_matrix<double>(6, 17, rng);
  d.forward(x);
  f.forward(x.cast<float>());
  const M<double> dxd = d.backward(g);
  const M<float> dxf = f.backward(g.cast<float>());
  REQUIRE(gea_test::rel_err(dxf, dxd) < 1e-5);
  REQUIRE(gea_test::rel_err(f.gradients(), d.gradients()) < 1e-5);
  // Without the input gradient only A and B get theirs.
  f.zero_grad();
  f.forward(x.cast<float>());
  REQUIRE(f.backward(g.cast<float>(), false).size() == 0);
  REQUIRE(gea_test::rel_err(f.gradients(), d.gradients()) < 1e-5);
}

TEST_CASE("LoRA dropout acts on the adapter path in training mode only", "[lora][dropout]") {
  auto layer = make_layer<float>(256, 8, {4, 8.0, 0.25}, 6);
  gea::Rng rng(3);
  const M<float> x = random_matrix<float>(64, 256, rng);
  layer.set_training(false);
  const M<float> eval1 = layer.forward(x);
  REQUIRE(layer.forward(x) == eval1);
  layer.set_training(true);
  const M<float> train1 = layer.forward(x);
  const M<float> train2 = layer.forward(x);
  REQUIRE(train1 != eval1);
  REQUIRE(train1 != train2);  // fresh masks from the layer's stream
  // The base path is untouched: with B = 0 training equals eval exactly.
  auto plain = make_layer<float>(256, 8, {4, 8.0, 0.25}, 6);
  plain.lora_b().setZero();
  const M<float> p_train = plain.forward(x);
  plain.set_training(false);
  REQUIRE(gea_test::rel_err(p_train, plain.forward(x)) < 1e-6);
  // About a quarter of the adapter's inputs are dropped: check through dA = dH^T dropout(x).
  layer.zero_grad();
  const std::vector<std::uint64_t> keys(64, 7);  // every row gets the same mask
  layer.forward(x, keys);
  layer.backward(M<float>::Ones(64, 8), false);
  const auto col_zero = (layer.lora_a_grad().colwise().squaredNorm().array() == 0.0f).count();
  REQUIRE(col_zero > 256 / 4 - 25);
  REQUIRE(col_zero < 256 / 4 + 25);
}

TEST_CASE("LoRA row keys make the first PPO ratio exactly 1 under dropout", "[lora][dropout]") {
  // The old log-probs' pass and the first minibatch's pass see the same rows
  // in another order and batching; keyed masks follow the rows.
  auto layer = make_layer<float>(32, 6, {4, 8.0, 0.1}, 13);
  gea::Rng rng(5);
  const M<float> x = random_matrix<float>(12, 32, rng);
  std::vector<std::uint64_t> keys(12);
  for (std::size_t i = 0; i < keys.size(); ++i) keys[i] = 1000 + i;  // e.g. update * N + sample index
  const M<float> rollout = layer.forward(x, keys);
  const std::vector<gea::Index> minibatch = {7, 2, 11, 0};
  M<float> xb(4, 32);
  std::vector<std::uint64_t> kb;
  for (std::size_t j = 0; j < minibatch.size(); ++j) {
    xb.row(gea::Index(j)) = x.row(minibatch[j]);
    kb.push_back(keys[std::size_t(minibatch[j])]);
  }
  const M<float> update = layer.forward(xb, kb);
  for (std::size_t j = 0; j < minibatch.size(); ++j) REQUIRE(update.row(gea::Index(j)) == rollout.row(minibatch[j]));
  // Unkeyed passes draw other masks, so the ratio would not be 1.
  const M<float> unkeyed = layer.forward(xb);
  REQUIRE(unkeyed != update);
}

TEST_CASE("LoRA rejects bad options, shapes and misuse", "[lora][errors]") {
  REQUIRE_THROWS_AS(gea::LoraLinear(0, 4), gea::shape_error);
  REQUIRE_THROWS_AS(gea::LoraLinear(4, 4, {0}), gea::value_error);
  REQUIRE_THROWS_AS(gea::LoraLinear(4, 4, {2, 4.0, 1.0}), gea::value_error);
  REQUIRE_THROWS_AS(gea::LoraLinear(4, 4, {2, NAN}), gea::value_error);
  GEA_REQUIRE_THROWS(gea::LoraLinear(4, 4, {0}), gea::value_error,
                     Catch::Contains("gea::LoraOptions::validate(): rank must be > 0, got 0"));
  GEA_REQUIRE_THROWS((gea::LoraOptions{2, 4.0, 1.0}.validate()), gea::value_error,
                     Catch::Contains("gea::LoraOptions::validate(): dropout must be in [0, 1), got 1"));
  GEA_REQUIRE_THROWS((gea::LoraOptions{2, INFINITY}.validate()), gea::value_error,
                     Catch::Contains("gea::LoraOptions::validate(): alpha must be finite, got inf"));
  gea::LoraLinear layer(6, 3, {2, 4.0, 0.1});
  GEA_REQUIRE_THROWS(layer.forward(M<float>::Zero(2, 5)), gea::shape_error,
                     Catch::Contains("gea::LoraLinear::forward()") && Catch::Contains("6 columns"));
  REQUIRE_THROWS_AS(layer.backward(M<float>::Zero(2, 3)), gea::logic_error);
  layer.forward(M<float>::Zero(2, 6));
  REQUIRE_THROWS_AS(layer.backward(M<float>::Zero(2, 4)), gea::shape_error);
  REQUIRE_THROWS_AS(layer.forward(M<float>::Zero(2, 6), {1}), gea::shape_error);
  REQUIRE_THROWS_AS(layer.unmerge(), gea::logic_error);
  layer.merge();
  REQUIRE_THROWS_AS(layer.merge(), gea::logic_error);
  layer.forward(M<float>::Zero(2, 6));
  GEA_REQUIRE_THROWS(layer.backward(M<float>::Zero(2, 3)), gea::logic_error, Catch::Contains("merged"));
  layer.set_training(false);
  layer.unmerge();
  layer.forward(M<float>::Zero(2, 6));
  REQUIRE_THROWS_AS(layer.backward(M<float>::Zero(2, 3)), gea::logic_error);
  gea::LoraLinear empty;
  REQUIRE_THROWS_AS(empty.forward(M<float>::Zero(1, 1)), gea::logic_error);
}

TEST_CASE("LoRA forward, backward and merge match PyTorch autograd (dropout off)", "[lora][golden]") {
  const auto f = gea::SafetensorsFile::load(gea_test::data("lora.safetensors"));
  const gea::Index rank = std::stoi(f.metadata().at("rank"));
  const double alpha = std::stod(f.metadata().at("alpha"));
  const M<double> w = f.matrix<double>("weight");
  gea::LoraLinearT<double> layer(w.cols(), w.rows(), {rank, alpha, 0.0}, 1);
  layer.weight() = w;
  layer.bias() = f.vector<double>("bias");
  layer.lora_a() = f.matrix<double>("lora_a");
  layer.lora_b() = f.matrix<double>("lora_b");
  layer.zero_grad();
  const M<double> x = f.matrix<double>("x");
  CHECK(gea_test::rel_err(layer.forward(x), f.matrix<double>("y")) < 1e-13);
  const M<double> dx = layer.backward(f.matrix<double>("dy"));
  CHECK(gea_test::rel_err(dx, f.matrix<double>("d_x")) < 1e-13);
  CHECK(gea_test::rel_err(M<double>(layer.lora_a_grad()), f.matrix<double>("d_lora_a")) < 1e-13);
  CHECK(gea_test::rel_err(M<double>(layer.lora_b_grad()), f.matrix<double>("d_lora_b")) < 1e-13);
  layer.set_training(false);
  layer.merge();
  CHECK(gea_test::rel_err(M<double>(layer.weight()), f.matrix<double>("merged_weight")) < 1e-14);
  CHECK(gea_test::rel_err(layer.forward(x), f.matrix<double>("y")) < 1e-13);
  layer.unmerge();
  CHECK(M<double>(layer.weight()) == w);
  // Float against the same fixture.
  gea::LoraLinearT<float> lf(w.cols(), w.rows(), {rank, alpha, 0.0}, 1);
  lf.weight() = w.cast<float>();
  lf.bias() = f.vector<float>("bias");
  lf.lora_a() = f.matrix<float>("lora_a");
  lf.lora_b() = f.matrix<float>("lora_b");
  lf.zero_grad();
  CHECK(gea_test::rel_err(lf.forward(x.cast<float>()), f.matrix<double>("y")) < 2e-6);
  CHECK(gea_test::rel_err(lf.backward(f.matrix<float>("dy")), f.matrix<double>("d_x")) < 2e-6);
  CHECK(gea_test::rel_err(M<float>(lf.lora_b_grad()), f.matrix<double>("d_lora_b")) < 2e-6);
}
