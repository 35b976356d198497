// The row-major rule: a parameter that means a list of values takes a vector
// and refuses a matrix with a shape_error (gea/matrix.hpp, ConstVectorRef and
// VectorRef), where Eigen::Ref would take a column-major matrix's first column.
#include <catch2/catch.hpp>

#include <gea/matrix.hpp>
#include <gea/nn/optim.hpp>
#include <gea/rvq/quantizer.hpp>

namespace {

float sum_of(const gea::ConstVectorRef<float>& v) { return v.sum(); }
void fill(gea::VectorRef<float> v, float x) { v.setConstant(x); }

}  // namespace

TEST_CASE("ConstVectorRef binds vectors, rows, columns and expressions", "[core][layout]") {
  gea::RowMatrix<float> m(3, 2);
  m << 1, 2, 3, 4, 5, 6;
  const Eigen::MatrixXf c = m;
  gea::Vector<float> v = Eigen::VectorXf::LinSpaced(4, 1, 4);
  CHECK(sum_of(v) == 10);
  CHECK(sum_of(m.row(1)) == 7);
  CHECK(sum_of(c.col(1)) == 12);
  CHECK(sum_of(v * 2.0f) == 20);
  CHECK(sum_of(v.segment(1, 2)) == 5);
  CHECK(sum_of(gea::Vector<float>()) == 0);
  CHECK(sum_of(m.reshaped<Eigen::RowMajor>()) == 21);
}

TEST_CASE("ConstVectorRef and VectorRef refuse a matrix of values", "[core][layout]") {
  gea::RowMatrix<float> m(3, 2);
  m << 1, 2, 3, 4, 5, 6;
  Eigen::MatrixXf c = m;
  // Without the check a release build sums c's first column (9), a debug build aborts.
  CHECK_THROWS_AS(sum_of(c), gea::shape_error);
  CHECK_THROWS_AS(sum_of(m), gea::shape_error);
  CHECK_THROWS_WITH(sum_of(c), Catch::Contains("got a 3 x 2 matrix"));
  CHECK_THROWS_AS(sum_of(gea::RowMatrix<float>(0, 3)), gea::shape_error);
  CHECK_THROWS_AS(fill(c, 1.0f), gea::shape_error);
  CHECK(c(0, 0) == 1);
  gea::Vector<float> v(3);
  fill(v, 2.0f);
  fill(c.col(1), 7.0f);
  CHECK(v.sum() == 6);
  CHECK(c.col(1).sum() == 21);
  CHECK(c(0, 0) == 1);
}

TEST_CASE("Flat-buffer setters refuse a matrix instead of reading its first column", "[core][layout]") {
  gea::RvqOptions options;
  options.levels = 2;
  options.codebook_size = 3;
  options.dim = 2;
  gea::ResidualVQ rvq(options, 1);
  // A 12 x 2 column-major matrix: Eigen::Ref would take its first column,
  // exactly the Q*K*D = 12 values expected, and drop the rest silently.
  const Eigen::MatrixXf books = Eigen::MatrixXf::Ones(12, 2);
  CHECK_THROWS_AS(rvq.set_codebooks(books), gea::shape_error);
  CHECK_FALSE(rvq.initialized());
  rvq.set_codebooks(gea::Vector<float>::Ones(12));
  CHECK(rvq.initialized());
  const Eigen::MatrixXf counts = Eigen::MatrixXf::Ones(6, 2);
  CHECK_THROWS_AS(rvq.set_ema_state(counts, gea::Vector<float>::Ones(12)), gea::shape_error);
}

TEST_CASE("AdamW and clip_grad_norm refuse matrices of parameters", "[core][layout]") {
  gea::AdamW opt(6);
  Eigen::MatrixXf params = Eigen::MatrixXf::Ones(3, 2), grads = Eigen::MatrixXf::Ones(3, 2);
  CHECK_THROWS_AS(opt.step(params, grads), gea::shape_error);
  CHECK_THROWS_AS(gea::clip_grad_norm<float>(grads, 1.0), gea::shape_error);
  CHECK((params.array() == 1.0f).all());
}
