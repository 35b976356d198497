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
#if defined(GEA_BENCH_HAVE_FAISS) || defined(GEA_BENCH_HAVE_ONEDNN)
#include <omp.h>
#endif
#ifdef GEA_BENCH_HAVE_ONEDNN
#include <oneapi/dnnl/dnnl.hpp>
#endif

#include "bench_support.hpp"

extern "C" void openblas_set_num_threads(int) __attribute__((weak));
extern "C" char* openblas_get_config(void) __attribute__((weak));

#ifdef GEA_BENCH_HAVE_ONEDNN
// "oneDNN 2.6.3 (hash), runtime OpenMP, ISA avx512_core_bf16": the version,
// the CPU threading runtime it was built with and the best ISA its JIT uses here.
std::string onednn_context() {
  const dnnl_version_t* v = dnnl::version();
  const char* runtime = v->cpu_runtime == DNNL_RUNTIME_OMP       ? "OpenMP"
                        : v->cpu_runtime == DNNL_RUNTIME_TBB     ? "TBB"
                        : v->cpu_runtime == DNNL_RUNTIME_SEQ     ? "sequential"
                        : v->cpu_runtime == DNNL_RUNTIME_THREADPOOL ? "threadpool"
                                                                  : "other";
  using isa = dnnl::cpu_isa;
  const isa i = dnnl::get_effective_cpu_isa();
  const char* name = i == isa::avx512_core_amx    ? "avx512_core_amx"
                     : i == isa::avx512_core_bf16 ? "avx512_core_bf16"
                     : i == isa::avx512_core_vnni ? "avx512_core_vnni"
                     : i == isa::avx512_core      ? "avx512_core"
                     : i == isa::avx2_vnni        ? "avx2_vnni"
                     : i == isa::avx2             ? "avx2"
                     : i == isa::avx              ? "avx"
                     : i == isa::sse41            ? "sse41"
                                                  : "other";
  return "oneDNN " + std::to_string(v->major) + "." + std::to_string(v->minor) + "." + std::to_string(v->patch) +
         " (" + v->hash + "), runtime " + runtime + ", ISA " + name;
}
#endif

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
#if defined(GEA_BENCH_HAVE_FAISS) || defined(GEA_BENCH_HAVE_ONEDNN)
  // FAISS and Debian's oneDNN (DNNL_CPU_RUNTIME OMP) run on libgomp, libtorch's runtime too.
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
#ifdef GEA_BENCH_HAVE_ONEDNN
  benchmark::AddCustomContext("onednn", onednn_context());
#endif
  benchmark::AddCustomContext("hardware_threads", std::to_string(std::thread::hardware_concurrency()));
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
