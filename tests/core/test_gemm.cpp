#include <catch2/catch.hpp>

#include <gea/detail/gemm.hpp>

#include "gea_test.hpp"

// Every transposition, a single row (the matrix-vector path) and a block
// (the blocked path), against a plain Eigen product in double.
TEST_CASE("GemmPlan computes alpha op(A) op(B) + beta C", "[gemm]") {
  gea::detail::GemmPlan<float> plan;
  for (gea::Index m : {1, 3, 37}) {
    for (int t = 0; t < 4; ++t) {
      const bool ta = t & 1, tb = t & 2;
      const gea::Index n = 29, k = 45;
      gea::RowMatrix<float> a = gea::RowMatrix<float>::Random(ta ? k : m, ta ? m : k);
      gea::RowMatrix<float> b = gea::RowMatrix<float>::Random(tb ? n : k, tb ? k : n);
      for (float beta : {0.0f, 1.0f, -0.5f}) {
        INFO("m " << m << " transA " << ta << " transB " << tb << " beta " << beta);
        gea::RowMatrix<float> c = gea::RowMatrix<float>::Random(m, n);
        const Eigen::MatrixXd opa = ta ? Eigen::MatrixXd(a.cast<double>().transpose()) : Eigen::MatrixXd(a.cast<double>());
        const Eigen::MatrixXd opb = tb ? Eigen::MatrixXd(b.cast<double>().transpose()) : Eigen::MatrixXd(b.cast<double>());
        const Eigen::MatrixXd expected = 1.5 * opa * opb + double(beta) * c.cast<double>();
        plan.run(ta, tb, m, n, k, 1.5f, a.data(), a.cols(), b.data(), b.cols(), beta, c.data(), n);
        REQUIRE(gea_test::rel_err(c, expected) < 1e-5);
      }
    }
  }
}

TEST_CASE("GemmPlan with beta 0 ignores NaN in C, as BLAS does", "[gemm]") {
  gea::detail::GemmPlan<double> plan;
  gea::RowMatrix<double> a = gea::RowMatrix<double>::Ones(2, 3), b = gea::RowMatrix<double>::Ones(3, 2);
  gea::RowMatrix<double> c = gea::RowMatrix<double>::Constant(2, 2, std::nan(""));
  plan.run(false, false, 2, 2, 3, 1.0, a.data(), 3, b.data(), 2, 0.0, c.data(), 2);
  REQUIRE(c.isApproxToConstant(3.0));
}
