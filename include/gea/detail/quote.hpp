// gea/detail/quote.hpp: the one backslash quoting of strings in gea.
// quote_escaped() writes a whole string for a format (the UI action grammar of
// <gea/gui/ui_action.hpp>, the JSON <gea/eval/scores.hpp> writes by hand);
// quote_excerpt() quotes text that came from outside in an error message: cut
// and escaped, so hostile input can neither flood a log nor forge lines in it.
#pragma once

#include <cstddef>
#include <cstdio>
#include <string>
#include <string_view>

#include "gea/limits.hpp"

namespace gea {

namespace detail {

/// What happens to a control character other than \n, \r and \t.
enum class OtherControls { keep, unicode_escape };

/// `text` in double quotes with \" for ", \\ for \, and \n, \r, \t for a
/// newline, carriage return and tab; other control characters kept as they
/// are (the UI grammar) or written \u00XX (JSON, which forbids them raw).
inline std::string quote_escaped(std::string_view text, OtherControls others) {
  std::string out = "\"";
  for (const char c : text) {
    switch (c) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\n': out += "\\n"; break;
      case '\r': out += "\\r"; break;
      case '\t': out += "\\t"; break;
      default:
        if (others == OtherControls::unicode_escape && static_cast<unsigned char>(c) < 0x20) {
          char buf[8];
          std::snprintf(buf, sizeof buf, "\\u%04x", unsigned(static_cast<unsigned char>(c)));
          out += buf;
        } else {
          out += c;
        }
    }
  }
  return out + "\"";
}

/// `text` cut to max_quote_bytes, between `quote` characters, with the quote
/// and backslashes escaped, \n \r \t written so, and other control or
/// non-ASCII bytes as \xHH.
inline std::string quote_excerpt(std::string_view text, char quote = '"') {
  static constexpr char hex[] = "0123456789abcdef";
  std::string out(1, quote);
  const std::size_t n = text.size() < max_quote_bytes ? text.size() : max_quote_bytes;
  for (std::size_t i = 0; i < n; ++i) {
    const auto c = static_cast<unsigned char>(text[i]);
    if (c == static_cast<unsigned char>(quote) || c == '\\') {
      out += '\\';
      out += char(c);
    } else if (c == '\n') {
      out += "\\n";
    } else if (c == '\r') {
      out += "\\r";
    } else if (c == '\t') {
      out += "\\t";
    } else if (c < 0x20 || c >= 0x7f) {
      out += "\\x";
      out += hex[c >> 4];
      out += hex[c & 15];
    } else {
      out += char(c);
    }
  }
  out += quote;
  if (n < text.size()) out += "... (" + std::to_string(text.size()) + " bytes)";
  return out;
}

}  // namespace detail
}  // namespace gea
