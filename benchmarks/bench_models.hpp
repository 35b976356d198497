// The GEA-size models and data the tokenizer and MLP cases share, one instance
// each in the binary (inline functions' statics), so that gea's, libtorch's
// and oneDNN's cases run on the same weights, codebooks, ids and actions.
#pragma once

#include <gea/nn/mlp.hpp>
#include <gea/tokenizer/training.hpp>

#include <cstdint>
#include <exception>
#include <string>
#include <vector>

#include "bench_support.hpp"
#include "bench_torch.hpp"

namespace gea_bench {

using gea::Index;

// ---- GEA's tokenizer on a 7-d arm ----------------------------------------------

inline const std::string kArm = "arm";
constexpr Index kArmDim = 7;
constexpr Index kInitRows = 1024;  // actions whose encodings seed the k-means codebooks

/// The arm: bounds of its min-max normaliser; any fixed ones make it do its work.
inline gea::Embodiment arm() {
  gea::Vector<double> low(kArmDim), high(kArmDim);
  for (Index j = 0; j < kArmDim; ++j) {
    low(j) = -0.1 * double(j + 1);
    high(j) = 0.2 * double(j + 1);
  }
  return {kArm, kArmDim, gea::Normalizer::min_max(low, high)};
}

/// n actions uniform inside the arm's bounds.
inline gea::RowMatrix<float> arm_actions(Index n, std::uint64_t seed) {
  const gea::Normalizer norm = arm().normalizer;
  gea::Rng rng(seed);
  gea::RowMatrix<float> a(n, kArmDim);
  for (Index i = 0; i < n; ++i)
    for (Index j = 0; j < kArmDim; ++j) a(i, j) = float(rng.uniform(norm.first()(j), norm.second()(j)));
  return a;
}

/// GEA's tokenizer with the arm, its hidden width `hidden`, codebooks from k-means.
inline gea::ActionTokenizer make_tokenizer(Index hidden) {
  gea::TokenizerConfig config;
  config.hidden = hidden;
  config.embodiments.add(arm(), config.padded_dim);
  gea::ActionTokenizer t(config, 0);
  gea::ActionBatch batch;
  batch.add(kArm, arm_actions(kInitRows, 11));
  t.init_codebooks(batch);
  return t;
}

/// The inference cases use it as a const TokenizerModel; the training cases train a copy.
inline const gea::ActionTokenizer& gea_tokenizer() {
  static const gea::ActionTokenizer t = make_tokenizer(gea::TokenizerConfig{}.hidden);
  return t;
}

/// n x Q token ids of uniformly drawn codes.
inline gea::IndexMatrix random_ids(const gea::TokenizerModel& m, Index n, std::uint64_t seed) {
  const gea::TokenMap& map = m.token_map();
  gea::Rng rng(seed);
  gea::IndexMatrix ids(n, map.levels);
  for (Index i = 0; i < n; ++i)
    for (std::int32_t q = 0; q < map.levels; ++q)
      ids(i, q) = map.id(q, std::int32_t(rng.below(std::uint64_t(map.codebook_size))));
  return ids;
}

/// Per sample: the quantiser's one distance product per level (K x D).
inline double search_flops(const gea::TokenizerModel& m) {
  const gea::RvqOptions& o = m.config().rvq;
  return 2.0 * double(o.levels * o.codebook_size * o.dim);
}
inline double encode_flops(const gea::TokenizerModel& m) {
  return flops_per_sample(m.encoder().widths()) + search_flops(m);
}
inline double decode_flops(const gea::TokenizerModel& m) { return flops_per_sample(m.decoder().widths()); }

// ---- the encoder-shape MLP --------------------------------------------------------

inline const std::vector<Index> kEncoder = {21, 4096, 4096, 4096, 1024};

/// The forward cases use its const forward with a workspace; the training
/// cases accumulate gradients into it without stepping, so its weights stay
/// those the peers copied.
inline gea::Mlp& encoder() {
  static gea::Mlp mlp(kEncoder, gea::Activation::relu, 0);
  return mlp;
}

/// A training step's products over a forward's: a backward costs about two forwards.
constexpr double kTrainFlopsFactor = 3;

/// A case body whose setup or step may throw (a gea error, a peer's error)
/// reports the error instead of ending the program.
template <class Fn>
auto guarded(Fn fn) {
  return [fn](benchmark::State& state, Index batch) {
    try {
      fn(state, batch);
    } catch (const std::exception& e) {
      state.SkipWithError(e.what());
    }
  };
}

}  // namespace gea_bench
