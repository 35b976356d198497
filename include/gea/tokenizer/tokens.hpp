// gea/tokenizer/tokens.hpp: mapping RVQ codes to LLM token ids and back.
//
// GEA maps the codes of both codebooks to LLM ids starting at 30000
// (docs/paper.md, "Action tokenizer"). The paper writes "30000-30512"; gea reads
// that as the 512 ids 30000..30511 shared by both levels, the position in the
// tuple giving the level: the `shared` layout, the default. `per_level` gives
// each level its own block of K ids instead (id = offset + q*K + code).
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "gea/detail/enum_names.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/rvq/options.hpp"

namespace gea {

enum class TokenLayout { shared, per_level };

template <>
struct enum_names<TokenLayout> {
  static constexpr const char* type = "gea::TokenLayout";
  static constexpr detail::EnumName<TokenLayout> table[] = {
      {TokenLayout::shared, "shared"}, {TokenLayout::per_level, "per_level"}
  };
};

/// Codes (N x Q, each in [0, K)) <-> LLM token ids (N x Q).
struct TokenMap {
  std::int32_t offset = 30000;
  std::int32_t codebook_size = 512;
  std::int32_t levels = 2;
  TokenLayout layout = TokenLayout::shared;

  /// Throws value_error unless the fields make a valid map.
  void validate(const char* where = "gea::TokenMap") const {
    if (codebook_size <= 0) detail::fail<value_error>(where, ": codebook_size must be positive, got ", codebook_size);
    if (levels <= 0) detail::fail<value_error>(where, ": levels must be positive, got ", levels);
    if (offset < 0) detail::fail<value_error>(where, ": offset must be >= 0, got ", offset);
    const std::int64_t span = id_count64();
    if (std::int64_t(offset) + span > INT32_MAX)
      detail::fail<value_error>(where, ": ids run past int32 (offset ", offset, " + ", span, ")");
  }

  /// How many distinct ids the map uses: K (shared) or Q*K (per_level), in 64
  /// bits so that a map validate() rejects cannot overflow computing it.
  std::int64_t id_count64() const {
    return layout == TokenLayout::shared ? std::int64_t(codebook_size)
                                         : std::int64_t(codebook_size) * std::int64_t(levels);
  }
  /// id_count64() of a validated map (which fits in int32).
  std::int32_t id_count() const { return std::int32_t(id_count64()); }
  /// The id range [first_id(), end_id()).
  std::int32_t first_id() const { return offset; }
  std::int32_t end_id() const { return offset + id_count(); }
  bool contains(std::int32_t id) const { return id >= first_id() && id < end_id(); }

  /// The id of code `code` at level `level`.
  std::int32_t id(std::int32_t level, std::int32_t code) const {
    return offset + (layout == TokenLayout::per_level ? level * codebook_size : 0) + code;
  }

  /// The ids a constrained decoder may emit at tuple position `level`.
  std::vector<std::int32_t> allowed_ids(std::int32_t level) const {
    if (level < 0 || level >= levels)
      detail::fail<value_error>("gea::TokenMap::allowed_ids(): level ", level, " is outside [0, ",
                                levels, ")");
    std::vector<std::int32_t> ids(static_cast<std::size_t>(codebook_size));
    for (std::int32_t k = 0; k < codebook_size; ++k) ids[std::size_t(k)] = id(level, k);
    return ids;
  }

  /// N x Q codes -> N x Q ids.
  IndexMatrix to_ids(const Eigen::Ref<const IndexMatrix>& codes) const {
    IndexMatrix ids(codes.rows(), codes.cols());
    to_ids(codes, ids);
    return ids;
  }
  /// to_ids() into `ids` (N x Q), allocation-free.
  void to_ids(const Eigen::Ref<const IndexMatrix>& codes, Eigen::Ref<IndexMatrix> ids) const {
    static constexpr const char* where = "gea::TokenMap::to_ids()";
    detail::require_cols(codes, levels, where, "codes");
    detail::require_shape(ids, codes.rows(), levels, where, "ids");
    detail::check_code_range(codes, codebook_size, where);
    for (Index r = 0; r < codes.rows(); ++r)
      for (Index q = 0; q < levels; ++q) ids(r, q) = id(std::int32_t(q), codes(r, q));
  }

  /// A flat run of ids (Q per action, level by level) -> N x Q codes. A count
  /// that is not a multiple of Q, or an id outside the level's range, is a
  /// value_error naming the position.
  IndexMatrix to_codes(const std::int32_t* ids, std::size_t count) const {
    if (count % std::size_t(levels) != 0)
      detail::fail<value_error>("gea::TokenMap::to_codes(): got ", count, " ids, not a multiple of the ",
                                levels, " levels");
    IndexMatrix codes(Index(count / std::size_t(levels)), levels);
    fill_codes([&](std::size_t i) { return ids[i]; }, count, codes);
    return codes;
  }
  IndexMatrix to_codes(const std::vector<std::int32_t>& ids) const {
    return to_codes(ids.data(), ids.size());
  }
  /// N x Q ids -> N x Q codes; an error names the position as in the flat run.
  IndexMatrix to_codes(const Eigen::Ref<const IndexMatrix>& ids) const {
    IndexMatrix codes(ids.rows(), ids.cols());
    to_codes(ids, codes);
    return codes;
  }
  /// to_codes() into `codes` (N x Q), allocation-free.
  void to_codes(const Eigen::Ref<const IndexMatrix>& ids, Eigen::Ref<IndexMatrix> codes) const {
    static constexpr const char* where = "gea::TokenMap::to_codes()";
    detail::require_cols(ids, levels, where, "ids");
    detail::require_shape(codes, ids.rows(), levels, where, "codes");
    const auto L = std::size_t(levels);
    fill_codes([&](std::size_t i) { return ids(Index(i / L), Index(i % L)); }, std::size_t(ids.size()), codes);
  }

 private:
  // codes(i / Q, i % Q) from id(i) for the flat positions i < count.
  template <class IdAt>
  void fill_codes(IdAt id_at, std::size_t count, Eigen::Ref<IndexMatrix> codes) const {
    static constexpr const char* where = "gea::TokenMap::to_codes()";
    for (std::size_t i = 0; i < count; ++i) {
      const auto q = std::int32_t(i % std::size_t(levels));
      const std::int32_t lo = id(q, 0), hi = id(q, codebook_size), v = id_at(i);
      if (v < lo || v >= hi)
        detail::fail<value_error>(where, ": token ", v, " at position ", i, " (level ", q,
                                  ") is outside [", lo, ", ", hi, ")");
      codes(Index(i / std::size_t(levels)), q) = v - lo;
    }
  }
};

}  // namespace gea
