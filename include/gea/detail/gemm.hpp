// gea/detail/gemm.hpp: the one matrix-product kernel every large product in gea
// goes through, C = alpha * op(A) * op(B) + beta * C on row-major buffers.
//
// By default it calls Eigen's blocked GEMM (GEBP) with a packing workspace the
// plan keeps, so repeated products of one shape allocate nothing (Eigen's own
// operator* allocates its packing buffers on every call). Defining
// GEA_USE_CBLAS (the CMake option of the same name sets it on gea::gea for the
// whole program) routes the products to cblas_?gemm instead, e.g. OpenBLAS.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <type_traits>

#include "gea/matrix.hpp"

#ifdef GEA_USE_CBLAS
#include <cblas.h>
#endif

namespace gea::detail {

template <class Scalar>
class GemmPlan {
 public:
  GemmPlan() = default;
  // The workspace is a cache: a copy starts without one.
  GemmPlan(const GemmPlan&) {}
  GemmPlan& operator=(const GemmPlan&) { return *this; }
  GemmPlan(GemmPlan&&) noexcept = default;
  GemmPlan& operator=(GemmPlan&&) noexcept = default;

  /// C[m x n] = alpha * op(A)[m x k] * op(B)[k x n] + beta * C, all row-major;
  /// lda, ldb, ldc are row strides of the stored (untransposed) buffers.
  /// The transposes are template arguments so that a translation unit
  /// instantiates Eigen's product kernel only for the forms it uses (each
  /// costs compile time); run(trans_a, trans_b, ...) chooses at run time.
  template <bool TransA, bool TransB>
  void run(Index m, Index n, Index k, Scalar alpha, const Scalar* a, Index lda, const Scalar* b,
           Index ldb, Scalar beta, Scalar* c, Index ldc) {
    if (m == 0 || n == 0) return;
#ifdef GEA_USE_CBLAS
    if constexpr (std::is_same_v<Scalar, float> || std::is_same_v<Scalar, double>) {
      const auto ta = TransA ? CblasTrans : CblasNoTrans;
      const auto tb = TransB ? CblasTrans : CblasNoTrans;
      if constexpr (std::is_same_v<Scalar, float>)
        cblas_sgemm(CblasRowMajor, ta, tb, int(m), int(n), int(k), alpha, a, int(lda), b, int(ldb),
                    beta, c, int(ldc));
      else
        cblas_dgemm(CblasRowMajor, ta, tb, int(m), int(n), int(k), alpha, a, int(lda), b, int(ldb),
                    beta, c, int(ldc));
      return;
    }
#endif
    scale_output(m, n, beta, c, ldc);
    if (k == 0) return;
    if (m == 1) {
      // One row: a matrix-vector product, which needs no packing of op(B).
      using VecMap = Eigen::Map<const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>, 0, Eigen::InnerStride<>>;
      using OutMap = Eigen::Map<Eigen::Matrix<Scalar, Eigen::Dynamic, 1>>;
      const VecMap x(a, k, Eigen::InnerStride<>(TransA ? lda : 1));
      OutMap y(c, n);
      if constexpr (TransB) {
        Eigen::Map<const RowMatrix<Scalar>, 0, Eigen::OuterStride<>> bt(b, n, k, Eigen::OuterStride<>(ldb));
        y.noalias() += alpha * (bt * x);
      } else {
        Eigen::Map<const RowMatrix<Scalar>, 0, Eigen::OuterStride<>> bm(b, k, n, Eigen::OuterStride<>(ldb));
        y.noalias() += alpha * (bm.transpose() * x);
      }
      return;
    }
    prepare(m, n, k);
    // op(A) of a row-major buffer is row-major; its transpose is column-major.
    constexpr int R = Eigen::RowMajor, C = Eigen::ColMajor;
    product<TransA ? C : R, TransB ? C : R>(m, n, k, a, lda, b, ldb, c, ldc, alpha);
  }

  /// run<TransA, TransB>() with the transposes chosen at run time.
  void run(bool trans_a, bool trans_b, Index m, Index n, Index k, Scalar alpha, const Scalar* a,
           Index lda, const Scalar* b, Index ldb, Scalar beta, Scalar* c, Index ldc) {
    if (!trans_a && !trans_b)
      run<false, false>(m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
    else if (!trans_a && trans_b)
      run<false, true>(m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
    else if (trans_a && !trans_b)
      run<true, false>(m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
    else
      run<true, true>(m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
  }

 private:
  using Blocking = Eigen::internal::gemm_blocking_space<Eigen::RowMajor, Scalar, Scalar,
                                                        Eigen::Dynamic, Eigen::Dynamic,
                                                        Eigen::Dynamic>;

  static void scale_output(Index m, Index n, Scalar beta, Scalar* c, Index ldc) {
    if (beta == Scalar(1)) return;
    Eigen::Map<RowMatrix<Scalar>, 0, Eigen::OuterStride<>> out(c, m, n, Eigen::OuterStride<>(ldc));
    if (beta == Scalar(0))
      out.setZero();  // as BLAS: beta = 0 ignores whatever C held, NaN included
    else
      out *= beta;
  }

  void prepare(Index m, Index n, Index k) {
    if (blocking_ && m == m_ && n == n_ && k == k_) return;
    blocking_ = std::make_unique<Blocking>(m, n, k, 1, true);
    blocking_->allocateAll();
    m_ = m;
    n_ = n;
    k_ = k;
  }

  template <int OrderA, int OrderB>
  void product(Index m, Index n, Index k, const Scalar* a, Index lda, const Scalar* b, Index ldb,
               Scalar* c, Index ldc, Scalar alpha) {
    Eigen::internal::general_matrix_matrix_product<Index, Scalar, OrderA, false, Scalar, OrderB,
                                                   false, Eigen::RowMajor, 1>::run(m, n, k, a, lda,
                                                                                   b, ldb, c, 1,
                                                                                   ldc, alpha,
                                                                                   *blocking_);
  }

  std::unique_ptr<Blocking> blocking_;
  Index m_ = -1, n_ = -1, k_ = -1;
};

}  // namespace gea::detail
