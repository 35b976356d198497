// gea/tokenizer.hpp: GEA's continuous action tokenizer, end to end.
//
// actions (N x d, one embodiment) -> normalise -> zero-pad to 21 -> MLP
// encoder {21, 4096, 4096, 4096, 1024} -> residual VQ (2 codebooks x 512 codes
// of dim 1024) -> LLM token ids from 30000; and back: ids -> codes -> sum of
// codes -> MLP decoder {1024, 4096, 4096, 4096, 21} -> truncate to d ->
// denormalise. Trained with reconstruction MSE + commitment loss (weight 1.0),
// AdamW and a cosine schedule with 10% linear warmup (gea_facts.md, "Action
// tokenizer"). Every size is a config field; TokenizerConfig{} is GEA's.
//
// This is a config / checkpoint header: it includes nlohmann/json (through
// safetensors.hpp). The checkpoint is a safetensors file with tensors
// encoder.layers.{i}.weight [out, in], encoder.layers.{i}.bias [out],
// decoder.layers.{i}.*, rvq.codebooks [Q, K, D], optionally rvq.ema_counts
// [Q, K] and rvq.ema_sums [Q, K, D], and the config JSON in the metadata key
// "gea.config".
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "gea/action.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/mlp.hpp"
#include "gea/optim.hpp"
#include "gea/rvq.hpp"
#include "gea/safetensors.hpp"
#include "gea/tokens.hpp"

namespace gea {

/// Everything that fixes the tokenizer's shape and behaviour. The defaults are
/// GEA's sizes; the activation is not given in the paper (relu here).
struct TokenizerConfig {
  Index padded_dim = kGeaPaddedDim;
  Index hidden = 4096;
  Index layers = 4;  ///< Linear layers in each of the encoder and decoder
  Index latent = 1024;
  Activation activation = Activation::relu;
  RvqOptions rvq;  ///< rvq.dim is kept equal to latent
  std::int32_t token_offset = 30000;
  TokenLayout token_layout = TokenLayout::shared;
  /// Reconstruction MSE over all padded dims instead of each sample's own.
  bool mse_includes_padding = false;
  EmbodimentRegistry embodiments;

  std::vector<Index> encoder_widths() const {
    std::vector<Index> w{padded_dim};
    for (Index i = 0; i + 1 < layers; ++i) w.push_back(hidden);
    w.push_back(latent);
    return w;
  }
  std::vector<Index> decoder_widths() const {
    std::vector<Index> w{latent};
    for (Index i = 0; i + 1 < layers; ++i) w.push_back(hidden);
    w.push_back(padded_dim);
    return w;
  }
  TokenMap token_map() const {
    return TokenMap{token_offset, std::int32_t(rvq.codebook_size), std::int32_t(rvq.levels), token_layout};
  }

  void validate(const char* where) const {
    auto positive = [&](const char* name, Index v) {
      if (v < 1) detail::fail<value_error>(where, ": ", name, " must be >= 1, got ", v);
    };
    positive("padded_dim", padded_dim);
    positive("hidden", hidden);
    positive("layers", layers);
    positive("latent", latent);
    if (rvq.dim != latent)
      detail::fail<value_error>(where, ": rvq.dim (", rvq.dim, ") must equal latent (", latent, ")");
    rvq.validate(where);
    if (rvq.codebook_size > INT32_MAX || rvq.levels > INT32_MAX)
      detail::fail<value_error>(where, ": codebook too large for int32 token ids");
    token_map().validate(where);
    for (const auto& name : embodiments.names())
      if (embodiments.get(name).dim > padded_dim)
        detail::fail<value_error>(where, ": embodiment '", name, "' has dim ", embodiments.get(name).dim,
                                  ", more than padded_dim ", padded_dim);
  }
};

/// How train_step() optimises. The paper gives AdamW, cosine decay to 0 with
/// warmup over the first 10% of updates, 15k updates; not the peak rate.
struct TrainOptions {
  double peak_lr = 1e-3;
  std::int64_t total_steps = 15000;
  double warmup_fraction = 0.1;
  AdamWOptions adamw{};  ///< lr is taken from the schedule
  bool decay_biases = false;
  double max_grad_norm = 0.0;  ///< global L2 clip over all trained parameters; 0 = off
};

/// A training or validation batch: actions of one or more embodiments.
class ActionBatch {
 public:
  /// Adds raw (unnormalised) actions, N x the embodiment's dim.
  void add(std::string embodiment, const Eigen::Ref<const RowMatrix<float>>& actions) {
    parts_.push_back({std::move(embodiment), RowMatrix<float>(actions)});
  }
  struct Part {
    std::string embodiment;
    RowMatrix<float> actions;
  };
  const std::vector<Part>& parts() const { return parts_; }
  Index rows() const {
    Index n = 0;
    for (const auto& p : parts_) n += p.actions.rows();
    return n;
  }
  void clear() { parts_.clear(); }

 private:
  std::vector<Part> parts_;
};

/// What one train_step() did.
struct TrainStats {
  std::int64_t step = 0;
  double lr = 0;
  double loss = 0;  ///< reconstruction + commitment (+ codebook loss in gradient mode)
  double reconstruction_mse = 0;
  double commitment_loss = 0;
  double codebook_loss = 0;
  double grad_norm = 0;  ///< before clipping
  std::vector<ResidualVQ::LevelStats> levels;
  Index distinct_tuples = 0;
  Index restarted_codes = 0;
};

namespace detail {

// Reads config fields with errors that give the JSON path.
class TokenizerJsonReader {
 public:
  TokenizerJsonReader(std::string where) : where_(std::move(where)) {}

  const nlohmann::json& at(const nlohmann::json& obj, const std::string& key, const std::string& path) const {
    if (!obj.is_object()) fail(path, "must be an object");
    auto it = obj.find(key);
    if (it == obj.end()) fail(path + "/" + key, "is missing");
    return *it;
  }
  Index integer(const nlohmann::json& obj, const std::string& key, const std::string& path) const {
    const auto& v = at(obj, key, path);
    if (!v.is_number_integer()) fail(path + "/" + key, "must be an integer");
    return v.get<Index>();
  }
  double number(const nlohmann::json& obj, const std::string& key, const std::string& path) const {
    const auto& v = at(obj, key, path);
    if (!v.is_number()) fail(path + "/" + key, "must be a number");
    return v.get<double>();
  }
  bool boolean(const nlohmann::json& obj, const std::string& key, const std::string& path) const {
    const auto& v = at(obj, key, path);
    if (!v.is_boolean()) fail(path + "/" + key, "must be true or false");
    return v.get<bool>();
  }
  std::string string(const nlohmann::json& obj, const std::string& key, const std::string& path) const {
    const auto& v = at(obj, key, path);
    if (!v.is_string()) fail(path + "/" + key, "must be a string");
    return v.get<std::string>();
  }
  Vector<double> numbers(const nlohmann::json& obj, const std::string& key, const std::string& path) const {
    const auto& v = at(obj, key, path);
    if (!v.is_array()) fail(path + "/" + key, "must be an array of numbers");
    Vector<double> out(Index(v.size()));
    for (std::size_t i = 0; i < v.size(); ++i) {
      if (!v[i].is_number()) fail(path + "/" + key + "/" + std::to_string(i), "must be a number");
      out(Index(i)) = v[i].get<double>();
    }
    return out;
  }
  /// Runs `parse` and turns a gea::value_error from it into a format_error at `path`.
  template <class F>
  auto convert(const std::string& path, F parse) const {
    try {
      return parse();
    } catch (const value_error& e) {
      fail(path, e.what());
    }
  }
  [[noreturn]] void fail(const std::string& path, const std::string& what) const {
    detail::fail<format_error>(where_, ": ", path.empty() ? "/" : path, " ", what);
  }

 private:
  std::string where_;
};

}  // namespace detail

inline nlohmann::json to_json(const Normalizer& n) {
  nlohmann::json j = {{"kind", to_string(n.kind())}};
  if (n.kind() == NormKind::min_max) {
    j["low"] = std::vector<double>(n.first().data(), n.first().data() + n.dim());
    j["high"] = std::vector<double>(n.second().data(), n.second().data() + n.dim());
    j["out_of_range"] = to_string(n.policy());
  } else if (n.kind() == NormKind::mean_std) {
    j["mean"] = std::vector<double>(n.first().data(), n.first().data() + n.dim());
    j["std"] = std::vector<double>(n.second().data(), n.second().data() + n.dim());
  }
  std::vector<Index> pass;
  for (Index i = 0; i < n.dim(); ++i)
    if (n.passthrough(i)) pass.push_back(i);
  j["passthrough"] = pass;
  return j;
}

inline nlohmann::json to_json(const TokenizerConfig& c) {
  nlohmann::json emb = nlohmann::json::array();
  for (const auto& name : c.embodiments.names()) {
    const Embodiment& e = c.embodiments.get(name);
    emb.push_back({{"name", e.name}, {"dim", e.dim}, {"normalizer", to_json(e.normalizer)}});
  }
  return {{"padded_dim", c.padded_dim},
          {"hidden", c.hidden},
          {"layers", c.layers},
          {"latent", c.latent},
          {"activation", to_string(c.activation)},
          {"rvq",
           {{"levels", c.rvq.levels},
            {"codebook_size", c.rvq.codebook_size},
            {"beta", c.rvq.beta},
            {"update", to_string(c.rvq.update)},
            {"ema_decay", c.rvq.ema_decay},
            {"ema_eps", c.rvq.ema_eps},
            {"dead_code_threshold", c.rvq.dead_code_threshold},
            {"init", to_string(c.rvq.init)},
            {"kmeans_iters", c.rvq.kmeans_iters}}},
          {"tokens", {{"offset", c.token_offset}, {"layout", to_string(c.token_layout)}}},
          {"mse_includes_padding", c.mse_includes_padding},
          {"embodiments", emb}};
}

/// Parses and validates a config; errors are format_errors naming `where` and the JSON path.
/// With `defaulted`, a missing field takes GEA's default (TokenizerConfig{},
/// no normalisation, no pass-through dims, clipping) and its JSON pointer is
/// appended there; an embodiment's name and dim are always required. Without
/// it every field is required.
inline TokenizerConfig tokenizer_config_from_json(const nlohmann::json& j, const std::string& where,
                                                  std::vector<std::string>* defaulted = nullptr) {
  const detail::TokenizerJsonReader r(where);
  if (!j.is_object()) r.fail("", "must be an object");
  const TokenizerConfig gea_default;
  static const nlohmann::json no_fields = nlohmann::json::object();
  // Whether obj lacks `key` and it may take its default (recorded).
  const auto defaults = [&](const nlohmann::json& obj, const char* key, const std::string& path) {
    if (!defaulted || !obj.is_object() || obj.contains(key)) return false;
    defaulted->push_back(path + "/" + key);
    return true;
  };
  // A sub-object, or no fields (each then defaulted one by one) when it is missing.
  const auto section = [&](const nlohmann::json& obj, const char* key, const std::string& path) -> const nlohmann::json& {
    if (defaulted && obj.is_object() && !obj.contains(key)) return no_fields;
    return r.at(obj, key, path);
  };
  TokenizerConfig c;
  c.padded_dim = defaults(j, "padded_dim", "") ? gea_default.padded_dim : r.integer(j, "padded_dim", "");
  c.hidden = defaults(j, "hidden", "") ? gea_default.hidden : r.integer(j, "hidden", "");
  c.layers = defaults(j, "layers", "") ? gea_default.layers : r.integer(j, "layers", "");
  c.latent = defaults(j, "latent", "") ? gea_default.latent : r.integer(j, "latent", "");
  if (!defaults(j, "activation", ""))
    c.activation = r.convert("/activation", [&] { return activation_from_string(r.string(j, "activation", "")); });
  const auto& q = section(j, "rvq", "");
  const RvqOptions& dq = gea_default.rvq;
  c.rvq.levels = defaults(q, "levels", "/rvq") ? dq.levels : r.integer(q, "levels", "/rvq");
  c.rvq.codebook_size = defaults(q, "codebook_size", "/rvq") ? dq.codebook_size : r.integer(q, "codebook_size", "/rvq");
  c.rvq.dim = c.latent;
  c.rvq.beta = defaults(q, "beta", "/rvq") ? dq.beta : r.number(q, "beta", "/rvq");
  if (!defaults(q, "update", "/rvq"))
    c.rvq.update = r.convert("/rvq/update", [&] { return codebook_update_from_string(r.string(q, "update", "/rvq")); });
  c.rvq.ema_decay = defaults(q, "ema_decay", "/rvq") ? dq.ema_decay : r.number(q, "ema_decay", "/rvq");
  c.rvq.ema_eps = defaults(q, "ema_eps", "/rvq") ? dq.ema_eps : r.number(q, "ema_eps", "/rvq");
  c.rvq.dead_code_threshold =
      defaults(q, "dead_code_threshold", "/rvq") ? dq.dead_code_threshold : r.number(q, "dead_code_threshold", "/rvq");
  if (!defaults(q, "init", "/rvq"))
    c.rvq.init = r.convert("/rvq/init", [&] { return codebook_init_from_string(r.string(q, "init", "/rvq")); });
  c.rvq.kmeans_iters = defaults(q, "kmeans_iters", "/rvq") ? dq.kmeans_iters : r.integer(q, "kmeans_iters", "/rvq");
  const auto& t = section(j, "tokens", "");
  if (!defaults(t, "offset", "/tokens")) {
    const Index offset = r.integer(t, "offset", "/tokens");
    if (offset < 0 || offset > INT32_MAX) r.fail("/tokens/offset", "must be in [0, 2^31)");
    c.token_offset = std::int32_t(offset);
  }
  if (!defaults(t, "layout", "/tokens"))
    c.token_layout = r.convert("/tokens/layout", [&] { return token_layout_from_string(r.string(t, "layout", "/tokens")); });
  if (!defaults(j, "mse_includes_padding", "")) c.mse_includes_padding = r.boolean(j, "mse_includes_padding", "");
  static const nlohmann::json no_embodiments = nlohmann::json::array();
  const auto& emb = defaults(j, "embodiments", "") ? no_embodiments : r.at(j, "embodiments", "");
  if (!emb.is_array()) r.fail("/embodiments", "must be an array");
  for (std::size_t i = 0; i < emb.size(); ++i) {
    const std::string p = "/embodiments/" + std::to_string(i);
    const auto& e = emb[i];
    const std::string name = r.string(e, "name", p);
    const Index dim = r.integer(e, "dim", p);
    static const nlohmann::json no_normalizer = {{"kind", "none"}, {"passthrough", nlohmann::json::array()}};
    const auto& nj = defaults(e, "normalizer", p) ? no_normalizer : r.at(e, "normalizer", p);
    const std::string np = p + "/normalizer";
    Normalizer norm = r.convert(np, [&] {
      const NormKind kind = norm_kind_from_string(r.string(nj, "kind", np));
      if (kind == NormKind::min_max)
        return Normalizer::min_max(r.numbers(nj, "low", np), r.numbers(nj, "high", np),
                                   defaults(nj, "out_of_range", np)
                                       ? OutOfRange::clip
                                       : out_of_range_from_string(r.string(nj, "out_of_range", np)));
      if (kind == NormKind::mean_std) return Normalizer::mean_std(r.numbers(nj, "mean", np), r.numbers(nj, "std", np));
      return Normalizer::none(dim);
    });
    if (norm.dim() != dim) r.fail(np, "has " + std::to_string(norm.dim()) + " dims, expected " + std::to_string(dim));
    static const nlohmann::json no_passthrough = nlohmann::json::array();
    const auto& pass = defaults(nj, "passthrough", np) ? no_passthrough : r.at(nj, "passthrough", np);
    if (!pass.is_array()) r.fail(np + "/passthrough", "must be an array of dims");
    for (const auto& d : pass) {
      if (!d.is_number_integer() || d.get<Index>() < 0 || d.get<Index>() >= dim)
        r.fail(np + "/passthrough", "holds an entry that is not a dim in [0, " + std::to_string(dim) + ")");
      norm.set_passthrough(d.get<Index>());
    }
    if (c.embodiments.contains(name)) r.fail(p + "/name", "'" + name + "' appears twice");
    r.convert(p, [&] {
      c.embodiments.add(Embodiment{name, dim, norm}, c.padded_dim);
      return 0;
    });
  }
  r.convert("", [&] {
    c.validate(where.c_str());
    return 0;
  });
  return c;
}

/// What ActionTokenizer::load() took from elsewhere than the file.
struct TokenizerLoadReport {
  bool config_from_file = true;        ///< false: the caller's config (a plain state_dict)
  std::vector<std::string> defaulted;  ///< gea.config fields (JSON pointers) missing from the file, given GEA's defaults
  bool fresh_ema_state = false;        ///< no EMA tensors: counts 1, sums = codes

  /// One line for a log, e.g. "config from the file; defaults for /rvq/beta, /tokens/offset; fresh EMA state".
  std::string summary() const {
    std::string out = config_from_file ? "config from the file" : "config given by the caller";
    if (!defaulted.empty()) {
      out += "; GEA's defaults for";
      for (std::size_t i = 0; i < defaulted.size(); ++i) out += (i ? ", " : " ") + defaulted[i];
    }
    if (fresh_ema_state) out += "; fresh EMA state (counts 1, sums = codes)";
    return out;
  }
};

/// Statistics of a batch without training: what train_step() reports before its update.
struct EvalStats {
  double reconstruction_mse = 0;  ///< over all rows, normalised units (each row over its own dims unless mse_includes_padding)
  double commitment_loss = 0;     ///< beta * sum_q mean((e_q - r_q)^2)
  std::map<std::string, double> mse_per_embodiment;  ///< as validation_mse()
};

/// GEA's action tokenizer: encoder, residual VQ, decoder, token map, embodiments.
class ActionTokenizer {
 public:
  explicit ActionTokenizer(TokenizerConfig config, std::uint64_t seed = 0)
      : config_(prepare(std::move(config))),
        tokens_(config_.token_map()),
        encoder_(config_.encoder_widths(), config_.activation, seed * 3 + 1),
        decoder_(config_.decoder_widths(), config_.activation, seed * 3 + 2),
        rvq_(config_.rvq, seed * 3 + 3),
        seed_(seed) {
    set_train_options(TrainOptions{});
  }

  const TokenizerConfig& config() const { return config_; }
  const TokenMap& token_map() const { return tokens_; }
  EmbodimentRegistry& embodiments() { return config_.embodiments; }
  const EmbodimentRegistry& embodiments() const { return config_.embodiments; }
  /// Adds or replaces an embodiment (e.g. with a normaliser fitted on its data).
  void add_embodiment(Embodiment e) {
    config_.embodiments.add(std::move(e), config_.padded_dim);
  }

  Mlp& encoder() { return encoder_; }
  Mlp& decoder() { return decoder_; }
  ResidualVQ& rvq() { return rvq_; }
  const Mlp& encoder() const { return encoder_; }
  const Mlp& decoder() const { return decoder_; }
  const ResidualVQ& rvq() const { return rvq_; }

  // ---- inference ----------------------------------------------------------

  /// N x d actions of `embodiment` -> N x Q codes.
  IndexMatrix encode_codes(const Eigen::Ref<const RowMatrix<float>>& actions, const std::string& embodiment) {
    static constexpr const char* where = "gea::ActionTokenizer::encode()";
    require_ready(where);
    const Embodiment& e = config_.embodiments.get(embodiment);
    check_actions(actions, e, where);
    const RowMatrix<float> x = pad_actions(e.normalizer.normalize(actions), config_.padded_dim);
    return rvq_.encode(encoder_.forward(x));
  }

  /// N x d actions of `embodiment` -> N x Q LLM token ids.
  IndexMatrix encode(const Eigen::Ref<const RowMatrix<float>>& actions, const std::string& embodiment) {
    return tokens_.to_ids(encode_codes(actions, embodiment));
  }

  /// N x Q codes -> N x d actions of `embodiment` (decoded, truncated, denormalised).
  RowMatrix<float> decode_codes(const Eigen::Ref<const IndexMatrix>& codes, const std::string& embodiment) {
    static constexpr const char* where = "gea::ActionTokenizer::decode()";
    require_ready(where);
    const Embodiment& e = config_.embodiments.get(embodiment);
    return e.normalizer.denormalize(truncate_actions(decode_padded(codes), e.dim));
  }

  /// N x Q token ids -> N x d actions.
  RowMatrix<float> decode(const Eigen::Ref<const IndexMatrix>& ids, const std::string& embodiment) {
    return decode_codes(tokens_.to_codes(ids), embodiment);
  }
  /// A flat run of ids, Q per action -> N x d actions.
  RowMatrix<float> decode(const std::vector<std::int32_t>& ids, const std::string& embodiment) {
    return decode_codes(tokens_.to_codes(ids), embodiment);
  }

  /// Codes -> the decoder's padded output in normalised units (N x padded_dim).
  RowMatrix<float> decode_padded(const Eigen::Ref<const IndexMatrix>& codes) {
    static constexpr const char* where = "gea::ActionTokenizer::decode()";
    require_ready(where);
    if (!table_.size()) return decoder_.forward(rvq_.decode(codes));
    detail::require_cols(codes, config_.rvq.levels, where, "codes");
    RowMatrix<float> out(codes.rows(), config_.padded_dim);
    for (Index i = 0; i < codes.rows(); ++i) out.row(i) = table_.row(table_index(codes.row(i), where));
    return out;
  }

  // ---- compiled detokenizer -------------------------------------------------

  /// Precomputes the decoded padded action of every code tuple (K^Q rows; 262,144
  /// x 21 floats, 22 MB, for GEA) so that decoding becomes a table lookup. The
  /// table is dropped by any training step or by clear_detokenizer().
  void compile_detokenizer(Index chunk = 4096) {
    static constexpr const char* where = "gea::ActionTokenizer::compile_detokenizer()";
    require_ready(where);
    const Index k = config_.rvq.codebook_size, q = config_.rvq.levels;
    double tuples = std::pow(double(k), double(q));
    if (tuples * double(config_.padded_dim) > double(1 << 28))
      detail::fail<value_error>(where, ": ", k, "^", q, " tuples x ", config_.padded_dim,
                                " dims is too large a table (limit 2^28 values)");
    if (chunk < 1) detail::fail<value_error>(where, ": chunk must be >= 1, got ", chunk);
    const auto total = Index(tuples);
    RowMatrix<float> table(total, config_.padded_dim);
    IndexMatrix codes(std::min(chunk, total), q);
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
      table.middleRows(start, n) = decoder_.forward(rvq_.decode(codes));
    }
    table_ = std::move(table);
  }
  bool detokenizer_compiled() const { return table_.size() != 0; }
  void clear_detokenizer() { table_.resize(0, 0); }

  // ---- training -------------------------------------------------------------

  /// Sets the optimiser and schedule, and resets the optimiser state.
  void set_train_options(TrainOptions options) {
    static constexpr const char* where = "gea::ActionTokenizer::set_train_options()";
    if (!(options.peak_lr >= 0) || !std::isfinite(options.peak_lr))
      detail::fail<value_error>(where, ": peak_lr must be finite and >= 0, got ", options.peak_lr);
    if (options.total_steps < 1)
      detail::fail<value_error>(where, ": total_steps must be >= 1, got ", options.total_steps);
    if (!(options.warmup_fraction >= 0 && options.warmup_fraction <= 1))
      detail::fail<value_error>(where, ": warmup_fraction must be in [0, 1], got ", options.warmup_fraction);
    if (!(options.max_grad_norm >= 0))
      detail::fail<value_error>(where, ": max_grad_norm must be >= 0, got ", options.max_grad_norm);
    options.adamw.lr = options.peak_lr;
    options.adamw.validate(where);
    train_ = options;
    schedule_ = CosineWarmupSchedule{options.peak_lr,
                                     std::int64_t(std::floor(options.warmup_fraction * double(options.total_steps))),
                                     options.total_steps};
    optimizers_ready_ = false;  // built at the first train_step(), so inference pays no optimiser memory
    step_ = 0;
  }
  const TrainOptions& train_options() const { return train_; }
  const CosineWarmupSchedule& schedule() const { return schedule_; }
  std::int64_t steps_done() const { return step_; }

  /// k-means initialisation of the codebooks on the encoder outputs of `batch`
  /// (at least K actions). train_step() calls it on its own batch when the
  /// codebooks are not initialised and the batch is large enough.
  void init_codebooks(const ActionBatch& batch) {
    static constexpr const char* where = "gea::ActionTokenizer::init_codebooks()";
    assemble(batch, where);
    if (config_.rvq.init == CodebookInit::random) {
      rvq_.init_random(seed_ * 7 + 11);
      return;
    }
    if (x_.rows() < config_.rvq.codebook_size)
      detail::fail<value_error>(where, ": k-means needs at least ", config_.rvq.codebook_size,
                                " actions, got ", x_.rows());
    rvq_.init_kmeans(encoder_.forward(x_), seed_ * 7 + 13);
    clear_detokenizer();
  }

  /// One update: forward, reconstruction + commitment loss, backward, AdamW on
  /// the MLPs (and the codebooks in gradient mode) at the scheduled rate, then
  /// the EMA codebook update with this step's assignments.
  TrainStats train_step(const ActionBatch& batch) {
    static constexpr const char* where = "gea::ActionTokenizer::train_step()";
    if (!rvq_.initialized()) {
      if (config_.rvq.init == CodebookInit::kmeans && batch.rows() < config_.rvq.codebook_size)
        detail::fail<value_error>(where, ": the codebooks are not initialised and k-means needs at least ",
                                  config_.rvq.codebook_size, " actions; call init_codebooks() with more data first");
      init_codebooks(batch);
    }
    assemble(batch, where);
    clear_detokenizer();
    TrainStats stats;
    stats.step = step_;
    stats.lr = schedule_.lr(step_);

    encoder_.set_training(true);
    decoder_.set_training(true);
    encoder_.zero_grad();
    decoder_.zero_grad();
    rvq_.zero_grad();
    const RowMatrix<float>& z = encoder_.forward(x_);
    const RowMatrix<float>& zq = rvq_.forward_train(z);
    const RowMatrix<float>& xhat = decoder_.forward(zq);
    stats.reconstruction_mse = reconstruction(xhat, &grad_out_);
    stats.commitment_loss = rvq_.commitment_loss();
    stats.codebook_loss = config_.rvq.update == CodebookUpdate::gradient ? rvq_.codebook_loss() : 0.0;
    stats.loss = stats.reconstruction_mse + stats.commitment_loss + stats.codebook_loss;
    if (!std::isfinite(stats.loss))
      detail::fail<value_error>(where, ": the loss is ", stats.loss, " at step ", step_, "; lower the learning rate");

    const RowMatrix<float>& d_zq = decoder_.backward(grad_out_);
    encoder_.backward(rvq_.backward(d_zq, 1.0, 1.0));

    const bool grad_codebooks = config_.rvq.update == CodebookUpdate::gradient;
    double sq = double(encoder_.gradients().squaredNorm()) + double(decoder_.gradients().squaredNorm());
    if (grad_codebooks) sq += double(rvq_.codebook_gradients().squaredNorm());
    stats.grad_norm = std::sqrt(sq);
    if (train_.max_grad_norm > 0) {
      const double coef = train_.max_grad_norm / (stats.grad_norm + 1e-6);
      if (coef < 1.0) {
        encoder_.gradients() *= float(coef);
        decoder_.gradients() *= float(coef);
        if (grad_codebooks) rvq_.codebook_gradients() *= float(coef);
      }
    }
    if (!optimizers_ready_) {
      opt_encoder_ = make_optimizer(encoder_);
      opt_decoder_ = make_optimizer(decoder_);
      opt_codebooks_ = AdamW(grad_codebooks ? rvq_.codebooks().size() : 0, train_.adamw);
      opt_codebooks_.set_weight_decay(0, opt_codebooks_.size(), 0.0);  // codes are not weights to shrink
      optimizers_ready_ = true;
    }
    opt_encoder_.step(encoder_.parameters(), encoder_.gradients(), stats.lr);
    opt_decoder_.step(decoder_.parameters(), decoder_.gradients(), stats.lr);
    if (grad_codebooks) opt_codebooks_.step(rvq_.codebooks(), rvq_.codebook_gradients(), stats.lr);

    stats.levels = rvq_.level_stats();
    stats.distinct_tuples = rvq_.distinct_tuples();
    if (config_.rvq.update == CodebookUpdate::ema)
      stats.restarted_codes = rvq_.update_codebooks(seed_ * 1000003 + std::uint64_t(step_));
    ++step_;
    return stats;
  }

  /// Reconstruction MSE (normalised units, each sample over its own dims) of
  /// encode -> decode, per embodiment in `batch`.
  std::map<std::string, double> validation_mse(const ActionBatch& batch) {
    static constexpr const char* where = "gea::ActionTokenizer::validation_mse()";
    require_ready(where);
    std::map<std::string, double> sum;
    std::map<std::string, Index> count;
    for (const auto& part : batch.parts()) {
      const Embodiment& e = config_.embodiments.get(part.embodiment);
      check_actions(part.actions, e, where);
      if (part.actions.rows() == 0) continue;
      const RowMatrix<float> x = e.normalizer.normalize(part.actions);
      const RowMatrix<float> xhat = decode_padded(rvq_.encode(encoder_.forward(pad_actions(x, config_.padded_dim))));
      sum[e.name] += double((xhat.leftCols(e.dim) - x).squaredNorm()) / double(e.dim);
      count[e.name] += part.actions.rows();
    }
    std::map<std::string, double> out;
    for (const auto& kv : sum) out[kv.first] = kv.second / double(count[kv.first]);
    return out;
  }

  // ---- mixed-embodiment batches -------------------------------------------

  /// Every row of `batch` (its parts in order, any embodiments) -> rows() x Q token ids.
  IndexMatrix encode(const ActionBatch& batch) {
    static constexpr const char* where = "gea::ActionTokenizer::encode()";
    require_ready(where);
    assemble(batch, where);
    return tokens_.to_ids(rvq_.encode(encoder_.forward(x_)));
  }

  /// rows() x Q ids of rows laid out as `layout` (its parts' embodiments and
  /// row counts; its actions are not read) -> a batch of the same parts holding
  /// the decoded actions.
  ActionBatch decode(const Eigen::Ref<const IndexMatrix>& ids, const ActionBatch& layout) {
    static constexpr const char* where = "gea::ActionTokenizer::decode()";
    if (ids.rows() != layout.rows())
      detail::fail<shape_error>(where, ": ", ids.rows(), " rows of ids for a batch of ", layout.rows(), " rows");
    ActionBatch out;
    Index row = 0;
    for (const auto& part : layout.parts()) {
      const Index n = part.actions.rows();
      out.add(part.embodiment, decode(ids.middleRows(row, n), part.embodiment));
      row += n;
    }
    return out;
  }

  /// Reconstruction MSE, commitment loss and per-embodiment MSE of `batch`
  /// through encode -> decode, without training (the encoder, codebooks and
  /// decoder are not changed).
  EvalStats evaluate(const ActionBatch& batch) {
    static constexpr const char* where = "gea::ActionTokenizer::evaluate()";
    require_ready(where);
    assemble(batch, where);
    const RowMatrix<float> z = encoder_.forward(x_);
    const IndexMatrix codes = rvq_.encode(z);
    EvalStats st;
    // Commitment: each level's residual against its code, as forward_train() computes it.
    RowMatrix<float> r = z;
    const Index q = config_.rvq.levels, k = config_.rvq.codebook_size, d = config_.rvq.dim;
    double commit = 0;
    for (Index level = 0; level < q; ++level) {
      const Eigen::Map<const RowMatrix<float>> book(rvq_.codebooks().data() + level * k * d, k, d);
      double sq = 0;
      for (Index i = 0; i < r.rows(); ++i) {
        const auto e = book.row(codes(i, level));
        sq += double((e - r.row(i)).squaredNorm());
        r.row(i) -= e;
      }
      commit += sq / double(r.rows() * d);
    }
    st.commitment_loss = config_.rvq.beta * commit;
    st.reconstruction_mse = reconstruction(decode_padded(codes), &grad_out_);
    st.mse_per_embodiment = validation_mse(batch);
    return st;
  }

  /// The commitment loss of `batch` without training (evaluate().commitment_loss).
  double commitment_loss(const ActionBatch& batch) { return evaluate(batch).commitment_loss; }

  // ---- checkpoints ----------------------------------------------------------

  /// Writes the safetensors checkpoint (see the header comment for its names).
  void save(const std::string& path, bool with_ema_state = true) const {
    SafetensorsWriter w;
    add_mlp(w, "encoder", encoder_);
    add_mlp(w, "decoder", decoder_);
    const Index q = config_.rvq.levels, k = config_.rvq.codebook_size, d = config_.rvq.dim;
    w.add_tensor<float>("rvq.codebooks", {q, k, d}, rvq_.codebooks().data());
    if (with_ema_state && config_.rvq.update == CodebookUpdate::ema) {
      w.add_tensor<float>("rvq.ema_counts", {q, k}, rvq_.ema_counts().data());
      w.add_tensor<float>("rvq.ema_sums", {q, k, d}, rvq_.ema_sums().data());
    }
    w.set_metadata("gea.config", to_json(config_).dump());
    w.set_metadata("format", "gea.action_tokenizer.v1");
    w.save(path);
  }

  /// Reads a checkpoint with its config in the metadata key gea.config. A
  /// field missing from gea.config takes GEA's default, and `report` (when
  /// given) lists it. Everything is validated (config, every tensor's
  /// presence, shape and finiteness) before a tokenizer is built, so a bad file
  /// yields a gea::error and no object. A file without EMA tensors gets a
  /// fresh EMA state: counts 1 and sums equal to the codes, so that the first
  /// EMA update moves every code only by its share of the batch (with counts
  /// 0, every code unused by that batch would be set to zero).
  static ActionTokenizer load(const std::string& path, TokenizerLoadReport* report = nullptr) {
    return load_impl(path, nullptr, report);
  }

  /// Reads a plain state_dict (gea's tensor names, no gea.config needed) with
  /// the caller's config; every tensor's shape is checked against `config`.
  /// A gea.config in the file is ignored.
  static ActionTokenizer load(const std::string& path, const TokenizerConfig& config,
                              TokenizerLoadReport* report = nullptr) {
    return load_impl(path, &config, report);
  }

 private:
  static ActionTokenizer load_impl(const std::string& path, const TokenizerConfig* given, TokenizerLoadReport* report) {
    const std::string where = "gea::ActionTokenizer::load(): '" + path + "'";
    const SafetensorsFile f = SafetensorsFile::load(path);
    TokenizerLoadReport info;
    TokenizerConfig config;
    if (given) {
      info.config_from_file = false;
      config = prepare(*given);
    } else {
      auto meta = f.metadata().find("gea.config");
      if (meta == f.metadata().end())
        detail::fail<format_error>(where, ": metadata has no 'gea.config' (a plain state_dict loads with "
                                          "ActionTokenizer::load(path, config))");
      nlohmann::json j;
      try {
        j = nlohmann::json::parse(meta->second);
      } catch (const nlohmann::json::exception& e) {
        detail::fail<format_error>(where, ": gea.config is not valid JSON: ", e.what());
      }
      config = tokenizer_config_from_json(j, where + ": gea.config", &info.defaulted);
    }

    // Read every tensor first; build the tokenizer only when all are good.
    auto read_mlp = [&](const std::string& prefix, const std::vector<Index>& widths) {
      std::vector<std::pair<RowMatrix<float>, Vector<float>>> layers;
      for (std::size_t l = 0; l + 1 < widths.size(); ++l) {
        const std::string p = prefix + ".layers." + std::to_string(l);
        RowMatrix<float> weight = f.matrix<float>(p + ".weight", widths[l + 1], widths[l]);
        Vector<float> bias = f.vector<float>(p + ".bias", widths[l + 1]);
        layers.emplace_back(std::move(weight), std::move(bias));
        if (!layers.back().first.allFinite() || !layers.back().second.allFinite())
          detail::fail<format_error>(where, ": tensor '", p, ".weight' or '", p, ".bias' holds a non-finite value");
      }
      const std::string extra = prefix + ".layers." + std::to_string(widths.size() - 1) + ".weight";
      if (f.contains(extra))
        detail::fail<format_error>(where, ": tensor '", extra, "' is more layers than the config's ",
                                   widths.size() - 1);
      return layers;
    };
    const auto enc = read_mlp("encoder", config.encoder_widths());
    const auto dec = read_mlp("decoder", config.decoder_widths());
    const Index q = config.rvq.levels, k = config.rvq.codebook_size, d = config.rvq.dim;
    f.require_shape("rvq.codebooks", {q, k, d});
    const std::vector<float> codebooks = f.tensor<float>("rvq.codebooks");
    std::vector<float> counts, sums;
    const bool has_ema = f.contains("rvq.ema_counts") || f.contains("rvq.ema_sums");
    if (has_ema) {
      f.require_shape("rvq.ema_counts", {q, k});
      f.require_shape("rvq.ema_sums", {q, k, d});
      counts = f.tensor<float>("rvq.ema_counts");
      sums = f.tensor<float>("rvq.ema_sums");
    }
    for (const std::vector<float>* v : std::initializer_list<const std::vector<float>*>{&codebooks, &counts, &sums})
      for (float x : *v)
        if (!std::isfinite(x)) detail::fail<format_error>(where, ": the rvq tensors hold a non-finite value");  // NOLINT
    for (float c : counts)
      if (c < 0) detail::fail<format_error>(where, ": rvq.ema_counts holds a negative count");

    ActionTokenizer t(std::move(config));
    for (std::size_t l = 0; l < enc.size(); ++l) {
      t.encoder_.weight(Index(l)) = enc[l].first;
      t.encoder_.bias(Index(l)) = enc[l].second;
    }
    for (std::size_t l = 0; l < dec.size(); ++l) {
      t.decoder_.weight(Index(l)) = dec[l].first;
      t.decoder_.bias(Index(l)) = dec[l].second;
    }
    t.rvq_.codebooks() = Eigen::Map<const Vector<float>>(codebooks.data(), Index(codebooks.size()));
    if (has_ema) {
      t.rvq_.ema_counts() = Eigen::Map<const Vector<float>>(counts.data(), Index(counts.size()));
      t.rvq_.ema_sums() = Eigen::Map<const Vector<float>>(sums.data(), Index(sums.size()));
    } else {
      t.rvq_.ema_counts().setOnes();
      t.rvq_.ema_sums() = t.rvq_.codebooks();
      info.fresh_ema_state = config_uses_ema(t.config_);
    }
    t.rvq_.set_initialized(true);
    if (report) *report = std::move(info);
    return t;
  }

  static bool config_uses_ema(const TokenizerConfig& c) { return c.rvq.update == CodebookUpdate::ema; }

  static TokenizerConfig prepare(TokenizerConfig c) {
    c.rvq.dim = c.latent;
    c.validate("gea::ActionTokenizer::ActionTokenizer()");
    return c;
  }

  AdamW make_optimizer(const Mlp& mlp) const {
    AdamW opt(mlp.num_parameters(), train_.adamw);
    if (!train_.decay_biases)
      for (Index l = 0; l < mlp.num_layers(); ++l) opt.set_weight_decay(mlp.bias_offset(l), mlp.widths()[l + 1], 0.0);
    return opt;
  }

  static void add_mlp(SafetensorsWriter& w, const std::string& prefix, const Mlp& mlp) {
    for (Index l = 0; l < mlp.num_layers(); ++l) {
      const std::string p = prefix + ".layers." + std::to_string(l);
      w.add(p + ".weight", mlp.weight(l));
      w.add_vector(p + ".bias", mlp.bias(l));
    }
  }

  void require_ready(const char* where) const {
    if (!rvq_.initialized())
      detail::fail<logic_error>(where, ": the codebooks are not initialised (train, init_codebooks() or load() first)");
  }

  static void check_actions(const Eigen::Ref<const RowMatrix<float>>& actions, const Embodiment& e,
                            const char* where) {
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

  // Normalised, padded rows of `batch` into x_, each row's native dim into dims_.
  void assemble(const ActionBatch& batch, const char* where) {
    const Index n = batch.rows();
    if (n == 0) detail::fail<value_error>(where, ": the batch is empty");
    x_.setZero(n, config_.padded_dim);
    dims_.resize(std::size_t(n));
    Index row = 0;
    for (const auto& part : batch.parts()) {
      const Embodiment& e = config_.embodiments.get(part.embodiment);
      check_actions(part.actions, e, where);
      x_.block(row, 0, part.actions.rows(), e.dim) = e.normalizer.normalize(part.actions);
      for (Index i = 0; i < part.actions.rows(); ++i) dims_[std::size_t(row + i)] = e.dim;
      row += part.actions.rows();
    }
  }

  // MSE of xhat against x_ (each sample over its own dims unless
  // mse_includes_padding), and its gradient into *grad.
  double reconstruction(const RowMatrix<float>& xhat, RowMatrix<float>* grad) const {
    const Index n = x_.rows(), p = config_.padded_dim;
    grad->setZero(n, p);
    double total = 0;
    for (Index i = 0; i < n; ++i) {
      const Index d = config_.mse_includes_padding ? p : dims_[std::size_t(i)];
      double row = 0;
      for (Index j = 0; j < d; ++j) {
        const double diff = double(xhat(i, j)) - double(x_(i, j));
        row += diff * diff;
        (*grad)(i, j) = float(2.0 * diff / (double(n) * double(d)));
      }
      total += row / double(d);
    }
    return total / double(n);
  }

  TokenizerConfig config_;
  TokenMap tokens_;
  Mlp encoder_, decoder_;
  ResidualVQ rvq_;
  std::uint64_t seed_ = 0;
  TrainOptions train_;
  CosineWarmupSchedule schedule_;
  AdamW opt_encoder_, opt_decoder_, opt_codebooks_;
  std::int64_t step_ = 0;
  RowMatrix<float> x_, grad_out_, table_;
  std::vector<Index> dims_;
  bool optimizers_ready_ = false;
};

}  // namespace gea
