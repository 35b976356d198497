// gea/tokenizer/model.hpp: the action tokenizer for inference, TokenizerModelT.
//
// actions (N x d, one embodiment) -> normalise -> zero-pad to 21 -> MLP
// encoder -> residual VQ -> LLM token ids from 30000; and back: ids -> codes ->
// sum of codes -> MLP decoder -> truncate to d -> denormalise (docs/paper.md,
// "Action tokenizer"; the sizes are TokenizerConfig's).
//
// The model holds the config and the weights only. Its inference calls are
// const: threads may share one model, each passing its own Workspace (the
// overloads without one make a workspace per call). The weights are read
// through const accessors and written only through set_encoder(),
// set_decoder() and set_codebooks(), which drop the compiled tables, so that
// a table never outlives the weights it was computed from. Neither JSON nor
// training code is included here; gea/tokenizer/training.hpp adds training,
// gea/tokenizer/io.hpp checkpoints (include it to call save() or load()).
//
// encode_into(), decode_codes_into() and decode_into() also take an
// InferenceExecutor, the latency mode (gea/threads.hpp): the products on its
// own workers or in the calling thread, with the same numbers.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "gea/detail/gemm.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/nn/mlp.hpp"
#include "gea/rvq/quantizer.hpp"
#include "gea/threads.hpp"
#include "gea/tokenizer/action.hpp"
#include "gea/tokenizer/config.hpp"
#include "gea/tokenizer/tokens.hpp"

namespace gea {

class SafetensorsFile;  // gea/io/safetensors.hpp, needed only by the load() that takes one

namespace detail {
/// Checkpoint save and load, defined in gea/tokenizer/io.hpp: save() and
/// load() need that header, and without it they stop at a static_assert.
struct TokenizerIo;
/// Builds a model of the config's shape with zero weights, to be loaded.
struct TokenizerZeroInit {};

template <class T, class = void>
struct is_complete : std::false_type {};
template <class T>
struct is_complete<T, std::void_t<decltype(sizeof(T))>> : std::true_type {};

template <class Io>
constexpr void require_tokenizer_io() {
  static_assert(is_complete<Io>::value,
                "gea: saving or loading a tokenizer needs #include <gea/tokenizer/io.hpp> (or <gea/tokenizer.hpp>)");
}

/// The load() overloads of a tokenizer type, written once: from a path or a
/// SafetensorsFile already in memory, with gea.config from the file or with
/// the caller's config (a plain state_dict; a gea.config in the file is then
/// ignored, and every tensor's shape is checked against it), with default
/// TokenizerLoadOptions or the caller's.
template <class Model>
struct TokenizerLoaders {
  template <class Io = TokenizerIo>
  static Model load(const std::string& path, TokenizerLoadReport* report = nullptr) {
    return read<Io>(path, nullptr, TokenizerLoadOptions{}, report);
  }
  template <class Io = TokenizerIo>
  static Model load(const std::string& path, const TokenizerConfig& config, TokenizerLoadReport* report = nullptr) {
    return read<Io>(path, &config, TokenizerLoadOptions{}, report);
  }
  template <class Io = TokenizerIo>
  static Model load(const SafetensorsFile& file, TokenizerLoadReport* report = nullptr) {
    return read<Io>(file, nullptr, TokenizerLoadOptions{}, report);
  }
  template <class Io = TokenizerIo>
  static Model load(const SafetensorsFile& file, const TokenizerConfig& config,
                    TokenizerLoadReport* report = nullptr) {
    return read<Io>(file, &config, TokenizerLoadOptions{}, report);
  }
  template <class Io = TokenizerIo>
  static Model load(const std::string& path, const TokenizerLoadOptions& options,
                    TokenizerLoadReport* report = nullptr) {
    return read<Io>(path, nullptr, options, report);
  }
  template <class Io = TokenizerIo>
  static Model load(const std::string& path, const TokenizerConfig& config, const TokenizerLoadOptions& options,
                    TokenizerLoadReport* report = nullptr) {
    return read<Io>(path, &config, options, report);
  }
  template <class Io = TokenizerIo>
  static Model load(const SafetensorsFile& file, const TokenizerLoadOptions& options,
                    TokenizerLoadReport* report = nullptr) {
    return read<Io>(file, nullptr, options, report);
  }
  template <class Io = TokenizerIo>
  static Model load(const SafetensorsFile& file, const TokenizerConfig& config, const TokenizerLoadOptions& options,
                    TokenizerLoadReport* report = nullptr) {
    return read<Io>(file, &config, options, report);
  }

 private:
  template <class Io, class Source>
  static Model read(const Source& source, const TokenizerConfig* config, const TokenizerLoadOptions& options,
                    TokenizerLoadReport* report) {
    require_tokenizer_io<Io>();
    if constexpr (is_complete<Io>::value)
      return Io::template load<Model>(source, Model::load_entry, config, options, report);
  }
};

/// The steps every detokenizer shares around its decoder (TokenizerModel,
/// TokenizerDecoderBf16): token ids -> codes, the embodiment and the shape of
/// the actions asked for, and the decoder's padded output (normalised units)
/// -> actions, truncated to the embodiment's dims and denormalised.
inline void ids_to_codes(const TokenMap& tokens, const Eigen::Ref<const IndexMatrix>& ids, IndexMatrix& codes) {
  codes.resize(ids.rows(), tokens.levels);
  tokens.to_codes(ids, codes);
}
template <class Out>
const Embodiment& action_embodiment(const EmbodimentRegistry& embodiments, const std::string& name, Index rows,
                                    const Out& actions, const char* where) {
  const Embodiment& e = embodiments.get(name);
  require_shape(actions, rows, e.dim, where, "actions");
  return e;
}
template <class Scalar>
void padded_to_actions(const Embodiment& e, const Eigen::Ref<const RowMatrix<Scalar>>& padded,
                       Eigen::Ref<RowMatrix<Scalar>> actions) {
  e.normalizer.denormalize_into(padded.leftCols(e.dim), actions);
}

/// The actions an encoder of embodiment `e` takes: e.dim columns, all finite
/// (TokenizerModel and TokenizerEncoderBf16 refuse the rest alike).
template <class Actions>
void check_embodiment_actions(const Actions& actions, const Embodiment& e, const char* where) {
  if (actions.cols() != e.dim)
    fail<shape_error>(where, ": embodiment '", e.name, "' has ", e.dim, "-d actions, got ", actions.rows(), " x ",
                      actions.cols());
  require_finite(actions, where, "actions");
}
}  // namespace detail

/// GEA's action tokenizer for inference: encoder, residual VQ, decoder, token
/// map and embodiments, with an optional compiled detokenizer table.
template <class Scalar>
class TokenizerModelT : public detail::TokenizerLoaders<TokenizerModelT<Scalar>> {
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

  const MlpType& encoder() const { return encoder_; }
  const MlpType& decoder() const { return decoder_; }
  const Quantizer& rvq() const { return rvq_; }

  /// Replaces the encoder's weights (an MLP of the config's widths and
  /// activation, finite), e.g. from another framework.
  void set_encoder(const MlpType& encoder) { set_mlp(encoder_, encoder, config_.encoder_widths(), "set_encoder()"); }
  /// Replaces the decoder's weights; drops the compiled tables.
  void set_decoder(const MlpType& decoder) { set_mlp(decoder_, decoder, config_.decoder_widths(), "set_decoder()"); }
  /// Replaces the codebooks (Q*K*D finite values, flat [Q, K, D]) and marks
  /// them initialised; drops the compiled tables. The EMA state is kept
  /// unless set_ema_state() replaces it.
  void set_codebooks(const ConstVectorRef<Scalar>& codebooks) {
    rvq_.set_codebooks(codebooks);
    clear_detokenizer();
  }
  /// Replaces the EMA counts [Q, K] and sums [Q, K, D] (ResidualVQ::set_ema_state()).
  void set_ema_state(const ConstVectorRef<Scalar>& counts, const ConstVectorRef<Scalar>& sums) {
    rvq_.set_ema_state(counts, sums);
  }

  // ---- encode -----------------------------------------------------------------

  /// N x d actions of `embodiment` -> N x Q codes into `codes`, with `ws`.
  void encode_codes_into(const Eigen::Ref<const Matrix>& actions, const std::string& embodiment,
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
    encode_codes_into(actions, embodiment, codes, ws);
    return codes;
  }

  /// N x d actions of `embodiment` -> N x Q LLM token ids into `ids`, with `ws`.
  void encode_into(const Eigen::Ref<const Matrix>& actions, const std::string& embodiment,
                   Eigen::Ref<IndexMatrix> ids, Workspace& ws) const {
    ws.codes.resize(actions.rows(), config_.rvq.levels);
    encode_codes_into(actions, embodiment, ws.codes, ws);
    tokens_.to_ids(ws.codes, ids);
  }
  /// encode_into() with the products on `executor` (the latency mode,
  /// gea/threads.hpp): the same ids.
  void encode_into(const Eigen::Ref<const Matrix>& actions, const std::string& embodiment,
                   Eigen::Ref<IndexMatrix> ids, Workspace& ws, const InferenceExecutor& executor) const {
    const auto scope = executor.scope();
    encode_into(actions, embodiment, ids, ws);
  }
  /// N x d actions of `embodiment` -> N x Q LLM token ids.
  IndexMatrix encode(const Eigen::Ref<const Matrix>& actions, const std::string& embodiment) const {
    return tokens_.to_ids(encode_codes(actions, embodiment));
  }

  // ---- decode -----------------------------------------------------------------

  /// Codes -> the decoder's padded output in normalised units (N x
  /// padded_dim) into `out`, with `ws`: the MLP path, or the compiled table.
  void decode_padded_into(const Eigen::Ref<const IndexMatrix>& codes, Eigen::Ref<Matrix> out, Workspace& ws) const {
    static constexpr const char* where = "gea::TokenizerModel::decode()";
    require_ready(where);
    detail::require_cols(codes, config_.rvq.levels, where, "codes");
    detail::require_shape(out, codes.rows(), config_.padded_dim, where, "output");
    if (table_.size()) {
      rvq_.check_codes(codes, where);
      for (Index i = 0; i < codes.rows(); ++i) out.row(i) = table_.row(table_index(codes.row(i)));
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
    decode_padded_into(codes, out, ws);
    return out;
  }

  /// N x Q codes -> N x d actions of `embodiment` (decoded, truncated,
  /// denormalised) into `actions`, with `ws`.
  void decode_codes_into(const Eigen::Ref<const IndexMatrix>& codes, const std::string& embodiment,
                         Eigen::Ref<Matrix> actions, Workspace& ws) const {
    static constexpr const char* where = "gea::TokenizerModel::decode()";
    require_ready(where);
    const Embodiment& e = detail::action_embodiment(config_.embodiments, embodiment, codes.rows(), actions, where);
    ws.padded_output.resize(codes.rows(), config_.padded_dim);
    decode_padded_into(codes, ws.padded_output, ws);
    detail::padded_to_actions<Scalar>(e, ws.padded_output, actions);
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
    static constexpr const char* where = "gea::TokenizerModel::decode()";
    require_ready(where);
    Matrix actions(codes.rows(), config_.embodiments.get(embodiment).dim);
    Workspace ws;
    decode_codes_into(codes, embodiment, actions, ws);
    return actions;
  }

  /// N x Q token ids -> N x d actions into `actions`, with `ws`.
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
  /// by clear_detokenizer(), and by every change of the weights or codebooks.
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
  /// with the compiled table, by any training step or clear_detokenizer(),
  /// and by every change of the weights or codebooks.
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

  /// Writes the weights (names in gea/tokenizer/io.hpp): MLPs, codebooks and,
  /// in EMA mode, the EMA state, with format gea.action_tokenizer.v1.
  /// ActionTokenizer::save_checkpoint() adds what resuming training needs.
  template <class Io = detail::TokenizerIo>
  void save(const std::string& path) const {
    detail::require_tokenizer_io<Io>();
    if constexpr (detail::is_complete<Io>::value) Io::save(*this, path);
  }
  // load(path), load(path, config), load(file), load(file, config), each
  // also with TokenizerLoadOptions after the config: reads
  // weights or a training checkpoint for inference, with no gradient or
  // optimiser memory and no random initialisation of weights that are then
  // overwritten. A gea.config field missing from the file takes GEA's default
  // and `report` lists it; a file without EMA tensors gets a fresh EMA state;
  // a file with gea.self_check is verified against it (gea/tokenizer/io.hpp).
  using detail::TokenizerLoaders<TokenizerModelT>::load;
  static constexpr const char* load_entry = "gea::TokenizerModel::load()";

 protected:
  friend struct detail::TokenizerIo;

  TokenizerModelT(TokenizerConfig config, detail::TokenizerZeroInit)
      : config_(prepare(std::move(config))),
        tokens_(config_.token_map()),
        encoder_(MlpType::zeros(config_.encoder_widths(), config_.activation)),
        decoder_(MlpType::zeros(config_.decoder_widths(), config_.activation)),
        rvq_(config_.rvq, 3) {}

  // Every write of the weights or codebooks after construction ends here.
  void weights_changed() { clear_detokenizer(); }

  void set_mlp(MlpType& mine, const MlpType& given, const std::vector<Index>& widths, const char* name) {
    const std::string where = std::string("gea::TokenizerModel::") + name;
    if (given.widths() != widths)
      detail::fail<shape_error>(where, ": expected an MLP of widths ", widths_text(widths), ", got ",
                                widths_text(given.widths()));
    if (given.activation() != mine.activation())
      detail::fail<value_error>(where, ": expected activation ", to_string(mine.activation()), ", got ",
                                to_string(given.activation()));
    detail::require_finite(given.parameters(), where.c_str(), "parameters");
    mine.parameters() = given.parameters();
    weights_changed();
  }

  static std::string widths_text(const std::vector<Index>& widths) {
    std::string out = "[";
    for (std::size_t i = 0; i < widths.size(); ++i) out += (i ? ", " : "") + std::to_string(widths[i]);
    return out + "]";
  }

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
    detail::check_embodiment_actions(actions, e, where);
  }

  // The compiled table's row of a code tuple checked by ResidualVQ::check_codes().
  Index table_index(const Eigen::Ref<const IndexMatrix>& row) const {
    Index t = 0;
    for (Index level = 0; level < row.cols(); ++level) t = t * config_.rvq.codebook_size + row(0, level);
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
