// Visual-token pooling: gea::BilinearTokenPool against libtorch's
// torch::nn::functional::interpolate on the same tokens, SigLIP's 27 x 27
// grid of 1152-wide tokens to LLaVA-OneVision's 14 x 14, for 1 to 16 frames.
// items/s counts frames. Three torch cases, each at 1 and 2 threads:
//   torch_llava          LLaVA-OneVision's get_2dPool: (F, H, W, C) permuted to
//                        NCHW and made contiguous, interpolated, permuted back
//                        and made contiguous (tokens in and out, as gea);
//   torch_channels_last  interpolate on the permuted view, which torch takes as
//                        channels-last memory (no copies around the kernel);
//   torch_nchw_kernel    the kernel alone on an NCHW tensor made beforehand.
// With GEA_BENCH_HAVE_VISION, also the preprocessing of a 1080 x 1920 screen.
#include <gea/vision/visual_tokens.hpp>

#include "bench_support.hpp"

#ifdef GEA_BENCH_HAVE_TORCH
#include <torch/torch.h>
#endif
#ifdef GEA_BENCH_HAVE_VISION
#include <gea/vision/preprocess.hpp>
#endif

namespace {

constexpr gea::Index kGrid = 27, kPooled = 14, kWidth = 1152;

gea::RowMatrix<float> siglip_tokens(gea::Index frames) {
  return gea_bench::normal(frames * kGrid * kGrid, kWidth, 11);
}

void set_pool_counters(benchmark::State& state, gea::Index frames) {
  state.SetItemsProcessed(state.iterations() * frames);
  const double bytes = double(frames) * (kGrid * kGrid + kPooled * kPooled) * kWidth * sizeof(float);
  state.SetBytesProcessed(static_cast<std::int64_t>(bytes * double(state.iterations())));
  state.counters["frames"] = double(frames);
}

void BM_pool_gea(benchmark::State& state) {
  const gea::Index frames = state.range(0);
  const gea::RowMatrix<float> x = siglip_tokens(frames);
  const gea::BilinearTokenPool pool(kGrid, kGrid, kPooled, kPooled);
  gea::RowMatrix<float> out(frames * kPooled * kPooled, kWidth);
  for (auto _ : state) {
    pool.apply(x, out);
    benchmark::DoNotOptimize(out.data());
    benchmark::ClobberMemory();
  }
  set_pool_counters(state, frames);
  state.counters["threads"] = 1;
}
BENCHMARK(BM_pool_gea)->ArgName("frames")->Arg(1)->Arg(4)->Arg(16)->Unit(benchmark::kMicrosecond)->UseRealTime();

#ifdef GEA_BENCH_HAVE_TORCH
enum class TorchCase { llava, channels_last, nchw_kernel };

template <TorchCase kind>
void BM_pool_torch(benchmark::State& state) {
  const gea::Index frames = state.range(0);
  const int threads = int(state.range(1));
  torch::set_num_threads(threads);
  torch::NoGradGuard no_grad;
  gea::RowMatrix<float> x = siglip_tokens(frames);
  const torch::Tensor fhwc = torch::from_blob(x.data(), {frames, kGrid, kGrid, kWidth}, torch::kFloat32);
  const torch::Tensor nchw = fhwc.permute({0, 3, 1, 2}).contiguous();
  namespace F = torch::nn::functional;
  const auto options = F::InterpolateFuncOptions()
                           .size(std::vector<int64_t>{kPooled, kPooled})
                           .mode(torch::kBilinear)
                           .align_corners(false);
  for (auto _ : state) {
    torch::Tensor out;
    if (kind == TorchCase::llava)
      out = F::interpolate(fhwc.permute({0, 3, 1, 2}).contiguous(), options).permute({0, 2, 3, 1}).contiguous();
    else if (kind == TorchCase::channels_last)
      out = F::interpolate(fhwc.permute({0, 3, 1, 2}), options).permute({0, 2, 3, 1});
    else
      out = F::interpolate(nchw, options);
    benchmark::DoNotOptimize(out.data_ptr());
    benchmark::ClobberMemory();
  }
  set_pool_counters(state, frames);
  state.counters["threads"] = torch::get_num_threads();
}
void torch_args(benchmark::internal::Benchmark* b) {
  b->ArgNames({"frames", "threads"});
  for (int frames : {1, 4, 16})
    for (int threads : {1, 2}) b->Args({frames, threads});
  b->Unit(benchmark::kMicrosecond)->UseRealTime();
}
BENCHMARK_TEMPLATE(BM_pool_torch, TorchCase::llava)->Name("BM_pool_torch_llava")->Apply(torch_args);
BENCHMARK_TEMPLATE(BM_pool_torch, TorchCase::channels_last)->Name("BM_pool_torch_channels_last")->Apply(torch_args);
BENCHMARK_TEMPLATE(BM_pool_torch, TorchCase::nchw_kernel)->Name("BM_pool_torch_nchw_kernel")->Apply(torch_args);
#endif

void BM_mean_pool_gea(benchmark::State& state) {
  const gea::Index frames = state.range(0);
  const gea::RowMatrix<float> x =
      siglip_tokens(frames).topRows(frames * kPooled * kPooled);  // 196 pooled tokens per frame
  for (auto _ : state) {
    gea::RowMatrix<float> m = gea::mean_pool_tokens(x, kPooled * kPooled);
    benchmark::DoNotOptimize(m.data());
  }
  state.SetItemsProcessed(state.iterations() * frames);
}
BENCHMARK(BM_mean_pool_gea)->ArgName("frames")->Arg(1)->Arg(16)->Unit(benchmark::kMicrosecond);

#ifdef GEA_BENCH_HAVE_VISION
void BM_preprocess_screen(benchmark::State& state) {
  gea::Rng rng(3);
  cv::Mat screen(1920, 1080, CV_8UC3);
  for (int r = 0; r < screen.rows; ++r) {
    unsigned char* p = screen.ptr<unsigned char>(r);
    for (int i = 0; i < screen.cols * 3; ++i) p[i] = static_cast<unsigned char>(rng.below(256));
  }
  gea::PreprocessOptions options;
  options.interpolation = static_cast<gea::Interpolation>(state.range(0));
  gea::ImagePreprocessor pre(options);
  gea::RowMatrix<float> out(3, 384 * 384);
  for (auto _ : state) {
    pre(screen, out);
    benchmark::DoNotOptimize(out.data());
  }
  state.SetItemsProcessed(state.iterations());
  state.counters["opencv_threads"] = cv::getNumThreads();
}
BENCHMARK(BM_preprocess_screen)
    ->ArgName("interpolation")
    ->Arg(int(gea::Interpolation::bilinear))
    ->Arg(int(gea::Interpolation::bicubic))
    ->Arg(int(gea::Interpolation::area))
    ->Unit(benchmark::kMicrosecond);
#endif

}  // namespace
