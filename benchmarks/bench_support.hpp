// Shared pieces of gea's benchmarks.
#pragma once

#include <benchmark/benchmark.h>

#include <gea/matrix.hpp>
#include <gea/random.hpp>

namespace gea_bench {

/// A row-major matrix of standard normals from `seed`.
inline gea::RowMatrix<float> normal(gea::Index rows, gea::Index cols, std::uint64_t seed) {
  gea::Rng rng(seed);
  gea::RowMatrix<float> m(rows, cols);
  for (gea::Index i = 0; i < m.size(); ++i) m.data()[i] = float(rng.normal());
  return m;
}

/// Sets items/s (samples) and GFLOPS counters for `flops_per_item` per sample.
inline void set_counters(benchmark::State& state, gea::Index batch, double flops_per_item) {
  state.SetItemsProcessed(std::int64_t(state.iterations()) * batch);
  state.counters["GFLOPS"] = benchmark::Counter(flops_per_item * double(batch) * 1e-9 * double(state.iterations()),
                                                benchmark::Counter::kIsRate);
}

}  // namespace gea_bench
