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
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "gea/detail/json_reader.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/mlp.hpp"
#include "gea/safetensors.hpp"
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
/// document `source` and the JSON pointer of the value.
inline TokenizerConfig tokenizer_config_from_json(const nlohmann::json& j, const std::string& where,
                                                  const std::string& source = "") {
  const detail::JsonReader r(where, source);
  using detail::json_child;
  r.only_keys(j, "", {"padded_dim", "hidden", "layers", "latent", "activation", "rvq", "tokens",
                      "mse_includes_padding", "embodiments"});
  constexpr std::int64_t index_max = std::numeric_limits<std::int32_t>::max();
  TokenizerConfig c;
  c.padded_dim = Index(r.integer(j, "", "padded_dim", 1, index_max));
  c.hidden = Index(r.integer(j, "", "hidden", 1, index_max));
  c.layers = Index(r.integer(j, "", "layers", 1, index_max));
  c.latent = Index(r.integer(j, "", "latent", 1, index_max));
  c.activation = r.convert("/activation", [&] { return activation_from_string(r.string(j, "", "activation")); });
  const auto& q = r.member(j, "", "rvq");
  r.only_keys(q, "/rvq", {"levels", "codebook_size", "beta", "update", "ema_decay", "ema_eps",
                          "dead_code_threshold", "init", "kmeans_iters"});
  c.rvq.levels = Index(r.integer(q, "/rvq", "levels", 1, index_max));
  c.rvq.codebook_size = Index(r.integer(q, "/rvq", "codebook_size", 1, index_max));
  c.rvq.dim = c.latent;
  c.rvq.beta = r.number(q, "/rvq", "beta");
  c.rvq.update = r.convert("/rvq/update", [&] { return codebook_update_from_string(r.string(q, "/rvq", "update")); });
  c.rvq.ema_decay = r.number(q, "/rvq", "ema_decay");
  c.rvq.ema_eps = r.number(q, "/rvq", "ema_eps");
  c.rvq.dead_code_threshold = r.number(q, "/rvq", "dead_code_threshold");
  c.rvq.init = r.convert("/rvq/init", [&] { return codebook_init_from_string(r.string(q, "/rvq", "init")); });
  c.rvq.kmeans_iters = Index(r.integer(q, "/rvq", "kmeans_iters", 0, index_max));
  const auto& t = r.member(j, "", "tokens");
  r.only_keys(t, "/tokens", {"offset", "layout"});
  c.token_offset = std::int32_t(r.integer(t, "/tokens", "offset", 0, index_max));
  c.token_layout = r.convert("/tokens/layout", [&] { return token_layout_from_string(r.string(t, "/tokens", "layout")); });
  c.mse_includes_padding = r.boolean(j, "", "mse_includes_padding");
  const auto& emb = r.member(j, "", "embodiments");
  if (!emb.is_array()) r.fail("/embodiments", "expected an array, got ", detail::describe_json(emb));
  for (std::size_t i = 0; i < emb.size(); ++i) {
    const std::string p = json_child("/embodiments", i);
    const auto& e = emb[i];
    r.only_keys(e, p, {"name", "dim", "normalizer"});
    const std::string name = r.string(e, p, "name");
    const Index dim = Index(r.integer(e, p, "dim", 1, index_max));
    const auto& nj = r.member(e, p, "normalizer");
    const std::string np = json_child(p, "normalizer");
    const NormKind kind = r.convert(json_child(np, "kind"), [&] { return norm_kind_from_string(r.string(nj, np, "kind")); });
    if (kind == NormKind::min_max)
      r.only_keys(nj, np, {"kind", "low", "high", "out_of_range", "passthrough"});
    else if (kind == NormKind::mean_std)
      r.only_keys(nj, np, {"kind", "mean", "std", "passthrough"});
    else
      r.only_keys(nj, np, {"kind", "passthrough"});
    Normalizer norm = r.convert(np, [&] {
      if (kind == NormKind::min_max)
        return Normalizer::min_max(r.numbers(nj, np, "low"), r.numbers(nj, np, "high"),
                                   out_of_range_from_string(r.string(nj, np, "out_of_range")));
      if (kind == NormKind::mean_std) return Normalizer::mean_std(r.numbers(nj, np, "mean"), r.numbers(nj, np, "std"));
      return Normalizer::none(dim);
    });
    if (norm.dim() != dim) r.fail(np, "has ", norm.dim(), " dims, expected ", dim);
    const auto& pass = r.member(nj, np, "passthrough");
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
  template <class Model>
  static Model load(const std::string& path, const char* entry) {
    using S = typename Model::Matrix::Scalar;
    const std::string where = std::string(entry) + ": '" + path + "'";
    const SafetensorsFile f = SafetensorsFile::load(path);
    auto meta = f.metadata().find("gea.config");
    if (meta == f.metadata().end())
      detail::fail<format_error>(where, ": metadata has no 'gea.config'");
    const std::string source = "'" + path + "' gea.config";
    TokenizerConfig config = tokenizer_config_from_json(detail::parse_json(meta->second, entry, source), entry, source);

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
