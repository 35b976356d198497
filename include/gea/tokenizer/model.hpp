// gea/tokenizer/model.hpp: the action tokenizer for inference, TokenizerModelT.
//
// actions (N x d, one embodiment) -> normalise -> zero-pad to 21 -> MLP
// encoder -> residual VQ -> LLM token ids from 30000; and back: ids -> codes ->
// sum of codes -> MLP decoder -> truncate to d -> denormalise (docs/paper.md,
// "Action tokenizer"; the sizes are TokenizerConfig's).
//
// The model holds the config and the weights only. Its inference calls are
// const: threads may share one model, each passing its own Workspace (the
// overloads without one make a workspace per call). Neither JSON nor training
// code is included here; gea/tokenizer/training.hpp adds training,
// gea/tokenizer/io.hpp checkpoints.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "gea/detail/gemm.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/nn/mlp.hpp"
#include "gea/rvq/quantizer.hpp"
#include "gea/tokenizer/action.hpp"
#include "gea/tokenizer/config.hpp"
#include "gea/tokenizer/tokens.hpp"

namespace gea {

class SafetensorsFile;  // gea/io/safetensors.hpp, needed only by the load() that takes one

namespace detail {
/// Checkpoint save and load, defined in gea/tokenizer/io.hpp: save() and
/// load() need that header, and without it they fail to compile.
struct TokenizerIo;
/// Builds a model of the config's shape with zero weights, to be loaded.
struct TokenizerZeroInit {};
}  // namespace detail

/// GEA's action tokenizer for inference: encoder, residual VQ, decoder, token
/// map and embodiments, with an optional compiled detokenizer table.
template <class Scalar>
class TokenizerModelT {
 public:
  using Matrix = RowMatrix<Scalar>;
  using MlpType = MlpT<Scalar>;
  using Quantizer = ResidualVQT<Scalar>;

  /// The scratch of encode and decode. Allocation-free after the first call
  /// at a batch size; one per thread when a model is shared.
  class Workspace {
    friend class TokenizerModelT;
    typename MlpType::Workspace encoder, decoder;
    typename Quantizer::Workspace rvq;
    Matrix padded_input, latent, code_sum, padded_output, first_layer;
    IndexMatrix codes;
  };

  /// A model of the config's shape, weights drawn from `seed` as torch.nn.Linear
  /// draws them; the codebooks are uninitialised until set or loaded.
  explicit TokenizerModelT(TokenizerConfig config, std::uint64_t seed = 0)
      : config_(prepare(std::move(config))),
        tokens_(config_.token_map()),
        encoder_(config_.encoder_widths(), config_.activation, seed * 3 + 1),
        decoder_(config_.decoder_widths(), config_.activation, seed * 3 + 2),
        rvq_(config_.rvq, seed * 3 + 3) {}

  const TokenizerConfig& config() const { return config_; }
  const TokenMap& token_map() const { return tokens_; }
  EmbodimentRegistry& embodiments() { return config_.embodiments; }
  const EmbodimentRegistry& embodiments() const { return config_.embodiments; }
  /// Adds or replaces an embodiment (e.g. with a normaliser fitted on its data).
  void add_embodiment(Embodiment e) { config_.embodiments.add(std::move(e), config_.padded_dim); }

  MlpType& encoder() { return encoder_; }
  MlpType& decoder() { return decoder_; }
  Quantizer& rvq() { return rvq_; }
  const MlpType& encoder() const { return encoder_; }
  const MlpType& decoder() const { return decoder_; }
  const Quantizer& rvq() const { return rvq_; }

  // ---- encode -----------------------------------------------------------------

  /// N x d actions of `embodiment` -> N x Q codes into `codes`, with `ws`.
  void encode_codes(const Eigen::Ref<const Matrix>& actions, const std::string& embodiment,
                    Eigen::Ref<IndexMatrix> codes, Workspace& ws) const {
    static constexpr const char* where = "gea::TokenizerModel::encode()";
    require_ready(where);
    const Embodiment& e = config_.embodiments.get(embodiment);
    check_actions(actions, e, where);
    detail::require_shape(codes, actions.rows(), config_.rvq.levels, where, "codes");
    ws.padded_input.setZero(actions.rows(), config_.padded_dim);
    e.normalizer.normalize_into(actions, ws.padded_input.leftCols(e.dim));
    ws.latent.resize(actions.rows(), config_.latent);
    encoder_.predict_into(ws.padded_input, ws.latent, ws.encoder);
    rvq_.encode_into(ws.latent, codes, ws.rvq);
  }
  /// N x d actions of `embodiment` -> N x Q codes.
  IndexMatrix encode_codes(const Eigen::Ref<const Matrix>& actions, const std::string& embodiment) const {
    IndexMatrix codes(actions.rows(), config_.rvq.levels);
    Workspace ws;
    encode_codes(actions, embodiment, codes, ws);
    return codes;
  }

  /// N x d actions of `embodiment` -> N x Q LLM token ids into `ids`, with `ws`.
  void encode(const Eigen::Ref<const Matrix>& actions, const std::string& embodiment,
              Eigen::Ref<IndexMatrix> ids, Workspace& ws) const {
    ws.codes.resize(actions.rows(), config_.rvq.levels);
    encode_codes(actions, embodiment, ws.codes, ws);
    tokens_.to_ids(ws.codes, ids);
  }
  /// N x d actions of `embodiment` -> N x Q LLM token ids.
  IndexMatrix encode(const Eigen::Ref<const Matrix>& actions, const std::string& embodiment) const {
    return tokens_.to_ids(encode_codes(actions, embodiment));
  }

  // ---- decode -----------------------------------------------------------------

  /// Codes -> the decoder's padded output in normalised units (N x
  /// padded_dim) into `out`, with `ws`: the MLP path, or the compiled table.
  void decode_padded(const Eigen::Ref<const IndexMatrix>& codes, Eigen::Ref<Matrix> out, Workspace& ws) const {
    static constexpr const char* where = "gea::TokenizerModel::decode()";
    require_ready(where);
    detail::require_cols(codes, config_.rvq.levels, where, "codes");
    detail::require_shape(out, codes.rows(), config_.padded_dim, where, "output");
    if (table_.size()) {
      for (Index i = 0; i < codes.rows(); ++i) out.row(i) = table_.row(table_index(codes.row(i), where));
      return;
    }
    if (input_table_.size()) {
      decode_with_input_table(codes, out, ws, where);
      return;
    }
    ws.code_sum.resize(codes.rows(), config_.latent);
    rvq_.decode_into(codes, ws.code_sum);
    decoder_.predict_into(ws.code_sum, out, ws.decoder);
  }
  /// Codes -> the decoder's padded output in normalised units (N x padded_dim).
  Matrix decode_padded(const Eigen::Ref<const IndexMatrix>& codes) const {
    Matrix out(codes.rows(), config_.padded_dim);
    Workspace ws;
    decode_padded(codes, out, ws);
    return out;
  }

  /// N x Q codes -> N x d actions of `embodiment` (decoded, truncated,
  /// denormalised) into `actions`, with `ws`.
  void decode_codes(const Eigen::Ref<const IndexMatrix>& codes, const std::string& embodiment,
                    Eigen::Ref<Matrix> actions, Workspace& ws) const {
    static constexpr const char* where = "gea::TokenizerModel::decode()";
    require_ready(where);
    const Embodiment& e = config_.embodiments.get(embodiment);
    detail::require_shape(actions, codes.rows(), e.dim, where, "actions");
    ws.padded_output.resize(codes.rows(), config_.padded_dim);
    decode_padded(codes, ws.padded_output, ws);
    e.normalizer.denormalize_into(ws.padded_output.leftCols(e.dim), actions);
  }
  /// N x Q codes -> N x d actions of `embodiment`.
  Matrix decode_codes(const Eigen::Ref<const IndexMatrix>& codes, const std::string& embodiment) const {
    static constexpr const char* where = "gea::TokenizerModel::decode()";
    require_ready(where);
    Matrix actions(codes.rows(), config_.embodiments.get(embodiment).dim);
    Workspace ws;
    decode_codes(codes, embodiment, actions, ws);
    return actions;
  }

  /// N x Q token ids -> N x d actions into `actions`, with `ws`.
  void decode(const Eigen::Ref<const IndexMatrix>& ids, const std::string& embodiment,
              Eigen::Ref<Matrix> actions, Workspace& ws) const {
    ws.codes.resize(ids.rows(), config_.rvq.levels);
    tokens_.to_codes(ids, ws.codes);
    decode_codes(ws.codes, embodiment, actions, ws);
  }
  /// N x Q token ids -> N x d actions.
  Matrix decode(const Eigen::Ref<const IndexMatrix>& ids, const std::string& embodiment) const {
    return decode_codes(tokens_.to_codes(ids), embodiment);
  }
  /// A flat run of ids, Q per action (as an LLM emits them) -> N x d actions.
  Matrix decode(const std::vector<std::int32_t>& ids, const std::string& embodiment) const {
    return decode_codes(tokens_.to_codes(ids), embodiment);
  }

  // ---- compiled detokenizer -----------------------------------------------------

  /// Precomputes the decoded padded action of every code tuple (K^Q rows; 262,144
  /// x 21 floats, 22 MB, for GEA) so that decoding becomes a table lookup (gea's
  /// option). Compiling costs K^Q decoder passes: about 20 TFLOP at GEA's size
  /// (262,144 x 75.7 MFLOP), minutes on a CPU; a narrower decoder makes a table
  /// of the same size far sooner. The table is dropped by any training step or
  /// by clear_detokenizer().
  void compile_detokenizer(Index chunk = 4096) {
    static constexpr const char* where = "gea::TokenizerModel::compile_detokenizer()";
    require_ready(where);
    const Index k = config_.rvq.codebook_size, q = config_.rvq.levels;
    const double tuples = std::pow(double(k), double(q));
    if (tuples * double(config_.padded_dim) > double(1 << 28))
      detail::fail<value_error>(where, ": ", k, "^", q, " tuples x ", config_.padded_dim,
                                " dims is too large a table (limit 2^28 values)");
    if (chunk < 1) detail::fail<value_error>(where, ": chunk must be >= 1, got ", chunk);
    const auto total = Index(tuples);
    Matrix table(total, config_.padded_dim);
    IndexMatrix codes(std::min(chunk, total), q);
    typename MlpType::Workspace ws;
    for (Index start = 0; start < total; start += chunk) {
      const Index n = std::min(chunk, total - start);
      codes.resize(n, q);
      for (Index i = 0; i < n; ++i) {
        Index t = start + i;
        for (Index level = q - 1; level >= 0; --level) {
          codes(i, level) = std::int32_t(t % k);
          t /= k;
        }
      }
      decoder_.predict_into(rvq_.decode(codes), table.middleRows(start, n), ws);
    }
    table_ = std::move(table);
  }
  bool detokenizer_compiled() const { return table_.size() != 0; }

  /// Precomputes the decoder's first layer on every code of every level,
  /// W1 c for each of the Q x K codes (Q*K x hidden; 1024 x 4096 floats,
  /// 16.8 MB, for GEA), so that decoding reads Q rows of it instead of the
  /// latent x hidden weight: b1 + W1 c1 + W1 c2 in place of W1 (c1 + c2) + b1
  /// (gea's option; the decoder's input is a sum of codes, so the two are
  /// equal up to float rounding: tests/tokenizer measures the difference).
  /// Decoding at batch 1 then reads 11% fewer bytes at GEA's size. Dropped,
  /// with the compiled table, by any training step or clear_detokenizer().
  void compile_decoder_input() {
    static constexpr const char* where = "gea::TokenizerModel::compile_decoder_input()";
    require_ready(where);
    const Index k = config_.rvq.codebook_size, q = config_.rvq.levels;
    Matrix table(q * k, decoder_.widths()[1]);
    detail::GemmPlan<Scalar> plan;
    for (Index level = 0; level < q; ++level)
      plan.template run<false, true>(k, table.cols(), config_.latent, Scalar(1),
                                     rvq_.codebooks().data() + level * k * config_.latent, config_.latent,
                                     decoder_.weight(0).data(), config_.latent, Scalar(0),
                                     table.data() + level * k * table.cols(), table.cols());
    input_table_ = std::move(table);
  }
  bool decoder_input_compiled() const { return input_table_.size() != 0; }

  /// Drops the compiled table and the precomputed first layer.
  void clear_detokenizer() {
    table_.resize(0, 0);
    input_table_.resize(0, 0);
  }

  // ---- checkpoints (gea/tokenizer/io.hpp) -----------------------------------------

  /// Writes the safetensors checkpoint (names in gea/tokenizer/io.hpp).
  template <class Io = detail::TokenizerIo>
  void save(const std::string& path, bool with_ema_state = true) const {
    Io::save(*this, path, with_ema_state);
  }
  /// Reads a checkpoint for inference: no gradient or optimiser memory, and no
  /// random initialisation of weights that are then overwritten.
  /// A gea.config field missing from the file takes GEA's default and
  /// `report` lists it; a file without EMA tensors gets a fresh EMA state.
  template <class Io = detail::TokenizerIo>
  static TokenizerModelT load(const std::string& path, TokenizerLoadReport* report = nullptr) {
    return Io::template load<TokenizerModelT>(path, "gea::TokenizerModel::load()", nullptr, report);
  }
  /// A plain state_dict (gea's tensor names, no gea.config needed) with the
  /// caller's config; every tensor's shape is checked against it.
  template <class Io = detail::TokenizerIo>
  static TokenizerModelT load(const std::string& path, const TokenizerConfig& config,
                              TokenizerLoadReport* report = nullptr) {
    return Io::template load<TokenizerModelT>(path, "gea::TokenizerModel::load()", &config, report);
  }
  /// load() of a safetensors file already in memory (SafetensorsFile::parse()
  /// of bytes from elsewhere); with `config`, as load(path, config).
  template <class Io = detail::TokenizerIo>
  static TokenizerModelT load(const SafetensorsFile& file, const TokenizerConfig* config = nullptr,
                              TokenizerLoadReport* report = nullptr) {
    return Io::template load<TokenizerModelT>(file, "gea::TokenizerModel::load()", config, report);
  }

 protected:
  friend struct detail::TokenizerIo;

  TokenizerModelT(TokenizerConfig config, detail::TokenizerZeroInit)
      : config_(prepare(std::move(config))),
        tokens_(config_.token_map()),
        encoder_(MlpType::zeros(config_.encoder_widths(), config_.activation)),
        decoder_(MlpType::zeros(config_.decoder_widths(), config_.activation)),
        rvq_(config_.rvq, 3) {}

  static TokenizerConfig prepare(TokenizerConfig c) {
    c.rvq.dim = c.latent;
    c.validate("gea::TokenizerModel::TokenizerModel()");
    return c;
  }

  void require_ready(const char* where) const {
    if (!rvq_.initialized())
      detail::fail<logic_error>(where, ": the codebooks are not initialised (train, init_codebooks() or load() first)");
  }

  static void check_actions(const Eigen::Ref<const Matrix>& actions, const Embodiment& e, const char* where) {
    if (actions.cols() != e.dim)
      detail::fail<shape_error>(where, ": embodiment '", e.name, "' has ", e.dim, "-d actions, got ",
                                actions.rows(), " x ", actions.cols());
    detail::require_finite(actions, where, "actions");
  }

  Index table_index(const Eigen::Ref<const IndexMatrix>& row, const char* where) const {
    Index t = 0;
    const Index k = config_.rvq.codebook_size;
    for (Index level = 0; level < row.cols(); ++level) {
      const std::int32_t c = row(0, level);
      if (c < 0 || c >= k)
        detail::fail<value_error>(where, ": code ", c, " at level ", level, " is outside [0, ", k, ")");
      t = t * k + c;
    }
    return t;
  }

  // Decoding through the precomputed first layer (compile_decoder_input()).
  void decode_with_input_table(const Eigen::Ref<const IndexMatrix>& codes, Eigen::Ref<Matrix> out, Workspace& ws,
                               const char* where) const {
    const Index k = config_.rvq.codebook_size, n = codes.rows();
    rvq_.check_codes(codes, where);
    Matrix& first = ws.first_layer;
    first.resize(n, input_table_.cols());
    first.rowwise() = decoder_.bias(0).transpose();
    for (Index i = 0; i < n; ++i)
      for (Index level = 0; level < codes.cols(); ++level) first.row(i) += input_table_.row(level * k + codes(i, level));
    if (decoder_.num_layers() == 1) {
      out = first;
      return;
    }
    detail::activate(decoder_.activation(), first.data(), first.data(), first.size());
    decoder_.predict_from_into(1, first, out, ws.decoder);
  }

  TokenizerConfig config_;
  TokenMap tokens_;
  MlpType encoder_, decoder_;
  Quantizer rvq_;
  Matrix table_;
  Matrix input_table_;  // compile_decoder_input(): level * K + code -> W1 code
};

using TokenizerModel = TokenizerModelT<float>;
using TokenizerModelD = TokenizerModelT<double>;
/// Per-thread scratch of TokenizerModel's encode and decode.
using TokenizerWorkspace = TokenizerModel::Workspace;

}  // namespace gea
