// gea/nn/mlp_bf16.hpp with Bf16Activations::round, and its kernel
// gea::detail::bf16::linear_rounded().
#include <catch2/catch.hpp>

#include <gea/nn/mlp_bf16.hpp>
#include <gea/threads.hpp>

#include <cmath>
#include <vector>

#include "gea_test.hpp"

namespace {

using gea::Index;
using Matrix = gea::RowMatrix<float>;
using MatrixD = gea::RowMatrix<double>;
namespace bf16 = gea::detail::bf16;

constexpr gea::MlpBf16Options rounded{gea::Bf16Activations::round};

// Higham's gamma_k for float32: a float sum of k terms is off by at most
// gamma_k times the sum of their magnitudes, whatever the order.
double gamma_f32(Index k) {
  const double u = 1.0 / (1 << 24);
  return double(k) * u / (1 - double(k) * u);
}

Matrix random_matrix(Index rows, Index cols, std::uint64_t seed) {
  gea::Rng rng(seed);
  Matrix m(rows, cols);
  for (Index i = 0; i < m.size(); ++i) m.data()[i] = float(rng.normal());
  return m;
}

MatrixD rounded_d(const Matrix& m) {
  MatrixD d(m.rows(), m.cols());
  for (Index i = 0; i < m.size(); ++i) d.data()[i] = double(bf16::widen(bf16::round(m.data()[i])));
  return d;
}

// One layer, widths off the multiple of 32 (the row padding) and batch 6
// (both row tiles), against the scalar reference: inputs and weights rounded
// to bfloat16, sums in double. Every product is exact in float32, so the only
// error is the float sum's: gamma_{k+1} times the sum of magnitudes.
void check_layer_against_reference(Index in, Index out, Index n, std::uint64_t seed) {
  const gea::Mlp mlp({in, out}, gea::Activation::identity, seed);
  const gea::MlpBf16 bf(mlp, rounded);
  const Matrix x = random_matrix(n, in, seed + 1);
  const MatrixD xr = rounded_d(x), wr = rounded_d(mlp.weight(0));
  const Eigen::RowVectorXd b = mlp.bias(0).cast<double>().transpose();
  MatrixD exact = xr * wr.transpose();
  exact.rowwise() += b;
  MatrixD tol = xr.cwiseAbs() * wr.cwiseAbs().transpose();
  tol.rowwise() += b.cwiseAbs();
  tol *= gamma_f32(in + 1);
  const Matrix y = bf.predict(x);
  CHECK(((y.cast<double>() - exact).cwiseAbs().array() <= tol.array()).all());
}

}  // namespace

TEST_CASE("MlpBf16 rounded activations: one layer within float summation of the bf16 x bf16 reference", "[bf16]") {
  check_layer_against_reference(203, 37, 6, 5);
  check_layer_against_reference(32, 16, 1, 6);
  check_layer_against_reference(7, 3, 9, 7);
}

TEST_CASE("MlpBf16 rounded activations: layers chain as single layers with the activation between", "[bf16]") {
  const gea::Mlp mlp({45, 70, 33, 21}, gea::Activation::relu, 11);
  const gea::MlpBf16 bf(mlp, rounded);
  const Matrix x = random_matrix(5, 45, 12);
  Matrix a = x;
  for (Index l = 0; l < mlp.num_layers(); ++l) {
    gea::Mlp one({mlp.widths()[l], mlp.widths()[l + 1]}, gea::Activation::identity, 0);
    one.weight(0) = mlp.weight(l);
    one.bias(0) = mlp.bias(l);
    a = gea::MlpBf16(one, rounded).predict(a);
    if (l + 1 < mlp.num_layers()) a = a.cwiseMax(0.0f);
  }
  const Matrix y = bf.predict(x);
  CHECK(y == a);
  // A reused workspace, a strided output, an empty batch.
  gea::MlpBf16::Workspace ws;
  Matrix wide = Matrix::Zero(5, 30);
  bf.predict_into(x, wide.leftCols(21), ws);
  bf.predict_into(x, wide.leftCols(21), ws);
  CHECK(Matrix(wide.leftCols(21)) == y);
  CHECK(bf.predict(Matrix(0, 45)).rows() == 0);
  // Against float32: within a few bfloat16 roundings, and not float32's bits.
  const Matrix yf = mlp.predict(x);
  const double err = gea_test::rel_err(y, yf.cast<double>());
  CHECK(err > 0);
  CHECK(err < 0.05);
}

TEST_CASE("bf16 dot kernel: the AVX512-BF16 and portable paths give the same bits", "[bf16]") {
  if (!bf16::has_avx512_bf16()) WARN("no AVX512-BF16 on this machine or compiler: only the portable path runs");
  const Index out = 37, in = 203, depth = bf16::padded_pairs(in);
  const Matrix wf = random_matrix(out, in, 21);
  std::vector<std::uint16_t> w(std::size_t(out * depth), 0);
  bf16::round_rows(wf.data(), in, out, in, w.data(), depth);
  const gea::Vector<float> b = random_matrix(out, 1, 22);
  for (Index n : {1, 2, 3, 4, 5, 9}) {
    INFO("rows " << n);
    const Matrix xf = random_matrix(n, in, 23 + std::uint64_t(n));
    std::vector<std::uint16_t> x(std::size_t(n * depth), 1);
    bf16::round_rows(xf.data(), in, n, in, x.data(), depth);
    Matrix y0 = Matrix::Constant(n, out, NAN), y1 = y0;
    bf16::linear_rounded({w.data(), depth, b.data(), out, depth, x.data(), depth, n, y0.data(), out},
                         bf16::DotIsa::portable);
    CHECK(y0.allFinite());
    if (!bf16::has_avx512_bf16()) continue;
    bf16::linear_rounded({w.data(), depth, b.data(), out, depth, x.data(), depth, n, y1.data(), out},
                         bf16::DotIsa::avx512_bf16);
    // Normal inputs and sums: the instruction's flush of subnormals never
    // comes into play, so the bits agree.
    CHECK(y0 == y1);
  }
}

TEST_CASE("MlpBf16 rounded activations: the same bits at 1 and 2 threads", "[bf16][threads]") {
  const int saved = gea::num_threads();
  const gea::Mlp mlp({300, 4100, 21}, gea::Activation::relu, 31);
  const gea::MlpBf16 bf(mlp, rounded);
  const Matrix x = random_matrix(3, 300, 32);
  gea::set_num_threads(1);
  const Matrix y1 = bf.predict(x);
  gea::set_num_threads(2);
  const Matrix y2 = bf.predict(x);
  gea::set_num_threads(saved);
  CHECK(y1 == y2);
}

TEST_CASE("MlpBf16 options: the default keeps float32 activations bit for bit, bad options are refused", "[bf16][errors]") {
  const gea::Mlp mlp({45, 70, 21}, gea::Activation::relu, 41);
  const gea::MlpBf16 plain(mlp);
  CHECK(plain.options().activations == gea::Bf16Activations::keep);
  const gea::MlpBf16 keep(mlp, gea::MlpBf16Options{gea::Bf16Activations::keep});
  const gea::MlpBf16 round(mlp, rounded);
  CHECK(round.options().activations == gea::Bf16Activations::round);
  const Matrix x = random_matrix(6, 45, 42);
  CHECK(keep.predict(x) == plain.predict(x));
  CHECK(round.predict(x) != plain.predict(x));
  CHECK(round.weight(1) == plain.weight(1));  // the same rounded weights
  GEA_REQUIRE_THROWS(gea::MlpBf16(mlp, gea::MlpBf16Options{gea::Bf16Activations(7)}), gea::value_error,
                     Catch::Contains("gea::MlpBf16::MlpBf16(): options.activations is 7"));
  gea::MlpBf16::Workspace ws;
  Matrix wrong(6, 20);
  GEA_REQUIRE_THROWS(round.predict_into(x, wrong, ws), gea::shape_error, Catch::Contains("gea::MlpBf16::predict_into()"));
}

TEST_CASE("bf16 round_rows: both paths give round()'s bits, padding zero", "[bf16]") {
  const float inf = INFINITY;
  std::vector<float> v = {0.0f, -0.0f, 1.0f, 1.00390625f, 1.01171875f, 3.0e38f, -3.4e38f, inf, -inf, NAN, -NAN,
                          1e-40f, -1e-40f, 1.1754944e-38f, 65504.0f, 0.1f, -2.5f};
  const Matrix r = random_matrix(1, 40, 51);
  v.insert(v.end(), r.data(), r.data() + r.size());
  const Index k = Index(v.size()), ld = bf16::padded_pairs(k);
  for (auto isa : {bf16::DotIsa::portable, bf16::DotIsa::avx512_bf16}) {
    if (isa == bf16::DotIsa::avx512_bf16 && !bf16::has_avx512_bf16()) continue;
    std::vector<std::uint16_t> d(std::size_t(2 * ld), 0xabcd);
    bf16::round_rows(v.data(), 0, 2, k, d.data(), ld, isa);  // the same row twice
    for (Index row = 0; row < 2; ++row) {
      for (Index i = 0; i < k; ++i) CHECK(d[std::size_t(row * ld + i)] == bf16::round(v[std::size_t(i)]));
      for (Index i = k; i < ld; ++i) CHECK(d[std::size_t(row * ld + i)] == 0);
    }
  }
}
