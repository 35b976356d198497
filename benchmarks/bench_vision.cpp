// Visual-token pooling: gea::BilinearTokenPool against libtorch's
// torch::nn::functional::interpolate on the same tokens, SigLIP's 27 x 27
// grid of 1152-wide tokens to LLaVA-OneVision's 14 x 14 (batch: frames).
//   token_pool/{gea,torch}/<frames>  the torch twin is LLaVA-OneVision's
//       get_2dPool: (F, H, W, C) permuted to NCHW and made contiguous,
//       interpolated, permuted back and made contiguous (tokens in and out,
//       as gea), after a check that both give the same tokens;
//   mean_pool/gea/<frames>           the mean of each frame's 196 tokens;
// with GEA_BENCH_HAVE_VISION, the preprocessing of a 1080 x 1920 screen by
//   preprocess_{bilinear,bicubic,area}/gea/1.
#include <gea/vision/visual_tokens.hpp>

#include <string>
#include <utility>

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

// Reads the 27 x 27 tokens and writes the 14 x 14 of each frame.
void set_pool_counters(benchmark::State& state, gea::Index frames) {
  state.SetItemsProcessed(state.iterations() * frames);
  gea_bench::set_bandwidth(state, double(frames) * (kGrid * kGrid + kPooled * kPooled) * kWidth * sizeof(float));
}

void pool_gea(benchmark::State& state, gea::Index frames) {
  const gea::RowMatrix<float> x = siglip_tokens(frames);
  const gea::BilinearTokenPool pool(kGrid, kGrid, kPooled, kPooled);
  gea::RowMatrix<float> out(frames * kPooled * kPooled, kWidth);
  for (auto _ : state) {
    pool.pool_into(x, out);
    benchmark::DoNotOptimize(out.data());
    benchmark::ClobberMemory();
  }
  set_pool_counters(state, frames);
}

#ifdef GEA_BENCH_HAVE_TORCH
void pool_torch(benchmark::State& state, gea::Index frames) {
  torch::NoGradGuard no_grad;
  gea::RowMatrix<float> x = siglip_tokens(frames);
  const torch::Tensor fhwc = torch::from_blob(x.data(), {frames, kGrid, kGrid, kWidth}, torch::kFloat32);
  namespace F = torch::nn::functional;
  const auto options = F::InterpolateFuncOptions()
                           .size(std::vector<int64_t>{kPooled, kPooled})
                           .mode(torch::kBilinear)
                           .align_corners(false);
  auto run = [&] {
    return F::interpolate(fhwc.permute({0, 3, 1, 2}).contiguous(), options).permute({0, 2, 3, 1}).contiguous();
  };
  {
    const torch::Tensor out = run();
    gea::RowMatrix<float> ours(frames * kPooled * kPooled, kWidth);
    gea::BilinearTokenPool(kGrid, kGrid, kPooled, kPooled).pool_into(x, ours);
    const Eigen::Map<const gea::RowMatrix<float>> theirs(out.data_ptr<float>(), ours.rows(), ours.cols());
    const float gap = (theirs - ours).cwiseAbs().maxCoeff() / ours.cwiseAbs().maxCoeff();
    if (!(gap <= 1e-5f)) {
      state.SkipWithError(("torch and gea disagree on the pooled tokens: relative gap " + std::to_string(gap)).c_str());
      return;
    }
  }
  for (auto _ : state) {
    torch::Tensor out = run();
    benchmark::DoNotOptimize(out.data_ptr());
    benchmark::ClobberMemory();
  }
  set_pool_counters(state, frames);
}
#endif

void mean_pool_gea(benchmark::State& state, gea::Index frames) {
  const gea::RowMatrix<float> x =
      siglip_tokens(frames).topRows(frames * kPooled * kPooled);  // 196 pooled tokens per frame
  for (auto _ : state) {
    gea::RowMatrix<float> m = gea::mean_pool_tokens(x, kPooled * kPooled);
    benchmark::DoNotOptimize(m.data());
  }
  state.SetItemsProcessed(state.iterations() * frames);
  gea_bench::set_bandwidth(state, double(x.size()) * sizeof(float));
}

#ifdef GEA_BENCH_HAVE_VISION
void preprocess_screen(benchmark::State& state, gea::Interpolation interpolation) {
  gea::Rng rng(3);
  cv::Mat screen(1920, 1080, CV_8UC3);
  for (int r = 0; r < screen.rows; ++r) {
    unsigned char* p = screen.ptr<unsigned char>(r);
    for (int i = 0; i < screen.cols * 3; ++i) p[i] = static_cast<unsigned char>(rng.below(256));
  }
  cv::setNumThreads(gea_bench::threads());
  gea::PreprocessOptions options;
  options.interpolation = interpolation;
  gea::ImagePreprocessor pre(options);
  gea::RowMatrix<float> out(3, 384 * 384);
  gea::ImagePreprocessor::Workspace ws;
  for (auto _ : state) {
    pre.preprocess_into(screen, out, ws);
    benchmark::DoNotOptimize(out.data());
  }
  state.SetItemsProcessed(state.iterations());
}
#endif

const bool registered = [] {
  using benchmark::kMicrosecond;
  gea_bench::add("token_pool", "gea", {1, 4, 16}, pool_gea, kMicrosecond);
#ifdef GEA_BENCH_HAVE_TORCH
  gea_bench::add("token_pool", "torch", {1, 4, 16}, pool_torch, kMicrosecond);
#endif
  gea_bench::add("mean_pool", "gea", {1, 16}, mean_pool_gea, kMicrosecond);
#ifdef GEA_BENCH_HAVE_VISION
  for (auto [name, interpolation] : {std::pair{"preprocess_bilinear", gea::Interpolation::bilinear},
                                     std::pair{"preprocess_bicubic", gea::Interpolation::bicubic},
                                     std::pair{"preprocess_area", gea::Interpolation::area}})
    gea_bench::add(
        name, "gea", {1}, [interpolation = interpolation](benchmark::State& s, std::int64_t) {
          preprocess_screen(s, interpolation);
        },
        kMicrosecond);
#endif
  return true;
}();

}  // namespace
