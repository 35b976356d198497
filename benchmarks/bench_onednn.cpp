// oneDNN (the kernel library of PyTorch's and OpenVINO's CPU paths; Debian's
// libdnnl-dev) as a peer of gea, on gea's weights and data: the MLP forward
// and training step at the encoder's shape {21, 4096, 4096, 4096, 1024}, and
// GEA's tokenizer's detokenize (float32 and bfloat16 weights), its per-call
// latency and tokenize. Every case checks its result against gea's in setup
// (rel_err, or mismatch for ids) and names the kernels oneDNN chose (the
// case's label, as DNNL_VERBOSE=1 prints them).
//
// Every Linear layer is one inner-product primitive created once per batch
// size, its weights reordered once into the layout the primitive asks for
// (format_tag::any: oneDNN's packed blocking) and ReLU fused as a post-op.
#ifdef GEA_BENCH_HAVE_ONEDNN

#include <gea/tokenizer/training.hpp>

#include <oneapi/dnnl/dnnl.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <exception>
#include <string>
#include <unordered_map>
#include <vector>

#include "bench_models.hpp"
#include "bench_support.hpp"
#include "bench_torch.hpp"

namespace {

using gea::Index;
using Matrix = gea::RowMatrix<float>;
using gea_bench::arm_actions;
using gea_bench::decode_flops;
using gea_bench::encode_flops;
using gea_bench::encoder;
using gea_bench::gea_tokenizer;
using gea_bench::guarded;
using gea_bench::kArm;
using gea_bench::kArmDim;
using gea_bench::kEncoder;
using gea_bench::kTrainFlopsFactor;
using gea_bench::random_ids;
using dt = dnnl::memory::data_type;
using tag = dnnl::memory::format_tag;
using Args = std::unordered_map<int, dnnl::memory>;

dnnl::engine& engine() {
  static dnnl::engine e(dnnl::engine::kind::cpu, 0);
  return e;
}


// The distinct kernel names (impl_info_str(), e.g. "brgemm:avx512_core") of
// a case's primitives, in order of first use.
struct Kernels {
  std::vector<std::string> names;
  void add(const dnnl::primitive_desc_base& pd, const char* what) {
    const std::string name = std::string(what) + " " + pd.impl_info_str();
    if (std::find(names.begin(), names.end(), name) == names.end()) names.push_back(name);
  }
  std::string str() const {
    std::string s;
    for (const auto& n : names) s += (s.empty() ? "" : ", ") + n;
    return s;
  }
};

dnnl::memory::desc md(Index rows, Index cols, dt type, tag t = tag::nc) {
  return dnnl::memory::desc({rows, cols}, type, t);
}

// max |a - b| / max |b| over n values.
double relative_error(const float* a, const float* b, Index n) {
  const Eigen::Map<const Eigen::VectorXf> x(a, n), y(b, n);
  return double((x - y).cwiseAbs().maxCoeff()) / std::max(1e-30, double(y.cwiseAbs().maxCoeff()));
}

bool check(benchmark::State& state, double err, double tolerance) {
  state.counters["rel_err"] = err;
  if (err <= tolerance) return true;
  state.SkipWithError("oneDNN and gea disagree beyond the tolerance (see rel_err)");
  return false;
}

// ---- inference: an MLP as inner-product primitives ---------------------------

// gea's MLP (ReLU between layers, none after the last) for `batch` rows of
// float32 input and output. With bf16 weights, the input is reordered to
// bf16, every layer reads bf16 activations and bf16 weights, accumulates in
// float32 and adds a float32 bias; the hidden layers write bf16, the last
// float32 (oneDNN 2.6's inner product takes bf16 weights only with a bf16
// source).
class OnednnMlp {
 public:
  OnednnMlp(const gea::Mlp& mlp, Index batch, dt type) {
    if (mlp.activation() != gea::Activation::relu)
      gea::detail::fail<gea::value_error>("OnednnMlp: only relu MLPs are implemented");
    const std::vector<Index>& w = mlp.widths();
    dnnl::engine& eng = engine();
    dnnl::stream s(eng);
    input_ = dnnl::memory(md(batch, w.front(), dt::f32), eng, DNNL_MEMORY_NONE);
    dnnl::memory src = input_;
    if (type != dt::f32) {
      dnnl::memory converted(md(batch, w.front(), type), eng);
      const dnnl::reorder::primitive_desc pd(input_, converted);
      kernels_.add(pd, "reorder");
      steps_.push_back({dnnl::reorder(pd), {{DNNL_ARG_FROM, input_}, {DNNL_ARG_TO, converted}}});
      src = converted;
    }
    for (Index l = 0; l < mlp.num_layers(); ++l) {
      const bool last = l + 1 == mlp.num_layers();
      const Index in = w[std::size_t(l)], out = w[std::size_t(l) + 1];
      const dnnl::inner_product_forward::desc d(dnnl::prop_kind::forward_inference, md(batch, in, type),
                                                md(out, in, type, tag::any), dnnl::memory::desc({out}, dt::f32, tag::x),
                                                md(batch, out, last ? dt::f32 : type));
      dnnl::primitive_attr attr;
      if (!last) {
        dnnl::post_ops relu;
        relu.append_eltwise(1.f, dnnl::algorithm::eltwise_relu, 0.f, 0.f);
        attr.set_post_ops(relu);
      }
      const dnnl::inner_product_forward::primitive_desc pd(d, attr, eng);
      kernels_.add(pd, "inner_product");
      // The weights as gea holds them ([out x in] row-major, oneDNN's oi),
      // reordered once into the primitive's layout and type.
      dnnl::memory user(md(out, in, dt::f32, tag::oi), eng, const_cast<float*>(mlp.weight(l).data()));
      dnnl::memory weights(pd.weights_desc(), eng);
      dnnl::reorder(user, weights).execute(s, user, weights);
      dnnl::memory bias(pd.bias_desc(), eng);
      std::copy_n(mlp.bias(l).data(), out, static_cast<float*>(bias.get_data_handle()));
      dnnl::memory dst(pd.dst_desc(), eng);
      steps_.push_back({dnnl::inner_product_forward(pd),
                        {{DNNL_ARG_SRC, src}, {DNNL_ARG_WEIGHTS, weights}, {DNNL_ARG_BIAS, bias}, {DNNL_ARG_DST, dst}}});
      src = dst;
    }
    s.wait();
    output_ = src;
  }

  // batch x widths.front() row-major floats -> batch x widths.back(), valid
  // until the next call.
  const float* forward(const float* x, dnnl::stream& s) {
    input_.set_data_handle(const_cast<float*>(x));
    for (auto& step : steps_) step.primitive.execute(s, step.args);
    s.wait();
    return static_cast<const float*>(output_.get_data_handle());
  }

  const Kernels& kernels() const { return kernels_; }

 private:
  struct Step {
    dnnl::primitive primitive;
    Args args;
  };
  dnnl::memory input_, output_;
  std::vector<Step> steps_;
  Kernels kernels_;
};

// ---- mlp_forward ---------------------------------------------------------------


void onednn_forward(benchmark::State& state, Index batch) {
  const gea::Mlp& mlp = encoder();
  const Matrix x = gea_bench::normal(batch, kEncoder.front(), 1);
  OnednnMlp net(mlp, batch, dt::f32);
  dnnl::stream s(engine());
  const Matrix ref = mlp.predict(x);
  state.SetLabel(net.kernels().str());
  if (!check(state, relative_error(net.forward(x.data(), s), ref.data(), ref.size()), 1e-4)) return;
  for (auto _ : state) benchmark::DoNotOptimize(net.forward(x.data(), s));
  gea_bench::set_counters(state, batch, gea_bench::flops_per_sample(kEncoder));
}

// ---- mlp_train_step ------------------------------------------------------------

// bench_mlp.cpp's training step (gradients of every parameter and of the input
// for one output gradient, no optimiser step) in oneDNN: forward-training
// inner products with ReLU fused, ReLU's backward from its output, and the
// backward-data and backward-weights inner products. The weights stay in
// gea's [out x in] layout (oi) and the gradients are written into one flat
// buffer in gea's parameter order: an optimiser sees one contiguous vector,
// as with gea, and nothing is reordered per step.
class OnednnTrainer {
 public:
  OnednnTrainer(const gea::Mlp& mlp, Index batch)
      : params_(mlp.parameters().data(), mlp.parameters().data() + mlp.num_parameters()),
        grads_(std::size_t(mlp.num_parameters()), 0.f) {
    const std::vector<Index>& w = mlp.widths();
    const Index layers = mlp.num_layers();
    dnnl::engine& eng = engine();
    const auto offset = [&](const float* p) { return p - mlp.parameters().data(); };
    input_ = dnnl::memory(md(batch, w.front(), dt::f32), eng, DNNL_MEMORY_NONE);
    output_grad_ = dnnl::memory(md(batch, w.back(), dt::f32), eng, DNNL_MEMORY_NONE);
    std::vector<dnnl::memory> dsts, dst_grads;  // each layer's output and the loss's gradient there
    std::vector<dnnl::inner_product_forward::primitive_desc> fwd;
    dnnl::memory src = input_;
    for (Index l = 0; l < layers; ++l) {
      const bool last = l + 1 == layers;
      const Index in = w[std::size_t(l)], out = w[std::size_t(l) + 1];
      const dnnl::inner_product_forward::desc d(dnnl::prop_kind::forward_training, md(batch, in, dt::f32),
                                                md(out, in, dt::f32, tag::oi),
                                                dnnl::memory::desc({out}, dt::f32, tag::x), md(batch, out, dt::f32));
      dnnl::primitive_attr attr;
      if (!last) {
        dnnl::post_ops relu;
        relu.append_eltwise(1.f, dnnl::algorithm::eltwise_relu, 0.f, 0.f);
        attr.set_post_ops(relu);
      }
      fwd.emplace_back(d, attr, eng);
      kernels_.add(fwd.back(), "inner_product fwd");
      dnnl::memory weights(fwd.back().weights_desc(), eng, params_.data() + offset(mlp.weight(l).data()));
      dnnl::memory bias(fwd.back().bias_desc(), eng, params_.data() + offset(mlp.bias(l).data()));
      dnnl::memory dst(fwd.back().dst_desc(), eng);
      forward_.push_back({dnnl::inner_product_forward(fwd.back()),
                          {{DNNL_ARG_SRC, src}, {DNNL_ARG_WEIGHTS, weights}, {DNNL_ARG_BIAS, bias}, {DNNL_ARG_DST, dst}}});
      weights_.push_back(weights);
      dsts.push_back(dst);
      dst_grads.push_back(last ? output_grad_ : dnnl::memory(dst.get_desc(), eng));
      src = dst;
    }
    input_grad_ = dnnl::memory(md(batch, w.front(), dt::f32), eng);
    for (Index l = layers - 1; l >= 0; --l) {
      const auto i = std::size_t(l);
      const bool last = l + 1 == layers;
      const Index in = w[i], out = w[i + 1];
      dnnl::memory grad = dst_grads[i];
      if (!last) {  // ReLU's backward from its output: dL/dpre = dL/dy where y > 0
        const dnnl::memory::desc y = dsts[i].get_desc();
        const dnnl::eltwise_forward::primitive_desc hint(
            {dnnl::prop_kind::forward_training, dnnl::algorithm::eltwise_relu_use_dst_for_bwd, y, 0.f}, eng);
        const dnnl::eltwise_backward::primitive_desc pd({dnnl::algorithm::eltwise_relu_use_dst_for_bwd, y, y, 0.f},
                                                        eng, hint);
        kernels_.add(pd, "eltwise bwd");
        dnnl::memory pre_grad(y, eng);
        backward_.push_back(
            {dnnl::eltwise_backward(pd), {{DNNL_ARG_DST, dsts[i]}, {DNNL_ARG_DIFF_DST, grad}, {DNNL_ARG_DIFF_SRC, pre_grad}}});
        grad = pre_grad;
      }
      const dnnl::memory src_l = l == 0 ? input_ : dsts[i - 1];
      const dnnl::inner_product_backward_weights::primitive_desc bw(
          {md(batch, in, dt::f32), md(out, in, dt::f32, tag::oi), dnnl::memory::desc({out}, dt::f32, tag::x),
           md(batch, out, dt::f32)},
          eng, fwd[i]);
      kernels_.add(bw, "inner_product bwd_weights");
      dnnl::memory weight_grad(bw.diff_weights_desc(), eng, grads_.data() + offset(mlp.weight(l).data()));
      dnnl::memory bias_grad(bw.diff_bias_desc(), eng, grads_.data() + offset(mlp.bias(l).data()));
      backward_.push_back({dnnl::inner_product_backward_weights(bw),
                           {{DNNL_ARG_SRC, src_l},
                            {DNNL_ARG_DIFF_DST, grad},
                            {DNNL_ARG_DIFF_WEIGHTS, weight_grad},
                            {DNNL_ARG_DIFF_BIAS, bias_grad}}});
      const dnnl::inner_product_backward_data::primitive_desc bd(
          {md(batch, in, dt::f32), md(out, in, dt::f32, tag::oi), md(batch, out, dt::f32)}, eng, fwd[i]);
      kernels_.add(bd, "inner_product bwd_data");
      backward_.push_back({dnnl::inner_product_backward_data(bd),
                           {{DNNL_ARG_DIFF_DST, grad},
                            {DNNL_ARG_WEIGHTS, weights_[i]},
                            {DNNL_ARG_DIFF_SRC, l == 0 ? input_grad_ : dst_grads[i - 1]}}});
    }
  }

  // One step on x (batch x in) and the output gradient dy (batch x out);
  // returns dL/dx, valid until the next call.
  const float* step(const float* x, const float* dy, dnnl::stream& s) {
    input_.set_data_handle(const_cast<float*>(x));
    output_grad_.set_data_handle(const_cast<float*>(dy));
    for (auto& step : forward_) step.primitive.execute(s, step.args);
    for (auto& step : backward_) step.primitive.execute(s, step.args);
    s.wait();
    return static_cast<const float*>(input_grad_.get_data_handle());
  }

  const std::vector<float>& gradients() const { return grads_; }
  const Kernels& kernels() const { return kernels_; }

 private:
  struct Step {
    dnnl::primitive primitive;
    Args args;
  };
  std::vector<float> params_, grads_;
  dnnl::memory input_, output_grad_, input_grad_;
  std::vector<dnnl::memory> weights_;
  std::vector<Step> forward_, backward_;
  Kernels kernels_;
};


void onednn_train_step(benchmark::State& state, Index batch) {
  gea::Mlp mlp = encoder();
  const Matrix x = gea_bench::normal(batch, kEncoder.front(), 1);
  const Matrix dy = gea_bench::normal(batch, kEncoder.back(), 2);
  OnednnTrainer net(mlp, batch);
  dnnl::stream s(engine());
  state.SetLabel(net.kernels().str());
  // Same weights, input and output gradient: the parameter and input
  // gradients agree with gea's after one step.
  mlp.set_training(true);
  mlp.zero_grad();
  mlp.forward(x);
  const Matrix dx = mlp.backward(dy);
  const float* got_dx = net.step(x.data(), dy.data(), s);
  const double err = std::max(relative_error(net.gradients().data(), mlp.gradients().data(), mlp.num_parameters()),
                              relative_error(got_dx, dx.data(), dx.size()));
  if (!check(state, err, 1e-3)) return;
  for (auto _ : state) benchmark::DoNotOptimize(net.step(x.data(), dy.data(), s));
  gea_bench::set_counters(state, batch, kTrainFlopsFactor * gea_bench::flops_per_sample(kEncoder));
}

// ---- the tokenizer -------------------------------------------------------------


// Detokenize with the decoder in oneDNN: ids -> codes -> the sum of their
// codewords (gea's) -> the decoder (oneDNN) -> truncated and denormalised
// (gea's), for a fixed batch, allocation-free per call.
class OnednnDetokenizer {
 public:
  OnednnDetokenizer(const gea::TokenizerModel& m, Index batch, dt type)
      : m_(m),
        arm_(m.embodiments().get(kArm)),
        net_(m.decoder(), batch, type),
        codes_(batch, m.config().rvq.levels),
        sum_(batch, m.config().latent) {}

  void decode_into(const Eigen::Ref<const gea::IndexMatrix>& ids, Eigen::Ref<Matrix> actions) {
    m_.token_map().to_codes(ids, codes_);
    m_.rvq().decode_into(codes_, sum_);
    const Eigen::Map<const Matrix> padded(net_.forward(sum_.data(), s_), ids.rows(), m_.config().padded_dim);
    arm_.normalizer.denormalize_into(padded.leftCols(arm_.dim), actions);
  }
  const Kernels& kernels() const { return net_.kernels(); }

 private:
  const gea::TokenizerModel& m_;
  const gea::Embodiment& arm_;
  OnednnMlp net_;
  dnnl::stream s_{engine()};
  gea::IndexMatrix codes_;
  Matrix sum_;
};

// bf16 is checked against gea's float32 decode with bf16's tolerance (its
// 8-bit mantissa through four layers), float32 with float32's.
double tolerance(dt type) { return type == dt::f32 ? 1e-4 : 5e-2; }

void onednn_detokenize(benchmark::State& state, Index batch, dt type) {
  const gea::TokenizerModel& m = gea_tokenizer();
  const gea::IndexMatrix ids = random_ids(m, batch, 21);
  OnednnDetokenizer d(m, batch, type);
  state.SetLabel(d.kernels().str());
  Matrix actions(batch, kArmDim);
  d.decode_into(ids, actions);
  const Matrix ref = m.decode(ids, kArm);
  if (!check(state, relative_error(actions.data(), ref.data(), ref.size()), tolerance(type))) return;
  for (auto _ : state) {
    d.decode_into(ids, actions);
    benchmark::DoNotOptimize(actions.data());
    benchmark::ClobberMemory();
  }
  gea_bench::set_counters(state, batch, decode_flops(m));
}

void onednn_detokenize_latency(benchmark::State& state, dt type) {
  const gea::TokenizerModel& m = gea_tokenizer();
  const gea::IndexMatrix ids = random_ids(m, gea_bench::kLatencyCalls, 22);
  OnednnDetokenizer d(m, 1, type);
  state.SetLabel(d.kernels().str());
  Matrix action(1, kArmDim);
  d.decode_into(ids.topRows(1), action);
  const Matrix ref = m.decode(ids.topRows(1), kArm);
  if (!check(state, relative_error(action.data(), ref.data(), ref.size()), tolerance(type))) return;
  gea_bench::time_calls(state, decode_flops(m), [&](int i) {
    d.decode_into(ids.middleRows(i, 1), action);
    benchmark::DoNotOptimize(action.data());
    benchmark::ClobberMemory();
  });
}

// Tokenize with the encoder in oneDNN and gea's residual search (gea's
// greedy RVQ encode on oneDNN's latents): actions -> normalised and padded
// (gea's) -> the encoder (oneDNN) -> codes -> ids.
void onednn_tokenize(benchmark::State& state, Index batch) {
  const gea::TokenizerModel& m = gea_tokenizer();
  const gea::Embodiment& e = m.embodiments().get(kArm);
  const Matrix actions = arm_actions(batch, 31);
  OnednnMlp net(m.encoder(), batch, dt::f32);
  dnnl::stream s(engine());
  state.SetLabel(net.kernels().str());
  Matrix padded = Matrix::Zero(batch, m.config().padded_dim);
  gea::IndexMatrix codes(batch, m.config().rvq.levels), ids(batch, m.config().rvq.levels);
  gea::TokenizerModel::Quantizer::Workspace ws;
  const auto tokenize = [&] {
    e.normalizer.normalize_into(actions, padded.leftCols(e.dim));
    const Eigen::Map<const Matrix> latent(net.forward(padded.data(), s), batch, m.config().latent);
    m.rvq().encode_into(latent, codes, ws);
    m.token_map().to_ids(codes, ids);
  };
  tokenize();
  // Rows whose ids differ from gea's: only a near-tie between two codes,
  // whose distances differ in the last bits, may flip.
  const gea::IndexMatrix ref = m.encode(actions, kArm);
  Index differing = 0;
  for (Index i = 0; i < batch; ++i) differing += ids.row(i) != ref.row(i) ? 1 : 0;
  state.counters["mismatch"] = double(differing) / double(batch);
  state.counters["mismatch_rows"] = double(differing);
  if (double(differing) > 0.01 * double(batch)) {
    state.SkipWithError("oneDNN and gea choose different codes for more than 1% of the rows (see mismatch)");
    return;
  }
  for (auto _ : state) {
    tokenize();
    benchmark::DoNotOptimize(ids.data());
    benchmark::ClobberMemory();
  }
  gea_bench::set_counters(state, batch, encode_flops(m));
}

const bool registered = [] {
  gea_bench::add("mlp_forward", "onednn", {1, 32, 256}, guarded(onednn_forward));
  gea_bench::add("mlp_train_step", "onednn", {256}, guarded(onednn_train_step));
  gea_bench::add("detokenize", "onednn", {1, 32, 256},
                 guarded([](benchmark::State& s, Index b) { onednn_detokenize(s, b, dt::f32); }));
  gea_bench::add("detokenize", "onednn-bf16", {1, 32, 256},
                 guarded([](benchmark::State& s, Index b) { onednn_detokenize(s, b, dt::bf16); }));
  gea_bench::add_latency("detokenize_latency", "onednn",
                         guarded([](benchmark::State& s, Index) { onednn_detokenize_latency(s, dt::f32); }));
  gea_bench::add_latency("detokenize_latency", "onednn-bf16",
                         guarded([](benchmark::State& s, Index) { onednn_detokenize_latency(s, dt::bf16); }));
  gea_bench::add("tokenize", "onednn", {4096}, guarded(onednn_tokenize));
  return true;
}();

}  // namespace

#endif  // GEA_BENCH_HAVE_ONEDNN
