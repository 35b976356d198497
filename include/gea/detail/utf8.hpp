// gea/detail/utf8.hpp: UTF-8 validation for text gea writes into JSON (tensor
// names, metadata, embodiment and task names): nlohmann/json would throw its
// own exception on invalid UTF-8 at dump(), after the caller's data was
// accepted, and JSON written by hand would be invalid.
#pragma once

#include <cstddef>
#include <string_view>

#include "gea/detail/quote.hpp"
#include "gea/error.hpp"

namespace gea::detail {

/// The byte offset of the first invalid UTF-8 sequence in `s` (overlong forms,
/// surrogates and code points past U+10FFFF are invalid), or npos.
inline std::size_t invalid_utf8_at(std::string_view s) {
  std::size_t i = 0;
  while (i < s.size()) {
    const auto c = static_cast<unsigned char>(s[i]);
    std::size_t len = 0;
    unsigned cp = 0, min = 0;
    if (c < 0x80) {
      ++i;
      continue;
    } else if ((c & 0xe0) == 0xc0) {
      len = 2, cp = c & 0x1f, min = 0x80;
    } else if ((c & 0xf0) == 0xe0) {
      len = 3, cp = c & 0x0f, min = 0x800;
    } else if ((c & 0xf8) == 0xf0) {
      len = 4, cp = c & 0x07, min = 0x10000;
    } else {
      return i;
    }
    if (i + len > s.size()) return i;
    for (std::size_t k = 1; k < len; ++k) {
      const auto d = static_cast<unsigned char>(s[i + k]);
      if ((d & 0xc0) != 0x80) return i;
      cp = (cp << 6) | (d & 0x3f);
    }
    if (cp < min || cp > 0x10ffff || (cp >= 0xd800 && cp <= 0xdfff)) return i;
    i += len;
  }
  return std::string_view::npos;
}

/// Fails with value_error unless `text` is valid UTF-8; `what` names it
/// ("embodiment name", "metadata key").
inline void require_utf8(std::string_view text, std::string_view where, std::string_view what) {
  const std::size_t at = invalid_utf8_at(text);
  if (at != std::string_view::npos)
    fail<value_error>(where, ": the ", what, " ", quote_excerpt(text, '\''), " is not valid UTF-8 (byte ", at, ")");
}

}  // namespace gea::detail
