// Shared pieces of gea's benchmarks.
//
// Every case is named <case>/<impl>/<batch> (impl: gea, torch, faiss) and
// runs at the thread count of --threads=N (gea_bench's own flag, default 2),
// which main.cpp gives to gea, libtorch, OpenBLAS and OpenMP (FAISS) alike.
#pragma once

#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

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

/// Registers a latency case "<name>/<impl>/1": one iteration of
/// time_calls()'s 10,000 calls, not repeated (the calls are the sample).
template <class Fn>
void add_latency(const std::string& name, const std::string& impl, Fn fn) {
  benchmark::RegisterBenchmark((name + "/" + impl + "/1").c_str(), [fn](benchmark::State& s) { fn(s, 1); })
      ->Unit(benchmark::kMillisecond)
      ->UseRealTime()
      ->Iterations(1)
      ->Repetitions(1);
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

/// Calls a latency case makes, one at a time, and the untimed calls before them.
constexpr int kLatencyCalls = 10000, kLatencyWarmup = 10;

/// Times call(i) for i < kLatencyCalls one by one (after a few untimed calls
/// that size the scratch) and reports the median, 99th and 99.9th percentile
/// of the single calls in microseconds, and p99 / p50.
template <class Call>
void time_calls(benchmark::State& state, double flops_per_call, Call call) {
  for (int i = 0; i < kLatencyWarmup; ++i) call(i);
  std::vector<double> us;
  us.reserve(kLatencyCalls);
  for (auto _ : state) {
    us.clear();
    for (int i = 0; i < kLatencyCalls; ++i) {
      const auto t0 = std::chrono::steady_clock::now();
      call(i);
      const auto t1 = std::chrono::steady_clock::now();
      us.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count());
    }
  }
  if (us.empty()) return;  // the case was skipped
  std::sort(us.begin(), us.end());
  const double p50 = us[us.size() / 2], p99 = us[us.size() * 99 / 100], p999 = us[us.size() * 999 / 1000];
  state.counters["p50_us"] = p50;
  state.counters["p99_us"] = p99;
  state.counters["p999_us"] = p999;
  state.counters["p99_over_p50"] = p99 / p50;
  set_counters(state, kLatencyCalls, flops_per_call);
}

}  // namespace gea_bench
