// gea/detail/json_writer.hpp: the one way gea turns a JSON document into text.
//
// nlohmann/json throws its own type_error at dump() on a string that is not
// valid UTF-8, and writes NaN and Inf as null, which gea's reader then refuses
// (or, worse, another reader takes as a missing value). json_text() checks the
// whole document first, so that a writer either produces text its reader
// takes back or throws a gea::value_error naming the entry point and the JSON
// pointer of the value, before anything is written.
#pragma once

#include <cmath>
#include <cstddef>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>

#include "gea/detail/json_reader.hpp"
#include "gea/detail/quote.hpp"
#include "gea/detail/utf8.hpp"
#include "gea/error.hpp"
#include "gea/limits.hpp"

namespace gea::detail {

/// Fails with value_error on the first value of `v` that JSON text cannot
/// hold as it is: a key or string that is not UTF-8, a NaN or an infinity,
/// or nesting past max_json_depth (which the reader refuses). `document`
/// names the document in the message ("gea.config").
inline void check_json_writable(const nlohmann::json& v, std::string_view where, std::string_view document,
                                const std::string& path = "", std::size_t depth = 0) {
  const auto bad = [&](const std::string& at, auto&&... what) {
    fail<value_error>(where, ": ", document, " ", at.empty() ? std::string("/") : at, ": ", what...);
  };
  if (v.is_structured() && depth >= max_json_depth)
    bad(path, "nests deeper than ", max_json_depth, " levels (gea::max_json_depth)");
  if (v.is_string()) {
    const std::string& s = v.get_ref<const std::string&>();
    const std::size_t at = invalid_utf8_at(s);
    if (at != std::string::npos) bad(path, "the string ", quote_excerpt(s), " is not valid UTF-8 (byte ", at, ")");
  } else if (v.is_number_float()) {
    const double x = v.get<double>();
    if (!std::isfinite(x)) bad(path, "the number ", x, " is not finite, which JSON cannot hold");
  } else if (v.is_object()) {
    for (auto it = v.begin(); it != v.end(); ++it) {
      const std::size_t at = invalid_utf8_at(it.key());
      if (at != std::string::npos)
        bad(path, "the key ", quote_excerpt(it.key()), " is not valid UTF-8 (byte ", at, ")");
      check_json_writable(it.value(), where, document, json_child(path, it.key()), depth + 1);
    }
  } else if (v.is_array()) {
    for (std::size_t i = 0; i < v.size(); ++i)
      check_json_writable(v[i], where, document, json_child(path, i), depth + 1);
  }
}

/// The text of `v` (nlohmann's dump(indent)) once check_json_writable() passed.
inline std::string json_text(const nlohmann::json& v, std::string_view where, std::string_view document,
                             int indent = -1) {
  check_json_writable(v, where, document);
  return v.dump(indent);
}

}  // namespace gea::detail
