// gea/detail/quote.hpp: how an error message quotes text that came from
// outside (a JSON value, a line of model output): cut and escaped, so hostile
// input can neither flood a log nor forge lines in it.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>

namespace gea {

/// At most this many bytes of an input are quoted in an error message.
inline constexpr std::size_t max_quote_bytes = 200;

namespace detail {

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
