// gea/prompt/domains_json.hpp: reads a domain table (gea's data/domains.json) into a
// gea::DomainTable. This is the one prompt header that needs nlohmann/json;
// gea/prompt/builtin_domains.hpp holds the same table compiled in, with no file and no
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
// A malformed document is a format_error whose message gives the JSON pointer
// of the offending value, e.g. /domains/babyai/action/words/2 (the shared
// reader, gea/detail/json_reader.hpp).
#pragma once

#include <cstdint>
#include <fstream>
#include <initializer_list>
#include <limits>
#include <sstream>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "gea/detail/file.hpp"
#include "gea/detail/json_reader.hpp"
#include "gea/error.hpp"
#include "gea/prompt/domain_table.hpp"

namespace gea {
namespace detail {

/// Reads one domains document, naming the entry point and the source in every
/// error.
class DomainsReader {
 public:
  using json = nlohmann::json;

  DomainsReader(std::string_view where, std::string_view source)
      : r_(std::string(where), std::string(source)) {}

  DomainTable read(const json& doc) const {
    r_.only_keys(doc, "", {"version", "description", "domains"});
    if (r_.integer(doc, "", "version") != 1)
      r_.fail("/version", "expected 1, got ", doc["version"].dump());
    if (doc.contains("description")) r_.string(doc, "", "description");
    const json& domains = r_.object(r_.member(doc, "", "domains"), "/domains");
    DomainTable table;
    for (auto it = domains.begin(); it != domains.end(); ++it)
      table.add(domain(it.key(), it.value(), json_child("/domains", it.key())));
    return table;
  }

 private:
  std::int32_t int32(const json& obj, const std::string& path, const char* key) const {
    return static_cast<std::int32_t>(r_.integer(obj, path, key, INT32_MIN, INT32_MAX));
  }

  Domain domain(const std::string& name, const json& j, const std::string& path) const {
    r_.only_keys(j, path,
                 {"agent", "actions", "simulator", "camera", "action", "observation", "fields", "description"});
    // "description" documents the entry (e.g. where its strings come from); a
    // string when given, not part of the Domain.
    if (r_.optional(j, path, "description")) r_.string(j, path, "description");
    Domain d;
    d.name = name;
    d.agent = r_.string(j, path, "agent");
    d.actions = r_.string(j, path, "actions");
    d.simulator = r_.string(j, path, "simulator");
    d.camera = r_.string(j, path, "camera");

    const std::string apath = json_child(path, "action");
    const json& action = r_.object(r_.member(j, path, "action"), apath);
    const std::string kind = r_.string(action, apath, "kind");
    if (kind == "continuous") {
      r_.only_keys(action, apath, {"kind", "dim", "embodiment"});
      d.action_kind = ActionKind::continuous;
      d.action_dim = int32(action, apath, "dim");
      d.embodiment = r_.string(action, apath, "embodiment");
    } else if (kind == "discrete" || kind == "mixed") {
      r_.only_keys(action, apath, {"kind", "words"});
      d.action_kind = kind == "discrete" ? ActionKind::discrete : ActionKind::mixed;
      const std::string wpath = json_child(apath, "words");
      const json& words = r_.member(action, apath, "words");
      if (!words.is_array()) r_.fail(wpath, "expected an array of strings, got ", describe_json(words));
      for (std::size_t i = 0; i < words.size(); ++i)
        d.action_words.push_back(r_.string_value(words[i], json_child(wpath, i)));
    } else {
      r_.fail(json_child(apath, "kind"), "unknown action kind ", quote_excerpt(kind),
              " (expected continuous, discrete or mixed)");
    }

    if (j.contains("observation")) {
      const std::string opath = json_child(path, "observation");
      const json& obs = r_.member(j, path, "observation");
      r_.only_keys(obs, opath, {"width", "height"});
      d.observation.width = int32(obs, opath, "width");
      d.observation.height = int32(obs, opath, "height");
    }
    if (j.contains("fields")) {
      const std::string fpath = json_child(path, "fields");
      const json& fields = r_.object(r_.member(j, path, "fields"), fpath);
      for (auto it = fields.begin(); it != fields.end(); ++it)
        d.fields[it.key()] = r_.string_value(it.value(), json_child(fpath, it.key()));
    }
    try {
      d.validate(path);  // its message starts with `path`
    } catch (const value_error& e) {
      detail::fail<format_error>(r_.where(), ": ", r_.source(), ": ", e.what());
    }
    return d;
  }

  JsonReader r_;
};

inline DomainTable parse_domains_text(std::string_view where, std::string_view text,
                                      std::string_view source) {
  return DomainsReader(where, source).read(parse_json(text, where, source));
}

}  // namespace detail

/// The domain table in the JSON text `text`; `source` names it in errors.
inline DomainTable parse_domains(std::string_view text, std::string_view source = "<string>") {
  return detail::parse_domains_text("gea::parse_domains()", text, source);
}

/// The domain table in the file `path` (io_error if it cannot be read).
inline DomainTable load_domains(const std::string& path) {
  static constexpr const char* where = "gea::load_domains()";
  const std::vector<char> text = detail::read_file<char>(path, where);
  return detail::parse_domains_text(where, std::string_view(text.data(), text.size()), path);
}

}  // namespace gea
