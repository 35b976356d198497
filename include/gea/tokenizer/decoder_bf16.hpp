// gea/tokenizer/decoder_bf16.hpp: action detokenization with the decoder's weights in
// bfloat16, TokenizerDecoderBf16 (gea's option; the paper states no
// precision for the decoder).
//
// At batch 1, decoding is a chain of matrix-vector products bound by the
// weight bytes read, which bfloat16 halves.
// The decoder is gea::MlpBf16 (gea/nn/mlp_bf16.hpp): weights rounded to nearest
// even, biases, activations and sums in float32. The outputs differ from
// float32's by the weights' rounding alone: tests/core/test_bf16.cpp bounds it
// layer by layer, and docs/tokenizer.md gives the figure at GEA's size.
//
// The object copies what decoding needs from a TokenizerModel (codebooks,
// token map, embodiments and the rounded decoder), so it does not refer to the
// model afterwards: rebuild it after the model is trained further.
//
// decode_into(..., executor) and decode_codes_into(..., executor) are the
// latency mode (gea/threads.hpp): the products on an InferenceExecutor's own
// workers or in the calling thread, with the same numbers.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "gea/nn/mlp_bf16.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/threads.hpp"
#include "gea/tokenizer/model.hpp"

namespace gea {

/// Token ids -> actions, as TokenizerModel::decode(), through a bfloat16 copy
/// of the model's decoder. Const and shareable between threads, each with its
/// own Workspace.
class TokenizerDecoderBf16 {
 public:
  using Matrix = RowMatrix<float>;

  /// Scratch of decode(); allocation-free after the first call at a batch size.
  class Workspace {
    friend class TokenizerDecoderBf16;
    IndexMatrix codes;
    Matrix code_sum, padded;
    MlpBf16::Workspace decoder;
  };

  /// Copies what decoding needs from `model`, whose codebooks must be
  /// initialised, and rounds its decoder's weights to bfloat16; `options`
  /// passes to the MlpBf16 (Bf16Activations::round rounds its activations
  /// too: opt-in, see gea/nn/mlp_bf16.hpp).
  explicit TokenizerDecoderBf16(const TokenizerModel& model, MlpBf16Options options = {})
      : rvq_(checked(model).rvq()),
        tokens_(model.token_map()),
        embodiments_(model.embodiments()),
        decoder_(model.decoder(), options) {}

  const MlpBf16& decoder() const { return decoder_; }
  const EmbodimentRegistry& embodiments() const { return embodiments_; }

  /// N x Q codes -> N x d actions of `embodiment` (decoded, truncated,
  /// denormalised) into `actions`, with `ws`.
  void decode_codes_into(const Eigen::Ref<const IndexMatrix>& codes, const std::string& embodiment,
                         Eigen::Ref<Matrix> actions, Workspace& ws) const {
    static constexpr const char* where = "gea::TokenizerDecoderBf16::decode()";
    const Embodiment& e = detail::action_embodiment(embodiments_, embodiment, codes.rows(), actions, where);
    ws.code_sum.resize(codes.rows(), rvq_.options().dim);
    rvq_.decode_into(codes, ws.code_sum);
    ws.padded.resize(codes.rows(), decoder_.out_features());
    decoder_.predict_into(ws.code_sum, ws.padded, ws.decoder);
    detail::padded_to_actions<float>(e, ws.padded, actions);
  }
  /// decode_codes_into() with the products on `executor` (the latency mode,
  /// gea/threads.hpp): the same numbers, bit for bit.
  void decode_codes_into(const Eigen::Ref<const IndexMatrix>& codes, const std::string& embodiment,
                         Eigen::Ref<Matrix> actions, Workspace& ws, const InferenceExecutor& executor) const {
    const auto scope = executor.scope();
    decode_codes_into(codes, embodiment, actions, ws);
  }
  /// N x Q codes -> N x d actions of `embodiment`.
  Matrix decode_codes(const Eigen::Ref<const IndexMatrix>& codes, const std::string& embodiment) const {
    Matrix actions(codes.rows(), embodiments_.get(embodiment).dim);
    Workspace ws;
    decode_codes_into(codes, embodiment, actions, ws);
    return actions;
  }

  /// N x Q token ids -> N x d actions of `embodiment` into `actions`, with `ws`.
  void decode_into(const Eigen::Ref<const IndexMatrix>& ids, const std::string& embodiment,
                   Eigen::Ref<Matrix> actions, Workspace& ws) const {
    detail::ids_to_codes(tokens_, ids, ws.codes);
    decode_codes_into(ws.codes, embodiment, actions, ws);
  }
  /// decode_into() with the products on `executor` (the latency mode,
  /// gea/threads.hpp): the same numbers, bit for bit.
  void decode_into(const Eigen::Ref<const IndexMatrix>& ids, const std::string& embodiment,
                   Eigen::Ref<Matrix> actions, Workspace& ws, const InferenceExecutor& executor) const {
    const auto scope = executor.scope();
    decode_into(ids, embodiment, actions, ws);
  }
  /// N x Q token ids -> N x d actions of `embodiment`.
  Matrix decode(const Eigen::Ref<const IndexMatrix>& ids, const std::string& embodiment) const {
    return decode_codes(tokens_.to_codes(ids), embodiment);
  }
  /// A flat run of ids, Q per action (as an LLM emits them) -> N x d actions.
  Matrix decode(const std::vector<std::int32_t>& ids, const std::string& embodiment) const {
    return decode_codes(tokens_.to_codes(ids), embodiment);
  }

 private:
  static const TokenizerModel& checked(const TokenizerModel& model) {
    if (!model.rvq().initialized())
      detail::fail<logic_error>("gea::TokenizerDecoderBf16::TokenizerDecoderBf16(): the model's codebooks are not "
                                "initialised (train, init_codebooks() or load() first)");
    return model;
  }

  ResidualVQ rvq_;
  TokenMap tokens_;
  EmbodimentRegistry embodiments_;
  MlpBf16 decoder_;
};

}  // namespace gea
