// Shared pieces of gea's benchmarks.
//
// Every case is named <case>/<impl>/<batch> (impl: gea, torch, faiss) and
// runs at the thread count of --threads=N (gea_bench's own flag, default 2),
// which main.cpp gives to gea, libtorch, OpenBLAS and OpenMP (FAISS) alike.
#pragma once

#include <benchmark/benchmark.h>

#include <cstdint>
#include <string>

#include <gea/matrix.hpp>
#include <gea/random.hpp>

namespace gea_bench {

/// The thread count every implementation runs at (--threads=N).
inline int& threads() {
  static int n = 2;
  return n;
}

/// Registers fn as "<name>/<impl>/<batch>" for each batch.
template <class Fn>
void add(const std::string& name, const std::string& impl, std::initializer_list<std::int64_t> batches, Fn fn,
         benchmark::TimeUnit unit = benchmark::kMillisecond) {
  for (std::int64_t b : batches)
    benchmark::RegisterBenchmark((name + "/" + impl + "/" + std::to_string(b)).c_str(),
                                 [fn, b](benchmark::State& s) { fn(s, b); })
        ->Unit(unit)
        ->UseRealTime();
}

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

/// Sets a GB/s counter for `bytes` moved per iteration.
inline void set_bandwidth(benchmark::State& state, double bytes) {
  state.counters["GBps"] = benchmark::Counter(bytes * 1e-9 * double(state.iterations()), benchmark::Counter::kIsRate);
}

}  // namespace gea_bench
