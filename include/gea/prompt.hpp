// gea/prompt.hpp: the per-domain prompt GEA puts before every sequence: the
// domain description, a template with named fields, and the chat wrapping.
//
// GEA's prompt (gea_facts.md, "Training sequences") is, line by line,
//   User: / Agent: <agent>. / Actions: / Simulator: <platform> / Camera: <camera> /
//   Instruction: <instruction> / blank line / Agent:
// The paper does not show what follows "Actions:"; gea puts the domain's
// action-space description there. The lines between "User:" and the blank line
// are the template body; "User:" and the final "Agent:" are the two chat turns,
// which ChatFormat::raw writes as GEA's text and ChatFormat::chatml as Qwen2's
// turns (the LLM of LLaVA-OneVision). No JSON here: gea/domains.hpp loads
// data/domains.json, gea/builtin_domains.hpp has the same table compiled in.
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

namespace detail {
inline constexpr EnumName<ActionKind> action_kind_names[] = {
    {ActionKind::continuous, "continuous"}, {ActionKind::discrete, "discrete"},
    {ActionKind::mixed, "mixed"}
};
}  // namespace detail

inline const char* to_string(ActionKind v) { return detail::enum_to_string(v, detail::action_kind_names); }

inline ActionKind action_kind_from_string(std::string_view s) {
  return detail::enum_from_string(s, detail::action_kind_names, "gea::action_kind_from_string()", "action kind");
}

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

/// A prompt body with named placeholders `{name}`. The standard fields are
/// agent, actions, simulator, camera and instruction; any other name must be
/// declared in `extra_fields`, so that a typo is caught when the template is
/// made rather than when a prompt comes out wrong. `{{` and `}}` write literal
/// braces.
///
/// An empty value at the end of a line takes the one space before it along,
/// so an empty {actions} leaves "Actions:" with no trailing space.
class PromptTemplate {
 public:
  /// GEA's body: the lines between "User:" and the blank line.
  static constexpr const char* gea_body =
      "Agent: {agent}.\n"
      "Actions: {actions}\n"
      "Simulator: {simulator}\n"
      "Camera: {camera}\n"
      "Instruction: {instruction}";

  static const std::vector<std::string>& standard_fields() {
    static const std::vector<std::string> names = {"agent", "actions", "simulator", "camera",
                                                   "instruction"};
    return names;
  }

  PromptTemplate() : PromptTemplate(gea_body) {}

  /// Parses `body`; a malformed or undeclared placeholder is a format_error
  /// naming its offset.
  explicit PromptTemplate(std::string body, std::vector<std::string> extra_fields = {})
      : body_(std::move(body)), extra_(std::move(extra_fields)) {
    static constexpr const char* where = "gea::PromptTemplate";
    for (const auto& f : extra_)
      if (!valid_name(f))
        detail::fail<format_error>(where, ": user field name '", f,
                                   "' is not an identifier ([A-Za-z_][A-Za-z0-9_]*)");
    std::string literal;
    for (std::size_t i = 0; i < body_.size(); ++i) {
      const char c = body_[i];
      if ((c == '{' || c == '}') && i + 1 < body_.size() && body_[i + 1] == c) {
        literal += c;
        ++i;
        continue;
      }
      if (c == '}')
        detail::fail<format_error>(where, ": unmatched '}' at offset ", i, " (write }} for a brace)");
      if (c != '{') {
        literal += c;
        continue;
      }
      const std::size_t close = body_.find('}', i + 1);
      if (close == std::string::npos)
        detail::fail<format_error>(where, ": placeholder at offset ", i, " has no closing '}'");
      const std::string name = body_.substr(i + 1, close - i - 1);
      if (!valid_name(name))
        detail::fail<format_error>(where, ": placeholder {", name, "} at offset ", i,
                                   " is not an identifier ([A-Za-z_][A-Za-z0-9_]*)");
      if (!known(name))
        detail::fail<format_error>(where, ": unknown placeholder {", name, "} at offset ", i,
                                   " (standard fields: agent, actions, simulator, camera, "
                                   "instruction; declare others in extra_fields)");
      pieces_.push_back({false, std::move(literal)});
      literal.clear();
      pieces_.push_back({true, name});
      if (std::find(fields_.begin(), fields_.end(), name) == fields_.end()) fields_.push_back(name);
      i = close;
    }
    pieces_.push_back({false, std::move(literal)});
  }

  const std::string& body() const { return body_; }
  /// The placeholders the body uses, in order of first appearance.
  const std::vector<std::string>& fields() const { return fields_; }

  /// The body with every placeholder replaced by its value. A placeholder with
  /// no entry in `values` is a value_error; values the body does not use are
  /// ignored.
  std::string fill(const PromptFields& values) const {
    std::string out;
    for (std::size_t i = 0; i < pieces_.size(); ++i) {
      const Piece& p = pieces_[i];
      if (!p.is_field) {
        out += p.text;
        continue;
      }
      const auto it = values.find(p.text);
      if (it == values.end())
        detail::fail<value_error>("gea::PromptTemplate::fill(): placeholder {", p.text,
                                  "} has no value");
      if (!it->second.empty()) {
        out += it->second;
        continue;
      }
      const bool line_ends = i + 1 == pieces_.size() ||
                             (!pieces_[i + 1].is_field && (pieces_[i + 1].text.empty() ||
                                                           pieces_[i + 1].text[0] == '\n'));
      if (line_ends && !out.empty() && out.back() == ' ') out.pop_back();
    }
    return out;
  }

 private:
  struct Piece {
    bool is_field;
    std::string text;  // literal text, or the field name
  };

  static bool valid_name(const std::string& s) {
    if (s.empty()) return false;
    for (std::size_t i = 0; i < s.size(); ++i) {
      const char c = s[i];
      const bool alpha = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || c == '_';
      if (!alpha && !(i > 0 && c >= '0' && c <= '9')) return false;
    }
    return true;
  }
  bool known(const std::string& name) const {
    const auto& std_names = standard_fields();
    return std::find(std_names.begin(), std_names.end(), name) != std_names.end() ||
           std::find(extra_.begin(), extra_.end(), name) != extra_.end();
  }

  std::string body_;
  std::vector<std::string> extra_;
  std::vector<std::string> fields_;
  std::vector<Piece> pieces_;
};

/// The chat turns around the body. raw: GEA's text, "User:\n" + body +
/// "\n\nAgent:". chatml: Qwen2's turns, "<|im_start|>user\n" + body +
/// "<|im_end|>\n<|im_start|>assistant\n", after an optional system turn.
enum class ChatFormat { raw, chatml };

namespace detail {
inline constexpr EnumName<ChatFormat> chat_format_names[] = {
    {ChatFormat::raw, "raw"}, {ChatFormat::chatml, "chatml"}
};
}  // namespace detail

inline const char* to_string(ChatFormat v) { return detail::enum_to_string(v, detail::chat_format_names); }

inline ChatFormat chat_format_from_string(std::string_view s) {
  return detail::enum_from_string(s, detail::chat_format_names, "gea::chat_format_from_string()", "chat format");
}

/// Renders a domain's prompt: the template filled from the domain and the
/// instruction, inside the chat turns.
class PromptFormatter {
 public:
  /// `system` is the text of a chatml system turn (none when empty; Hugging
  /// Face's Qwen2 chat template writes "You are a helpful assistant." when a
  /// conversation has none). raw has no system turn: a system text with raw is a
  /// value_error.
  explicit PromptFormatter(PromptTemplate tmpl = {}, ChatFormat chat = ChatFormat::raw,
                           std::string system = {})
      : tmpl_(std::move(tmpl)), chat_(chat), system_(std::move(system)) {
    if (chat_ == ChatFormat::raw && !system_.empty())
      detail::fail<value_error>("gea::PromptFormatter: a system turn needs ChatFormat::chatml");
  }
  explicit PromptFormatter(ChatFormat chat, std::string system = {})
      : PromptFormatter(PromptTemplate(), chat, std::move(system)) {}

  const PromptTemplate& prompt_template() const { return tmpl_; }
  ChatFormat chat() const { return chat_; }

  /// The prompt for `domain` and `instruction`. Field values come from the
  /// domain (its four strings, then its user fields); `extra` adds or overrides.
  std::string render(const Domain& domain, std::string_view instruction,
                     const PromptFields& extra = {}) const {
    PromptFields values;
    values["agent"] = domain.agent;
    values["actions"] = domain.actions;
    values["simulator"] = domain.simulator;
    values["camera"] = domain.camera;
    values["instruction"] = std::string(instruction);
    for (const auto& kv : domain.fields) values[kv.first] = kv.second;
    for (const auto& kv : extra) values[kv.first] = kv.second;
    return wrap(tmpl_.fill(values));
  }

  /// The prompt from field values alone.
  std::string render(const PromptFields& values) const { return wrap(tmpl_.fill(values)); }

  /// `body` inside the chat turns.
  std::string wrap(std::string_view body) const {
    std::string out;
    if (chat_ == ChatFormat::raw) {
      out.append("User:\n").append(body).append("\n\nAgent:");
      return out;
    }
    if (!system_.empty()) out.append("<|im_start|>system\n").append(system_).append("<|im_end|>\n");
    out.append("<|im_start|>user\n").append(body).append("<|im_end|>\n<|im_start|>assistant\n");
    return out;
  }

 private:
  PromptTemplate tmpl_;
  ChatFormat chat_;
  std::string system_;
};

}  // namespace gea
