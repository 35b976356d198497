// gea/tokenizer/io.hpp: the action tokenizer's checkpoints and its config as
// JSON; the only tokenizer header that includes nlohmann/json (through
// safetensors.hpp). Include it (or gea/tokenizer.hpp) to call save() and load().
//
// The checkpoint is a safetensors file with tensors encoder.layers.{i}.weight
// [out, in], encoder.layers.{i}.bias [out], decoder.layers.{i}.*,
// rvq.codebooks [Q, K, D], optionally rvq.ema_counts [Q, K] and rvq.ema_sums
// [Q, K, D], and the config JSON in the metadata key "gea.config". A PyTorch
// module whose state_dict has these names loads with load(path, config); with
// gea.config in its metadata (tools/torch/gea_tokenizer.py's save_gea()) it
// loads with load(path), fields missing from gea.config taking GEA's defaults.
// The metadata key "format" is gea.action_tokenizer.v1 for weights (save()).
//
// A training checkpoint (ActionTokenizer::save_checkpoint(), format
// gea.action_tokenizer.train.v1) adds the EMA state in both codebook modes,
// the AdamW moments train.{encoder,decoder,codebooks}.{exp_avg,exp_avg_sq}
// (flat, in the order of the parameter buffers; codebooks in gradient mode
// only, none before the first step) and the metadata key "gea.train": the
// step, the train options, the AdamW step counts and the Rng state.
//
// Both formats carry a self-check in the metadata key "gea.self_check", so that
// weights transposed or misordered on their way from another framework fail
// at load instead of decoding nonsense: for the first 4 embodiments by name
// (byte order, as gea.config lists them), 4 actions in raw units (the
// normaliser's inverse of the centre 0, the corners -1 and +1, and 0.5, -0.5,
// 0.5, ... in normalised units), their token ids and the actions decoded from
// those ids, as computed by the model that was saved:
//   {"version": 1, "embodiments": [{"name": "arm7", "actions": [[...] x 4],
//    "ids": [[...] x 4], "decoded": [[...] x 4]}]}
// load() re-encodes the actions and decodes the stored ids: ids must match
// exactly, except at a tie (a stored code whose squared distance to the
// residual exceeds the nearest code's by at most 1e-4 of the magnitudes
// compared, level by level along the stored codes), and each decoded value
// within 1e-4 of the stored one relative to max(1, |stored|).
// TokenizerLoadOptions::verify_self_check = false skips it; a file without
// the key loads as before. tools/torch/gea_tokenizer.py writes the same key.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "gea/detail/json_reader.hpp"
#include "gea/detail/json_writer.hpp"
#include "gea/detail/quote.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/nn/mlp.hpp"
#include "gea/io/safetensors.hpp"
#include "gea/tokenizer/config.hpp"
#include "gea/tokenizer/model.hpp"
#include "gea/tokenizer/training.hpp"

namespace gea {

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
  // gea's formula is the one a file without "formula" means, so files that
  // use it read as they did before the key existed.
  if (n.kind() != NormKind::none && n.formula() != NormFormula::gea) j["formula"] = to_string(n.formula());
  std::vector<Index> pass, zero;
  for (Index i = 0; i < n.dim(); ++i) {
    if (n.passthrough(i)) pass.push_back(i);
    if (n.zero(i)) zero.push_back(i);
  }
  j["passthrough"] = pass;
  if (!zero.empty()) j["zero"] = zero;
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

namespace detail {

// Reads the fields of a tokenizer config: each taken from the JSON, or, when
// missing and defaults are allowed, GEA's default with its JSON pointer
// recorded in *defaulted.
class TokenizerConfigReader {
 public:
  TokenizerConfigReader(const JsonReader& r, std::vector<std::string>* defaulted) : r_(r), defaulted_(defaulted) {}

  // Whether obj lacks `key` and may take its default (recorded).
  bool defaults(const nlohmann::json& obj, const std::string& path, const char* key) const {
    if (!defaulted_ || !obj.is_object() || obj.contains(key)) return false;
    defaulted_->push_back(json_child(path, key));
    return true;
  }
  // A section (rvq, tokens), or no fields when it is missing: each field is
  // then defaulted, and recorded, one by one.
  const nlohmann::json& section(const nlohmann::json& obj, const std::string& path, const char* key) const {
    static const nlohmann::json no_fields = nlohmann::json::object();
    if (defaulted_ && obj.is_object() && !obj.contains(key)) return no_fields;
    return r_.member(obj, path, key);
  }
  // A member, or `fallback` (recorded) when it is missing.
  const nlohmann::json& member_or(const nlohmann::json& obj, const std::string& path, const char* key,
                                  const nlohmann::json& fallback) const {
    return defaults(obj, path, key) ? fallback : r_.member(obj, path, key);
  }
  // An integer in [lo, hi]; the sizes are bounded by gea's limits here, so
  // that nothing is sized by a hostile value before validate() runs.
  Index count(const nlohmann::json& obj, const std::string& path, const char* key, Index fallback, std::int64_t lo,
              std::int64_t hi) const {
    return defaults(obj, path, key) ? fallback : Index(r_.integer(obj, path, key, lo, hi));
  }
  double real(const nlohmann::json& obj, const std::string& path, const char* key, double fallback) const {
    return defaults(obj, path, key) ? fallback : r_.number(obj, path, key);
  }
  // An enum through from_string<E>(), or `fallback`.
  template <class E>
  E name(const nlohmann::json& obj, const std::string& path, const char* key, E fallback) const {
    if (defaults(obj, path, key)) return fallback;
    return r_.convert(json_child(path, key), [&] { return from_string<E>(r_.string(obj, path, key)); });
  }

  void read_rvq(const nlohmann::json& q, RvqOptions& o) const {
    r_.only_keys(q, "/rvq", {"levels", "codebook_size", "beta", "update", "ema_decay", "ema_eps",
                             "dead_code_threshold", "init", "kmeans_iters"});
    const RvqOptions d;
    o.levels = count(q, "/rvq", "levels", d.levels, 1, max_codebook_levels);
    o.codebook_size = count(q, "/rvq", "codebook_size", d.codebook_size, 1, max_codebook_size);
    o.beta = real(q, "/rvq", "beta", d.beta);
    o.update = name(q, "/rvq", "update", d.update);
    o.ema_decay = real(q, "/rvq", "ema_decay", d.ema_decay);
    o.ema_eps = real(q, "/rvq", "ema_eps", d.ema_eps);
    o.dead_code_threshold = real(q, "/rvq", "dead_code_threshold", d.dead_code_threshold);
    o.init = name(q, "/rvq", "init", d.init);
    o.kmeans_iters = count(q, "/rvq", "kmeans_iters", d.kmeans_iters, 0, std::numeric_limits<std::int32_t>::max());
  }

  void read_tokens(const nlohmann::json& t, TokenizerConfig& c) const {
    r_.only_keys(t, "/tokens", {"offset", "layout"});
    const TokenizerConfig d;
    c.token_offset =
        std::int32_t(count(t, "/tokens", "offset", d.token_offset, 0, std::numeric_limits<std::int32_t>::max()));
    c.token_layout = name(t, "/tokens", "layout", d.token_layout);
  }

  // Embodiment `p` (a JSON pointer) into c.embodiments.
  void read_embodiment(const nlohmann::json& e, const std::string& p, TokenizerConfig& c) const {
    r_.only_keys(e, p, {"name", "dim", "normalizer"});
    const std::string emb_name = r_.string(e, p, "name");
    const Index dim = Index(r_.integer(e, p, "dim", 1, c.padded_dim));  // before a normaliser is sized by it
    static const nlohmann::json no_normalizer = {{"kind", "none"}, {"passthrough", nlohmann::json::array()}};
    Normalizer norm = read_normalizer(member_or(e, p, "normalizer", no_normalizer), json_child(p, "normalizer"), dim);
    if (c.embodiments.contains(emb_name)) r_.fail(json_child(p, "name"), "'", emb_name, "' appears twice");
    r_.convert(p, [&] {
      c.embodiments.add(Embodiment{emb_name, dim, norm}, c.padded_dim);
      return 0;
    });
  }

 private:
  Normalizer read_normalizer(const nlohmann::json& nj, const std::string& np, Index dim) const {
    const NormKind kind = r_.convert(json_child(np, "kind"), [&] { return from_string<NormKind>(r_.string(nj, np, "kind")); });
    if (kind == NormKind::min_max)
      r_.only_keys(nj, np, {"kind", "low", "high", "out_of_range", "formula", "passthrough", "zero"});
    else if (kind == NormKind::mean_std)
      r_.only_keys(nj, np, {"kind", "mean", "std", "formula", "passthrough", "zero"});
    else
      r_.only_keys(nj, np, {"kind", "passthrough", "zero"});
    const NormFormula formula =
        nj.contains("formula")
            ? r_.convert(json_child(np, "formula"), [&] { return from_string<NormFormula>(r_.string(nj, np, "formula")); })
            : NormFormula::gea;
    Normalizer norm = r_.convert(np, [&] {
      if (kind == NormKind::min_max)
        return Normalizer::min_max(r_.numbers(nj, np, "low"), r_.numbers(nj, np, "high"),
                                   defaults(nj, np, "out_of_range")
                                       ? OutOfRange::clip
                                       : from_string<OutOfRange>(r_.string(nj, np, "out_of_range")),
                                   formula);
      if (kind == NormKind::mean_std)
        return Normalizer::mean_std(r_.numbers(nj, np, "mean"), r_.numbers(nj, np, "std"), formula);
      return Normalizer::none(dim);
    });
    if (norm.dim() != dim) r_.fail(np, "has ", norm.dim(), " dims, expected ", dim);
    static const nlohmann::json no_dims = nlohmann::json::array();
    for (const char* key : {"passthrough", "zero"}) {
      // "zero" (dims that normalise to 0) and "formula" are written only when
      // they say something, so a file without them is complete, not defaulted.
      const auto& dims = key[0] == 'z' ? (nj.contains(key) ? nj[key] : no_dims) : member_or(nj, np, key, no_dims);
      const std::string pp = json_child(np, key);
      if (!dims.is_array()) r_.fail(pp, "expected an array of dims, got ", describe_json(dims));
      for (std::size_t k = 0; k < dims.size(); ++k) {
        const Index d = Index(r_.integer_value(dims[k], json_child(pp, k), 0, std::int64_t(dim) - 1));
        if (key[0] == 'p')
          norm.set_passthrough(d);
        else
          norm.set_zero(d);
      }
    }
    return norm;
  }

  const JsonReader& r_;
  std::vector<std::string>* defaulted_;
};

}  // namespace detail

/// Parses and validates a config strictly (an unknown key is an error, as
/// for every JSON gea reads): errors are format_errors naming `where`, the
/// document `source` and the JSON pointer of the value. With `defaulted`, a
/// missing field takes GEA's default (TokenizerConfig{}; an embodiment
/// without a normaliser gets none, a normaliser without passthrough none,
/// without out_of_range clipping) and its JSON pointer is appended there; an
/// embodiment's name and dim are always required. Without it every field is.
inline TokenizerConfig tokenizer_config_from_json(const nlohmann::json& j, const std::string& where,
                                                  const std::string& source = "",
                                                  std::vector<std::string>* defaulted = nullptr) {
  const detail::JsonReader r(where, source);
  const detail::TokenizerConfigReader f(r, defaulted);
  r.only_keys(j, "", {"padded_dim", "hidden", "layers", "latent", "activation", "rvq", "tokens",
                      "mse_includes_padding", "embodiments"});
  const TokenizerConfig d;
  TokenizerConfig c;
  c.padded_dim = f.count(j, "", "padded_dim", d.padded_dim, 1, max_tokenizer_width);
  c.hidden = f.count(j, "", "hidden", d.hidden, 1, max_tokenizer_width);
  c.layers = f.count(j, "", "layers", d.layers, 1, max_tokenizer_layers);
  c.latent = f.count(j, "", "latent", d.latent, 1, max_tokenizer_width);
  c.activation = f.name(j, "", "activation", d.activation);
  f.read_rvq(f.section(j, "", "rvq"), c.rvq);
  c.rvq.dim = c.latent;
  f.read_tokens(f.section(j, "", "tokens"), c);
  if (!f.defaults(j, "", "mse_includes_padding")) c.mse_includes_padding = r.boolean(j, "", "mse_includes_padding");
  static const nlohmann::json no_embodiments = nlohmann::json::array();
  const auto& emb = f.member_or(j, "", "embodiments", no_embodiments);
  if (!emb.is_array()) r.fail("/embodiments", "expected an array, got ", detail::describe_json(emb));
  for (std::size_t i = 0; i < emb.size(); ++i) f.read_embodiment(emb[i], detail::json_child("/embodiments", i), c);
  r.convert("", [&] {
    c.validate(where.c_str());
    return 0;
  });
  return c;
}

inline nlohmann::json to_json(const TokenizerTrainOptions& o) {
  return {{"peak_lr", o.peak_lr},
          {"total_steps", o.total_steps},
          {"warmup_fraction", o.warmup_fraction},
          {"adamw",
           {{"beta1", o.adamw.beta1}, {"beta2", o.adamw.beta2}, {"eps", o.adamw.eps},
            {"weight_decay", o.adamw.weight_decay}}},
          {"decay_biases", o.decay_biases},
          {"max_grad_norm", o.max_grad_norm},
          {"skip_bad_steps", o.skip_bad_steps},
          {"max_value", o.max_value}};
}

namespace detail {

inline constexpr const char* tokenizer_weights_format = "gea.action_tokenizer.v1";
inline constexpr const char* tokenizer_checkpoint_format = "gea.action_tokenizer.train.v1";
inline constexpr const char* tokenizer_self_check_key = "gea.self_check";

/// A training checkpoint's state beyond the weights, read and checked before
/// a tokenizer is built from it.
template <class S>
struct TokenizerTrainState {
  TokenizerTrainOptions options;
  std::int64_t step = 0;
  RngState rng;
  bool optimizers_ready = false;
  std::int64_t adamw_steps[3] = {0, 0, 0};  // encoder, decoder, codebooks
  Vector<S> exp_avg[3], exp_avg_sq[3];
};

struct TokenizerIo {
  template <class Model>
  static void save(const Model& m, const std::string& path) {
    static constexpr const char* where = "gea::TokenizerModel::save()";
    const bool ema = m.config().rvq.update == CodebookUpdate::ema;
    check_savable(m, ema, where);
    SafetensorsWriter w = weights(m, ema, where);
    w.set_metadata("format", tokenizer_weights_format);
    w.save(path);
  }

  template <class S>
  static void save_checkpoint(const ActionTokenizerT<S>& t, const std::string& path) {
    static constexpr const char* where = "gea::ActionTokenizer::save_checkpoint()";
    check_savable(t, true, where);
    SafetensorsWriter w = weights(t, true, where);
    const AdamWT<S>* opts[3] = {&t.opt_encoder_, &t.opt_decoder_, &t.opt_codebooks_};
    nlohmann::json adamw = {{"ready", t.optimizers_ready_}};
    for (int i = 0; i < 3; ++i) {
      if (!t.optimizers_ready_) break;
      adamw[std::string(optimizer_names[i]) + "_steps"] = opts[i]->steps();
      if (opts[i]->size() == 0) continue;
      const std::string p = std::string("train.") + optimizer_names[i];
      // The loader refuses moments that are not finite, or negative second moments.
      if (!opts[i]->first_moment().allFinite() || !opts[i]->second_moment().allFinite() ||
          (opts[i]->second_moment().array() < S(0)).any())
        detail::fail<value_error>(where, ": the AdamW moments of the ", optimizer_names[i],
                                  " hold a non-finite or negative value");
      w.add_vector(p + ".exp_avg", opts[i]->first_moment());
      w.add_vector(p + ".exp_avg_sq", opts[i]->second_moment());
    }
    const RngState rng = t.rng_.state();
    nlohmann::json words = nlohmann::json::array();
    for (std::uint64_t x : rng.words) words.push_back(hex(x));
    const nlohmann::json train = {{"step", t.step_},
                                  {"options", to_json(t.train_)},
                                  {"adamw", adamw},
                                  {"rng", {{"words", words}, {"has_spare", rng.has_spare}, {"spare", rng.spare}}}};
    w.set_metadata("gea.train", json_text(train, where, "gea.train"));
    w.set_metadata("format", tokenizer_checkpoint_format);
    w.save(path);
  }

  /// Everything is validated (config, every tensor's presence, shape and
  /// finiteness) before a model is built, so a bad file yields a gea::error
  /// and no object; the model is built with zero weights, then filled.
  /// With `given`, the caller's config (a plain state_dict; a gea.config in
  /// the file is ignored); without it, gea.config with GEA's defaults for
  /// missing fields. A file without EMA tensors gets a fresh EMA state.
  template <class Model>
  static Model load(const std::string& path, const char* entry, const TokenizerConfig* given,
                    const TokenizerLoadOptions& options, TokenizerLoadReport* report) {
    options.validate();
    return load<Model>(SafetensorsFile::load(path), entry, given, options, report);
  }

  /// load() of a file already read (or parsed from memory); f.path() names it.
  template <class Model>
  static Model load(const SafetensorsFile& f, const char* entry, const TokenizerConfig* given,
                    const TokenizerLoadOptions& options, TokenizerLoadReport* report) {
    options.validate();
    using S = typename Model::Matrix::Scalar;
    const std::string& path = f.path();
    const std::string where = std::string(entry) + ": '" + path + "'";
    const auto format = f.metadata().find("format");
    const bool checkpoint = format != f.metadata().end() && format->second == tokenizer_checkpoint_format;
    if (format != f.metadata().end() && !checkpoint && format->second != tokenizer_weights_format)
      detail::fail<format_error>(where, ": metadata format '", format->second, "' is neither ",
                                 tokenizer_weights_format, " nor ", tokenizer_checkpoint_format);
    TokenizerLoadReport info;
    TokenizerConfig config;
    if (given) {
      info.config_from_file = false;
      config = *given;
      config.rvq.dim = config.latent;
      config.validate(entry);
    } else {
      auto meta = f.metadata().find("gea.config");
      if (meta == f.metadata().end())
        detail::fail<format_error>(where, ": metadata has no 'gea.config' (a plain state_dict loads with "
                                          "load(path, config))");
      const std::string source = "'" + path + "' gea.config";
      config = tokenizer_config_from_json(detail::parse_json(meta->second, entry, source), entry, source,
                                          &info.defaulted);
    }

    // Read every tensor first; build the model only when all are good.
    auto read_mlp = [&](const std::string& prefix, const std::vector<Index>& widths) {
      std::vector<std::pair<RowMatrix<S>, Vector<S>>> layers;
      for (std::size_t l = 0; l + 1 < widths.size(); ++l) {
        const std::string p = prefix + ".layers." + std::to_string(l);
        RowMatrix<S> weight = f.matrix<S>(p + ".weight", widths[l + 1], widths[l]);
        Vector<S> bias = f.vector<S>(p + ".bias", widths[l + 1]);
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
    const std::vector<S> codebooks = f.tensor<S>("rvq.codebooks");
    std::vector<S> counts, sums;
    const bool has_ema = f.contains("rvq.ema_counts") || f.contains("rvq.ema_sums");
    if (has_ema) {
      f.require_shape("rvq.ema_counts", {q, k});
      f.require_shape("rvq.ema_sums", {q, k, d});
      counts = f.tensor<S>("rvq.ema_counts");
      sums = f.tensor<S>("rvq.ema_sums");
    }
    for (const std::vector<S>* v : std::initializer_list<const std::vector<S>*>{&codebooks, &counts, &sums})
      for (S x : *v)
        if (!std::isfinite(x)) detail::fail<format_error>(where, ": the rvq tensors hold a non-finite value");
    for (S c : counts)
      if (c < 0) detail::fail<format_error>(where, ": rvq.ema_counts holds a negative count");
    constexpr bool trains = std::is_same_v<Model, ActionTokenizerT<S>>;
    TokenizerTrainState<S> train;
    if (trains && checkpoint) train = read_train_state<S>(f, where, entry, config);

    Model t(std::move(config), TokenizerZeroInit{});
    for (std::size_t l = 0; l < enc.size(); ++l) {
      t.encoder_.weight(Index(l)) = enc[l].first;
      t.encoder_.bias(Index(l)) = enc[l].second;
    }
    for (std::size_t l = 0; l < dec.size(); ++l) {
      t.decoder_.weight(Index(l)) = dec[l].first;
      t.decoder_.bias(Index(l)) = dec[l].second;
    }
    t.rvq_.codebooks() = Eigen::Map<const Vector<S>>(codebooks.data(), Index(codebooks.size()));
    if (has_ema) {
      t.rvq_.ema_counts() = Eigen::Map<const Vector<S>>(counts.data(), Index(counts.size()));
      t.rvq_.ema_sums() = Eigen::Map<const Vector<S>>(sums.data(), Index(sums.size()));
    } else {
      t.rvq_.ema_counts().setOnes();
      t.rvq_.ema_sums() = t.rvq_.codebooks();
      info.fresh_ema_state = t.config().rvq.update == CodebookUpdate::ema;
    }
    t.rvq_.set_initialized(true);
    if constexpr (trains) {
      if (checkpoint) {
        t.resume(train);
        info.training_state = true;
      }
    }
    if (options.verify_self_check) info.self_checked = verify_self_check<S>(t, f, entry);
    if (report) *report = std::move(info);
    return t;
  }

 private:
  static constexpr const char* optimizer_names[3] = {"encoder", "decoder", "codebooks"};

  static std::string hex(std::uint64_t x) {
    static constexpr char digits[] = "0123456789abcdef";
    std::string out(16, '0');
    for (int i = 15; i >= 0; --i, x >>= 4) out[std::size_t(i)] = digits[x & 15];
    return out;
  }

  // What save() writes must load again: whatever the loader would refuse, or
  // JSON cannot hold, is a value_error here, before anything is written. The
  // embodiments are checked one by one because they are mutable in place
  // (TokenizerModel::embodiments().get(name)), after the registry checked them.
  template <class Model>
  static void check_savable(const Model& m, bool ema, const char* where) {
    using S = typename Model::Matrix::Scalar;
    const TokenizerConfig& c = m.config();
    c.validate(where);
    for (const std::string& key : c.embodiments.names()) {
      const Embodiment& e = c.embodiments.get(key);
      require_utf8(key, where, "embodiment name");
      const std::string name = quote_excerpt(key, '\'');
      if (e.name != key)
        detail::fail<value_error>(where, ": embodiment ", name, " holds the name ", quote_excerpt(e.name, '\''),
                                  " (renamed in place; add it again under the new name)");
      if (e.dim < 1 || e.dim > c.padded_dim || e.normalizer.dim() != e.dim)
        detail::fail<value_error>(where, ": embodiment ", name, " has dim ", e.dim, " and a normaliser of ",
                                  e.normalizer.dim(), " dims; expected both in [1, ", c.padded_dim, "]");
      if (!e.normalizer.first().allFinite() || !e.normalizer.second().allFinite())
        detail::fail<value_error>(where, ": embodiment ", name, "'s normaliser holds a non-finite value");
    }
    const auto finite_mlp = [&](const MlpT<S>& mlp, const char* what) {
      for (Index l = 0; l < mlp.num_layers(); ++l)
        if (!mlp.weight(l).allFinite() || !mlp.bias(l).allFinite())
          detail::fail<value_error>(where, ": ", what, " layer ", l, " holds a non-finite value");
    };
    finite_mlp(m.encoder(), "the encoder");
    finite_mlp(m.decoder(), "the decoder");
    if (!m.rvq().codebooks().allFinite()) detail::fail<value_error>(where, ": the codebooks hold a non-finite value");
    if (ema && (!m.rvq().ema_counts().allFinite() || !m.rvq().ema_sums().allFinite() ||
                (m.rvq().ema_counts().array() < S(0)).any()))
      detail::fail<value_error>(where, ": the EMA state holds a non-finite value or a negative count");
  }

  // The tensors and gea.config of save(); the EMA state when `ema`.
  template <class Model>
  static SafetensorsWriter weights(const Model& m, bool ema, const char* where) {
    using S = typename Model::Matrix::Scalar;
    const TokenizerConfig& config = m.config();
    SafetensorsWriter w;
    add_mlp(w, "encoder", m.encoder());
    add_mlp(w, "decoder", m.decoder());
    const Index q = config.rvq.levels, k = config.rvq.codebook_size, d = config.rvq.dim;
    w.add_tensor<S>("rvq.codebooks", {q, k, d}, m.rvq().codebooks().data());
    if (ema) {
      w.add_tensor<S>("rvq.ema_counts", {q, k}, m.rvq().ema_counts().data());
      w.add_tensor<S>("rvq.ema_sums", {q, k, d}, m.rvq().ema_sums().data());
    }
    w.set_metadata("gea.config", json_text(to_json(config), where, "gea.config"));
    if (m.rvq().initialized() && !config.embodiments.names().empty())
      w.set_metadata(tokenizer_self_check_key, json_text(self_check<S>(m), where, tokenizer_self_check_key));
    return w;
  }

  static constexpr std::size_t self_check_embodiments = 4;
  static constexpr double self_check_tolerance = 1e-4;  // decoded values, relative to max(1, |stored|)
  static constexpr double self_check_tie = 1e-4;        // squared distances, relative to the magnitudes compared

  // The self-check's actions of `e`: the normaliser's inverse of fixed points
  // in normalised units, so that every normaliser gives actions in its range.
  template <class S>
  static RowMatrix<S> self_check_actions(const Embodiment& e) {
    RowMatrix<S> u(4, e.dim);
    for (Index j = 0; j < e.dim; ++j) {
      u(0, j) = S(0);
      u(1, j) = S(-1);
      u(2, j) = S(1);
      u(3, j) = S(j % 2 ? -0.5 : 0.5);
    }
    return e.normalizer.denormalize(u);
  }

  template <class M>
  static nlohmann::json rows_json(const M& m) {
    nlohmann::json rows = nlohmann::json::array();
    for (Index i = 0; i < m.rows(); ++i) {
      nlohmann::json row = nlohmann::json::array();
      for (Index j = 0; j < m.cols(); ++j) row.push_back(m(i, j));
      rows.push_back(std::move(row));
    }
    return rows;
  }

  // gea.self_check, computed by the model being saved.
  template <class S>
  static nlohmann::json self_check(const TokenizerModelT<S>& m) {
    nlohmann::json embodiments = nlohmann::json::array();
    for (const auto& name : m.embodiments().names()) {
      if (embodiments.size() == self_check_embodiments) break;
      const RowMatrix<S> actions = self_check_actions<S>(m.embodiments().get(name));
      const IndexMatrix ids = m.encode(actions, name);
      embodiments.push_back({{"name", name},
                             {"actions", rows_json(actions)},
                             {"ids", rows_json(ids)},
                             {"decoded", rows_json(m.decode(ids, name))}});
    }
    return {{"version", 1}, {"embodiments", std::move(embodiments)}};
  }

  // The array of `rows` (any count when -1) arrays of `cols` values at obj[key],
  // each read by `value(json, path)`.
  template <class M, class Read>
  static M read_rows(const JsonReader& r, const nlohmann::json& obj, const std::string& path, const char* key,
                     Index rows, Index cols, Read value) {
    const nlohmann::json& v = r.member(obj, path, key);
    const std::string p = json_child(path, key);
    if (!v.is_array() || v.empty() || (rows >= 0 && Index(v.size()) != rows))
      r.fail(p, "expected ", rows >= 0 ? std::to_string(rows) : std::string("one or more"), " rows, got ",
             describe_json(v));
    M out(Index(v.size()), cols);
    for (std::size_t i = 0; i < v.size(); ++i) {
      const std::string pi = json_child(p, i);
      if (!v[i].is_array() || Index(v[i].size()) != cols)
        r.fail(pi, "expected a row of ", cols, " values, got ", describe_json(v[i]));
      for (Index j = 0; j < cols; ++j)
        out(Index(i), j) = typename M::Scalar(value(v[i][std::size_t(j)], json_child(pi, std::size_t(j))));
    }
    return out;
  }

  // Verifies the file's gea.self_check against the loaded model; false when
  // the file has none. A malformed key and a failed example are format_errors.
  template <class S>
  static bool verify_self_check(const TokenizerModelT<S>& t, const SafetensorsFile& f, const char* entry) {
    const auto meta = f.metadata().find(tokenizer_self_check_key);
    if (meta == f.metadata().end()) return false;
    const std::string source = "'" + f.path() + "' " + tokenizer_self_check_key;
    const nlohmann::json j = parse_json(meta->second, entry, source);
    const JsonReader r(entry, source);
    r.only_keys(j, "", {"version", "embodiments"});
    r.integer(j, "", "version", 1, 1);
    const auto& embodiments = r.member(j, "", "embodiments");
    if (!embodiments.is_array()) r.fail("/embodiments", "expected an array, got ", describe_json(embodiments));
    const auto number = [&](const nlohmann::json& v, const std::string& p) { return r.number_value(v, p); };
    const auto id = [&](const nlohmann::json& v, const std::string& p) {
      return r.integer_value(v, p, 0, std::numeric_limits<std::int32_t>::max());
    };
    for (std::size_t i = 0; i < embodiments.size(); ++i) {
      const nlohmann::json& ej = embodiments[i];
      const std::string p = json_child("/embodiments", i);
      r.only_keys(ej, p, {"name", "actions", "ids", "decoded"});
      const std::string name = r.string(ej, p, "name");
      if (!t.embodiments().contains(name))
        r.fail(json_child(p, "name"), "embodiment '", name, "' is not in the config");
      const Embodiment& e = t.embodiments().get(name);
      const auto actions = read_rows<RowMatrix<S>>(r, ej, p, "actions", -1, e.dim, number);
      const auto ids = read_rows<IndexMatrix>(r, ej, p, "ids", actions.rows(), t.config().rvq.levels, id);
      const auto decoded = read_rows<RowMatrix<S>>(r, ej, p, "decoded", actions.rows(), e.dim, number);
      const auto codes = r.convert(json_child(p, "ids"), [&] { return t.token_map().to_codes(ids); });
      const auto fail = [&](Index row, auto&&... what) {
        detail::fail<format_error>(entry, ": '", f.path(), "' self-check failed for embodiment '", name,
                                   "', example ", row, ": ", what...,
                                   "; the weights may be transposed or misordered");
      };
      const IndexMatrix got = t.encode(actions, name);
      for (Index row = 0; row < actions.rows(); ++row)
        if (got.row(row) != ids.row(row))
          check_tie(t, e, actions.row(row), codes.row(row), got.row(row), ids.row(row),
                    [&](auto&&... what) { fail(row, what...); });
      const RowMatrix<S> out = t.decode_codes(codes, name);
      for (Index row = 0; row < actions.rows(); ++row) {
        double worst = 0;
        for (Index c = 0; c < e.dim; ++c)
          worst = std::max(worst, std::abs(double(out(row, c)) - double(decoded(row, c))) /
                                      std::max(1.0, std::abs(double(decoded(row, c)))));
        if (!(worst <= self_check_tolerance))
          fail(row, "decoded action differs by ", worst, " (tolerance 1e-4)");
      }
    }
    return true;
  }

  // An example whose ids differ from the stored ones passes only at a tie:
  // walking the stored codes level by level, each must be as near the
  // residual as the nearest code up to float rounding of the distances.
  template <class S, class Row, class CodeRow, class IdRow, class Fail>
  static void check_tie(const TokenizerModelT<S>& t, const Embodiment& e, const Row& action, const CodeRow& codes,
                        const IdRow& got, const IdRow& stored, Fail fail) {
    const TokenizerConfig& c = t.config();
    RowMatrix<S> x = RowMatrix<S>::Zero(1, c.padded_dim);
    x.leftCols(e.dim) = e.normalizer.normalize(action);
    RowMatrix<S> residual = t.encoder().predict(x);
    const Index k = c.rvq.codebook_size, d = c.rvq.dim;
    for (Index level = 0; level < c.rvq.levels; ++level) {
      const Eigen::Map<const RowMatrix<S>> book(t.rvq().codebooks().data() + level * k * d, k, d);
      const Vector<S> dist = (book.rowwise() - residual.row(0)).rowwise().squaredNorm();
      const S nearest = dist.minCoeff();
      const Index code = codes(0, level);
      const double scale = double(residual.squaredNorm()) + double(book.row(code).squaredNorm());
      if (double(dist(code)) - double(nearest) > self_check_tie * scale)
        fail("token ", level, " is ", got(0, level), ", expected ", stored(0, level), " (squared distance ",
             double(nearest), " against ", double(dist(code)), " for the stored code; tie tolerance 1e-4)");
      residual.row(0) -= book.row(code);
    }
  }

  // gea.train and the AdamW moments of a training checkpoint, every value
  // checked (a missing or misshapen tensor, a bad field: format_error).
  template <class S>
  static TokenizerTrainState<S> read_train_state(const SafetensorsFile& f, const std::string& where,
                                                 const char* entry, const TokenizerConfig& config) {
    TokenizerTrainState<S> st;
    const auto meta = f.metadata().find("gea.train");
    if (meta == f.metadata().end())
      detail::fail<format_error>(where, ": a ", tokenizer_checkpoint_format, " file needs the metadata 'gea.train'");
    const std::string source = "'" + f.path() + "' gea.train";
    const nlohmann::json j = parse_json(meta->second, entry, source);
    const JsonReader r(entry, source);
    r.only_keys(j, "", {"step", "options", "adamw", "rng"});
    st.step = r.integer(j, "", "step", 0);
    st.options = read_train_options(r, r.member(j, "", "options"));

    const auto& rng = r.member(j, "", "rng");
    r.only_keys(rng, "/rng", {"words", "has_spare", "spare"});
    const auto& words = r.member(rng, "/rng", "words");
    if (!words.is_array() || words.size() != 4) r.fail("/rng/words", "expected 4 hex strings, got ", describe_json(words));
    for (std::size_t i = 0; i < 4; ++i) {
      const std::string w = r.string_value(words[i], json_child("/rng/words", i));
      if (w.size() != 16 || w.find_first_not_of("0123456789abcdef") != std::string::npos)
        r.fail(json_child("/rng/words", i), "expected 16 lower-case hex digits, got '", w, "'");
      st.rng.words[i] = std::stoull(w, nullptr, 16);
    }
    st.rng.has_spare = r.boolean(rng, "/rng", "has_spare");
    st.rng.spare = r.number(rng, "/rng", "spare");
    r.convert("/rng", [&] {
      Rng().set_state(st.rng);
      return 0;
    });

    const auto& adamw = r.member(j, "", "adamw");
    st.optimizers_ready = r.boolean(adamw, "/adamw", "ready");
    if (!st.optimizers_ready) {
      r.only_keys(adamw, "/adamw", {"ready"});
      return st;
    }
    r.only_keys(adamw, "/adamw", {"ready", "encoder_steps", "decoder_steps", "codebooks_steps"});
    const Index sizes[3] = {mlp_parameters(config.encoder_widths()), mlp_parameters(config.decoder_widths()),
                            config.rvq.update == CodebookUpdate::gradient
                                ? config.rvq.levels * config.rvq.codebook_size * config.rvq.dim
                                : 0};
    for (int i = 0; i < 3; ++i) {
      st.adamw_steps[i] = r.integer(adamw, "/adamw", (std::string(optimizer_names[i]) + "_steps").c_str(), 0);
      const std::string p = std::string("train.") + optimizer_names[i];
      if (sizes[i] == 0) {
        if (f.contains(p + ".exp_avg") || f.contains(p + ".exp_avg_sq"))
          detail::fail<format_error>(where, ": tensor '", p, ".exp_avg' belongs to gradient codebooks, but the "
                                            "config's codebooks learn by EMA");
        continue;
      }
      st.exp_avg[i] = f.vector<S>(p + ".exp_avg", sizes[i]);
      st.exp_avg_sq[i] = f.vector<S>(p + ".exp_avg_sq", sizes[i]);
      if (!st.exp_avg[i].allFinite() || !st.exp_avg_sq[i].allFinite())
        detail::fail<format_error>(where, ": tensor '", p, ".exp_avg' or '", p, ".exp_avg_sq' holds a non-finite value");
      if ((st.exp_avg_sq[i].array() < S(0)).any())
        detail::fail<format_error>(where, ": tensor '", p, ".exp_avg_sq' holds a negative value");
    }
    return st;
  }

  static TokenizerTrainOptions read_train_options(const JsonReader& r, const nlohmann::json& o) {
    r.only_keys(o, "/options", {"peak_lr", "total_steps", "warmup_fraction", "adamw", "decay_biases",
                                "max_grad_norm", "skip_bad_steps", "max_value"});
    TokenizerTrainOptions t;
    t.peak_lr = r.number(o, "/options", "peak_lr");
    t.total_steps = r.integer(o, "/options", "total_steps", 1);
    t.warmup_fraction = r.number(o, "/options", "warmup_fraction");
    const auto& a = r.member(o, "/options", "adamw");
    r.only_keys(a, "/options/adamw", {"beta1", "beta2", "eps", "weight_decay"});
    t.adamw.beta1 = r.number(a, "/options/adamw", "beta1");
    t.adamw.beta2 = r.number(a, "/options/adamw", "beta2");
    t.adamw.eps = r.number(a, "/options/adamw", "eps");
    t.adamw.weight_decay = r.number(a, "/options/adamw", "weight_decay");
    t.decay_biases = r.boolean(o, "/options", "decay_biases");
    t.max_grad_norm = r.number(o, "/options", "max_grad_norm");
    t.skip_bad_steps = r.boolean(o, "/options", "skip_bad_steps");
    t.max_value = r.number(o, "/options", "max_value");
    r.convert("/options", [&] {
      t.validate();
      return 0;
    });
    return t;
  }

  static Index mlp_parameters(const std::vector<Index>& widths) {
    Index n = 0;
    for (std::size_t l = 0; l + 1 < widths.size(); ++l) n += widths[l + 1] * widths[l] + widths[l + 1];
    return n;
  }

  template <class S>
  static void add_mlp(SafetensorsWriter& w, const std::string& prefix, const MlpT<S>& mlp) {
    for (Index l = 0; l < mlp.num_layers(); ++l) {
      const std::string p = prefix + ".layers." + std::to_string(l);
      w.add(p + ".weight", mlp.weight(l));
      w.add_vector(p + ".bias", mlp.bias(l));
    }
  }
};

}  // namespace detail

}  // namespace gea
