// gea/prompt/prompt.hpp: the per-domain prompt GEA puts before every sequence:
// a template with named fields filled from the domain's description
// (<gea/prompt/domain_table.hpp>), and the chat wrapping.
//
// GEA's prompt (docs/paper.md, "Training sequences") is, line by line,
//   User: / Agent: <agent>. / Actions: / Simulator: <platform> / Camera: <camera> /
//   Instruction: <instruction> / blank line / Agent:
// The paper does not show what follows "Actions:"; gea puts the domain's
// action-space description there. The lines between "User:" and the blank line
// are the template body; "User:" and the final "Agent:" are the two chat turns,
// which ChatFormat::raw writes as GEA's text and ChatFormat::chatml as Qwen2's
// turns (the LLM of LLaVA-OneVision). No JSON here: gea/prompt/domains_json.hpp loads
// data/domains.json, gea/prompt/builtin_domains.hpp has the same table compiled in.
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
#include "gea/prompt/domain_table.hpp"

namespace gea {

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

template <>
struct enum_names<ChatFormat> {
  static constexpr const char* type = "gea::ChatFormat";
  static constexpr detail::EnumName<ChatFormat> table[] = {
      {ChatFormat::raw, "raw"}, {ChatFormat::chatml, "chatml"}
  };
};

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
