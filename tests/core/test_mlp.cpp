#include <catch2/catch.hpp>

#include <gea/nn/mlp.hpp>
#include <gea/io/safetensors.hpp>

#include "gea_test.hpp"

namespace {

template <class Scalar>
void check_against_fixture(const std::string& act_name, double fwd_tol, double grad_tol) {
  const auto file = gea::SafetensorsFile::load(gea_test::data("mlp_" + act_name + ".safetensors"));
  const std::string tag = std::is_same_v<Scalar, float> ? "f32." : "f64.";
  const std::vector<gea::Index> widths = {5, 16, 12, 3};
  gea::MlpT<Scalar> mlp(widths, gea::from_string<gea::Activation>(act_name), 0);
  for (gea::Index l = 0; l < mlp.num_layers(); ++l) {
    mlp.weight(l) = file.matrix<Scalar>(tag + "layers." + std::to_string(l) + ".weight", widths[l + 1], widths[l]);
    mlp.bias(l) = file.vector<Scalar>(tag + "layers." + std::to_string(l) + ".bias", widths[l + 1]);
  }
  const auto x = file.matrix<Scalar>(tag + "x");
  const auto dy = file.matrix<Scalar>(tag + "dy");
  mlp.zero_grad();
  const auto y = mlp.forward(x);
  CHECK(gea_test::rel_err(y, file.matrix<Scalar>(tag + "y")) < fwd_tol);
  const auto dx = mlp.backward(dy);
  CHECK(gea_test::rel_err(dx, file.matrix<Scalar>(tag + "dx")) < grad_tol);
  for (gea::Index l = 0; l < mlp.num_layers(); ++l) {
    const std::string p = tag + "layers." + std::to_string(l);
    CHECK(gea_test::rel_err(mlp.weight_grad(l), file.matrix<Scalar>(p + ".weight.grad")) < grad_tol);
    CHECK(gea_test::rel_err(mlp.bias_grad(l), file.vector<Scalar>(p + ".bias.grad")) < grad_tol);
  }
}

const char* const kActivations[] = {"identity", "relu", "gelu", "gelu_tanh", "silu", "tanh"};

}  // namespace

TEST_CASE("MLP forward and backward match PyTorch", "[mlp][golden]") {
  for (const char* act : kActivations) {
    INFO("activation " << act);
    check_against_fixture<float>(act, 1e-5, 1e-4);
    check_against_fixture<double>(act, 1e-12, 1e-12);
  }
}

TEST_CASE("MLP gradients equal finite differences in double", "[mlp][gradcheck]") {
  for (const char* act : kActivations) {
    INFO("activation " << act);
    gea::MlpD mlp({4, 7, 6, 3}, gea::from_string<gea::Activation>(act), 11);
    gea::Rng rng(5);
    gea::RowMatrix<double> x(5, 4), w(5, 3);
    for (gea::Index i = 0; i < x.size(); ++i) x.data()[i] = rng.normal();
    for (gea::Index i = 0; i < w.size(); ++i) w.data()[i] = rng.normal();
    // L = sum(w .* mlp(x)); dL/dY = w.
    auto loss = [&](const gea::RowMatrix<double>& in) { return (mlp.forward(in).array() * w.array()).sum(); };
    mlp.zero_grad();
    loss(x);
    const gea::RowMatrix<double> dx = mlp.backward(w);
    const gea::Vector<double> grads = mlp.gradients();
    const double h = 1e-6;
    for (gea::Index i = 0; i < mlp.num_parameters(); ++i) {
      const double keep = mlp.parameters()(i);
      mlp.parameters()(i) = keep + h;
      const double up = loss(x);
      mlp.parameters()(i) = keep - h;
      const double down = loss(x);
      mlp.parameters()(i) = keep;
      REQUIRE(std::abs((up - down) / (2 * h) - grads(i)) < 1e-6 * (1 + std::abs(grads(i))));
    }
    for (gea::Index i = 0; i < x.size(); ++i) {
      gea::RowMatrix<double> xp = x, xm = x;
      xp.data()[i] += h;
      xm.data()[i] -= h;
      const double fd = (loss(xp) - loss(xm)) / (2 * h);
      REQUIRE(std::abs(fd - dx.data()[i]) < 1e-6 * (1 + std::abs(fd)));
    }
  }
}

TEST_CASE("MLP gradients equal finite differences in float", "[mlp][gradcheck]") {
  gea::Mlp mlp({3, 8, 2}, gea::Activation::tanh, 2);
  gea::RowMatrix<float> x = gea::RowMatrix<float>::Random(4, 3);
  gea::RowMatrix<float> w = gea::RowMatrix<float>::Ones(4, 2);
  auto loss = [&]() { return double(mlp.forward(x).sum()); };
  mlp.zero_grad();
  loss();
  mlp.backward(w);
  const gea::Vector<float> grads = mlp.gradients();
  const float h = 1e-2f;
  for (gea::Index i = 0; i < mlp.num_parameters(); ++i) {
    const float keep = mlp.parameters()(i);
    mlp.parameters()(i) = keep + h;
    const double up = loss();
    mlp.parameters()(i) = keep - h;
    const double down = loss();
    mlp.parameters()(i) = keep;
    REQUIRE(std::abs((up - down) / (2 * h) - grads(i)) < 2e-3 * (1 + std::abs(grads(i))));
  }
}

TEST_CASE("MLP layout matches torch.nn.Linear", "[mlp]") {
  gea::Mlp mlp({21, 64, 64, 64, 16}, gea::Activation::relu, 3);
  REQUIRE(mlp.num_layers() == 4);
  REQUIRE(mlp.num_parameters() == 21 * 64 + 64 + 64 * 64 + 64 + 64 * 64 + 64 + 64 * 16 + 16);
  REQUIRE(mlp.weight(0).rows() == 64);
  REQUIRE(mlp.weight(0).cols() == 21);
  REQUIRE(mlp.weight_offset(1) == 21 * 64 + 64);
  REQUIRE(mlp.bias_offset(0) == 21 * 64);
  // Weights and biases are uniform in +-1/sqrt(in), as torch.nn.Linear's default.
  for (gea::Index l = 0; l < 4; ++l) {
    const float bound = 1.0f / std::sqrt(float(mlp.widths()[l]));
    REQUIRE(mlp.weight(l).cwiseAbs().maxCoeff() <= bound);
    REQUIRE(mlp.bias(l).cwiseAbs().maxCoeff() <= bound);
    REQUIRE(mlp.weight(l).cwiseAbs().maxCoeff() > 0.9f * bound);
    REQUIRE(std::abs(mlp.weight(l).mean()) < 0.1f * bound);
  }
  // The same seed gives the same weights; another seed does not.
  gea::Mlp same({21, 64, 64, 64, 16}, gea::Activation::relu, 3);
  gea::Mlp other({21, 64, 64, 64, 16}, gea::Activation::relu, 4);
  REQUIRE(same.parameters() == mlp.parameters());
  REQUIRE(other.parameters() != mlp.parameters());
  // The flat buffer is what the layers see.
  mlp.parameters()(mlp.bias_offset(2) + 5) = 42.0f;
  REQUIRE(mlp.bias(2)(5) == 42.0f);
}

TEST_CASE("MLP forward is independent of the batch around a sample", "[mlp]") {
  gea::Mlp mlp({6, 32, 5}, gea::Activation::gelu, 9);
  gea::RowMatrix<float> x = gea::RowMatrix<float>::Random(37, 6);
  const gea::RowMatrix<float> all = mlp.forward(x);
  for (gea::Index r : {0, 17, 36}) {
    const gea::RowMatrix<float> one = mlp.forward(x.row(r));
    REQUIRE(gea_test::rel_err(one, all.row(r)) < 1e-6);
  }
  // A strided block is accepted and gives the same rows.
  gea::RowMatrix<float> wide = gea::RowMatrix<float>::Random(37, 10);
  wide.leftCols(6) = x;
  REQUIRE(gea_test::rel_err(mlp.forward(wide.leftCols(6)), all) < 1e-6);
}

TEST_CASE("MLP rejects bad shapes and misuse", "[mlp][errors]") {
  REQUIRE_THROWS_AS(gea::Mlp({4}, gea::Activation::relu), gea::shape_error);
  REQUIRE_THROWS_AS(gea::Mlp({4, 0, 2}, gea::Activation::relu), gea::shape_error);
  REQUIRE_THROWS_AS(gea::from_string<gea::Activation>("swish"), gea::value_error);
  gea::Mlp mlp({4, 8, 2}, gea::Activation::relu, 1);
  REQUIRE_THROWS_WITH(mlp.forward(gea::RowMatrix<float>::Zero(3, 5)),
                      Catch::Contains("gea::Mlp::forward()") && Catch::Contains("4 columns"));
  REQUIRE_THROWS_AS(mlp.backward(gea::RowMatrix<float>::Zero(3, 2)), gea::logic_error);
  mlp.forward(gea::RowMatrix<float>::Zero(3, 4));
  REQUIRE_THROWS_AS(mlp.backward(gea::RowMatrix<float>::Zero(2, 2)), gea::shape_error);
  mlp.set_training(false);
  mlp.forward(gea::RowMatrix<float>::Zero(3, 4));
  REQUIRE_THROWS_AS(mlp.backward(gea::RowMatrix<float>::Zero(3, 2)), gea::logic_error);
  REQUIRE_THROWS_AS(mlp.weight(2), gea::value_error);
  gea::Mlp empty;
  REQUIRE_THROWS_AS(empty.forward(gea::RowMatrix<float>::Zero(1, 1)), gea::logic_error);
}

TEST_CASE("GEA encoder shape runs forward and backward", "[mlp][large]") {
  gea::Mlp enc({21, 4096, 4096, 4096, 1024}, gea::Activation::relu, 0);
  REQUIRE(enc.num_parameters() == 21 * 4096 + 4096 + 2 * (4096 * 4096 + 4096) + 4096 * 1024 + 1024);
  gea::RowMatrix<float> x = gea::RowMatrix<float>::Random(8, 21);
  const gea::RowMatrix<float> y = enc.forward(x);
  REQUIRE(y.rows() == 8);
  REQUIRE(y.cols() == 1024);
  // Check one output against a plain Eigen evaluation of the same layers.
  gea::RowMatrix<float> h = x.row(3);
  for (gea::Index l = 0; l < 4; ++l) {
    gea::RowMatrix<float> next = h * enc.weight(l).transpose();
    next.row(0) += enc.bias(l).transpose();
    if (l < 3) next = next.cwiseMax(0.0f);
    h = next;
  }
  REQUIRE(gea_test::rel_err(y.row(3), h) < 1e-5);
  enc.zero_grad();
  enc.backward(gea::RowMatrix<float>::Ones(8, 1024));
  REQUIRE(enc.gradients().allFinite());
  REQUIRE(enc.bias_grad(3).isApproxToConstant(8.0f));
}

TEST_CASE("the const predict and predict_into equal the training forward", "[mlp]") {
  gea::Mlp mlp({21, 40, 30, 7}, gea::Activation::gelu, 3);
  const gea::Mlp& shared = mlp;
  gea::Mlp::Workspace ws;
  for (gea::Index rows : {1, 5, 64, 2}) {
    INFO(rows << " rows");
    const gea::RowMatrix<float> x = gea::RowMatrix<float>::Random(rows, 21);
    const gea::RowMatrix<float> y = mlp.forward(x);
    REQUIRE(shared.predict(x) == y);
    gea::RowMatrix<float> out(rows, 7);
    shared.predict_into(x, out, ws);
    REQUIRE(out == y);
    // A block of a wider buffer (row stride 30) gives the same rows, in and out.
    gea::RowMatrix<float> wide = gea::RowMatrix<float>::Random(rows, 30);
    wide.leftCols(21) = x;
    gea::RowMatrix<float> wide_out = gea::RowMatrix<float>::Constant(rows, 10, 9.0f);
    shared.predict_into(wide.leftCols(21), wide_out.rightCols(7), ws);
    REQUIRE(wide_out.rightCols(7) == y);
    REQUIRE((wide_out.leftCols(3).array() == 9.0f).all());
  }
  gea::RowMatrix<float> out(2, 7);
  GEA_REQUIRE_THROWS(shared.predict_into(gea::RowMatrix<float>::Zero(2, 20), out, ws), gea::shape_error,
                     Catch::Contains("gea::Mlp::predict_into()") && Catch::Contains("21 columns"));
  GEA_REQUIRE_THROWS(shared.predict_into(gea::RowMatrix<float>::Zero(3, 21), out, ws), gea::shape_error,
                     Catch::Contains("gea::Mlp::predict_into(): output must be 3 x 7, got 2 x 7"));
}

TEST_CASE("gradients are allocated when training first needs them", "[mlp]") {
  const gea::Mlp z = gea::Mlp::zeros({21, 8, 4}, gea::Activation::tanh);
  const gea::Mlp r({21, 8, 4}, gea::Activation::tanh, 0);
  REQUIRE(z.num_parameters() == r.num_parameters());
  REQUIRE(z.parameters().isZero(0));
  REQUIRE(z.gradients().size() == 0);
  REQUIRE(r.gradients().size() == 0);
  gea::Mlp m = r;
  m.forward(gea::RowMatrix<float>::Ones(2, 21));
  REQUIRE(static_cast<const gea::Mlp&>(m).gradients().size() == 0);  // inference needs none
  m.backward(gea::RowMatrix<float>::Ones(2, 4));
  REQUIRE(static_cast<const gea::Mlp&>(m).gradients().size() == m.num_parameters());
  m.gradients().resize(3);
  GEA_REQUIRE_THROWS(m.backward(gea::RowMatrix<float>::Ones(2, 4)), gea::shape_error,
                     Catch::Contains("gradient buffer"));
}

TEST_CASE("an MLP without layers refuses inference with a logic_error", "[mlp][errors]") {
  const gea::Mlp empty;
  REQUIRE(empty.in_features() == 0);
  REQUIRE(empty.out_features() == 0);
  GEA_REQUIRE_THROWS(empty.predict(gea::RowMatrix<float>::Zero(2, 3)), gea::logic_error,
                     Catch::Contains("gea::Mlp::predict_into(): the MLP has no layers"));
}
