// gea/tokenizer/config.hpp: TokenizerConfig, everything that fixes the action
// tokenizer's shape and behaviour, without JSON (gea/tokenizer/io.hpp reads
// and writes it).
//
// TokenizerConfig{} is GEA's tokenizer (docs/paper.md, "Action tokenizer"):
// actions zero-padded to 21 dims, MLP encoder {21, 4096, 4096, 4096, 1024},
// 2 codebooks x 512 codes of dim 1024, commitment weight 1.0, token ids from
// 30000, MLP decoder {1024, 4096, 4096, 4096, 21}. The activation (relu), the
// normalisers and the codebook learning are gea's choices.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "gea/error.hpp"
#include "gea/limits.hpp"
#include "gea/matrix.hpp"
#include "gea/nn/mlp.hpp"
#include "gea/rvq/options.hpp"
#include "gea/tokenizer/action.hpp"
#include "gea/tokenizer/tokens.hpp"

namespace gea {

/// Everything that fixes the tokenizer's shape and behaviour. The defaults are
/// GEA's sizes; the activation is not given in the paper (relu here).
struct TokenizerConfig {
  Index padded_dim = gea_padded_dim;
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

  /// Values in the encoder, decoder and codebooks, in 64 bits (call after
  /// the sizes are checked against the limits, which keep it from overflowing).
  std::int64_t parameter_count() const {
    std::int64_t n = 0;
    for (const auto& w : {encoder_widths(), decoder_widths()})
      for (std::size_t l = 0; l + 1 < w.size(); ++l) n += std::int64_t(w[l + 1]) * (std::int64_t(w[l]) + 1);
    return n + std::int64_t(rvq.levels) * std::int64_t(rvq.codebook_size) * std::int64_t(latent);
  }

  void validate(const char* where) const {
    detail::require_size(where, "padded_dim", padded_dim, max_tokenizer_width, "max_tokenizer_width");
    detail::require_size(where, "hidden", hidden, max_tokenizer_width, "max_tokenizer_width");
    detail::require_size(where, "layers", layers, max_tokenizer_layers, "max_tokenizer_layers");
    detail::require_size(where, "latent", latent, max_tokenizer_width, "max_tokenizer_width");
    if (rvq.dim != latent)
      detail::fail<value_error>(where, ": rvq.dim (", rvq.dim, ") must equal latent (", latent, ")");
    rvq.validate();
    const std::int64_t params = parameter_count();
    if (params > max_tokenizer_parameters)
      detail::fail<value_error>(where, ": the sizes make ", params, " parameters, more than ",
                                max_tokenizer_parameters, " (gea::max_tokenizer_parameters)");
    if (token_offset < 0) detail::fail<value_error>(where, ": tokens.offset must be >= 0, got ", token_offset);
    const std::int64_t ids = std::int64_t(rvq.codebook_size) *
                             (token_layout == TokenLayout::per_level ? std::int64_t(rvq.levels) : 1);
    if (std::int64_t(token_offset) + ids > INT32_MAX)
      detail::fail<value_error>(where, ": token ids run past int32: offset ", token_offset, " + ", ids, " ids");
    token_map().validate(where);
    for (const auto& name : embodiments.names())
      if (embodiments.get(name).dim > padded_dim)
        detail::fail<value_error>(where, ": embodiment '", name, "' has dim ", embodiments.get(name).dim,
                                  ", more than padded_dim ", padded_dim);
  }
};

/// How a tokenizer load() reads a file.
struct TokenizerLoadOptions {
  /// Verify the examples of the metadata key gea.self_check, when the file
  /// has one (gea/tokenizer/io.hpp).
  bool verify_self_check = true;

  /// Every field is a flag, so any value is valid; kept so that every options
  /// struct has one.
  void validate() const {}
};

/// What a tokenizer load() took from elsewhere than the file, and what it checked.
struct TokenizerLoadReport {
  bool config_from_file = true;        ///< false: the caller's config (a plain state_dict)
  std::vector<std::string> defaulted;  ///< gea.config fields (JSON pointers) missing from the file, given GEA's defaults
  bool fresh_ema_state = false;        ///< no EMA tensors: counts 1, sums = codes
  /// The file is a training checkpoint (ActionTokenizer::save_checkpoint()),
  /// and ActionTokenizer::load() resumed its step, optimisers and random state.
  bool training_state = false;
  /// The file's gea.self_check examples were verified (and passed).
  bool self_checked = false;

  /// One line for a log, e.g. "config from the file; GEA's defaults for /rvq/beta; fresh EMA state (...)".
  std::string summary() const {
    std::string out = config_from_file ? "config from the file" : "config given by the caller";
    if (!defaulted.empty()) {
      out += "; GEA's defaults for";
      for (std::size_t i = 0; i < defaulted.size(); ++i) out += (i ? ", " : " ") + defaulted[i];
    }
    if (fresh_ema_state) out += "; fresh EMA state (counts 1, sums = codes)";
    if (training_state) out += "; training resumed from the checkpoint's step";
    if (self_checked) out += "; self-check passed";
    return out;
  }
};

}  // namespace gea
