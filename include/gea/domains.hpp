// gea/domains.hpp: reads a domain table (gea's data/domains.json) into a
// gea::DomainTable. This is the one prompt header that needs nlohmann/json;
// gea/builtin_domains.hpp holds the same table compiled in, with no file and no
// JSON at run time.
//
// Format (every key required unless marked optional; unknown keys are errors,
// so a misspelt key does not silently drop a field):
//   { "version": 1,
//     "description": "...",                                      (optional)
//     "domains": {
//       "<name>": {
//         "agent": "...", "actions": "...", "simulator": "...", "camera": "...",
//         "action": { "kind": "continuous", "dim": 4, "embodiment": "sawyer" }
//                 | { "kind": "discrete" | "mixed", "words": ["...", ...] },
//         "observation": { "width": 336, "height": 336 },       (optional)
//         "fields": { "<user field>": "...", ... } } } }         (optional)
// A malformed document is a format_error whose message gives the JSON path of
// the offending value, e.g. $.domains.babyai.action.words[2].
#pragma once

#include <cstdint>
#include <fstream>
#include <initializer_list>
#include <limits>
#include <sstream>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "gea/error.hpp"
#include "gea/prompt.hpp"

namespace gea {
namespace detail {

/// Reads one domains document, naming the entry point and the source in every
/// error.
class DomainsReader {
 public:
  using json = nlohmann::json;

  DomainsReader(std::string_view where, std::string_view source)
      : where_(where), source_(source) {}

  DomainTable read(const json& doc) const {
    if (!doc.is_object()) fail("$", "expected an object, got ", type_of(doc));
    only_keys(doc, "$", {"version", "description", "domains"});
    const json& version = member(doc, "$", "version");
    if (!version.is_number_integer() || version.get<std::int64_t>() != 1)
      fail("$.version", "expected 1, got ", version.dump());
    if (doc.contains("description")) string_member(doc, "$", "description");
    const json& domains = member(doc, "$", "domains");
    if (!domains.is_object()) fail("$.domains", "expected an object, got ", type_of(domains));
    DomainTable table;
    for (auto it = domains.begin(); it != domains.end(); ++it)
      table.add(domain(it.key(), it.value(), key_path("$.domains", it.key())));
    return table;
  }

 private:
  template <class... Args>
  [[noreturn]] void fail(const std::string& path, Args&&... what) const {
    detail::fail<format_error>(where_, ": ", source_, ": ", path, ": ",
                               std::forward<Args>(what)...);
  }

  static std::string type_of(const json& v) { return v.type_name(); }

  /// JSONPath of `key` under `parent`: .key for identifiers, ["key"] otherwise.
  static std::string key_path(const std::string& parent, const std::string& key) {
    bool ident = !key.empty() && !(key[0] >= '0' && key[0] <= '9');
    for (const char c : key)
      ident = ident && ((c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') ||
                        (c >= '0' && c <= '9') || c == '_');
    return ident ? parent + "." + key : parent + "[" + json(key).dump() + "]";
  }

  void only_keys(const json& obj, const std::string& path,
                 std::initializer_list<const char*> allowed) const {
    for (auto it = obj.begin(); it != obj.end(); ++it) {
      bool ok = false;
      for (const char* a : allowed) ok = ok || it.key() == a;
      if (ok) continue;
      std::string list;
      for (const char* a : allowed) list += (list.empty() ? "" : ", ") + std::string(a);
      fail(key_path(path, it.key()), "unknown key (expected one of: ", list, ")");
    }
  }

  const json& member(const json& obj, const std::string& path, const char* key) const {
    const auto it = obj.find(key);
    if (it == obj.end()) fail(path, "missing key \"", key, "\"");
    return *it;
  }

  std::string string_member(const json& obj, const std::string& path, const char* key) const {
    const json& v = member(obj, path, key);
    if (!v.is_string()) fail(key_path(path, key), "expected a string, got ", type_of(v));
    return v.get<std::string>();
  }

  std::int32_t int_member(const json& obj, const std::string& path, const char* key) const {
    const json& v = member(obj, path, key);
    if (!v.is_number_integer()) fail(key_path(path, key), "expected an integer, got ", v.dump());
    const bool fits = v.is_number_unsigned()
                          ? v.get<std::uint64_t>() <= std::uint64_t(INT32_MAX)
                          : v.get<std::int64_t>() >= INT32_MIN && v.get<std::int64_t>() <= INT32_MAX;
    if (!fits) fail(key_path(path, key), "integer ", v.dump(), " does not fit in int32");
    return static_cast<std::int32_t>(v.get<std::int64_t>());
  }

  const json& object_member(const json& obj, const std::string& path, const char* key) const {
    const json& v = member(obj, path, key);
    if (!v.is_object()) fail(key_path(path, key), "expected an object, got ", type_of(v));
    return v;
  }

  Domain domain(const std::string& name, const json& j, const std::string& path) const {
    if (!j.is_object()) fail(path, "expected an object, got ", type_of(j));
    only_keys(j, path, {"agent", "actions", "simulator", "camera", "action", "observation", "fields"});
    Domain d;
    d.name = name;
    d.agent = string_member(j, path, "agent");
    d.actions = string_member(j, path, "actions");
    d.simulator = string_member(j, path, "simulator");
    d.camera = string_member(j, path, "camera");

    const std::string apath = key_path(path, "action");
    const json& action = object_member(j, path, "action");
    const std::string kind = string_member(action, apath, "kind");
    if (kind == "continuous") {
      only_keys(action, apath, {"kind", "dim", "embodiment"});
      d.action_kind = ActionKind::continuous;
      d.action_dim = int_member(action, apath, "dim");
      d.embodiment = string_member(action, apath, "embodiment");
    } else if (kind == "discrete" || kind == "mixed") {
      only_keys(action, apath, {"kind", "words"});
      d.action_kind = kind == "discrete" ? ActionKind::discrete : ActionKind::mixed;
      const std::string wpath = key_path(apath, "words");
      const json& words = member(action, apath, "words");
      if (!words.is_array()) fail(wpath, "expected an array of strings, got ", type_of(words));
      for (std::size_t i = 0; i < words.size(); ++i) {
        if (!words[i].is_string())
          fail(wpath + "[" + std::to_string(i) + "]", "expected a string, got ", type_of(words[i]));
        d.action_words.push_back(words[i].get<std::string>());
      }
    } else {
      fail(key_path(apath, "kind"), "unknown action kind \"", kind,
           "\" (expected continuous, discrete or mixed)");
    }

    if (j.contains("observation")) {
      const std::string opath = key_path(path, "observation");
      const json& obs = object_member(j, path, "observation");
      only_keys(obs, opath, {"width", "height"});
      d.observation.width = int_member(obs, opath, "width");
      d.observation.height = int_member(obs, opath, "height");
    }
    if (j.contains("fields")) {
      const std::string fpath = key_path(path, "fields");
      const json& fields = object_member(j, path, "fields");
      for (auto it = fields.begin(); it != fields.end(); ++it)
        d.fields[it.key()] = string_member(fields, fpath, it.key().c_str());
    }
    try {
      d.validate(path);
    } catch (const value_error& e) {
      detail::fail<format_error>(where_, ": ", source_, ": ", e.what());
    }
    return d;
  }

  std::string where_;
  std::string source_;
};

inline DomainTable parse_domains_text(std::string_view where, std::string_view text,
                                      std::string_view source) {
  nlohmann::json doc;
  try {
    doc = nlohmann::json::parse(text.begin(), text.end());
  } catch (const nlohmann::json::parse_error& e) {
    fail<format_error>(where, ": ", source, ": not valid JSON (byte ", e.byte, "): ", e.what());
  }
  return DomainsReader(where, source).read(doc);
}

}  // namespace detail

/// The domain table in the JSON text `text`; `source` names it in errors.
inline DomainTable parse_domains(std::string_view text, std::string_view source = "<string>") {
  return detail::parse_domains_text("gea::parse_domains()", text, source);
}

/// The domain table in the file `path` (io_error if it cannot be read).
inline DomainTable load_domains(const std::string& path) {
  static constexpr const char* where = "gea::load_domains()";
  std::ifstream in(path, std::ios::binary);
  if (!in) detail::fail<io_error>(where, ": cannot open '", path, "'");
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) detail::fail<io_error>(where, ": cannot read '", path, "'");
  return detail::parse_domains_text(where, text.str(), path);
}

}  // namespace gea
