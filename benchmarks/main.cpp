// gea_bench entry point: records which GEMM backend each side used.
#include <benchmark/benchmark.h>

#include <string>
#include <thread>

#ifdef GEA_BENCH_HAVE_TORCH
#include <torch/torch.h>
#endif

int main(int argc, char** argv) {
#ifdef GEA_USE_CBLAS
  benchmark::AddCustomContext("gea_gemm", "CBLAS (the libblas.so.3 alternative, OpenBLAS on Debian)");
#else
  benchmark::AddCustomContext("gea_gemm", "Eigen GEBP, 1 thread");
#endif
#ifdef GEA_BENCH_HAVE_TORCH
  benchmark::AddCustomContext("torch", std::string("libtorch ") + TORCH_VERSION +
                                           ", BLAS from libblas.so.3 (OpenBLAS on Debian) and oneDNN");
#endif
  benchmark::AddCustomContext("hardware_threads", std::to_string(std::thread::hardware_concurrency()));
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
