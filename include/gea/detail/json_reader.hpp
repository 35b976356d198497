// gea/detail/json_reader.hpp: the one way gea reads a JSON document.
//
// Every JSON input (tokenizer configs, domain tables, Android Control actions,
// dataset statistics) goes through here, so they share one behaviour:
//   - strict: an object's keys are checked with only_keys(), so a misspelt key
//     is an error rather than a silently dropped field;
//   - errors are format_errors "where: source: /json/pointer: what", the path
//     an RFC 6901 JSON pointer ("/domains/babyai/action/words/2");
//   - a value quoted in an error is cut to max_quote_bytes and escaped
//     (detail/quote.hpp), and containers are never dumped, so a hostile
//     document cannot flood a log;
//   - parse_json() rejects nesting deeper than max_json_depth before nlohmann
//     sees the text, and turns every nlohmann exception into a format_error.
#pragma once

#include <cstddef>
#include <cstdint>
#include <initializer_list>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>
#include <utility>

#include "gea/detail/quote.hpp"
#include "gea/error.hpp"
#include "gea/limits.hpp"
#include "gea/matrix.hpp"

namespace gea {

namespace detail {

/// A short description of `v` for an error: its type, and its value when it is
/// a scalar (strings quoted with quote_excerpt); containers are never dumped.
inline std::string describe_json(const nlohmann::json& v) {
  if (v.is_string()) return "string " + quote_excerpt(v.get_ref<const std::string&>());
  if (v.is_object()) return "an object of " + std::to_string(v.size()) + " keys";
  if (v.is_array()) return "an array of " + std::to_string(v.size()) + " values";
  if (v.is_null()) return "null";
  return std::string(v.type_name()) + " " + v.dump();  // number or boolean: short
}

/// RFC 6901 pointer of member `key` under `path` ("" is the document).
inline std::string json_child(std::string_view path, std::string_view key) {
  std::string out(path);
  out += '/';
  for (const char c : key) {
    if (c == '~') out += "~0";
    else if (c == '/') out += "~1";
    else out += c;
  }
  return out;
}

/// RFC 6901 pointer of element `index` under `path`.
inline std::string json_child(std::string_view path, std::size_t index) {
  return std::string(path) + "/" + std::to_string(index);
}

/// Fails unless arrays and objects in `text` nest at most max_json_depth deep.
/// A linear scan that skips strings, run before the recursive parser.
inline void check_json_depth(std::string_view text, std::string_view where, std::string_view source) {
  std::size_t depth = 0;
  bool in_string = false, escaped = false;
  for (std::size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (in_string) {
      if (escaped) escaped = false;
      else if (c == '\\') escaped = true;
      else if (c == '"') in_string = false;
    } else if (c == '"') {
      in_string = true;
    } else if (c == '[' || c == '{') {
      if (++depth > max_json_depth)
        fail<format_error>(where, ": ", source, ": JSON nests deeper than ", max_json_depth,
                           " levels (at byte ", i, "; gea::max_json_depth)");
    } else if ((c == ']' || c == '}') && depth > 0) {
      --depth;
    }
  }
}

/// Parses `text` (named `source` in errors) with the depth check; invalid JSON
/// and every nlohmann exception become a format_error.
inline nlohmann::json parse_json(std::string_view text, std::string_view where, std::string_view source) {
  check_json_depth(text, where, source);
  try {
    return nlohmann::json::parse(text.begin(), text.end());
  } catch (const nlohmann::json::parse_error& e) {
    fail<format_error>(where, ": ", source, ": not valid JSON (byte ", e.byte, "): ", e.what());
  } catch (const nlohmann::json::exception& e) {
    fail<format_error>(where, ": ", source, ": ", e.what());
  }
}

/// Reads members of a parsed document with errors naming the entry point
/// (`where`), the document (`source`: a file name, "<string>", or empty for a
/// value handed over in memory) and the JSON pointer of the value.
class JsonReader {
 public:
  using json = nlohmann::json;

  JsonReader(std::string where, std::string source) : where_(std::move(where)), source_(std::move(source)) {}

  const std::string& where() const { return where_; }
  const std::string& source() const { return source_; }

  template <class... Args>
  [[noreturn]] void fail(std::string_view path, Args&&... what) const {
    detail::fail<format_error>(where_, ": ", source_, source_.empty() ? "" : ": ",
                               path.empty() ? std::string_view("/") : path, ": ", std::forward<Args>(what)...);
  }

  /// Fails unless `v` (at `path`) is an object.
  const json& object(const json& v, std::string_view path) const {
    if (!v.is_object()) fail(path, "expected an object, got ", describe_json(v));
    return v;
  }

  /// Fails on any key of the object `obj` (at `path`) not in `allowed`.
  void only_keys(const json& obj, std::string_view path, std::initializer_list<const char*> allowed) const {
    object(obj, path);
    for (auto it = obj.begin(); it != obj.end(); ++it) {
      bool ok = false;
      for (const char* a : allowed) ok = ok || it.key() == a;
      if (ok) continue;
      std::string list;
      for (const char* a : allowed) list += (list.empty() ? "" : ", ") + std::string(a);
      fail(json_child(path, it.key()), "unknown key (expected one of: ", list, ")");
    }
  }

  /// The member `key` of the object `obj` at `path`; missing is an error.
  const json& member(const json& obj, std::string_view path, const char* key) const {
    object(obj, path);
    const auto it = obj.find(key);
    if (it == obj.end()) fail(json_child(path, key), "is missing");
    return *it;
  }

  /// The member, or nullptr when `obj` has no `key`.
  const json* optional(const json& obj, std::string_view path, const char* key) const {
    object(obj, path);
    const auto it = obj.find(key);
    return it == obj.end() ? nullptr : &*it;
  }

  /// An integer member in [lo, hi].
  std::int64_t integer(const json& obj, std::string_view path, const char* key,
                       std::int64_t lo = std::numeric_limits<std::int64_t>::min(),
                       std::int64_t hi = std::numeric_limits<std::int64_t>::max()) const {
    return integer_value(member(obj, path, key), json_child(path, key), lo, hi);
  }

  /// `v` (at `path`) as an integer in [lo, hi].
  std::int64_t integer_value(const json& v, std::string_view path,
                             std::int64_t lo = std::numeric_limits<std::int64_t>::min(),
                             std::int64_t hi = std::numeric_limits<std::int64_t>::max()) const {
    if (!v.is_number_integer()) fail(path, "expected an integer, got ", describe_json(v));
    bool fits;
    if (v.is_number_unsigned()) {
      const auto u = v.get<std::uint64_t>();
      fits = hi >= 0 && u <= std::uint64_t(hi) && (lo <= 0 || u >= std::uint64_t(lo));
    } else {
      const auto s = v.get<std::int64_t>();
      fits = s >= lo && s <= hi;
    }
    if (!fits) fail(path, "expected an integer in [", lo, ", ", hi, "], got ", v.dump());
    return v.get<std::int64_t>();
  }

  /// A number member (integer or floating point), finite.
  double number(const json& obj, std::string_view path, const char* key) const {
    return number_value(member(obj, path, key), json_child(path, key));
  }

  double number_value(const json& v, std::string_view path) const {
    if (!v.is_number()) fail(path, "expected a number, got ", describe_json(v));
    return v.get<double>();
  }

  bool boolean(const json& obj, std::string_view path, const char* key) const {
    const json& v = member(obj, path, key);
    if (!v.is_boolean()) fail(json_child(path, key), "expected true or false, got ", describe_json(v));
    return v.get<bool>();
  }

  std::string string(const json& obj, std::string_view path, const char* key) const {
    return string_value(member(obj, path, key), json_child(path, key));
  }

  std::string string_value(const json& v, std::string_view path) const {
    if (!v.is_string()) fail(path, "expected a string, got ", describe_json(v));
    return v.get<std::string>();
  }

  /// An array member of numbers.
  Vector<double> numbers(const json& obj, std::string_view path, const char* key) const {
    const json& v = member(obj, path, key);
    const std::string p = json_child(path, key);
    if (!v.is_array()) fail(p, "expected an array of numbers, got ", describe_json(v));
    Vector<double> out(Index(v.size()));
    for (std::size_t i = 0; i < v.size(); ++i) out(Index(i)) = number_value(v[i], json_child(p, i));
    return out;
  }

  /// Runs `parse` and turns a gea::value_error from it into a format_error at `path`.
  template <class F>
  auto convert(std::string_view path, F&& parse) const {
    try {
      return parse();
    } catch (const value_error& e) {
      fail(path, e.what());
    }
  }

 private:
  std::string where_;
  std::string source_;
};

}  // namespace detail
}  // namespace gea
