// gea/rl/allowed_tokens.hpp: the token ids a constrained decoder may emit (AllowedTokens)
// and which set each row of logits uses (RowSets).
//
// GEA constrains decoding to the environment's valid action tokens
// (docs/paper.md, "RL stage").
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cstdint>
#include <numeric>
#include <utility>
#include <vector>

#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/rl/types.hpp"
#include "gea/tokenizer/tokens.hpp"

namespace gea {

/// Sets of token ids a constrained decoder may emit, each referred to by the
/// index add() returned: a contiguous range (GEA's action-token block) or any
/// list (the tokens that may continue a valid action word).
class AllowedTokens {
 public:
  /// The ids [first, end); returns the set's index.
  Index add_range(std::int32_t first, std::int32_t end) {
    if (first < 0 || end <= first)
      detail::fail<value_error>("gea::AllowedTokens::add_range(): need 0 <= first < end, got [",
                                first, ", ", end, ")");
    sets_.push_back({first, end, {}});
    return num_sets() - 1;
  }

  /// The ids a TokenMap allows at tuple position `level`.
  Index add_level(const TokenMap& map, std::int32_t level) {
    map.validate("gea::AllowedTokens::add_level()");
    if (level < 0 || level >= map.levels)
      detail::fail<value_error>("gea::AllowedTokens::add_level(): level ", level,
                                " is outside [0, ", map.levels, ")");
    return add_range(map.id(level, 0), map.id(level, 0) + map.codebook_size);
  }

  /// Any ids (order and repeats do not matter); returns the set's index.
  Index add(std::vector<std::int32_t> ids) {
    static constexpr const char* where = "gea::AllowedTokens::add()";
    if (ids.empty()) detail::fail<value_error>(where, ": an allowed set needs at least one id");
    std::sort(ids.begin(), ids.end());
    ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
    if (ids.front() < 0) detail::fail<value_error>(where, ": id ", ids.front(), " is negative");
    if (ids.back() - ids.front() + 1 == std::int32_t(ids.size()))
      return add_range(ids.front(), ids.back() + 1);
    const std::int32_t first = ids.front(), end = ids.back() + 1;
    sets_.push_back({first, end, std::move(ids)});
    return num_sets() - 1;
  }

  Index num_sets() const { return Index(sets_.size()); }

  /// How many ids set `s` allows.
  Index size(Index s) const {
    const Set& set = at(s, "gea::AllowedTokens::size()");
    return set.ids.empty() ? Index(set.end - set.first) : Index(set.ids.size());
  }

  bool contains(Index s, std::int32_t id) const {
    const Set& set = at(s, "gea::AllowedTokens::contains()");
    if (set.ids.empty()) return id >= set.first && id < set.end;
    return std::binary_search(set.ids.begin(), set.ids.end(), id);
  }

  /// The ids of set `s`, in increasing order.
  std::vector<std::int32_t> ids(Index s) const {
    const Set& set = at(s, "gea::AllowedTokens::ids()");
    if (!set.ids.empty()) return set.ids;
    std::vector<std::int32_t> out(std::size_t(set.end - set.first));
    std::iota(out.begin(), out.end(), set.first);
    return out;
  }

  /// The smallest and one past the largest id of set `s`.
  std::int32_t first(Index s) const { return at(s, "gea::AllowedTokens::first()").first; }
  std::int32_t end(Index s) const { return at(s, "gea::AllowedTokens::end()").end; }
  bool is_range(Index s) const { return at(s, "gea::AllowedTokens::is_range()").ids.empty(); }
  /// The list of a set that is not a range (empty for a range).
  const std::vector<std::int32_t>& list(Index s) const { return at(s, "gea::AllowedTokens::list()").ids; }

 private:
  struct Set {
    std::int32_t first, end;
    std::vector<std::int32_t> ids;  // sorted; empty for the range [first, end)
  };
  const Set& at(Index s, const char* where) const {
    if (s < 0 || s >= num_sets())
      detail::fail<value_error>(where, ": set ", s, " is outside [0, ", num_sets(), ")");
    return sets_[std::size_t(s)];
  }
  std::vector<Set> sets_;
};

/// Which allowed set each row of logits uses: one for every row, or one per row.
class RowSets {
 public:
  RowSets(std::int32_t all_rows) : all_(all_rows) {}  // NOLINT: implicit on purpose
  /// A vector of one set index per row (a matrix is a shape_error).
  template <class Derived>
  RowSets(const Eigen::MatrixBase<Derived>& per_row) : per_row_(checked(per_row)), all_(-1) {}  // NOLINT
  RowSets(const std::vector<std::int32_t>& per_row)  // NOLINT
      : per_row_(Eigen::Map<const TokenIdVector>(per_row.data(), Index(per_row.size()))), all_(-1) {}

  bool per_row() const { return all_ < 0; }
  Index size() const { return per_row_.size(); }
  std::int32_t operator[](Index row) const { return all_ >= 0 ? all_ : per_row_(row); }

 private:
  template <class Derived>
  static TokenIdVector checked(const Eigen::MatrixBase<Derived>& per_row) {
    detail::require_vector(per_row, "gea::RowSets::RowSets()", "per_row");
    TokenIdVector v(per_row.size());
    for (Index i = 0; i < v.size(); ++i) v(i) = std::int32_t(per_row.derived()(i));
    return v;
  }

  TokenIdVector per_row_;
  std::int32_t all_;
};

}  // namespace gea
