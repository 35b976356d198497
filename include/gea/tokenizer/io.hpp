// gea/tokenizer/io.hpp: the action tokenizer's checkpoints and its config as
// JSON; the only tokenizer header that includes nlohmann/json (through
// safetensors.hpp). Include it (or gea/tokenizer.hpp) to call save() and load().
//
// The checkpoint is a safetensors file with tensors encoder.layers.{i}.weight
// [out, in], encoder.layers.{i}.bias [out], decoder.layers.{i}.*,
// rvq.codebooks [Q, K, D], optionally rvq.ema_counts [Q, K] and rvq.ema_sums
// [Q, K, D], and the config JSON in the metadata key "gea.config". A PyTorch
// module whose state_dict has these names saves a file gea loads unchanged.
#pragma once

#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/mlp.hpp"
#include "gea/safetensors.hpp"
#include "gea/tokenizer/config.hpp"
#include "gea/tokenizer/model.hpp"

namespace gea {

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
inline TokenizerConfig tokenizer_config_from_json(const nlohmann::json& j, const std::string& where) {
  const detail::TokenizerJsonReader r(where);
  TokenizerConfig c;
  c.padded_dim = r.integer(j, "padded_dim", "");
  c.hidden = r.integer(j, "hidden", "");
  c.layers = r.integer(j, "layers", "");
  c.latent = r.integer(j, "latent", "");
  c.activation = r.convert("/activation", [&] { return activation_from_string(r.string(j, "activation", "")); });
  const auto& q = r.at(j, "rvq", "");
  c.rvq.levels = r.integer(q, "levels", "/rvq");
  c.rvq.codebook_size = r.integer(q, "codebook_size", "/rvq");
  c.rvq.dim = c.latent;
  c.rvq.beta = r.number(q, "beta", "/rvq");
  c.rvq.update = r.convert("/rvq/update", [&] { return codebook_update_from_string(r.string(q, "update", "/rvq")); });
  c.rvq.ema_decay = r.number(q, "ema_decay", "/rvq");
  c.rvq.ema_eps = r.number(q, "ema_eps", "/rvq");
  c.rvq.dead_code_threshold = r.number(q, "dead_code_threshold", "/rvq");
  c.rvq.init = r.convert("/rvq/init", [&] { return codebook_init_from_string(r.string(q, "init", "/rvq")); });
  c.rvq.kmeans_iters = r.integer(q, "kmeans_iters", "/rvq");
  const auto& t = r.at(j, "tokens", "");
  const Index offset = r.integer(t, "offset", "/tokens");
  if (offset < 0 || offset > INT32_MAX) r.fail("/tokens/offset", "must be in [0, 2^31)");
  c.token_offset = std::int32_t(offset);
  c.token_layout = r.convert("/tokens/layout", [&] { return token_layout_from_string(r.string(t, "layout", "/tokens")); });
  c.mse_includes_padding = r.boolean(j, "mse_includes_padding", "");
  const auto& emb = r.at(j, "embodiments", "");
  if (!emb.is_array()) r.fail("/embodiments", "must be an array");
  for (std::size_t i = 0; i < emb.size(); ++i) {
    const std::string p = "/embodiments/" + std::to_string(i);
    const auto& e = emb[i];
    const std::string name = r.string(e, "name", p);
    const Index dim = r.integer(e, "dim", p);
    const auto& nj = r.at(e, "normalizer", p);
    const std::string np = p + "/normalizer";
    Normalizer norm = r.convert(np, [&] {
      const NormKind kind = norm_kind_from_string(r.string(nj, "kind", np));
      if (kind == NormKind::min_max)
        return Normalizer::min_max(r.numbers(nj, "low", np), r.numbers(nj, "high", np),
                                   out_of_range_from_string(r.string(nj, "out_of_range", np)));
      if (kind == NormKind::mean_std) return Normalizer::mean_std(r.numbers(nj, "mean", np), r.numbers(nj, "std", np));
      return Normalizer::none(dim);
    });
    if (norm.dim() != dim) r.fail(np, "has " + std::to_string(norm.dim()) + " dims, expected " + std::to_string(dim));
    const auto& pass = r.at(nj, "passthrough", np);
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
  template <class Model>
  static Model load(const std::string& path, const char* entry) {
    using S = typename Model::Matrix::Scalar;
    const std::string where = std::string(entry) + ": '" + path + "'";
    const SafetensorsFile f = SafetensorsFile::load(path);
    auto meta = f.metadata().find("gea.config");
    if (meta == f.metadata().end())
      detail::fail<format_error>(where, ": metadata has no 'gea.config'");
    nlohmann::json j;
    try {
      j = nlohmann::json::parse(meta->second);
    } catch (const nlohmann::json::exception& e) {
      detail::fail<format_error>(where, ": gea.config is not valid JSON: ", e.what());
    }
    TokenizerConfig config = tokenizer_config_from_json(j, where + ": gea.config");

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
    }
    t.rvq_.set_initialized(true);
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
