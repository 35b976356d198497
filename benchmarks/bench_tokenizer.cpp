// GEA's action tokenizer at its own size (TokenizerConfig{}: 21-d padded
// actions, encoder {21, 4096, 4096, 4096, 1024}, 2 codebooks x 512 codes x
// 1024, decoder {1024, 4096, 4096, 4096, 21}) on a 7-d arm: detokenize
// (ids -> actions), its per-call latency and its compiled table, tokenize
// (actions -> ids; also with the encoder's weights in bfloat16) and one
// training step, each against libtorch doing the same on the same weights,
// codebooks and data. Every torch case checks its result against gea's in
// setup.
#include <gea/tokenizer/decoder_bf16.hpp>
#include <gea/tokenizer/encoder_bf16.hpp>
#include <gea/detail/gemm.hpp>
#include <gea/detail/thread_pool.hpp>
#include <gea/tokenizer/training.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <exception>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <gea/threads.hpp>

#include "bench_models.hpp"
#include "bench_support.hpp"
#include "bench_torch.hpp"

#ifdef GEA_BENCH_HAVE_TORCH
#include <torch/torch.h>
#endif


namespace {

using gea::Index;
using Matrix = gea::RowMatrix<float>;
using gea_bench::arm;
using gea_bench::arm_actions;
using gea_bench::decode_flops;
using gea_bench::encode_flops;
using gea_bench::gea_tokenizer;
using gea_bench::guarded;
using gea_bench::kArm;
using gea_bench::kArmDim;
using gea_bench::make_tokenizer;
using gea_bench::random_ids;
using gea_bench::search_flops;

constexpr Index kTrainBatch = 256;

// Forward and backward through both MLPs (a backward costs two forwards'
// products) and the search.
double train_flops(const gea::TokenizerModel& m) {
  return 3 * (gea_bench::flops_per_sample(m.encoder().widths()) + decode_flops(m)) + search_flops(m);
}


// ---- latency -------------------------------------------------------------------

using gea_bench::kLatencyCalls;
using gea_bench::time_calls;

// ---- gea -----------------------------------------------------------------------

// A GEA-size case runs about one timed iteration, so each gea case makes one
// untimed call first (the torch cases' setup check is theirs): the first call
// at a batch size sizes the workspace and touches its pages.

// The timed loop of m.decode(ids) into one output with one workspace (nothing
// allocated per call); returns the nanoseconds per action.
template <class Decoder>
double time_decode(benchmark::State& state, const Decoder& m, const gea::IndexMatrix& ids) {
  Matrix actions(ids.rows(), kArmDim);
  typename Decoder::Workspace ws;
  m.decode_into(ids, kArm, actions, ws);
  const auto start = std::chrono::steady_clock::now();
  for (auto _ : state) {
    m.decode_into(ids, kArm, actions, ws);
    benchmark::DoNotOptimize(actions.data());
    benchmark::ClobberMemory();
  }
  const std::chrono::duration<double, std::nano> elapsed = std::chrono::steady_clock::now() - start;
  return elapsed.count() / (double(state.iterations()) * double(ids.rows()));
}

void gea_detokenize(benchmark::State& state, Index batch) {
  const gea::TokenizerModel& m = gea_tokenizer();
  time_decode(state, m, random_ids(m, batch, 21));
  gea_bench::set_counters(state, batch, decode_flops(m));
}

template <class Decoder>
void latency_of(benchmark::State& state, const Decoder& d) {
  const gea::TokenizerModel& m = gea_tokenizer();
  const gea::IndexMatrix ids = random_ids(m, kLatencyCalls, 22);
  Matrix action(1, kArmDim);
  typename Decoder::Workspace ws;
  time_calls(state, decode_flops(m), [&](int i) {
    d.decode_into(ids.middleRows(i, 1), kArm, action, ws);
    benchmark::DoNotOptimize(action.data());
    benchmark::ClobberMemory();
  });
}

void gea_detokenize_latency(benchmark::State& state, Index) { latency_of(state, gea_tokenizer()); }

// gea's two decoding options at GEA's size: the first layer precomputed on
// the codes (TokenizerModel::compile_decoder_input()) and the decoder's
// weights in bfloat16 (TokenizerDecoderBf16). Each reports its largest
// difference from the float32 decoder (rel_err, relative to the largest
// output) over the case's batch.
const gea::TokenizerModel& first_layer_tokenizer() {
  static const gea::TokenizerModel m = [] {
    gea::TokenizerModel t = gea_tokenizer();
    t.compile_decoder_input();
    return t;
  }();
  return m;
}
const gea::TokenizerDecoderBf16& bf16_decoder() {
  static const gea::TokenizerDecoderBf16 d(gea_tokenizer());
  return d;
}

template <class Decoder>
void report_difference(benchmark::State& state, const Decoder& d, const gea::IndexMatrix& ids) {
  const Matrix ref = gea_tokenizer().decode(ids, kArm), got = d.decode(ids, kArm);
  state.counters["rel_err"] = double((got - ref).cwiseAbs().maxCoeff()) / double(ref.cwiseAbs().maxCoeff());
}

void gea_first_layer_detokenize(benchmark::State& state, Index batch) {
  const gea::IndexMatrix ids = random_ids(gea_tokenizer(), batch, 21);
  report_difference(state, first_layer_tokenizer(), ids);
  time_decode(state, first_layer_tokenizer(), ids);
  gea_bench::set_counters(state, batch, decode_flops(gea_tokenizer()));
}
void gea_bf16_detokenize(benchmark::State& state, Index batch) {
  const gea::IndexMatrix ids = random_ids(gea_tokenizer(), batch, 21);
  report_difference(state, bf16_decoder(), ids);
  time_decode(state, bf16_decoder(), ids);
  gea_bench::set_counters(state, batch, decode_flops(gea_tokenizer()));
}
// The same with the activations rounded to bfloat16 too (MlpBf16Options,
// Bf16Activations::round: vdpbf16ps where the processor has AVX512-BF16).
const gea::TokenizerDecoderBf16& bf16_act_decoder() {
  static const gea::TokenizerDecoderBf16 d(gea_tokenizer(), gea::MlpBf16Options{gea::Bf16Activations::round});
  return d;
}
void gea_bf16_act_detokenize(benchmark::State& state, Index batch) {
  const gea::IndexMatrix ids = random_ids(gea_tokenizer(), batch, 21);
  report_difference(state, bf16_act_decoder(), ids);
  time_decode(state, bf16_act_decoder(), ids);
  gea_bench::set_counters(state, batch, decode_flops(gea_tokenizer()));
}
void gea_first_layer_detokenize_latency(benchmark::State& state, Index) { latency_of(state, first_layer_tokenizer()); }
void gea_bf16_detokenize_latency(benchmark::State& state, Index) { latency_of(state, bf16_decoder()); }

// The latency mode (gea/threads.hpp): the same decoders with their products
// on an InferenceExecutor of no workers, every product in the calling thread.
// On this 2-core machine shared with other work, that mode had the tightest
// tail of those measured (one pinned worker, one unpinned worker, the
// caller alone pinned or not): a split product waits for whichever of its two
// threads was preempted, a single-thread one only for its own. Each case
// checks its actions against the default mode's, bit for bit, on its first
// 100 calls.
// The -pinned-latency cases run the other mode the executor offers: one
// worker of its own beside the caller, pinned to the last CPU the process may
// use (the split of the default mode, without sharing the program's pool).
template <class Decoder>
void latency_mode_of(benchmark::State& state, const Decoder& d,
                     const gea::InferenceOptions& options = gea::InferenceOptions::single_thread()) {
  const gea::TokenizerModel& m = gea_tokenizer();
  const gea::IndexMatrix ids = random_ids(m, kLatencyCalls, 22);
  const gea::InferenceExecutor executor(options);
  Matrix action(1, kArmDim), expected(1, kArmDim);
  typename Decoder::Workspace ws, ref_ws;
  for (int i = 0; i < 100; ++i) {
    d.decode_into(ids.middleRows(i, 1), kArm, action, ws, executor);
    d.decode_into(ids.middleRows(i, 1), kArm, expected, ref_ws);
    if (!(action.array() == expected.array()).all()) {
      state.SkipWithError("the latency mode's actions differ from the default mode's");
      return;
    }
  }
  time_calls(state, decode_flops(m), [&](int i) {
    d.decode_into(ids.middleRows(i, 1), kArm, action, ws, executor);
    benchmark::DoNotOptimize(action.data());
    benchmark::ClobberMemory();
  });
  state.counters["workers"] = options.workers;
}

void gea_detokenize_latency_mode(benchmark::State& state, Index) { latency_mode_of(state, gea_tokenizer()); }
void gea_first_layer_detokenize_latency_mode(benchmark::State& state, Index) {
  latency_mode_of(state, first_layer_tokenizer());
}
void gea_bf16_detokenize_latency_mode(benchmark::State& state, Index) { latency_mode_of(state, bf16_decoder()); }

gea::InferenceOptions pinned_worker() {
  gea::InferenceOptions o;
  o.workers = 1;
  for (int cpu = 0; cpu < 1024; ++cpu)
    if (gea::detail::cpu_allowed(cpu)) o.cpus = {cpu};
  if (o.cpus.empty()) throw std::runtime_error("no CPU this process may run on to pin a worker to");
  return o;
}
void gea_detokenize_pinned_latency(benchmark::State& state, Index) {
  latency_mode_of(state, gea_tokenizer(), pinned_worker());
}
void gea_bf16_detokenize_pinned_latency(benchmark::State& state, Index) {
  latency_mode_of(state, bf16_decoder(), pinned_worker());
}

// The table holds the decoded padded action of every code tuple, K^Q x
// padded_dim, whatever the decoder's widths: a narrow decoder (hidden 64 here)
// makes the same 262,144 x 21 table as GEA's, and its lookups cost the same,
// while compiling GEA's own would take some 20 TFLOP (262,144 decoder passes).
constexpr Index kTableHidden = 64;

const gea::TokenizerModel& table_tokenizer() {
  static const gea::TokenizerModel m = [] {
    gea::TokenizerModel t = make_tokenizer(kTableHidden);
    t.compile_detokenizer();
    return t;
  }();
  return m;
}

void gea_detokenize_table(benchmark::State& state, Index batch) {
  const gea::TokenizerModel& m = table_tokenizer();
  const gea::IndexMatrix ids = random_ids(m, batch, 23);
  // The table gives what the decoder gives.
  gea::TokenizerModel plain = m;
  plain.clear_detokenizer();
  const Matrix ref = plain.decode(ids, kArm), got = m.decode(ids, kArm);
  const double err = double((got - ref).cwiseAbs().maxCoeff()) / double(ref.cwiseAbs().maxCoeff());
  state.counters["rel_err"] = err;
  if (!(err <= 1e-4)) state.SkipWithError("the compiled table and the decoder disagree (see rel_err)");
  state.counters["ns_per_action"] = time_decode(state, m, ids);
  state.SetItemsProcessed(std::int64_t(state.iterations()) * batch);
}

void gea_tokenize(benchmark::State& state, Index batch) {
  const gea::TokenizerModel& m = gea_tokenizer();
  const Matrix actions = arm_actions(batch, 31);
  gea::IndexMatrix ids(batch, m.config().rvq.levels);
  gea::TokenizerModel::Workspace ws;
  m.encode_into(actions, kArm, ids, ws);
  for (auto _ : state) {
    m.encode_into(actions, kArm, ids, ws);
    benchmark::DoNotOptimize(ids.data());
    benchmark::ClobberMemory();
  }
  gea_bench::set_counters(state, batch, encode_flops(m));
}

// The same encode with the encoder's weights in bfloat16
// (TokenizerEncoderBf16; the search stays float32 on the float32 codebooks).
// ids_changed counts the ids (of batch x Q) that differ from the float32
// model's on the same actions, rows_changed the actions with any such id.
const gea::TokenizerEncoderBf16& bf16_encoder() {
  static const gea::TokenizerEncoderBf16 e(gea_tokenizer());
  return e;
}

void gea_bf16_tokenize(benchmark::State& state, Index batch) {
  const gea::TokenizerModel& m = gea_tokenizer();
  const gea::TokenizerEncoderBf16& e = bf16_encoder();
  const Matrix actions = arm_actions(batch, 31);
  // The float32 ids once per batch size: Google Benchmark calls a case more
  // than once, and at 4096 rows the float32 encode is a second and more.
  static std::map<Index, gea::IndexMatrix> float32_ids;
  if (!float32_ids.count(batch)) float32_ids[batch] = m.encode(actions, kArm);
  const gea::IndexMatrix& ref = float32_ids[batch];
  gea::IndexMatrix ids(batch, m.config().rvq.levels);
  gea::TokenizerEncoderBf16::Workspace ws;
  e.encode_into(actions, kArm, ids, ws);
  const auto ids_changed = Index((ids.array() != ref.array()).count());
  Index rows_changed = 0;
  for (Index i = 0; i < batch; ++i) rows_changed += ids.row(i) != ref.row(i) ? 1 : 0;
  // A rounding of the weights moves a latent by about 2^-9 of its size: past
  // a code boundary for a few rows, not for most (a broken path would).
  if (2 * rows_changed > batch) state.SkipWithError("bf16 and float32 ids differ in most rows (see rows_changed)");
  for (auto _ : state) {
    e.encode_into(actions, kArm, ids, ws);
    benchmark::DoNotOptimize(ids.data());
    benchmark::ClobberMemory();
  }
  gea_bench::set_counters(state, batch, encode_flops(m));
  state.counters["ids_changed"] = double(ids_changed);
  state.counters["rows_changed"] = double(rows_changed);
}

// ---- training ------------------------------------------------------------------

// GEA's optimiser settings (AdamW, cosine decay over 15k updates; the peak rate
// is gea's choice) with the schedule starting at its peak instead of a warmup
// from 0, so that the first step moves the weights and the setup check covers
// AdamW's update too. The rate does not change a step's cost.
gea::TokenizerTrainOptions train_options() {
  gea::TokenizerTrainOptions o;
  o.warmup_fraction = 0;
  return o;
}

#ifdef GEA_BENCH_HAVE_TORCH
// The arm's min-max normaliser (clip policy) in torch, as gea's Normalizer.
struct TorchArm {
  torch::Tensor low, scale, half_span;  // [d]: low, 2 / (high - low), (high - low) / 2
  Index padded_dim = 0;

  explicit TorchArm(const gea::TokenizerModel& m) : padded_dim(m.config().padded_dim) {
    const gea::Normalizer& n = m.embodiments().get(kArm).normalizer;
    if (n.kind() != gea::NormKind::min_max || n.policy() != gea::OutOfRange::clip)
      throw std::runtime_error("the torch twin implements min-max normalisation with clipping only");
    const Eigen::VectorXf lo = n.first().cast<float>(), span = (n.second() - n.first()).cast<float>();
    low = torch::from_blob(const_cast<float*>(lo.data()), {lo.size()}).clone();
    half_span = torch::from_blob(const_cast<float*>(span.data()), {span.size()}).clone() * 0.5;
    scale = 1.0 / half_span;
  }
  // N x d actions -> N x padded_dim, normalised and zero-padded.
  torch::Tensor pad_normalized(const torch::Tensor& actions) const {
    const torch::Tensor y = ((actions - low) * scale - 1).clamp(-1, 1);
    return torch::constant_pad_nd(y, {0, padded_dim - y.size(1)});
  }
  // N x padded_dim decoder output -> N x d actions.
  torch::Tensor truncate_denormalized(const torch::Tensor& y) const {
    return torch::addcmul(low, y.narrow(1, 0, low.size(0)).clamp(-1, 1) + 1, half_span);
  }
};

// Level q's K x D codebook of gea's quantiser, copied.
torch::Tensor torch_codebook(const gea::ResidualVQ& rvq, Index q) { return gea_bench::to_torch(rvq.codebook(q)); }

// Inference: gea's weights, codebooks (with their squared norms, computed
// once) and token offset in torch.
struct TorchTokenizer {
  std::vector<torch::Tensor> encoder, decoder, books, norms;
  TorchArm arm;
  std::int64_t offset;

  explicit TorchTokenizer(const gea::TokenizerModel& m)
      : encoder(gea_bench::torch_layers(m.encoder(), false)),
        decoder(gea_bench::torch_layers(m.decoder(), false)),
        arm(m),
        offset(m.token_map().offset) {
    if (m.config().activation != gea::Activation::relu || m.config().token_layout != gea::TokenLayout::shared)
      throw std::runtime_error("the torch twin implements relu MLPs and the shared token layout only");
    for (Index q = 0; q < m.rvq().levels(); ++q) {
      books.push_back(torch_codebook(m.rvq(), q));
      norms.push_back(books.back().pow(2).sum(1));
    }
  }

  // N x d actions -> N x Q ids: the greedy residual search, one addmm per level.
  torch::Tensor tokenize(const torch::Tensor& actions) const {
    torch::Tensor r = gea_bench::torch_mlp(encoder, arm.pad_normalized(actions));
    std::vector<torch::Tensor> ids;
    for (std::size_t q = 0; q < books.size(); ++q) {
      const torch::Tensor code = torch::addmm(norms[q], r, books[q].t(), 1, -2).argmin(1);
      ids.push_back(code + offset);
      if (q + 1 < books.size()) r = r - books[q].index_select(0, code);
    }
    return torch::stack(ids, 1);
  }

  // N x Q ids -> N x d actions.
  torch::Tensor detokenize(const torch::Tensor& ids) const {
    const torch::Tensor codes = ids - offset;
    torch::Tensor sum = books[0].index_select(0, codes.select(1, 0));
    for (std::size_t q = 1; q < books.size(); ++q) sum = sum + books[q].index_select(0, codes.select(1, q));
    return arm.truncate_denormalized(gea_bench::torch_mlp(decoder, sum));
  }
};

const TorchTokenizer& torch_tokenizer() {
  static const TorchTokenizer t(gea_tokenizer());
  return t;
}

torch::Tensor torch_ids(const gea::IndexMatrix& ids) {
  return torch::from_blob(const_cast<std::int32_t*>(ids.data()), {ids.rows(), ids.cols()}, torch::kInt32)
      .to(torch::kInt64);
}

void torch_detokenize(benchmark::State& state, Index batch) {
  const gea::TokenizerModel& m = gea_tokenizer();
  const TorchTokenizer& t = torch_tokenizer();
  const gea::IndexMatrix ids = random_ids(m, batch, 21);
  const torch::Tensor ids_t = torch_ids(ids);
  c10::InferenceMode guard;
  const Matrix ref = m.decode(ids, kArm);
  gea_bench::check_agreement(state, t.detokenize(ids_t), ref.data(), ref.size(), 1e-4);
  for (auto _ : state) benchmark::DoNotOptimize(t.detokenize(ids_t).data_ptr());
  gea_bench::set_counters(state, batch, decode_flops(m));
}

void torch_detokenize_latency(benchmark::State& state, Index) {
  const gea::TokenizerModel& m = gea_tokenizer();
  const TorchTokenizer& t = torch_tokenizer();
  const torch::Tensor ids = torch_ids(random_ids(m, kLatencyCalls, 22));
  c10::InferenceMode guard;
  time_calls(state, decode_flops(m),
             [&](int i) { benchmark::DoNotOptimize(t.detokenize(ids.narrow(0, i, 1)).data_ptr()); });
}

// Rows of the check against gea's ids: enough to see a systematic
// difference, a fraction of a 4096-row encode.
constexpr Index kTokenizeCheckRows = 512;

void torch_tokenize(benchmark::State& state, Index batch) {
  const gea::TokenizerModel& m = gea_tokenizer();
  const TorchTokenizer& t = torch_tokenizer();
  const Matrix actions = arm_actions(batch, 31);
  const torch::Tensor actions_t = gea_bench::to_torch(actions);
  c10::InferenceMode guard;
  // Rows whose ids differ from gea's: only a near-tie between two codes may
  // differ in the last bits of a distance.
  const Index checked = std::min(batch, kTokenizeCheckRows);
  const gea::IndexMatrix ref = m.encode(actions.topRows(checked), kArm);
  const torch::Tensor ids = t.tokenize(actions_t).narrow(0, 0, checked).to(torch::kInt32).contiguous();
  const Eigen::Map<const gea::IndexMatrix> got(ids.data_ptr<std::int32_t>(), checked, ref.cols());
  Index differing = 0;
  for (Index i = 0; i < checked; ++i) differing += got.row(i) != ref.row(i) ? 1 : 0;
  state.counters["mismatch"] = double(differing) / double(checked);
  if (double(differing) > 0.01 * double(checked))
    state.SkipWithError("torch and gea choose different codes for more than 1% of the rows (see mismatch)");
  for (auto _ : state) benchmark::DoNotOptimize(t.tokenize(actions_t).data_ptr());
  gea_bench::set_counters(state, batch, encode_flops(m));
}

// One ActionTokenizer::train_step in torch: the same forward (straight-through
// greedy residual VQ, commitment on each level's residual against its code),
// reconstruction MSE over the arm's own 7 dims plus beta x commitment, backward,
// the global gradient norm (gea measures it; its clip is off), AdamW with the
// same rate, betas, eps and decay (none on biases), and the EMA codebook
// update with Laplace-smoothed counts, plus the per-level code use gea reports.
struct TorchTrainer {
  std::vector<torch::Tensor> encoder, decoder;
  std::vector<torch::Tensor> books, ema_counts, ema_sums;  // per level: K x D, K, K x D
  std::vector<torch::Tensor> codes;                        // the last step's, per level
  TorchArm arm;
  gea::RvqOptions rvq;
  gea::CosineWarmupSchedule schedule;
  std::int64_t steps = 0;
  std::unique_ptr<torch::optim::AdamW> adamw;

  struct Stats {
    double loss, grad_norm, perplexity_sum;
    std::int64_t distinct_tuples;
  };

  TorchTrainer(const gea::ActionTokenizer& g, const gea::TokenizerTrainOptions& options)
      : encoder(gea_bench::torch_layers(g.encoder(), true)),
        decoder(gea_bench::torch_layers(g.decoder(), true)),
        arm(g),
        rvq(g.config().rvq),
        schedule(g.schedule()) {
    const Index K = rvq.codebook_size, D = rvq.dim;
    for (Index q = 0; q < rvq.levels; ++q) {
      books.push_back(torch_codebook(g.rvq(), q));
      ema_counts.push_back(
          torch::from_blob(const_cast<float*>(g.rvq().ema_counts().data()) + q * K, {K}).clone());
      ema_sums.push_back(
          torch::from_blob(const_cast<float*>(g.rvq().ema_sums().data()) + q * K * D, {K, D}).clone());
    }
    std::vector<torch::Tensor> weights, biases;
    for (const auto* mlp : {&encoder, &decoder})
      for (std::size_t i = 0; i < mlp->size(); ++i) (i % 2 ? biases : weights).push_back((*mlp)[i]);
    const gea::AdamWOptions& a = options.adamw;
    const auto adamw_options = [&](double decay) {
      return std::make_unique<torch::optim::AdamWOptions>(torch::optim::AdamWOptions(options.peak_lr)
                                                              .betas(std::make_tuple(a.beta1, a.beta2))
                                                              .eps(a.eps)
                                                              .weight_decay(decay));
    };
    std::vector<torch::optim::OptimizerParamGroup> groups;
    groups.emplace_back(weights, adamw_options(a.weight_decay));
    groups.emplace_back(biases, adamw_options(options.decay_biases ? a.weight_decay : 0.0));
    adamw = std::make_unique<torch::optim::AdamW>(groups);
  }

  std::vector<torch::Tensor> parameters() const {
    std::vector<torch::Tensor> p = encoder;
    p.insert(p.end(), decoder.begin(), decoder.end());
    return p;
  }

  Stats step(const torch::Tensor& actions) {
    const double lr = schedule.lr(steps);
    for (auto& group : adamw->param_groups()) static_cast<torch::optim::AdamWOptions&>(group.options()).lr(lr);
    adamw->zero_grad();
    const torch::Tensor x = arm.pad_normalized(actions);
    const torch::Tensor z = gea_bench::torch_mlp(encoder, x);
    const auto Q = std::size_t(rvq.levels);
    codes.assign(Q, {});
    std::vector<torch::Tensor> inputs(Q);  // each level's residual, for the EMA sums
    torch::Tensor residual = z, quantized, commitment;
    for (std::size_t q = 0; q < Q; ++q) {
      inputs[q] = residual.detach();
      {
        torch::NoGradGuard no_grad;
        codes[q] = torch::addmm(books[q].pow(2).sum(1), inputs[q], books[q].t(), 1, -2).argmin(1);
      }
      const torch::Tensor e = books[q].index_select(0, codes[q]);
      const torch::Tensor level = torch::mse_loss(residual, e);
      commitment = q == 0 ? level : commitment + level;
      residual = residual - e;
      quantized = q == 0 ? e : quantized + e;
    }
    const torch::Tensor zq = z + (quantized - z).detach();
    const torch::Tensor xhat = gea_bench::torch_mlp(decoder, zq);
    const Index d = arm.low.size(0);
    const torch::Tensor loss =
        torch::mse_loss(xhat.narrow(1, 0, d), x.narrow(1, 0, d)) + rvq.beta * commitment;
    loss.backward();
    std::vector<torch::Tensor> norms;
    for (const auto& p : parameters()) norms.push_back(p.grad().norm());
    Stats stats{loss.item<double>(), torch::stack(norms).norm().item<double>(), 0.0, 0};
    if (!std::isfinite(stats.loss) || !std::isfinite(stats.grad_norm))
      throw std::runtime_error("the torch twin's loss or gradient is not finite");
    adamw->step();
    update_codebooks(inputs, stats);
    ++steps;
    return stats;
  }

  void update_codebooks(const std::vector<torch::Tensor>& inputs, Stats& stats) {
    torch::NoGradGuard no_grad;
    const Index K = rvq.codebook_size;
    const double g = rvq.ema_decay, eps = rvq.ema_eps;
    for (std::size_t q = 0; q < books.size(); ++q) {
      const torch::Tensor counts = torch::bincount(codes[q], {}, K).to(torch::kFloat32);
      const torch::Tensor sums = torch::zeros_like(books[q]).index_add_(0, codes[q], inputs[q]);
      ema_counts[q].mul_(g).add_(counts, 1 - g);
      ema_sums[q].mul_(g).add_(sums, 1 - g);
      const double total = ema_counts[q].sum().item<double>();
      const torch::Tensor smoothed = (ema_counts[q] + eps) * (total / (total + double(K) * eps));
      books[q].copy_(ema_sums[q] / smoothed.unsqueeze(1));
      const torch::Tensor p = counts / counts.sum();
      stats.perplexity_sum += torch::exp(-torch::xlogy(p, p).sum()).item<double>();
    }
    torch::Tensor tuple = codes[0];
    for (std::size_t q = 1; q < codes.size(); ++q) tuple = tuple * K + codes[q];
    stats.distinct_tuples = std::get<0>(at::_unique(tuple)).numel();
  }
};
#endif

// GEA's tokenizer to train, a copy of the inference cases' one, and its batch.
gea::ActionTokenizer trainer() {
  gea::ActionTokenizer t = gea_tokenizer();
  t.set_train_options(train_options());
  return t;
}

struct GeaTraining {
  gea::ActionTokenizer tokenizer = trainer();
  gea::ActionBatch batch;
  bool stepped = false;  // the first step, which builds the optimiser state, is done
  GeaTraining() { batch.add(kArm, arm_actions(kTrainBatch, 41)); }
};

#ifdef GEA_BENCH_HAVE_TORCH
// gea's and torch's trainers from one state (built together, so that the
// first step of each starts from it), and how far apart that step left them.
struct Training : GeaTraining {
  torch::Tensor actions = gea_bench::to_torch(batch.parts().front().actions);
  TorchTrainer twin{tokenizer, train_options()};
  double loss_err = 0, grad_norm_err = 0, codebook_err = 0, update_err = 0, code_mismatch = 0;

  Training() {
    // A layer whose update is compared: its weights before the step.
    const torch::Tensor before = twin.decoder[0].detach().clone();
    const gea::TokenizerTrainStats g = tokenizer.train_step(batch);
    const TorchTrainer::Stats t = twin.step(actions);
    loss_err = std::abs(t.loss - g.loss) / std::abs(g.loss);
    grad_norm_err = std::abs(t.grad_norm - g.grad_norm) / g.grad_norm;
    codebook_err = rms_error(torch::stack(twin.books), tokenizer.rvq().codebooks().data());
    const Eigen::Map<const Matrix> w0(before.data_ptr<float>(), before.size(0), before.size(1));
    const Matrix gea_update = tokenizer.decoder().weight(0) - w0;
    update_err = rms_error(twin.decoder[0].detach() - before, gea_update.data());
    const gea::IndexMatrix& gea_codes = tokenizer.rvq().last_codes();
    const torch::Tensor codes = torch::stack(twin.codes, 1).to(torch::kInt32).contiguous();
    const Eigen::Map<const gea::IndexMatrix> torch_codes(codes.data_ptr<std::int32_t>(), gea_codes.rows(),
                                                         gea_codes.cols());
    Index differing = 0;
    for (Index i = 0; i < gea_codes.rows(); ++i) differing += torch_codes.row(i) != gea_codes.row(i) ? 1 : 0;
    code_mismatch = double(differing) / double(gea_codes.rows());
    stepped = true;
  }

  // ||a - b|| / ||b||: a few flipped near-zero gradient signs move single
  // AdamW updates by 2 lr, which a max-based error would take for a mismatch.
  static double rms_error(const torch::Tensor& a, const float* b) {
    const torch::Tensor dense = a.contiguous();
    const Eigen::Map<const Eigen::VectorXf> x(dense.data_ptr<float>(), dense.numel()), y(b, dense.numel());
    return double((x - y).norm()) / std::max(1e-30, double(y.norm()));
  }

  void report(benchmark::State& state) const {
    state.counters["loss_rel_err"] = loss_err;
    state.counters["grad_norm_rel_err"] = grad_norm_err;
    state.counters["codebook_rel_err"] = codebook_err;
    state.counters["update_rel_err"] = update_err;
    state.counters["code_mismatch"] = code_mismatch;
    if (!(loss_err <= 1e-4 && grad_norm_err <= 1e-3 && codebook_err <= 1e-3 && update_err <= 1e-2 &&
          code_mismatch <= 0.01))
      state.SkipWithError("torch's training step and gea's disagree (see the *_err counters)");
  }
};
#else
using Training = GeaTraining;
#endif

Training& training() {
  static Training t;
  return t;
}

// The step's bound: its products' FLOPs at the machine's SGEMM rate plus one
// AdamW pass over the parameters at its read bandwidth, both measured here as
// machine_sgemm and machine_read measure them (gea's GEMM plan on 4096^3;
// a 256 MB sum over gea's pool), each the best of a few runs.
struct TrainBound {
  double sgemm_flops_per_s = 0, read_bytes_per_s = 0;
  double gemm_flops = 0, adamw_bytes = 0;

  explicit TrainBound(const gea::ActionTokenizer& t) {
    // Forward: every layer of both MLPs and each level's distance product;
    // backward: every layer's weight gradient and input gradient, but the
    // encoder's first layer's (the actions need none).
    const Index n = kTrainBatch;
    const auto products = [&](const gea::Mlp& m, bool first_input_grad) {
      double f = 0;
      for (Index l = 0; l < m.num_layers(); ++l) {
        const double layer = 2.0 * double(n) * double(m.widths()[std::size_t(l)] * m.widths()[std::size_t(l + 1)]);
        f += layer * (l == 0 && !first_input_grad ? 2 : 3);
      }
      return f;
    };
    gemm_flops = products(t.encoder(), false) + products(t.decoder(), true) + double(n) * search_flops(t);
    // AdamW reads parameters, gradients and both moments and writes back
    // parameters and moments.
    adamw_bytes = 7.0 * double(sizeof(float)) * double(t.encoder().num_parameters() + t.decoder().num_parameters());
    measure();
  }

  double gemm_ms() const { return gemm_flops / sgemm_flops_per_s * 1e3; }
  double adamw_ms() const { return adamw_bytes / read_bytes_per_s * 1e3; }
  double ms() const { return gemm_ms() + adamw_ms(); }

 private:
  static double best_seconds(int runs, const std::function<void()>& f) {
    double best = std::numeric_limits<double>::infinity();
    for (int r = 0; r < runs; ++r) {
      const auto t0 = std::chrono::steady_clock::now();
      f();
      best = std::min(best, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    }
    return best;
  }

  void measure() {
    constexpr Index k = 4096;
    const Matrix a = gea_bench::normal(k, k, 1), b = gea_bench::normal(k, k, 2);
    Matrix c(k, k);
    gea::detail::GemmPlan<float> plan;
    const auto gemm = [&] {
      plan.run<false, false>(k, k, k, 1.0f, a.data(), k, b.data(), k, 0.0f, c.data(), k);
      benchmark::DoNotOptimize(c.data());
    };
    gemm();  // sizes the plan's workspace
    sgemm_flops_per_s = 2.0 * double(k) * double(k) * double(k) / best_seconds(3, gemm);
    const Eigen::VectorXf buffer = Eigen::VectorXf::Ones(Index(64) << 20);  // 256 MB
    const int parts = gea_bench::threads();
    std::vector<double> partial(static_cast<std::size_t>(parts));
    const auto read = [&] {
      gea::detail::ThreadPool::instance().parallel_for(parts, [&](int p) {
        const Index begin = buffer.size() * p / parts, end = buffer.size() * (p + 1) / parts;
        partial[std::size_t(p)] = double(buffer.segment(begin, end - begin).sum());
      });
      benchmark::DoNotOptimize(partial.data());
    };
    read_bytes_per_s = double(buffer.size()) * double(sizeof(float)) / best_seconds(8, read);
  }
};

void gea_train_step(benchmark::State& state, Index batch) {
  Training& tr = training();
  if (!tr.stepped) tr.tokenizer.train_step(tr.batch);
  tr.stepped = true;
  static const TrainBound bound(tr.tokenizer);
  // Each part's time, from the step's own TokenizerTrainTimes, per iteration.
  gea::TokenizerTrainTimes sum;
  for (auto _ : state) {
    const gea::TokenizerTrainStats st = tr.tokenizer.train_step(tr.batch);
    benchmark::DoNotOptimize(st.loss);
    sum.forward += st.times.forward;
    sum.rvq += st.times.rvq;
    sum.backward += st.times.backward;
    sum.optimiser += st.times.optimiser;
    sum.total += st.times.total;
  }
  gea_bench::set_counters(state, batch, train_flops(tr.tokenizer));
  const double per = 1e3 / double(std::max<benchmark::IterationCount>(1, state.iterations()));
  state.counters["forward_ms"] = sum.forward * per;
  state.counters["rvq_ms"] = sum.rvq * per;
  state.counters["backward_ms"] = sum.backward * per;
  state.counters["optimiser_ms"] = sum.optimiser * per;
  state.counters["other_ms"] = (sum.total - sum.forward - sum.rvq - sum.backward - sum.optimiser) * per;
  state.counters["gemm_bound_ms"] = bound.gemm_ms();
  state.counters["adamw_bound_ms"] = bound.adamw_ms();
  state.counters["bound_ms"] = bound.ms();
  state.counters["over_bound"] = sum.total * per / bound.ms();
}

#ifdef GEA_BENCH_HAVE_TORCH
void torch_train_step(benchmark::State& state, Index batch) {
  Training& tr = training();
  tr.report(state);
  for (auto _ : state) benchmark::DoNotOptimize(tr.twin.step(tr.actions).loss);
  gea_bench::set_counters(state, batch, train_flops(tr.tokenizer));
}
#endif

const bool registered = [] {
  gea_bench::add("detokenize", "gea", {1, 32, 256}, guarded(gea_detokenize));
#ifdef GEA_BENCH_HAVE_TORCH
  gea_bench::add("detokenize", "torch", {1, 32, 256}, guarded(torch_detokenize));
#endif
  gea_bench::add("detokenize", "gea-first-layer", {1, 32, 256}, guarded(gea_first_layer_detokenize));
  gea_bench::add("detokenize", "gea-bf16", {1, 32, 256}, guarded(gea_bf16_detokenize));
  gea_bench::add("detokenize", "gea-bf16-act", {1, 32, 256}, guarded(gea_bf16_act_detokenize));
  gea_bench::add_latency("detokenize_latency", "gea", guarded(gea_detokenize_latency));
  gea_bench::add_latency("detokenize_latency", "gea-first-layer", guarded(gea_first_layer_detokenize_latency));
  gea_bench::add_latency("detokenize_latency", "gea-bf16", guarded(gea_bf16_detokenize_latency));
  gea_bench::add_latency("detokenize_latency", "gea-latency", guarded(gea_detokenize_latency_mode));
  gea_bench::add_latency("detokenize_latency", "gea-first-layer-latency", guarded(gea_first_layer_detokenize_latency_mode));
  gea_bench::add_latency("detokenize_latency", "gea-bf16-latency", guarded(gea_bf16_detokenize_latency_mode));
  gea_bench::add_latency("detokenize_latency", "gea-pinned-latency", guarded(gea_detokenize_pinned_latency));
  gea_bench::add_latency("detokenize_latency", "gea-bf16-pinned-latency", guarded(gea_bf16_detokenize_pinned_latency));
#ifdef GEA_BENCH_HAVE_TORCH
  gea_bench::add_latency("detokenize_latency", "torch", guarded(torch_detokenize_latency));
#endif
  gea_bench::add("detokenize_table", "gea", {1, 256}, guarded(gea_detokenize_table), benchmark::kMicrosecond);
  gea_bench::add("tokenize", "gea", {256, 4096}, guarded(gea_tokenize));
  gea_bench::add("tokenize", "gea-bf16", {256, 4096}, guarded(gea_bf16_tokenize));
#ifdef GEA_BENCH_HAVE_TORCH
  gea_bench::add("tokenize", "torch", {256, 4096}, guarded(torch_tokenize));
#endif
  gea_bench::add("train_step", "gea", {kTrainBatch}, guarded(gea_train_step));
#ifdef GEA_BENCH_HAVE_TORCH
  gea_bench::add("train_step", "torch", {kTrainBatch}, guarded(torch_train_step));
#endif
  return true;
}();

}  // namespace
