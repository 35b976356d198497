// The parts of one 4096 x 4096 Linear + ReLU layer at batch 32 and 256 (a hidden
// layer of GEA's tokenizer MLPs), in gea and in oneDNN, on the same weights:
//
// linear_parts/gea/<batch> times, one after another in every iteration (so load
// on the machine hits all of them alike), and reports the medians in ms:
//   total_ms      the layer as gea::Mlp runs it (predict_into of an MLP
//                 {4096, 4096, 1}: this layer, then a 4096 -> 1 layer of
//                 1M multiply-adds, under 1% of the total);
//   gemm_ms       detail::GemmPlan's product alone (C += X W^T, C holding the bias);
//   pack_rhs_ms   Eigen's packing of the weight alone, as GemmPlan's call packs
//                 it: after the transpose to the column-major product Eigen runs,
//                 the weight is that product's left-hand side, packed by
//                 internal::gemm_pack_lhs in blocks of mc x kc of GemmPlan's
//                 blocking, over the same per-thread slices of output columns;
//   pack_input_ms the same call's packing of the input (gemm_pack_rhs), once
//                 per block of mc weight rows and kc depth, as Eigen's loop does;
//   bias_relu_ms  gea::Mlp's passes around the product: the bias copied into
//                 every output row, then ReLU into the activation buffer.
//   prepacked_gemm_ms  the same product with the weight packed once in setup:
//                 per call only the input packing and Eigen's GEBP kernel, in
//                 Eigen's loop order (prepacked_diff: its largest difference to
//                 GemmPlan's result, 0 when the sums are the same).
// Its time is total_ms's (manual time). In gea_bench_cblas (GEA_USE_CBLAS)
// the product is CBLAS's and the packing counters describe Eigen's path only.
//
// linear_parts/onednn/256 is one inner-product primitive with ReLU as a
// post-op, weights reordered once into the layout it asks for (format_tag::any,
// as bench_onednn.cpp); total_ms is the median call, rel_err its distance to gea's
// activations, the label the kernel oneDNN chose.
#include <gea/nn/mlp.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <exception>
#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

#ifdef GEA_BENCH_HAVE_ONEDNN
#include <oneapi/dnnl/dnnl.hpp>
#endif

#include "bench_support.hpp"

namespace {

using gea::Index;
using Matrix = gea::RowMatrix<float>;

constexpr Index kWidth = 4096;

// The layer's MLP: bench_mlp.cpp's seed, a 4096 x 4096 hidden layer with
// ReLU, and the smallest possible last layer after it.
const gea::Mlp& layer() {
  static const gea::Mlp mlp({kWidth, kWidth, 1}, gea::Activation::relu, 0);
  return mlp;
}

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

template <class F>
double time_ms(F f) {
  const auto t0 = std::chrono::steady_clock::now();
  f();
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

// GemmPlan's packing of the weight (and of the input) for
// run<false, true>(batch, kWidth, kWidth, ...), without the kernel: the same
// blocking (made as GemmPlan::prepare makes it), the same cut of the output
// columns over the pool (GemmPlan::run_impl), and per slice the packing calls
// of Eigen's general_matrix_matrix_product<ColMajor>::run (GeneralMatrixMatrix.h).
class Packing {
 public:
  using Blocking = Eigen::internal::gemm_blocking_space<Eigen::RowMajor, float, float, Eigen::Dynamic,
                                                        Eigen::Dynamic, Eigen::Dynamic>;
  using Traits = Eigen::internal::gebp_traits<float, float>;
  // The column-major product: lhs = the weight slice (RowMajor), rhs = X^T (ColMajor).
  using LhsMapper = Eigen::internal::const_blas_data_mapper<float, Index, Eigen::RowMajor>;
  using RhsMapper = Eigen::internal::const_blas_data_mapper<float, Index, Eigen::ColMajor>;

  Packing(Index batch, const float* w, const float* x)
      : batch_(batch), w_(w), x_(x), blocking_(batch, kWidth, kWidth, 1, true) {
    const Index block = blocking_.mc();
    const Index grain = block < kWidth ? block : Index(Traits::mr) * 4;
    slices_ = gea::detail::slice_work(kWidth, grain, double(batch) * double(kWidth) * double(kWidth),
                                      double(1 << 21));
    for (int p = 0; p < slices_.parts; ++p) {
      a_.emplace_back(std::size_t(blocking_.kc() * blocking_.mc()));
      b_.emplace_back(std::size_t(blocking_.kc() * blocking_.nc()));
    }
  }

  void pack_weight() {
    gea::detail::ThreadPool::instance().parallel_for(slices_.parts, [&](int p) {
      const Index begin = slices_.begin(p), rows = slices_.end(p) - begin;
      const Index kc = blocking_.kc(), mc = std::min(rows, blocking_.mc());
      const LhsMapper lhs(w_ + begin * kWidth, kWidth);
      Eigen::internal::gemm_pack_lhs<float, Index, LhsMapper, Traits::mr, Traits::LhsProgress,
                                     typename Traits::LhsPacket4Packing, Eigen::RowMajor>
          pack;
      for (Index i2 = 0; i2 < rows; i2 += mc)
        for (Index k2 = 0; k2 < kWidth; k2 += kc)
          pack(a_[std::size_t(p)].data(), lhs.getSubMapper(i2, k2), std::min(k2 + kc, kWidth) - k2,
               std::min(i2 + mc, rows) - i2);
    });
  }

  void pack_input() {
    gea::detail::ThreadPool::instance().parallel_for(slices_.parts, [&](int p) {
      const Index rows = slices_.end(p) - slices_.begin(p);
      const Index kc = blocking_.kc(), mc = std::min(rows, blocking_.mc()), nc = std::min(batch_, blocking_.nc());
      const RhsMapper rhs(x_, kWidth);
      Eigen::internal::gemm_pack_rhs<float, Index, RhsMapper, Traits::nr, Eigen::ColMajor> pack;
      const bool once = mc != rows && kc == kWidth && nc == batch_;
      for (Index i2 = 0; i2 < rows; i2 += mc)
        for (Index k2 = 0; k2 < kWidth; k2 += kc)
          for (Index j2 = 0; j2 < batch_; j2 += nc)
            if (!once || i2 == 0)
              pack(b_[std::size_t(p)].data(), rhs.getSubMapper(k2, j2), std::min(k2 + kc, kWidth) - k2,
                   std::min(j2 + nc, batch_) - j2);
    });
  }

  // What GemmPlan's product would cost with the weight packed once: every
  // mc x kc block of the weight packed here, then per call only the input
  // packing and Eigen's GEBP kernel, in Eigen's loop order, into c (batch x
  // kWidth row-major, accumulated).
  void prepack_weight() {
    packed_.resize(std::size_t(slices_.parts));
    for (int p = 0; p < slices_.parts; ++p)
      packed_[std::size_t(p)].resize(std::size_t((slices_.end(p) - slices_.begin(p)) * kWidth));
    gea::detail::ThreadPool::instance().parallel_for(slices_.parts, [&](int p) {
      const Index begin = slices_.begin(p), rows = slices_.end(p) - begin;
      const Index kc = blocking_.kc(), mc = std::min(rows, blocking_.mc());
      const LhsMapper lhs(w_ + begin * kWidth, kWidth);
      Eigen::internal::gemm_pack_lhs<float, Index, LhsMapper, Traits::mr, Traits::LhsProgress,
                                     typename Traits::LhsPacket4Packing, Eigen::RowMajor>
          pack;
      float* dst = packed_[std::size_t(p)].data();
      for (Index i2 = 0; i2 < rows; i2 += mc)
        for (Index k2 = 0; k2 < kWidth; k2 += kc) {
          const Index kk = std::min(k2 + kc, kWidth) - k2, mm = std::min(i2 + mc, rows) - i2;
          pack(dst, lhs.getSubMapper(i2, k2), kk, mm);
          dst += kk * mm;
        }
    });
  }

  void prepacked_product(float* c) {
    using ResMapper = Eigen::internal::blas_data_mapper<float, Index, Eigen::ColMajor, Eigen::Unaligned, 1>;
    gea::detail::ThreadPool::instance().parallel_for(slices_.parts, [&](int p) {
      const Index begin = slices_.begin(p), rows = slices_.end(p) - begin;
      const Index kc = blocking_.kc(), mc = std::min(rows, blocking_.mc()), nc = std::min(batch_, blocking_.nc());
      const RhsMapper rhs(x_, kWidth);
      const ResMapper res(c + begin, kWidth);
      Eigen::internal::gemm_pack_rhs<float, Index, RhsMapper, Traits::nr, Eigen::ColMajor> pack;
      Eigen::internal::gebp_kernel<float, float, Index, ResMapper, Traits::mr, Traits::nr, false, false> gebp;
      const float* a = packed_[std::size_t(p)].data();
      float* b = b_[std::size_t(p)].data();
      for (Index i2 = 0; i2 < rows; i2 += mc)
        for (Index k2 = 0; k2 < kWidth; k2 += kc) {
          const Index kk = std::min(k2 + kc, kWidth) - k2, mm = std::min(i2 + mc, rows) - i2;
          for (Index j2 = 0; j2 < batch_; j2 += nc) {
            const Index nn = std::min(j2 + nc, batch_) - j2;
            pack(b, rhs.getSubMapper(k2, j2), kk, nn);
            gebp(res.getSubMapper(i2, j2), a, b, mm, kk, nn, 1.f);
          }
          a += kk * mm;
        }
    });
  }

  std::string describe() const {
    return "Eigen blocking mc=" + std::to_string(blocking_.mc()) + " kc=" + std::to_string(blocking_.kc()) +
           " nc=" + std::to_string(blocking_.nc()) + ", " + std::to_string(slices_.parts) + " slices";
  }

 private:
  Index batch_;
  const float* w_;
  const float* x_;
  Blocking blocking_;
  gea::detail::Slices slices_;
  std::vector<std::vector<float, Eigen::aligned_allocator<float>>> a_, b_, packed_;  // Eigen stores packets aligned
};

void gea_parts(benchmark::State& state, Index batch) {
  const gea::Mlp& mlp = layer();
  const Matrix x = gea_bench::normal(batch, kWidth, 1);
  const float* w = mlp.weight(0).data();
  const auto bias = mlp.bias(0);
  gea::Mlp::Workspace ws;
  Matrix y(batch, 1), pre(batch, kWidth), act(batch, kWidth);
  gea::detail::GemmPlan<float> plan;
  Packing packing(batch, w, x.data());
  state.SetLabel(packing.describe());

  const auto model = [&] { mlp.predict_into(x, y, ws); };
  const auto gemm = [&] {
    plan.run<false, true>(batch, kWidth, kWidth, 1.f, x.data(), kWidth, w, kWidth, 1.f, pre.data(), kWidth);
  };
  const auto bias_relu = [&] {
    for (Index r = 0; r < batch; ++r) pre.row(r) = bias.transpose();
    gea::detail::activate(gea::Activation::relu, pre.data(), act.data(), pre.size());
  };
  // Once untimed, which sizes every buffer (and starts the pool).
  model();
  bias_relu();
  gemm();
  packing.pack_weight();
  packing.pack_input();
  // The prepacked product agrees with GemmPlan's (same kernel, same sums).
  packing.prepack_weight();
  Matrix pre2(batch, kWidth);
  for (Index r = 0; r < batch; ++r) pre.row(r) = pre2.row(r) = bias.transpose();
  gemm();
  packing.prepacked_product(pre2.data());
  state.counters["prepacked_diff"] = double((pre - pre2).cwiseAbs().maxCoeff());

  std::vector<double> total, gemm_t, pack_w, pack_x, br, pre_t;
  for (auto _ : state) {
    const double t = time_ms(model);
    total.push_back(t);
    state.SetIterationTime(t * 1e-3);
    br.push_back(time_ms(bias_relu));  // also resets pre to the bias for the product
    gemm_t.push_back(time_ms(gemm));
    pack_w.push_back(time_ms([&] { packing.pack_weight(); }));
    pack_x.push_back(time_ms([&] { packing.pack_input(); }));
    pre_t.push_back(time_ms([&] { packing.prepacked_product(pre2.data()); }));
    benchmark::DoNotOptimize(y.data());
    benchmark::DoNotOptimize(act.data());
    benchmark::ClobberMemory();
  }
  state.counters["total_ms"] = median(total);
  state.counters["gemm_ms"] = median(gemm_t);
  state.counters["pack_rhs_ms"] = median(pack_w);
  state.counters["pack_input_ms"] = median(pack_x);
  state.counters["bias_relu_ms"] = median(br);
  state.counters["prepacked_gemm_ms"] = median(pre_t);
  gea_bench::set_counters(state, batch, 2.0 * double(kWidth) * double(kWidth));
}

#ifdef GEA_BENCH_HAVE_ONEDNN
// One inner product with ReLU fused, as bench_onednn.cpp's OnednnMlp builds each hidden layer.
void onednn_parts(benchmark::State& state, Index batch) {
  using dt = dnnl::memory::data_type;
  using tag = dnnl::memory::format_tag;
  try {
    const gea::Mlp& mlp = layer();
    const Matrix x = gea_bench::normal(batch, kWidth, 1);
    dnnl::engine eng(dnnl::engine::kind::cpu, 0);
    dnnl::stream s(eng);
    const auto md = [](Index rows, Index cols, tag t) { return dnnl::memory::desc({rows, cols}, dt::f32, t); };
    const dnnl::inner_product_forward::desc d(dnnl::prop_kind::forward_inference, md(batch, kWidth, tag::nc),
                                              md(kWidth, kWidth, tag::any), dnnl::memory::desc({kWidth}, dt::f32, tag::x),
                                              md(batch, kWidth, tag::nc));
    dnnl::post_ops relu;
    relu.append_eltwise(1.f, dnnl::algorithm::eltwise_relu, 0.f, 0.f);
    dnnl::primitive_attr attr;
    attr.set_post_ops(relu);
    const dnnl::inner_product_forward::primitive_desc pd(d, attr, eng);
    state.SetLabel(std::string("inner_product ") + pd.impl_info_str());
    dnnl::memory user(md(kWidth, kWidth, tag::oi), eng, const_cast<float*>(mlp.weight(0).data()));
    dnnl::memory weights(pd.weights_desc(), eng);
    dnnl::reorder(user, weights).execute(s, user, weights);
    dnnl::memory bias(pd.bias_desc(), eng);
    std::copy_n(mlp.bias(0).data(), kWidth, static_cast<float*>(bias.get_data_handle()));
    dnnl::memory src(md(batch, kWidth, tag::nc), eng, const_cast<float*>(x.data()));
    dnnl::memory dst(pd.dst_desc(), eng);
    dnnl::inner_product_forward ip(pd);
    const std::unordered_map<int, dnnl::memory> args = {
        {DNNL_ARG_SRC, src}, {DNNL_ARG_WEIGHTS, weights}, {DNNL_ARG_BIAS, bias}, {DNNL_ARG_DST, dst}};
    const auto call = [&] {
      ip.execute(s, args);
      s.wait();
    };
    call();
    // gea's activations of the same layer.
    Matrix ref = x * mlp.weight(0).transpose();
    ref.rowwise() += mlp.bias(0).transpose();
    ref = ref.cwiseMax(0.f);
    const Eigen::Map<const Eigen::VectorXf> got(static_cast<const float*>(dst.get_data_handle()), ref.size()),
        want(ref.data(), ref.size());
    const double err = double((got - want).cwiseAbs().maxCoeff()) / std::max(1e-30, double(want.cwiseAbs().maxCoeff()));
    state.counters["rel_err"] = err;
    if (err > 1e-4) {
      state.SkipWithError("oneDNN and gea disagree beyond 1e-4 (see rel_err)");
      return;
    }
    std::vector<double> total;
    for (auto _ : state) {
      const double t = time_ms(call);
      total.push_back(t);
      state.SetIterationTime(t * 1e-3);
    }
    state.counters["total_ms"] = median(total);
    gea_bench::set_counters(state, batch, 2.0 * double(kWidth) * double(kWidth));
  } catch (const std::exception& e) {
    state.SkipWithError(e.what());
  }
}
#endif

void add(const char* impl, void (*fn)(benchmark::State&, Index)) {
  for (Index batch : {32, 256})
    benchmark::RegisterBenchmark((std::string("linear_parts/") + impl + "/" + std::to_string(batch)).c_str(),
                                 [fn, batch](benchmark::State& s) { fn(s, batch); })
        ->Unit(benchmark::kMillisecond)
        ->UseManualTime();
}

const bool registered = [] {
  add("gea", gea_parts);
#ifdef GEA_BENCH_HAVE_ONEDNN
  add("onednn", onednn_parts);
#endif
  return true;
}();

}  // namespace
