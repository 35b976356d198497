// gea/detail/gemm.hpp: the one matrix-product kernel every large product in gea
// goes through, C = alpha * op(A) * op(B) + beta * C on row-major buffers.
//
// By default it calls Eigen's blocked GEMM (GEBP) with a packing workspace the
// plan keeps, so repeated products of one shape allocate nothing (Eigen's own
// operator* allocates its packing buffers on every call). Defining
// GEA_USE_CBLAS (the CMake option of the same name sets it on gea::gea for the
// whole program) routes the products to cblas_?gemm instead, e.g. OpenBLAS.
//
// Large products are cut into slices of C, one per thread of gea's pool
// (gea/threads.hpp): whole 64-row or 64-column blocks for a GEMM, output
// slices for a one-row product. Every slice is packed with the depth blocking
// of the whole product, so the thread count does not change the numbers.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <memory>
#include <type_traits>
#include <vector>

#include "gea/detail/thread_pool.hpp"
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
    run_impl<TransA, TransB, true>(m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
  }

  /// run<TransA, TransB>() for a caller whose products never have one row
  /// (m != 1), always through the blocked kernel: the matrix-vector paths
  /// (one row, and 2-16 rows against a weight matrix) are then not compiled,
  /// which a translation unit with only such products would pay for in
  /// compile time. The RVQ distances use it, so their sums keep one order at
  /// every batch above 8 rows.
  template <bool TransA, bool TransB>
  void run_many_rows(Index m, Index n, Index k, Scalar alpha, const Scalar* a, Index lda, const Scalar* b,
                     Index ldb, Scalar beta, Scalar* c, Index ldc) {
    GEA_ASSERT(m != 1);
    run_impl<TransA, TransB, false>(m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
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

  template <bool TransA, bool TransB, bool MatrixVector>
  void run_impl(Index m, Index n, Index k, Scalar alpha, const Scalar* a, Index lda, const Scalar* b,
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
    if constexpr (MatrixVector) {
      if (m == 1) {
        gemv<TransA, TransB>(n, k, alpha, a, lda, b, ldb, c);
        return;
      }
    }
    if constexpr (MatrixVector && !TransA && TransB) {
      // A few rows against a weight matrix (an MLP layer at batch 2-16):
      // blocked packing would read and write the whole weight once more per
      // call, so each block of weight rows is read once and applied to
      // every row while it sits in cache.
      if (m <= few_rows_max) {
        few_rows(m, n, k, alpha, a, lda, b, ldb, c, ldc);
        return;
      }
    }
    // The larger side of C is cut into slices, one per thread, each an
    // independent product. The cuts fall on the boundaries of Eigen's own
    // blocks of that side (or of its register blocks when one block spans it),
    // so every entry of C goes through the same kernel path as unsplit.
    const bool by_rows = m > n;
    const Index side = by_rows ? m : n;
    prepare(m, n, k, 1);
    // The blocking is for the transposed, column-major product Eigen runs:
    // its mc() cuts our columns and its nc() our rows.
    const Index block = by_rows ? blocking_[0]->nc() : blocking_[0]->mc();
    using Traits = Eigen::internal::gebp_traits<Scalar, Scalar>;
    const Index grain = block < side ? block : Index(by_rows ? Traits::nr : Traits::mr) * 4;
    const Slices slices = slice_work(side, grain, double(m) * double(n) * double(k), min_macs_per_part);
    prepare(m, n, k, slices.parts);
    constexpr int R = Eigen::RowMajor, C = Eigen::ColMajor;
    ThreadPool::current().parallel_for(slices.parts, [&](int p) {
      const Index begin = slices.begin(p), len = slices.end(p) - begin;
      // op(A) of a row-major buffer is row-major; its transpose is column-major.
      if (by_rows)
        product<TransA ? C : R, TransB ? C : R>(len, n, k, a + (TransA ? begin : begin * lda), lda, b,
                                                ldb, c + begin * ldc, ldc, alpha, *blocking_[std::size_t(p)]);
      else
        product<TransA ? C : R, TransB ? C : R>(m, len, k, a, lda, b + (TransB ? begin * ldb : begin),
                                                ldb, c + begin, ldc, alpha, *blocking_[std::size_t(p)]);
    });
  }

  static void scale_output(Index m, Index n, Scalar beta, Scalar* c, Index ldc) {
    if (beta == Scalar(1)) return;
    Eigen::Map<RowMatrix<Scalar>, 0, Eigen::OuterStride<>> out(c, m, n, Eigen::OuterStride<>(ldc));
    if (beta == Scalar(0))
      out.setZero();  // as BLAS: beta = 0 ignores whatever C held, NaN included
    else
      out *= beta;
  }

  // Below these sizes per slice a product stays in one thread (detail::slice_work).
  static constexpr double min_macs_per_part = double(1 << 21);
  static constexpr double min_gemv_values_per_part = double(1 << 16);
  // A one-row product is cut at multiples of 64 outputs (Eigen's kernels take
  // rows of a matrix-vector product 8 or 4 at a time).
  static constexpr Index gemv_grain = 64;

  // One row: a matrix-vector product, which needs no packing of op(B); its
  // outputs are cut into slices, one per thread.
  template <bool TransA, bool TransB>
  static void gemv(Index n, Index k, Scalar alpha, const Scalar* a, Index lda, const Scalar* b, Index ldb,
                   Scalar* c) {
    using VecMap = Eigen::Map<const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>, 0, Eigen::InnerStride<>>;
    using OutMap = Eigen::Map<Eigen::Matrix<Scalar, Eigen::Dynamic, 1>>;
    const VecMap x(a, k, Eigen::InnerStride<>(TransA ? lda : 1));
    const Slices slices = slice_work(n, gemv_grain, double(n) * double(k), min_gemv_values_per_part);
    ThreadPool::current().parallel_for(slices.parts, [&](int p) {
      const Index begin = slices.begin(p), len = slices.end(p) - begin;
      OutMap y(c + begin, len);
      if constexpr (TransB) {
        Eigen::Map<const RowMatrix<Scalar>, 0, Eigen::OuterStride<>> bt(b + begin * ldb, len, k,
                                                                       Eigen::OuterStride<>(ldb));
        y.noalias() += alpha * (bt * x);
      } else {
        Eigen::Map<const RowMatrix<Scalar>, 0, Eigen::OuterStride<>> bm(b + begin, k, len, Eigen::OuterStride<>(ldb));
        y.noalias() += alpha * (bm.transpose() * x);
      }
    });
  }

  // C (m x n) += alpha A B^T for m <= few_rows_max: output slices over the
  // pool as gemv(); within a slice, blocks of few_rows_block weight rows
  // (256 KB at k = 4096, in L2) times each row of A, by Eigen's
  // matrix-vector kernel. For so few rows, packing op(B) costs more than the
  // product it prepares.
  static constexpr Index few_rows_max = 16, few_rows_block = 16;
  static void few_rows(Index m, Index n, Index k, Scalar alpha, const Scalar* a, Index lda, const Scalar* b,
                       Index ldb, Scalar* c, Index ldc) {
    using VecMap = Eigen::Map<const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>>;
    using OutMap = Eigen::Map<Eigen::Matrix<Scalar, Eigen::Dynamic, 1>>;
    const Slices slices = slice_work(n, gemv_grain, double(m) * double(n) * double(k), min_gemv_values_per_part);
    ThreadPool::current().parallel_for(slices.parts, [&](int p) {
      const Index begin = slices.begin(p), end = slices.end(p);
      for (Index j = begin; j < end; j += few_rows_block) {
        const Index len = std::min(few_rows_block, end - j);
        const Eigen::Map<const RowMatrix<Scalar>, 0, Eigen::OuterStride<>> block(b + j * ldb, len, k,
                                                                                Eigen::OuterStride<>(ldb));
        for (Index i = 0; i < m; ++i) {
          OutMap y(c + i * ldc + j, len);
          y.noalias() += alpha * (block * VecMap(a + i * lda, k));
        }
      }
    });
  }

  // One packing workspace per thread, each sized for the whole product so
  // that every slice uses the depth blocking (kc) of the unsplit product: the
  // order of each sum over k is the same at any thread count.
  void prepare(Index m, Index n, Index k, int parts) {
    if (m == m_ && n == n_ && k == k_ && Index(blocking_.size()) >= parts) return;
    if (m != m_ || n != n_ || k != k_) blocking_.clear();
    while (Index(blocking_.size()) < parts) {
      blocking_.push_back(std::make_unique<Blocking>(m, n, k, 1, true));
      blocking_.back()->allocateAll();
    }
    m_ = m;
    n_ = n;
    k_ = k;
  }

  template <int OrderA, int OrderB>
  static void product(Index m, Index n, Index k, const Scalar* a, Index lda, const Scalar* b, Index ldb,
                      Scalar* c, Index ldc, Scalar alpha, Blocking& blocking) {
    Eigen::internal::general_matrix_matrix_product<Index, Scalar, OrderA, false, Scalar, OrderB,
                                                   false, Eigen::RowMajor, 1>::run(m, n, k, a, lda,
                                                                                   b, ldb, c, 1,
                                                                                   ldc, alpha,
                                                                                   blocking);
  }

  std::vector<std::unique_ptr<Blocking>> blocking_;
  Index m_ = -1, n_ = -1, k_ = -1;
};

}  // namespace gea::detail
