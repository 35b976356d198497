// gea/prompt/domain_table.hpp: what GEA's prompt says about each domain (its
// agent, action space, simulator and camera), and the table of domains by name.
//
// GEA's prompt lines (docs/paper.md, "Training sequences") name the agent, the
// actions, the simulation platform and the camera per domain. No JSON here:
// gea/prompt/domains_json.hpp loads data/domains.json, gea/prompt/builtin_domains.hpp has the
// same table compiled in.
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <map>
#include <set>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "gea/detail/enum_names.hpp"
#include "gea/error.hpp"

namespace gea {

/// How a domain acts: continuous vectors (tokenized by the action tokenizer),
/// one of a list of action words, or Android Control's action type followed by
/// text arguments.
enum class ActionKind { continuous, discrete, mixed };

template <>
struct enum_names<ActionKind> {
  static constexpr const char* type = "gea::ActionKind";
  static constexpr detail::EnumName<ActionKind> table[] = {
      {ActionKind::continuous, "continuous"}, {ActionKind::discrete, "discrete"},
      {ActionKind::mixed, "mixed"}
  };
};

/// Width x height of a domain's observation image; 0 x 0 when the paper does not
/// state it (the vision encoder resizes every image anyway).
struct ImageSize {
  std::int32_t width = 0;
  std::int32_t height = 0;
  bool operator==(const ImageSize& o) const { return width == o.width && height == o.height; }
  bool operator!=(const ImageSize& o) const { return !(*this == o); }
};

/// Field values of a prompt, by placeholder name.
using PromptFields = std::map<std::string, std::string, std::less<>>;

/// One GEA domain: the strings of its prompt and what its actions look like.
struct Domain {
  std::string name;       ///< "meta_world", "openx/fractal", ...
  std::string agent;      ///< fills {agent}: "Agent: <agent>."
  std::string actions;    ///< fills {actions}: the action space in words
  std::string simulator;  ///< fills {simulator}
  std::string camera;     ///< fills {camera}
  ActionKind action_kind = ActionKind::continuous;
  std::int32_t action_dim = 0;  ///< continuous: native dims, before padding to 21
  std::string embodiment;       ///< continuous: the robot whose dims these are
  /// discrete: every action the agent may take, as text; mixed: the action types
  /// (single words) an action starts with.
  std::vector<std::string> action_words;
  ImageSize observation;  ///< nominal image size, 0 x 0 if not stated
  /// Values of user fields a custom template may use ({robot_id}, ...).
  PromptFields fields;

  /// Throws value_error unless the domain is usable: a name, a positive dim and
  /// an embodiment for continuous actions, distinct non-empty words otherwise
  /// (single words for mixed), no words for continuous.
  void validate(std::string_view where = "gea::Domain::validate()") const {
    if (name.empty()) detail::fail<value_error>(where, ": the domain has no name");
    const auto bad = [&](auto&&... what) {
      detail::fail<value_error>(where, ": domain '", name, "': ", what...);
    };
    if (observation.width < 0 || observation.height < 0)
      bad("observation size ", observation.width, " x ", observation.height, " is negative");
    if (action_kind == ActionKind::continuous) {
      if (action_dim <= 0) bad("a continuous domain needs action_dim > 0, got ", action_dim);
      if (embodiment.empty()) bad("a continuous domain needs an embodiment name");
      if (!action_words.empty()) bad("a continuous domain has no action words");
      return;
    }
    if (action_dim != 0) bad("action_dim is for continuous domains, got ", action_dim);
    if (action_words.empty()) bad("a ", to_string(action_kind), " domain needs action words");
    std::set<std::string_view> seen;
    for (std::size_t i = 0; i < action_words.size(); ++i) {
      const std::string& w = action_words[i];
      if (w.empty()) bad("action word ", i, " is empty");
      if (action_kind == ActionKind::mixed && w.find_first_of(" \t\n") != std::string::npos)
        bad("action type '", w, "' must be a single word");
      if (!seen.insert(w).second) bad("action word '", w, "' appears twice");
    }
  }

  /// The index of `word` in action_words, or -1.
  std::ptrdiff_t action_index(std::string_view word) const {
    for (std::size_t i = 0; i < action_words.size(); ++i)
      if (action_words[i] == word) return std::ptrdiff_t(i);
    return -1;
  }

  bool operator==(const Domain& o) const {
    return name == o.name && agent == o.agent && actions == o.actions &&
           simulator == o.simulator && camera == o.camera && action_kind == o.action_kind &&
           action_dim == o.action_dim && embodiment == o.embodiment &&
           action_words == o.action_words && observation == o.observation && fields == o.fields;
  }
  bool operator!=(const Domain& o) const { return !(*this == o); }
};

/// Domains by name. Lookup of a name it does not hold is a value_error that
/// lists the names it does.
class DomainTable {
 public:
  DomainTable() = default;
  explicit DomainTable(std::vector<Domain> domains) {
    for (auto& d : domains) add(std::move(d));
  }

  /// Validates `d` and adds it; a name already present is a value_error.
  void add(Domain d) {
    d.validate("gea::DomainTable::add()");
    if (contains(d.name))
      detail::fail<value_error>("gea::DomainTable::add(): domain '", d.name, "' is already present");
    std::string key = d.name;
    domains_.emplace(std::move(key), std::move(d));
  }

  bool contains(std::string_view name) const { return domains_.find(name) != domains_.end(); }
  const Domain* find(std::string_view name) const {
    const auto it = domains_.find(name);
    return it == domains_.end() ? nullptr : &it->second;
  }
  const Domain& at(std::string_view name) const {
    if (const Domain* d = find(name)) return *d;
    std::string known;
    for (const auto& kv : domains_) known += (known.empty() ? "" : ", ") + kv.first;
    detail::fail<value_error>("gea::DomainTable::at(): unknown domain '", name, "' (known: ",
                              known.empty() ? std::string("none") : known, ")");
  }

  /// Names in sorted order.
  std::vector<std::string> names() const {
    std::vector<std::string> out;
    for (const auto& kv : domains_) out.push_back(kv.first);
    return out;
  }
  std::size_t size() const { return domains_.size(); }
  bool empty() const { return domains_.empty(); }

  bool operator==(const DomainTable& o) const { return domains_ == o.domains_; }
  bool operator!=(const DomainTable& o) const { return !(*this == o); }

 private:
  std::map<std::string, Domain, std::less<>> domains_;
};

}  // namespace gea
