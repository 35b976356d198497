// gea/detail/quote.hpp: the one backslash quoting of a string, shared by the UI
// action grammar (<gea/gui/ui_action.hpp>) and the JSON that gea writes by
// hand (<gea/rl/scores.hpp>).
#pragma once

#include <cstdio>
#include <string>
#include <string_view>

namespace gea::detail {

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

}  // namespace gea::detail
