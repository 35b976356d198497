// gea/rvq/options.hpp: the residual quantiser's options, without the
// quantiser: what a tokenizer config needs to name its codebooks.
//
// GEA: 2 codebooks of 512 codes of dim 1024, commitment weight 1.0
// (docs/paper.md, "Action tokenizer"). The paper does not say how codebooks are
// initialised or learnt, nor what happens to unused codes: those fields are
// gea's choices (docs/rvq.md).
#pragma once

#include <cmath>
#include <cstdint>
#include <limits>
#include <string_view>

#include "gea/detail/enum_names.hpp"
#include "gea/error.hpp"
#include "gea/limits.hpp"
#include "gea/matrix.hpp"

namespace gea {

/// How codebooks learn: exponential moving averages of the assigned residuals
/// (VQ-VAE-2 style), or the VQ-VAE codebook loss through an optimiser.
enum class CodebookUpdate { ema, gradient };

template <>
struct enum_names<CodebookUpdate> {
  static constexpr const char* type = "gea::CodebookUpdate";
  static constexpr detail::EnumName<CodebookUpdate> table[] = {
      {CodebookUpdate::ema, "ema"}, {CodebookUpdate::gradient, "gradient"}
  };
};

/// Whether ResidualVQ::update_codebooks() restarts dead codes after the EMA update.
enum class DeadCodes { restart, keep };

template <>
struct enum_names<DeadCodes> {
  static constexpr const char* type = "gea::DeadCodes";
  static constexpr detail::EnumName<DeadCodes> table[] = {{DeadCodes::restart, "restart"}, {DeadCodes::keep, "keep"}};
};

/// How codebooks start: k-means on the first batch's residuals, or random.
enum class CodebookInit { kmeans, random };

template <>
struct enum_names<CodebookInit> {
  static constexpr const char* type = "gea::CodebookInit";
  static constexpr detail::EnumName<CodebookInit> table[] = {
      {CodebookInit::kmeans, "kmeans"}, {CodebookInit::random, "random"}
  };
};

namespace detail {
/// A size must be in [1, limit]; the value_error names gea's limit variable.
inline void require_size(const char* where, const char* name, Index v, Index limit, const char* limit_name) {
  if (v < 1 || v > limit)
    fail<value_error>(where, ": ", name, " must be in [1, ", limit, "], got ", v, " (gea::", limit_name, ")");
}
}  // namespace detail

struct RvqOptions {
  Index levels = 2;           // Q (GEA: 2)
  Index codebook_size = 512;  // K (GEA: 512)
  Index dim = 1024;           // D (GEA: 1024)
  double beta = 1.0;          // commitment weight (GEA: 1.0)
  CodebookUpdate update = CodebookUpdate::ema;
  double ema_decay = 0.99;
  double ema_eps = 1e-5;             // Laplace smoothing of the EMA counts (detail::laplace_smoothed)
  double dead_code_threshold = 0.0;  // EMA count below which a code restarts; 0 disables
  CodebookInit init = CodebookInit::kmeans;
  Index kmeans_iters = 10;

  /// Throws value_error `gea::RvqOptions::validate(): <field> must be <rule>, got <value>`.
  void validate() const {
    static constexpr const char* where = "gea::RvqOptions::validate()";
    auto bad = [&](const char* name, double v, const char* range) {
      detail::fail<value_error>(where, ": ", name, " must be ", range, ", got ", v);
    };
    detail::require_size(where, "levels", levels, max_codebook_levels, "max_codebook_levels");
    detail::require_size(where, "codebook_size", codebook_size, max_codebook_size, "max_codebook_size");
    detail::require_size(where, "dim", dim, max_codebook_dim, "max_codebook_dim");
    // Each factor is at most 2^20 here, so the product fits in 64 bits.
    const std::int64_t values = std::int64_t(levels) * std::int64_t(codebook_size) * std::int64_t(dim);
    if (values > max_codebook_values)
      detail::fail<value_error>(where, ": levels x codebook_size x dim = ", values, " values, more than ",
                                max_codebook_values, " (gea::max_codebook_values)");
    if (!(beta >= 0.0) || !std::isfinite(beta)) bad("beta", beta, "finite and >= 0");
    if (!(ema_decay >= 0.0 && ema_decay < 1.0)) bad("ema_decay", ema_decay, "in [0, 1)");
    if (!(ema_eps > 0.0) || !std::isfinite(ema_eps)) bad("ema_eps", ema_eps, "finite and > 0");
    if (!(dead_code_threshold >= 0.0) || !std::isfinite(dead_code_threshold))
      bad("dead_code_threshold", dead_code_threshold, "finite and >= 0");
    if (kmeans_iters < 0) bad("kmeans_iters", double(kmeans_iters), ">= 0");
    if (update != CodebookUpdate::ema && update != CodebookUpdate::gradient)
      bad("update", double(int(update)), "ema or gradient");
    if (init != CodebookInit::kmeans && init != CodebookInit::random)
      bad("init", double(int(init)), "kmeans or random");
  }
};

/// A level's code use in one batch.
struct RvqLevelStats {
  double perplexity;  ///< exp(entropy) of the level's code histogram in the batch
  double usage;       ///< fraction of the K codes used in the batch
};

namespace detail {

/// The one code-range check: a value_error naming `where`, the row and the
/// level of the first code of `codes` (N x levels) outside [0, k).
inline void check_code_range(const Eigen::Ref<const IndexMatrix>& codes, Index k, const char* where) {
  for (Index n = 0; n < codes.rows(); ++n)
    for (Index q = 0; q < codes.cols(); ++q)
      if (codes(n, q) < 0 || codes(n, q) >= k)
        fail<value_error>(where, ": code ", codes(n, q), " at row ", n, ", level ", q, " is outside [0, ", k, ")");
}

/// The Laplace-smoothed EMA count of one code (VQ-VAE-2, Sonnet's
/// VectorQuantizerEMA): (N_k + eps) / (sum N + K eps) * sum N, so that no code
/// divides by 0 and the counts still sum to sum N.
inline double laplace_smoothed(double count, double total, double codes, double eps) {
  return (count + eps) / (total + codes * eps) * total;
}

}  // namespace detail

}  // namespace gea
