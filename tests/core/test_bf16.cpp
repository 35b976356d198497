#include <catch2/catch.hpp>

#include <gea/nn/mlp_bf16.hpp>
#include <gea/io/safetensors.hpp>
#include <gea/threads.hpp>

#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "gea_test.hpp"

namespace {

using gea::Index;
using Matrix = gea::RowMatrix<float>;
using MatrixD = gea::RowMatrix<double>;
namespace bf16 = gea::detail::bf16;

std::uint32_t bits_of(float f) {
  std::uint32_t b;
  std::memcpy(&b, &f, 4);
  return b;
}

float float_of(std::uint32_t b) {
  float f;
  std::memcpy(&f, &b, 4);
  return f;
}

struct ThreadCount {
  int saved = gea::num_threads();
  ~ThreadCount() { gea::set_num_threads(saved); }
};

// Unit roundoff of bfloat16 (8 significant bits, 7 stored) and of float32
// (24): rounding to nearest moves w by at most u |w|.
constexpr double u_bf16 = 1.0 / 256;
constexpr double u_f32 = 1.0 / (1 << 24);
// Higham's gamma_k: a float sum of k products is off by at most gamma_k times
// the sum of their magnitudes, whatever the order of the sum.
double gamma_f32(Index k) { return double(k) * u_f32 / (1 - double(k) * u_f32); }

// Elementwise bound on |MlpBf16(x) - Mlp(x)| for a relu or identity MLP
// (both 1-Lipschitz and exact in float). Both are compared with the exact
// result a_l (computed in double): each layer's error e grows to
//   float32 MLP:  |W| e + gamma (|W| (|a| + e) + |b|)
//   bf16 MLP:     |W'| e + u_bf16 |W| |a| + gamma (|W'| (|a| + e) + |b|)
// with W' the rounded weights (|W' - W| <= u_bf16 |W|) and gamma the float
// summation bound of a layer's k + 1 terms.
MatrixD error_bound(const gea::Mlp& mlp, const gea::MlpBf16& bf, const Matrix& x) {
  MatrixD a = x.cast<double>();
  MatrixD e_f = MatrixD::Zero(x.rows(), x.cols()), e_b = e_f;
  for (Index l = 0; l < mlp.num_layers(); ++l) {
    const MatrixD w = mlp.weight(l).cast<double>(), wa = w.cwiseAbs();
    const MatrixD wb = bf.weight(l).cast<double>().cwiseAbs();
    const Eigen::RowVectorXd b = mlp.bias(l).cast<double>().transpose(), ba = b.cwiseAbs();
    const double g = gamma_f32(mlp.widths()[l] + 1);
    const MatrixD aa = a.cwiseAbs();
    const MatrixD wa_a = aa * wa.transpose();
    MatrixD next_f = e_f * wa.transpose() + g * ((aa + e_f) * wa.transpose());
    MatrixD next_b = e_b * wb.transpose() + u_bf16 * wa_a + g * ((aa + e_b) * wb.transpose());
    next_f.rowwise() += g * ba;
    next_b.rowwise() += g * ba;
    a = a * w.transpose();
    a.rowwise() += b;
    if (l + 1 < mlp.num_layers() && mlp.activation() == gea::Activation::relu) a = a.cwiseMax(0.0);
    e_f = next_f;
    e_b = next_b;
  }
  return e_f + e_b;
}

Matrix random_matrix(Index rows, Index cols, std::uint64_t seed, double scale = 1) {
  gea::Rng rng(seed);
  Matrix m(rows, cols);
  for (Index i = 0; i < m.size(); ++i) m.data()[i] = float(scale * rng.normal());
  return m;
}

gea::Mlp mlp_from_fixture(const gea::SafetensorsFile& file, const std::string& act) {
  gea::Mlp mlp = gea::Mlp::zeros({5, 8, 3}, gea::from_string<gea::Activation>(act));
  for (Index l = 0; l < mlp.num_layers(); ++l) {
    const std::string p = act + ".layers." + std::to_string(l);
    mlp.weight(l) = file.matrix<float>(p + ".weight", mlp.widths()[l + 1], mlp.widths()[l]);
    mlp.bias(l) = file.vector<float>(p + ".bias", mlp.widths()[l + 1]);
  }
  return mlp;
}

}  // namespace

TEST_CASE("bf16 rounding matches torch's Tensor.bfloat16() bit for bit", "[bf16][golden]") {
  const auto file = gea::SafetensorsFile::load(gea_test::data("bf16.safetensors"));
  const std::vector<float> values = file.tensor<float>("values");
  const std::vector<std::int32_t> expected = file.tensor<std::int32_t>("values.bits");
  const std::vector<float> widened = file.tensor<float>("values.bf16");
  REQUIRE(values.size() == expected.size());
  REQUIRE(values.size() > 4000);
  Index nans = 0;
  for (std::size_t i = 0; i < values.size(); ++i) {
    INFO("value " << i << ": float bits 0x" << std::hex << bits_of(values[i]) << ", torch 0x" << expected[i]);
    const std::uint16_t got = bf16::round(values[i]);
    if (std::isnan(values[i])) {
      // torch writes 0xffff for every NaN here (0x7fc0 on its scalar path);
      // gea keeps the sign and top payload bits and sets the quiet bit.
      ++nans;
      REQUIRE(std::isnan(bf16::widen(got)));
      REQUIRE(std::isnan(widened[i]));
      REQUIRE(got == std::uint16_t((bits_of(values[i]) >> 16) | 0x40));
    } else {
      REQUIRE(got == std::uint16_t(expected[i]));
      REQUIRE(bits_of(bf16::widen(got)) == bits_of(widened[i]));
    }
  }
  REQUIRE(nans >= 8);
}

TEST_CASE("bf16 rounding: ties to even, overflow to inf, NaN never inf", "[bf16]") {
  CHECK(bf16::round(float_of(0x3f808000u)) == 0x3f80);  // tie, even below
  CHECK(bf16::round(float_of(0x3f818000u)) == 0x3f82);  // tie, even above
  CHECK(bf16::round(float_of(0x7f7fffffu)) == 0x7f80);  // FLT_MAX -> inf
  CHECK(bf16::round(float_of(0xff7fffffu)) == 0xff80);
  CHECK(bf16::round(float_of(0x7f800001u)) == 0x7fc0);  // a signalling NaN whose rounding would carry into inf
  CHECK(bf16::round(float_of(0xff800001u)) == 0xffc0);
  CHECK(bf16::round(float_of(0x80000000u)) == 0x8000);
  for (std::uint32_t h = 0; h < 0x10000u; ++h)  // every bfloat16 survives the round trip
    if (!std::isnan(bf16::widen(std::uint16_t(h)))) REQUIRE(bf16::round(bf16::widen(std::uint16_t(h))) == h);
}

TEST_CASE("MlpBf16 matches PyTorch with bf16 weights", "[bf16][golden]") {
  const auto file = gea::SafetensorsFile::load(gea_test::data("bf16.safetensors"));
  for (const char* act : {"relu", "gelu"}) {
    INFO("activation " << act);
    const gea::Mlp mlp = mlp_from_fixture(file, act);
    const gea::MlpBf16 bf(mlp);
    CHECK(bf.activation() == mlp.activation());
    CHECK(bf.widths() == mlp.widths());
    for (Index l = 0; l < mlp.num_layers(); ++l)
      for (Index i = 0; i < mlp.weight(l).size(); ++i)
        REQUIRE(bf.weight(l).data()[i] == bf16::widen(bf16::round(mlp.weight(l).data()[i])));
    const Matrix x = file.matrix<float>(std::string(act) + ".x");
    const Matrix y = bf.predict(x);
    const Matrix expected = file.matrix<float>(std::string(act) + ".y");
    CHECK(gea_test::rel_err(y, expected) < 1e-6);
    // The float32 MLP is off by the weight rounding: far more than the above.
    CHECK(gea_test::rel_err(mlp.predict(x), expected) > 1e-4);
  }
}

TEST_CASE("MlpBf16 stays within the derived bound of the float32 MLP", "[bf16]") {
  // Widths off the multiple of 16 exercise the row padding; batch 6 both row tiles.
  for (auto act : {gea::Activation::relu, gea::Activation::identity}) {
    INFO("activation " << gea::to_string(act));
    const gea::Mlp mlp({300, 517, 260, 21}, act, 7);
    const gea::MlpBf16 bf(mlp);
    const Matrix x = random_matrix(6, 300, 3);
    const Matrix yf = mlp.predict(x);
    const Matrix yb = bf.predict(x);
    const MatrixD bound = error_bound(mlp, bf, x);
    const MatrixD err = (yb.cast<double>() - yf.cast<double>()).cwiseAbs();
    CHECK((err.array() <= bound.array()).all());
    // The weights were rounded, and the outputs show it.
    CHECK(err.maxCoeff() > 1e-5 * yf.cwiseAbs().maxCoeff());
  }
}

TEST_CASE("MlpBf16 on GEA's action decoder: each layer within its bound, the whole within the rounding's spread", "[bf16][large]") {
  const gea::Mlp mlp({1024, 4096, 4096, 4096, 21}, gea::Activation::relu, 11);
  const gea::MlpBf16 bf(mlp);
  CHECK(bf.bytes() == std::size_t(mlp.num_parameters() - (3 * 4096 + 21)) * 2);
  const Matrix x = random_matrix(2, 1024, 5);
  // Layer by layer on the float32 MLP's own activations, the worst-case bound
  // of error_bound() is tight up to the random signs of the rounding errors.
  Matrix a = x;
  for (Index l = 0; l < mlp.num_layers(); ++l) {
    INFO("layer " << l);
    const bool last = l + 1 == mlp.num_layers();
    gea::Mlp layer = gea::Mlp::zeros({mlp.widths()[l], mlp.widths()[l + 1]}, gea::Activation::identity);
    layer.weight(0) = mlp.weight(l);
    layer.bias(0) = mlp.bias(l);
    const gea::MlpBf16 layer_bf(layer);
    const Matrix yf = layer.predict(a);
    const MatrixD bound = error_bound(layer, layer_bf, a);
    const MatrixD err = (layer_bf.predict(a).cast<double>() - yf.cast<double>()).cwiseAbs();
    CHECK((err.array() <= bound.array()).all());
    CHECK(err.maxCoeff() > 1e-3 * bound.maxCoeff());  // and the bound is not vacuous
    a = last ? yf : Matrix(yf.cwiseMax(0.0f));
  }
  // Through four layers the worst case grows with |W| and says little; the
  // rounding errors are independent with zero mean and an rms of at most
  // u_bf16 |w| / sqrt(3) (uniform over half an ulp), so each layer adds about
  // that much relative rms error and L layers sqrt(L) times it: 4.5e-3 here.
  // Measured with seeds 1 and 2 and 8 inputs: rms 3.0e-3 to 3.3e-3 of the
  // output rms, max 2.9e-3 to 3.9e-3 of max |y|.
  const Matrix yf = mlp.predict(x);
  const Matrix yb = bf.predict(x);
  const double spread = std::sqrt(double(mlp.num_layers())) * u_bf16 / std::sqrt(3.0);
  CHECK((yb - yf).norm() < 2 * spread * yf.norm());
  CHECK((yb - yf).norm() > 0.1 * spread * yf.norm());
}

TEST_CASE("MlpBf16 gives the same bits at 1 and 2 threads", "[bf16][threads]") {
  ThreadCount keep;
  const gea::MlpBf16 bf(gea::Mlp({1024, 4096, 37}, gea::Activation::gelu, 3));
  for (Index batch : {1, 3, 8}) {
    INFO("batch " << batch);
    const Matrix x = random_matrix(batch, 1024, 9);
    gea::MlpBf16::Workspace ws;
    Matrix one(batch, 37), two(batch, 37);
    gea::set_num_threads(1);
    bf.predict_into(x, one, ws);
    gea::set_num_threads(2);
    bf.predict_into(x, two, ws);
    REQUIRE(std::memcmp(one.data(), two.data(), sizeof(float) * std::size_t(one.size())) == 0);
  }
}

TEST_CASE("MlpBf16 takes a strided input and output, an empty batch and a reused workspace", "[bf16]") {
  const gea::Mlp mlp({32, 20, 5}, gea::Activation::tanh, 4);
  const gea::MlpBf16 bf(mlp);
  const Matrix wide = random_matrix(3, 40, 8);
  const Matrix x = wide.leftCols(32);
  const Matrix dense = bf.predict(x);
  gea::MlpBf16::Workspace ws;
  Matrix out = Matrix::Constant(3, 9, -7.0f);  // the output as a block of a wider matrix
  bf.predict_into(wide.leftCols(32), out.leftCols(5), ws);
  CHECK(out.leftCols(5) == dense);
  CHECK((out.rightCols(4).array() == -7.0f).all());  // nothing written past the block
  Matrix y(3, 5);
  bf.predict_into(x, y, ws);
  CHECK(y == dense);
  Matrix none(0, 5);
  bf.predict_into(Matrix(0, 32), none, ws);
  bf.predict_into(x, y, ws);  // the workspace sized for batch 0 serves batch 3 again
  CHECK(y == dense);
}

TEST_CASE("MlpBf16 rejects a wrong input shape and an empty MLP", "[bf16][errors]") {
  const gea::MlpBf16 bf(gea::Mlp({21, 16, 4}));
  gea::MlpBf16::Workspace ws;
  Matrix y(7, 4);
  GEA_REQUIRE_THROWS(bf.predict_into(Matrix::Zero(7, 8), y, ws), gea::shape_error,
                     Catch::Equals("gea::MlpBf16::predict_into(): input must have 21 columns, got 7 x 8"));
  Matrix wrong(7, 3);
  GEA_REQUIRE_THROWS(bf.predict_into(Matrix::Zero(7, 21), wrong, ws), gea::shape_error,
                     Catch::Equals("gea::MlpBf16::predict_into(): output must be 7 x 4, got 7 x 3"));
  GEA_REQUIRE_THROWS(bf.weight(2), gea::value_error, Catch::Contains("layer 2 is outside [0, 2)"));
  GEA_REQUIRE_THROWS(gea::MlpBf16().predict(Matrix::Zero(1, 1)), gea::logic_error,
                     Catch::Contains("gea::MlpBf16::predict_into(): the MLP has no layers"));
}

TEST_CASE("bf16 kernel: the AVX-512 and portable paths agree up to float summation", "[bf16]") {
  if (!bf16::has_avx512()) {
    WARN("no AVX-512 on this machine or compiler: only the portable path is checked");
  }
  const Index out = 37, in = 203, depth = bf16::padded(in);
  Matrix wf = random_matrix(out, in, 21);
  std::vector<std::uint16_t> w(std::size_t(out * depth), 0);
  for (Index o = 0; o < out; ++o)
    for (Index i = 0; i < in; ++i) {
      w[std::size_t(o * depth + i)] = bf16::round(wf(o, i));
      wf(o, i) = bf16::widen(w[std::size_t(o * depth + i)]);
    }
  const gea::Vector<float> b = random_matrix(out, 1, 22);
  for (Index n : {1, 2, 3, 4, 5, 9}) {
    INFO("rows " << n);
    Matrix x = Matrix::Zero(n, depth);
    x.leftCols(in) = random_matrix(n, in, 23 + std::uint64_t(n));
    const MatrixD exact = (x.leftCols(in).cast<double>() * wf.cast<double>().transpose()).rowwise() +
                          b.cast<double>().transpose();
    MatrixD tol = x.leftCols(in).cast<double>().cwiseAbs() * wf.cast<double>().cwiseAbs().transpose();
    tol.rowwise() += b.cast<double>().cwiseAbs().transpose();
    tol *= gamma_f32(in + 1);
    for (auto isa : {bf16::Isa::portable, bf16::Isa::avx512}) {
      if (isa == bf16::Isa::avx512 && !bf16::has_avx512()) continue;
      Matrix y = Matrix::Constant(n, out, NAN);
      bf16::linear({w.data(), depth, b.data(), out, depth, x.data(), depth, n, y.data(), out}, isa);
      CHECK(((y.cast<double>() - exact).cwiseAbs().array() <= tol.array()).all());
    }
  }
}
