// gea/tokenizer/encoder_bf16.hpp: action tokenization with the encoder's weights in
// bfloat16, TokenizerEncoderBf16 (gea's option; the paper states no
// precision for the encoder).
//
// actions -> normalise -> zero-pad -> encoder -> residual VQ -> token ids, as
// TokenizerModel::encode(), with the encoder a gea::MlpBf16
// (gea/nn/mlp_bf16.hpp): weights rounded to nearest even, biases, activations
// and sums in float32. The residual VQ's search is the float32 model's, on
// its float32 codebooks. The latent differs from float32's by the weights'
// rounding alone, so the ids differ only where that moves a latent across the
// boundary between two codes: benchmarks/bench_tokenizer.cpp counts them at
// GEA's size (tokenize/gea-bf16, counters ids_changed and rows_changed).
//
// The object copies what encoding needs from a TokenizerModel (codebooks,
// token map, embodiments and the rounded encoder), so it does not refer to
// the model afterwards: rebuild it after the model is trained further.
#pragma once

#include <string>

#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/nn/mlp_bf16.hpp"
#include "gea/rvq/quantizer.hpp"
#include "gea/tokenizer/action.hpp"
#include "gea/tokenizer/model.hpp"
#include "gea/tokenizer/tokens.hpp"

namespace gea {

/// Actions -> token ids, as TokenizerModel::encode(), through a bfloat16 copy
/// of the model's encoder. Const and shareable between threads, each with its
/// own Workspace.
class TokenizerEncoderBf16 {
 public:
  using Matrix = RowMatrix<float>;

  /// Scratch of encode(); allocation-free after the first call at a batch size.
  class Workspace {
    friend class TokenizerEncoderBf16;
    Matrix padded_input, latent;
    IndexMatrix codes;
    MlpBf16::Workspace encoder;
    ResidualVQ::Workspace rvq;
  };

  /// Copies what encoding needs from `model`, whose codebooks must be
  /// initialised, and rounds its encoder's weights to bfloat16; `options`
  /// passes to the MlpBf16 (Bf16Activations::round rounds its activations
  /// too: opt-in, see gea/nn/mlp_bf16.hpp).
  explicit TokenizerEncoderBf16(const TokenizerModel& model, MlpBf16Options options = {})
      : rvq_(checked(model).rvq()),
        tokens_(model.token_map()),
        embodiments_(model.embodiments()),
        padded_dim_(model.config().padded_dim),
        encoder_(model.encoder(), options) {}

  const MlpBf16& encoder() const { return encoder_; }
  const ResidualVQ& rvq() const { return rvq_; }
  const EmbodimentRegistry& embodiments() const { return embodiments_; }

  /// N x d actions of `embodiment` -> N x Q codes into `codes`, with `ws`.
  /// Refuses what TokenizerModel::encode() refuses, with the same errors: an
  /// unknown embodiment, actions of another width, non-finite actions, a
  /// `codes` of the wrong shape.
  void encode_codes_into(const Eigen::Ref<const Matrix>& actions, const std::string& embodiment,
                         Eigen::Ref<IndexMatrix> codes, Workspace& ws) const {
    static constexpr const char* where = "gea::TokenizerEncoderBf16::encode()";
    const Embodiment& e = embodiments_.get(embodiment);
    detail::check_embodiment_actions(actions, e, where);
    detail::require_shape(codes, actions.rows(), tokens_.levels, where, "codes");
    ws.padded_input.setZero(actions.rows(), padded_dim_);
    e.normalizer.normalize_into(actions, ws.padded_input.leftCols(e.dim));
    ws.latent.resize(actions.rows(), encoder_.out_features());
    encoder_.predict_into(ws.padded_input, ws.latent, ws.encoder);
    rvq_.encode_into(ws.latent, codes, ws.rvq);
  }
  /// N x d actions of `embodiment` -> N x Q codes.
  IndexMatrix encode_codes(const Eigen::Ref<const Matrix>& actions, const std::string& embodiment) const {
    IndexMatrix codes(actions.rows(), tokens_.levels);
    Workspace ws;
    encode_codes_into(actions, embodiment, codes, ws);
    return codes;
  }

  /// N x d actions of `embodiment` -> N x Q LLM token ids into `ids`, with `ws`.
  void encode_into(const Eigen::Ref<const Matrix>& actions, const std::string& embodiment,
                   Eigen::Ref<IndexMatrix> ids, Workspace& ws) const {
    ws.codes.resize(actions.rows(), tokens_.levels);
    encode_codes_into(actions, embodiment, ws.codes, ws);
    tokens_.to_ids(ws.codes, ids);
  }
  /// N x d actions of `embodiment` -> N x Q LLM token ids.
  IndexMatrix encode(const Eigen::Ref<const Matrix>& actions, const std::string& embodiment) const {
    return tokens_.to_ids(encode_codes(actions, embodiment));
  }

 private:
  static const TokenizerModel& checked(const TokenizerModel& model) {
    if (!model.rvq().initialized())
      detail::fail<logic_error>("gea::TokenizerEncoderBf16::TokenizerEncoderBf16(): the model's codebooks are not "
                                "initialised (train, init_codebooks() or load() first)");
    return model;
  }

  ResidualVQ rvq_;
  TokenMap tokens_;
  EmbodimentRegistry embodiments_;
  Index padded_dim_;
  MlpBf16 encoder_;
};

}  // namespace gea
