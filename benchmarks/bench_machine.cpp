// The machine's limits, against which the other figures are read: a large
// SGEMM (the compute bound of every MLP case) through gea's GEMM plan and
// through torch::mm, and memory read bandwidth (the bound of batch-1 cases,
// which read every weight once per call), both at --threads.
#include <gea/detail/gemm.hpp>
#include <gea/detail/thread_pool.hpp>

#include <algorithm>
#include <vector>

#include "bench_support.hpp"

#ifdef GEA_BENCH_HAVE_TORCH
#include <torch/torch.h>
#endif

namespace {

using gea::Index;
using Matrix = gea::RowMatrix<float>;

// A, B of n x n standard normals (fixed seeds), for both implementations.
struct SgemmInputs {
  Matrix a, b;
  explicit SgemmInputs(Index n) : a(gea_bench::normal(n, n, 1)), b(gea_bench::normal(n, n, 2)) {}
};

const SgemmInputs& sgemm_inputs(Index n) {
  static const SgemmInputs inputs(n);  // every case uses n = 4096
  return inputs;
}

// Per row of C: n multiply-adds for each of its n entries.
double sgemm_flops_per_row(Index n) { return 2.0 * double(n) * double(n); }

void gea_sgemm(benchmark::State& state, Index n) {
  const SgemmInputs& in = sgemm_inputs(n);
  Matrix c(n, n);
  gea::detail::GemmPlan<float> plan;
  // The first run sizes the plan's packing workspace (torch's first is its setup check).
  plan.run<false, false>(n, n, n, 1.0f, in.a.data(), n, in.b.data(), n, 0.0f, c.data(), n);
  for (auto _ : state) {
    plan.run<false, false>(n, n, n, 1.0f, in.a.data(), n, in.b.data(), n, 0.0f, c.data(), n);
    benchmark::DoNotOptimize(c.data());
    benchmark::ClobberMemory();
  }
  gea_bench::set_counters(state, n, sgemm_flops_per_row(n));
}

#ifdef GEA_BENCH_HAVE_TORCH
void torch_sgemm(benchmark::State& state, Index n) {
  const SgemmInputs& in = sgemm_inputs(n);
  const auto wrap = [n](const Matrix& m) { return torch::from_blob(const_cast<float*>(m.data()), {n, n}); };
  const torch::Tensor a = wrap(in.a), b = wrap(in.b);
  torch::Tensor c = torch::empty({n, n});
  c10::InferenceMode guard;
  // Both sides compute the same product.
  Matrix ref(n, n);
  gea::detail::GemmPlan<float>().run<false, false>(n, n, n, 1.0f, in.a.data(), n, in.b.data(), n, 0.0f,
                                                   ref.data(), n);
  torch::mm_out(c, a, b);
  const Eigen::Map<const Matrix> got(c.data_ptr<float>(), n, n);
  const double err = double((got - ref).cwiseAbs().maxCoeff()) / double(ref.cwiseAbs().maxCoeff());
  state.counters["rel_err"] = err;
  if (!(err <= 1e-4)) state.SkipWithError("torch::mm and gea's GEMM disagree (see rel_err)");
  for (auto _ : state) {
    torch::mm_out(c, a, b);
    benchmark::DoNotOptimize(c.data_ptr());
    benchmark::ClobberMemory();
  }
  gea_bench::set_counters(state, n, sgemm_flops_per_row(n));
}
#endif

// Passes over the buffer per iteration: a pass of 256 MB is tens of
// milliseconds, several of them give a steady rate per iteration.
constexpr int kReadPasses = 4;

// Sum of `megabytes` MB of floats, each thread of gea's pool reading its own
// contiguous slice; far larger than any cache, so the rate is DRAM's.
void gea_read(benchmark::State& state, Index megabytes) {
  static const Eigen::VectorXf buffer =  // one size is registered (256 MB)
      Eigen::VectorXf::Ones(megabytes * (1 << 20) / Index(sizeof(float)));
  const int parts = gea_bench::threads();
  std::vector<double> partial(std::size_t(parts), 0.0);
  const Index n = buffer.size();
  for (auto _ : state) {
    double total = 0;
    for (int pass = 0; pass < kReadPasses; ++pass) {
      gea::detail::ThreadPool::instance().parallel_for(parts, [&](int p) {
        const Index begin = n * p / parts, end = n * (p + 1) / parts;
        partial[std::size_t(p)] = double(buffer.segment(begin, end - begin).sum());
      });
      for (double v : partial) total += v;
    }
    benchmark::DoNotOptimize(total);
  }
  gea_bench::set_bandwidth(state, double(kReadPasses) * double(n) * double(sizeof(float)));
  state.counters["threads"] = double(parts);
}

const bool registered = [] {
  gea_bench::add("machine_sgemm", "gea", {4096}, gea_sgemm);
#ifdef GEA_BENCH_HAVE_TORCH
  gea_bench::add("machine_sgemm", "torch", {4096}, torch_sgemm);
#endif
  gea_bench::add("machine_read", "gea", {256}, gea_read);
  return true;
}();

}  // namespace
