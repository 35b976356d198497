// gea/gui/ui_action.hpp: phone-UI actions as GEA speaks them (Android Control), and
// the one-line text grammar the model emits them in.
//
// An action is one of Android Control's click, long_press, scroll, open_app,
// input_text, navigate_home, navigate_back and wait (docs/paper.md, "Android
// Control").
//
// Text grammar (format_ui_action writes it, parse_ui_action reads it back), in
// one of two wordings (UiActionWording):
//   android_control (the default): the dataset's action types,
//     click C R | long_press C R | scroll up|down|left|right |
//     open_app "NAME" | input_text "TEXT" | navigate_home | navigate_back | wait
//   paper: the paper's words ("the action type's name, like \"tap\",
//     \"scroll\", or \"input text\"", then the arguments),
//     tap C R | long press C R | scroll ... | open app "NAME" | input text "TEXT" |
//     navigate home | navigate back | wait
// The android_control wording is the words of the built-in android_control
// domain's "Actions:" line and of its constrained decoding (data/domains.json,
// <gea/prompt/sequence.hpp>). C and R are patch indices in [0, cols) and [0, rows)
// of a TapGrid (GEA's 50 x 50 by default; only its cols and rows are read).
// Inside quotes \" stands for ", \\ for \, and \n, \r, \t for a newline,
// carriage return and tab.
//
// JSON (Android Control's raw actions) lives in <gea/gui/android_control_json.hpp>, so this
// header costs no nlohmann/json.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <utility>

#include "gea/detail/enum_names.hpp"
#include "gea/detail/quote.hpp"
#include "gea/error.hpp"
#include "gea/gui/tap_grid.hpp"

namespace gea {

/// Android Control's action types, with the dataset's names.
enum class UiActionType { click, long_press, scroll, open_app, input_text, navigate_home, navigate_back, wait };
inline constexpr std::array<UiActionType, 8> ui_action_types = {
    UiActionType::click,      UiActionType::long_press,    UiActionType::scroll,
    UiActionType::open_app,   UiActionType::input_text,    UiActionType::navigate_home,
    UiActionType::navigate_back, UiActionType::wait};

template <>
struct enum_names<UiActionType> {
  static constexpr const char* type = "gea::UiActionType";
  static constexpr detail::EnumName<UiActionType> table[] = {
      {UiActionType::click, "click"}, {UiActionType::long_press, "long_press"},
      {UiActionType::scroll, "scroll"}, {UiActionType::open_app, "open_app"},
      {UiActionType::input_text, "input_text"}, {UiActionType::navigate_home, "navigate_home"},
      {UiActionType::navigate_back, "navigate_back"}, {UiActionType::wait, "wait"}
  };
};

/// How an action's type is written. android_control: the dataset's
/// action_type names (click, long_press, ..., with underscores). paper: the
/// paper's words, "tap" for a click and spaces between words (long press, open
/// app, input text, navigate home, navigate back); the paper names tap,
/// scroll and input text, the others follow its spelling of the dataset's
/// names (gea's reading). The built-in android_control domain uses android_control.
enum class UiActionWording { android_control, paper };

template <>
struct enum_names<UiActionWording> {
  static constexpr const char* type = "gea::UiActionWording";
  static constexpr detail::EnumName<UiActionWording> table[] = {
      {UiActionWording::android_control, "android_control"}, {UiActionWording::paper, "paper"}
  };
};

/// The word(s) that name `type` in `wording`: "click" or "tap", "long_press" or "long press", ...
inline const char* ui_action_verb(UiActionType type, UiActionWording wording) {
  if (wording == UiActionWording::android_control) return to_string(type);
  switch (type) {
    case UiActionType::click: return "tap";
    case UiActionType::long_press: return "long press";
    case UiActionType::scroll: return "scroll";
    case UiActionType::open_app: return "open app";
    case UiActionType::input_text: return "input text";
    case UiActionType::navigate_home: return "navigate home";
    case UiActionType::navigate_back: return "navigate back";
    case UiActionType::wait: return "wait";
  }
  detail::fail<value_error>("gea::ui_action_verb(): action type ", int(type), " is not one of the 8 action types");
}

enum class ScrollDirection { up, down, left, right };

template <>
struct enum_names<ScrollDirection> {
  static constexpr const char* type = "gea::ScrollDirection";
  static constexpr detail::EnumName<ScrollDirection> table[] = {
      {ScrollDirection::up, "up"}, {ScrollDirection::down, "down"}, {ScrollDirection::left, "left"},
      {ScrollDirection::right, "right"}
  };
};

/// One UI action. Only the fields of its type mean anything (and only they
/// take part in ==): `patch` for click and long_press, `direction` for scroll,
/// `text` for open_app (the app's name) and input_text (the typed text).
struct UiAction {
  UiActionType type = UiActionType::wait;
  TapPatch patch;
  ScrollDirection direction = ScrollDirection::down;
  std::string text;

  static UiAction click(TapPatch p) { return with_patch(UiActionType::click, p); }
  static UiAction long_press(TapPatch p) { return with_patch(UiActionType::long_press, p); }
  static UiAction scroll(ScrollDirection d) {
    UiAction a;
    a.type = UiActionType::scroll;
    a.direction = d;
    return a;
  }
  static UiAction open_app(std::string name) { return with_text(UiActionType::open_app, std::move(name)); }
  static UiAction input_text(std::string text) { return with_text(UiActionType::input_text, std::move(text)); }
  static UiAction navigate_home() { return of_type(UiActionType::navigate_home); }
  static UiAction navigate_back() { return of_type(UiActionType::navigate_back); }
  static UiAction wait() { return of_type(UiActionType::wait); }

  bool has_patch() const { return type == UiActionType::click || type == UiActionType::long_press; }
  bool has_text() const { return type == UiActionType::open_app || type == UiActionType::input_text; }

  friend bool operator==(const UiAction& a, const UiAction& b) {
    if (a.type != b.type) return false;
    if (a.has_patch()) return a.patch == b.patch;
    if (a.type == UiActionType::scroll) return a.direction == b.direction;
    if (a.has_text()) return a.text == b.text;
    return true;
  }
  friend bool operator!=(const UiAction& a, const UiAction& b) { return !(a == b); }

 private:
  static UiAction of_type(UiActionType t) {
    UiAction a;
    a.type = t;
    return a;
  }
  static UiAction with_patch(UiActionType t, TapPatch p) {
    UiAction a = of_type(t);
    a.patch = p;
    return a;
  }
  static UiAction with_text(UiActionType t, std::string s) {
    UiAction a = of_type(t);
    a.text = std::move(s);
    return a;
  }
};

namespace detail {
namespace ui {

inline char ascii_lower(char c) { return c >= 'A' && c <= 'Z' ? char(c - 'A' + 'a') : c; }

inline bool is_word_char(char c) {
  return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_';
}

inline bool equal_ignoring_case(std::string_view a, std::string_view b) {
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i < a.size(); ++i)
    if (ascii_lower(a[i]) != ascii_lower(b[i])) return false;
  return true;
}

inline std::string lowered(std::string_view s) {
  std::string out(s);
  for (char& c : out) c = ascii_lower(c);
  return out;
}

/// Reads one action in the text grammar; every failure names the whole text.
class UiActionScanner {
 public:
  UiActionScanner(std::string_view text, const TapGrid& grid, UiActionWording wording)
      : text_(text), cols_(grid.cols), rows_(grid.rows), wording_(wording) {}

  UiAction action() {
    while (pos_ < text_.size() && is_space(text_[pos_])) ++pos_;
    if (pos_ == text_.size()) fail("no action");
    const std::string verb = word();
    if (verb == (wording_ == UiActionWording::paper ? "tap" : "click")) return UiAction::click(patch());
    if (compound(verb, "long", "press")) return UiAction::long_press(patch());
    if (verb == "scroll") {
      const std::string dir = word();
      if (dir.empty()) fail("missing scroll direction");
      for (ScrollDirection d : {ScrollDirection::up, ScrollDirection::down, ScrollDirection::left,
                                ScrollDirection::right})
        if (dir == to_string(d)) return UiAction::scroll(d);
      fail("unknown scroll direction '" + dir + "' (expected up, down, left or right)");
    }
    if (compound(verb, "open", "app")) {
      std::string name = argument("app name");
      if (name.empty()) fail("empty app name");
      return UiAction::open_app(std::move(name));
    }
    if (compound(verb, "input", "text")) return UiAction::input_text(argument("text"));
    if (verb == "navigate_home") return UiAction::navigate_home();
    if (verb == "navigate_back") return UiAction::navigate_back();
    if (verb == "navigate") {
      const std::string where = word();
      if (where == "home") return UiAction::navigate_home();
      if (where == "back") return UiAction::navigate_back();
      fail(where.empty() ? std::string("navigate needs home or back")
                         : "unknown navigation '" + where + "' (expected home or back)");
    }
    if (verb == "wait") return UiAction::wait();
    unknown_verb(verb);
  }

 private:
  static bool is_space(char c) { return c == ' ' || c == '\t' || c == '\n' || c == '\r'; }
  static bool is_blank(char c) { return c == ' ' || c == '\t'; }

  [[noreturn]] void fail(const std::string& what) const {
    detail::fail<value_error>("gea::parse_ui_action(): ", what, " in ", detail::quote_excerpt(text_));
  }

  [[noreturn]] void unknown_verb(const std::string& verb) const {
    std::string expected;
    for (UiActionType t : ui_action_types)
      expected += std::string(expected.empty() ? "" : t == UiActionType::wait ? " or " : ", ") +
                  ui_action_verb(t, wording_);
    fail((verb.empty() ? std::string("no verb") : "unknown verb '" + verb + "'") + " (expected " + expected +
         " in the " + to_string(wording_) + " wording)");
  }

  void skip_blanks() {
    while (pos_ < text_.size() && is_blank(text_[pos_])) ++pos_;
  }

  // The next run of word characters, lowered; empty when none follows.
  std::string word() {
    skip_blanks();
    const std::size_t begin = pos_;
    while (pos_ < text_.size() && is_word_char(text_[pos_])) ++pos_;
    return lowered(text_.substr(begin, pos_ - begin));
  }

  // Whether the verb is first_second, written with an underscore or as two
  // words (then the second is read here); `first` and anything else after it
  // is an unknown verb.
  bool compound(const std::string& verb, const char* first, const char* second) {
    if (verb == std::string(first) + "_" + second) return true;
    if (verb != first) return false;
    const std::string w = word();
    if (w != second) unknown_verb(verb + (w.empty() ? "" : " " + w));
    return true;
  }

  static bool is_digit(char c) { return c >= '0' && c <= '9'; }

  // An integer, signed or not, that ends at a word boundary (so 31x and 1.5
  // are not read as 31 and 1).
  std::int32_t index(const char* name, std::int32_t count) {
    skip_blanks();
    const std::size_t begin = pos_;
    bool negative = false;
    if (pos_ < text_.size() && (text_[pos_] == '-' || text_[pos_] == '+'))
      negative = text_[pos_++] == '-';
    std::int64_t value = 0;
    std::size_t digits = 0;
    for (; pos_ < text_.size() && is_digit(text_[pos_]); ++pos_, ++digits)
      if (value <= count) value = value * 10 + (text_[pos_] - '0');  // past count it is out anyway
    const bool ends = pos_ == text_.size() ||
                      !(is_word_char(text_[pos_]) ||
                        (text_[pos_] == '.' && pos_ + 1 < text_.size() && is_digit(text_[pos_ + 1])));
    if (digits == 0 || !ends) {
      std::size_t end = begin;
      while (end < text_.size() && !is_space(text_[end])) ++end;
      if (end == begin) fail(std::string("missing ") + name + " (expected an integer)");
      fail(std::string("bad ") + name + " '" + std::string(text_.substr(begin, end - begin)) +
           "' (expected an integer)");
    }
    if (negative) value = -value;
    if (value < 0 || value >= count)
      fail(std::string(name) + " " + std::string(text_.substr(begin, pos_ - begin)) +
           " is outside [0, " + std::to_string(count) + ")");
    return std::int32_t(value);
  }

  TapPatch patch() {
    const std::int32_t col = index("column", cols_);
    const std::int32_t row = index("row", rows_);
    return {col, row};
  }

  // A quoted string with escapes, or (tolerated) the rest of the line unquoted.
  std::string argument(const char* name) {
    skip_blanks();
    if (pos_ == text_.size() || text_[pos_] == '\n' || text_[pos_] == '\r')
      fail(std::string("missing ") + name);
    std::string out;
    if (text_[pos_] != '"') {
      std::size_t end = pos_;
      while (end < text_.size() && text_[end] != '\n' && text_[end] != '\r') ++end;
      out = std::string(text_.substr(pos_, end - pos_));
      while (!out.empty() && is_blank(out.back())) out.pop_back();
      pos_ = end;
      return out;
    }
    for (++pos_; pos_ < text_.size(); ++pos_) {
      const char c = text_[pos_];
      if (c == '"') {
        ++pos_;
        return out;
      }
      if (c == '\\' && pos_ + 1 < text_.size()) {
        const char e = text_[++pos_];
        switch (e) {
          case '"': out += '"'; break;
          case '\\': out += '\\'; break;
          case 'n': out += '\n'; break;
          case 'r': out += '\r'; break;
          case 't': out += '\t'; break;
          default: out += '\\'; out += e;  // not an escape: kept as written
        }
        continue;
      }
      out += c;
    }
    fail(std::string("unterminated quoted ") + name);
  }

  std::string_view text_;
  std::int32_t cols_, rows_;
  UiActionWording wording_;
  std::size_t pos_ = 0;
};


}  // namespace ui
}  // namespace detail

/// The text the model emits for `action`, e.g. `click 12 31` or
/// `input_text "hello world"` (in the paper's wording `tap 12 31`, `input text
/// "hello world"`). A patch outside the grid's cols x rows (the screen size
/// is not read, so TapGrid{} is GEA's 50 x 50) or an open app without a name
/// is a value_error.
inline std::string format_ui_action(const UiAction& action, const TapGrid& grid = TapGrid{},
                                    UiActionWording wording = UiActionWording::android_control) {
  static constexpr const char* where = "gea::format_ui_action()";
  grid.validate_patches(where);
  const std::int32_t cols = grid.cols, rows = grid.rows;
  const auto quoted = [](const std::string& s) { return detail::quote_escaped(s, detail::OtherControls::keep); };
  const std::string verb = ui_action_verb(action.type, wording);
  if (action.has_patch()) {
    const TapPatch p = action.patch;
    if (p.col < 0 || p.col >= cols || p.row < 0 || p.row >= rows)
      detail::fail<value_error>(where, ": patch (", p.col, ", ", p.row, ") is outside the ", cols,
                                " x ", rows, " grid");
    return verb + " " + std::to_string(p.col) + " " + std::to_string(p.row);
  }
  switch (action.type) {
    case UiActionType::scroll: return verb + " " + to_string(action.direction);
    case UiActionType::open_app:
      if (action.text.empty()) detail::fail<value_error>(where, ": open_app has an empty app name");
      return verb + " " + quoted(action.text);
    case UiActionType::input_text: return verb + " " + quoted(action.text);
    case UiActionType::navigate_home:
    case UiActionType::navigate_back:
    case UiActionType::wait: return verb;
    default: break;
  }
  detail::fail<value_error>(where, ": action type ", int(action.type), " is not one of the 8 action types");
}

/// Reads the model's text back into an action, in `wording`'s verbs: the
/// click is "click" (android_control) or "tap" (paper), and every other verb
/// reads in either spelling. Tolerant in form: any case,
/// a space for the underscore of a verb (`long press`, `navigate home`), any
/// run of spaces or tabs between words, leading white space, and anything
/// after a complete action (an end-of-turn token, a second line) is ignored;
/// an app name or text may also be given unquoted, running to the end of the
/// line. Strict in meaning: an unknown verb, a missing argument, a patch index
/// outside the grid's cols x rows (its screen size is not read), an unknown
/// scroll direction or an unterminated quote is a value_error quoting the text.
inline UiAction parse_ui_action(std::string_view text, const TapGrid& grid = TapGrid{},
                                UiActionWording wording = UiActionWording::android_control) {
  grid.validate_patches("gea::parse_ui_action()");
  return detail::ui::UiActionScanner(text, grid, wording).action();
}

}  // namespace gea
