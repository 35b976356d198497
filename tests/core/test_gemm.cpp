#include <catch2/catch.hpp>

#include <gea/detail/gemm.hpp>
#include <gea/threads.hpp>

#include <sys/wait.h>
#include <unistd.h>

#include <thread>
#include <vector>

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

namespace {
// Restores the program's thread count when a test ends.
struct ThreadCount {
  int saved = gea::num_threads();
  ~ThreadCount() { gea::set_num_threads(saved); }
};
}  // namespace

// Sizes large enough to be cut into slices (rows, columns, or the outputs of a
// one-row product), and uneven ones whose last slice is short: the result is
// the same, bit for bit, at 1, 2 and 3 threads, and matches double.
TEST_CASE("GemmPlan gives the same bits at every thread count", "[gemm][threads]") {
  ThreadCount restore;
  struct Shape { gea::Index m, n, k; };
  for (const Shape s : {Shape{1, 4096, 1024}, Shape{1, 1000, 777}, Shape{2, 4096, 1024}, Shape{8, 1000, 777}, Shape{5, 70, 33}, Shape{32, 4096, 1024}, Shape{300, 150, 513},
                        Shape{1000, 70, 700}, Shape{129, 1025, 64}}) {
    for (int t = 0; t < 4; ++t) {
      const bool ta = t & 1, tb = t & 2;
      INFO("m " << s.m << " n " << s.n << " k " << s.k << " transA " << ta << " transB " << tb);
      const gea::RowMatrix<float> a = gea::RowMatrix<float>::Random(ta ? s.k : s.m, ta ? s.m : s.k);
      const gea::RowMatrix<float> b = gea::RowMatrix<float>::Random(tb ? s.n : s.k, tb ? s.k : s.n);
      const gea::RowMatrix<float> c0 = gea::RowMatrix<float>::Random(s.m, s.n);
      std::vector<gea::RowMatrix<float>> out;
      for (int threads : {1, 2, 3}) {
        gea::set_num_threads(threads);
        gea::detail::GemmPlan<float> plan;
        gea::RowMatrix<float> c = c0;
        plan.run(ta, tb, s.m, s.n, s.k, 0.75f, a.data(), a.cols(), b.data(), b.cols(), 1.0f, c.data(), s.n);
        out.push_back(c);
      }
      REQUIRE((out[0].array() == out[1].array()).all());
      REQUIRE((out[0].array() == out[2].array()).all());
      const Eigen::MatrixXd opa = ta ? Eigen::MatrixXd(a.cast<double>().transpose()) : Eigen::MatrixXd(a.cast<double>());
      const Eigen::MatrixXd opb = tb ? Eigen::MatrixXd(b.cast<double>().transpose()) : Eigen::MatrixXd(b.cast<double>());
      REQUIRE(gea_test::rel_err(out[1], 0.75 * opa * opb + c0.cast<double>()) < 1e-5);
    }
  }
}

TEST_CASE("gea::set_num_threads rejects a count below 1", "[gemm][threads]") {
  ThreadCount restore;
  REQUIRE_THROWS_AS(gea::set_num_threads(0), gea::value_error);
  REQUIRE_THROWS_WITH(gea::set_num_threads(-2), Catch::Contains("gea::set_num_threads(): need at least 1 thread, got -2"));
  gea::set_num_threads(2);
  REQUIRE(gea::num_threads() == 2);
}

// Several callers at once: one holds the pool, the others run in their own
// thread, and every result is right.
TEST_CASE("GemmPlan from several threads at once", "[gemm][threads]") {
  ThreadCount restore;
  gea::set_num_threads(2);
  const gea::RowMatrix<float> a = gea::RowMatrix<float>::Random(64, 512), b = gea::RowMatrix<float>::Random(512, 512);
  const gea::RowMatrix<float> expected = a * b;
  std::vector<gea::RowMatrix<float>> out(4, gea::RowMatrix<float>::Zero(64, 512));
  std::vector<std::thread> callers;
  for (std::size_t i = 0; i < out.size(); ++i)
    callers.emplace_back([&, i] {
      gea::detail::GemmPlan<float> plan;
      for (int rep = 0; rep < 20; ++rep)
        plan.run(false, false, 64, 512, 512, 1.0f, a.data(), 512, b.data(), 512, 0.0f, out[i].data(), 512);
    });
  for (auto& t : callers) t.join();
  for (const auto& c : out) REQUIRE(gea_test::rel_err(c, expected.cast<double>()) < 1e-5);
}

// A child of fork() has none of the parent's workers: its products run in the
// calling thread and finish.
TEST_CASE("GemmPlan in a child of fork()", "[gemm][threads]") {
  ThreadCount restore;
  gea::set_num_threads(2);
  const gea::RowMatrix<float> a = gea::RowMatrix<float>::Random(256, 512), b = gea::RowMatrix<float>::Random(512, 512);
  gea::RowMatrix<float> c(256, 512);
  gea::detail::GemmPlan<float> plan;
  plan.run(false, false, 256, 512, 512, 1.0f, a.data(), 512, b.data(), 512, 0.0f, c.data(), 512);  // workers started
  const pid_t child = fork();
  REQUIRE(child >= 0);
  if (child == 0) {
    gea::RowMatrix<float> d(256, 512);
    plan.run(false, false, 256, 512, 512, 1.0f, a.data(), 512, b.data(), 512, 0.0f, d.data(), 512);
    _exit((d.array() == c.array()).all() ? 0 : 1);
  }
  int status = 0;
  REQUIRE(waitpid(child, &status, 0) == child);
  REQUIRE(WIFEXITED(status));
  REQUIRE(WEXITSTATUS(status) == 0);
}
