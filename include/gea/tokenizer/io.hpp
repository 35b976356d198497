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
#pragma once

#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "gea/detail/json_reader.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/nn/mlp.hpp"
#include "gea/io/safetensors.hpp"
#include "gea/tokenizer/config.hpp"
#include "gea/tokenizer/model.hpp"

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
  using detail::json_child;
  r.only_keys(j, "", {"padded_dim", "hidden", "layers", "latent", "activation", "rvq", "tokens",
                      "mse_includes_padding", "embodiments"});
  constexpr std::int64_t index_max = std::numeric_limits<std::int32_t>::max();
  const TokenizerConfig gea_default;
  static const nlohmann::json no_fields = nlohmann::json::object();
  // Whether obj lacks `key` and may take its default (recorded).
  const auto defaults = [&](const nlohmann::json& obj, const std::string& path, const char* key) {
    if (!defaulted || !obj.is_object() || obj.contains(key)) return false;
    defaulted->push_back(json_child(path, key));
    return true;
  };
  // A sub-object, or no fields (each then defaulted one by one) when it is missing.
  const auto section = [&](const nlohmann::json& obj, const std::string& path, const char* key) -> const nlohmann::json& {
    if (defaulted && obj.is_object() && !obj.contains(key)) return no_fields;
    return r.member(obj, path, key);
  };
  // An integer in [lo, hi]; the sizes are bounded by gea's limits here, so that
  // nothing below is sized by a hostile value before validate() runs.
  const auto count = [&](const nlohmann::json& obj, const std::string& path, const char* key, Index fallback,
                         std::int64_t lo, std::int64_t hi) {
    return defaults(obj, path, key) ? fallback : Index(r.integer(obj, path, key, lo, hi));
  };
  const auto real = [&](const nlohmann::json& obj, const std::string& path, const char* key, double fallback) {
    return defaults(obj, path, key) ? fallback : r.number(obj, path, key);
  };
  TokenizerConfig c;
  c.padded_dim = count(j, "", "padded_dim", gea_default.padded_dim, 1, max_tokenizer_width);
  c.hidden = count(j, "", "hidden", gea_default.hidden, 1, max_tokenizer_width);
  c.layers = count(j, "", "layers", gea_default.layers, 1, max_tokenizer_layers);
  c.latent = count(j, "", "latent", gea_default.latent, 1, max_tokenizer_width);
  if (!defaults(j, "", "activation"))
    c.activation = r.convert("/activation", [&] { return from_string<Activation>(r.string(j, "", "activation")); });
  const auto& q = section(j, "", "rvq");
  r.only_keys(q, "/rvq", {"levels", "codebook_size", "beta", "update", "ema_decay", "ema_eps",
                          "dead_code_threshold", "init", "kmeans_iters"});
  const RvqOptions& dq = gea_default.rvq;
  c.rvq.levels = count(q, "/rvq", "levels", dq.levels, 1, max_codebook_levels);
  c.rvq.codebook_size = count(q, "/rvq", "codebook_size", dq.codebook_size, 1, max_codebook_size);
  c.rvq.dim = c.latent;
  c.rvq.beta = real(q, "/rvq", "beta", dq.beta);
  if (!defaults(q, "/rvq", "update"))
    c.rvq.update = r.convert("/rvq/update", [&] { return from_string<CodebookUpdate>(r.string(q, "/rvq", "update")); });
  c.rvq.ema_decay = real(q, "/rvq", "ema_decay", dq.ema_decay);
  c.rvq.ema_eps = real(q, "/rvq", "ema_eps", dq.ema_eps);
  c.rvq.dead_code_threshold = real(q, "/rvq", "dead_code_threshold", dq.dead_code_threshold);
  if (!defaults(q, "/rvq", "init"))
    c.rvq.init = r.convert("/rvq/init", [&] { return from_string<CodebookInit>(r.string(q, "/rvq", "init")); });
  c.rvq.kmeans_iters = count(q, "/rvq", "kmeans_iters", dq.kmeans_iters, 0, index_max);
  const auto& t = section(j, "", "tokens");
  r.only_keys(t, "/tokens", {"offset", "layout"});
  c.token_offset = std::int32_t(count(t, "/tokens", "offset", gea_default.token_offset, 0, index_max));
  if (!defaults(t, "/tokens", "layout"))
    c.token_layout = r.convert("/tokens/layout", [&] { return from_string<TokenLayout>(r.string(t, "/tokens", "layout")); });
  if (!defaults(j, "", "mse_includes_padding")) c.mse_includes_padding = r.boolean(j, "", "mse_includes_padding");
  static const nlohmann::json no_embodiments = nlohmann::json::array();
  const auto& emb = defaults(j, "", "embodiments") ? no_embodiments : r.member(j, "", "embodiments");
  if (!emb.is_array()) r.fail("/embodiments", "expected an array, got ", detail::describe_json(emb));
  for (std::size_t i = 0; i < emb.size(); ++i) {
    const std::string p = json_child("/embodiments", i);
    const auto& e = emb[i];
    r.only_keys(e, p, {"name", "dim", "normalizer"});
    const std::string name = r.string(e, p, "name");
    const Index dim = Index(r.integer(e, p, "dim", 1, c.padded_dim));  // before a normaliser is sized by it
    static const nlohmann::json no_normalizer = {{"kind", "none"}, {"passthrough", nlohmann::json::array()}};
    const auto& nj = defaults(e, p, "normalizer") ? no_normalizer : r.member(e, p, "normalizer");
    const std::string np = json_child(p, "normalizer");
    const NormKind kind = r.convert(json_child(np, "kind"), [&] { return from_string<NormKind>(r.string(nj, np, "kind")); });
    if (kind == NormKind::min_max)
      r.only_keys(nj, np, {"kind", "low", "high", "out_of_range", "passthrough"});
    else if (kind == NormKind::mean_std)
      r.only_keys(nj, np, {"kind", "mean", "std", "passthrough"});
    else
      r.only_keys(nj, np, {"kind", "passthrough"});
    Normalizer norm = r.convert(np, [&] {
      if (kind == NormKind::min_max)
        return Normalizer::min_max(r.numbers(nj, np, "low"), r.numbers(nj, np, "high"),
                                   defaults(nj, np, "out_of_range")
                                       ? OutOfRange::clip
                                       : from_string<OutOfRange>(r.string(nj, np, "out_of_range")));
      if (kind == NormKind::mean_std) return Normalizer::mean_std(r.numbers(nj, np, "mean"), r.numbers(nj, np, "std"));
      return Normalizer::none(dim);
    });
    if (norm.dim() != dim) r.fail(np, "has ", norm.dim(), " dims, expected ", dim);
    static const nlohmann::json no_passthrough = nlohmann::json::array();
    const auto& pass = defaults(nj, np, "passthrough") ? no_passthrough : r.member(nj, np, "passthrough");
    const std::string pp = json_child(np, "passthrough");
    if (!pass.is_array()) r.fail(pp, "expected an array of dims, got ", detail::describe_json(pass));
    for (std::size_t k = 0; k < pass.size(); ++k)
      norm.set_passthrough(Index(r.integer_value(pass[k], json_child(pp, k), 0, std::int64_t(dim) - 1)));
    if (c.embodiments.contains(name)) r.fail(json_child(p, "name"), "'", name, "' appears twice");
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

namespace detail {

struct TokenizerIo {
  template <class Model>
  static void save(const Model& m, const std::string& path, bool with_ema_state) {
    using S = typename Model::Matrix::Scalar;
    const TokenizerConfig& config = m.config();
    SafetensorsWriter w;
    add_mlp(w, "encoder", m.encoder());
    add_mlp(w, "decoder", m.decoder());
    const Index q = config.rvq.levels, k = config.rvq.codebook_size, d = config.rvq.dim;
    w.add_tensor<S>("rvq.codebooks", {q, k, d}, m.rvq().codebooks().data());
    if (with_ema_state && config.rvq.update == CodebookUpdate::ema) {
      w.add_tensor<S>("rvq.ema_counts", {q, k}, m.rvq().ema_counts().data());
      w.add_tensor<S>("rvq.ema_sums", {q, k, d}, m.rvq().ema_sums().data());
    }
    w.set_metadata("gea.config", to_json(config).dump());
    w.set_metadata("format", "gea.action_tokenizer.v1");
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
                    TokenizerLoadReport* report) {
    return load<Model>(SafetensorsFile::load(path), entry, given, report);
  }

  /// load() of a file already read (or parsed from memory); f.path() names it.
  template <class Model>
  static Model load(const SafetensorsFile& f, const char* entry, const TokenizerConfig* given,
                    TokenizerLoadReport* report) {
    using S = typename Model::Matrix::Scalar;
    const std::string& path = f.path();
    const std::string where = std::string(entry) + ": '" + path + "'";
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
    if (report) *report = std::move(info);
    return t;
  }

 private:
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
