// gea_bench entry point: takes --threads=N (default 2) for every
// implementation, and records which GEMM backend each side used.
#include <benchmark/benchmark.h>

#include <gea/threads.hpp>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <thread>

#ifdef GEA_BENCH_HAVE_TORCH
#include <ATen/Version.h>
#include <torch/torch.h>
#endif
#ifdef GEA_BENCH_HAVE_FAISS
#include <omp.h>
#endif

#include "bench_support.hpp"

extern "C" void openblas_set_num_threads(int) __attribute__((weak));
extern "C" char* openblas_get_config(void) __attribute__((weak));

int main(int argc, char** argv) {
  // --threads=N is gea_bench's own; every other flag goes to Google Benchmark.
  int kept = 1;
  for (int i = 1; i < argc; ++i) {
    if (std::strncmp(argv[i], "--threads=", 10) == 0) {
      char* end = nullptr;
      const long n = std::strtol(argv[i] + 10, &end, 10);
      if (*end != '\0' || n < 1 || n > 1024) {
        std::fprintf(stderr, "gea_bench: --threads needs a count in [1, 1024], got '%s'\n", argv[i] + 10);
        return 2;
      }
      gea_bench::threads() = int(n);
    } else {
      argv[kept++] = argv[i];
    }
  }
  argc = kept;
  const int threads = gea_bench::threads();
  gea::set_num_threads(threads);
  if (openblas_set_num_threads) openblas_set_num_threads(threads);
#ifdef GEA_BENCH_HAVE_TORCH
  torch::set_num_threads(threads);
#endif
#ifdef GEA_BENCH_HAVE_FAISS
  omp_set_num_threads(threads);
#endif
  benchmark::AddCustomContext("threads", std::to_string(threads));
#ifdef GEA_USE_CBLAS
  benchmark::AddCustomContext("gea_gemm", "CBLAS (the libblas.so.3 alternative, OpenBLAS on Debian)");
#else
  benchmark::AddCustomContext("gea_gemm", "Eigen GEBP on gea's thread pool");
#endif
  if (openblas_get_config) benchmark::AddCustomContext("openblas", openblas_get_config());
#ifdef GEA_BENCH_HAVE_TORCH
  benchmark::AddCustomContext("torch", std::string("libtorch ") + TORCH_VERSION);
  benchmark::AddCustomContext("torch_config", at::show_config());
#endif
  benchmark::AddCustomContext("hardware_threads", std::to_string(std::thread::hardware_concurrency()));
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
