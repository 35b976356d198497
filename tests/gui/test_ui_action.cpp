#include <catch2/catch.hpp>

#include <algorithm>
#include <gea/prompt/builtin_domains.hpp>
#include <gea/gui/ui_action.hpp>
#include <gea/random.hpp>
#include <gea_test.hpp>
#include <string>
#include <utility>
#include <vector>

using gea::UiActionType;
using gea::ScrollDirection;
using gea::UiAction;
using Catch::Contains;

namespace {

struct Case {
  UiAction action;
  const char* text;
};

std::vector<Case> every_type() {
  return {{UiAction::click({12, 31}), "click 12 31"},
          {UiAction::long_press({0, 49}), "long_press 0 49"},
          {UiAction::scroll(ScrollDirection::up), "scroll up"},
          {UiAction::scroll(ScrollDirection::down), "scroll down"},
          {UiAction::scroll(ScrollDirection::left), "scroll left"},
          {UiAction::scroll(ScrollDirection::right), "scroll right"},
          {UiAction::open_app("Gmail"), "open_app \"Gmail\""},
          {UiAction::input_text("hello world"), "input_text \"hello world\""},
          {UiAction::navigate_home(), "navigate_home"},
          {UiAction::navigate_back(), "navigate_back"},
          {UiAction::wait(), "wait"}};
}

// The parse error for `text`, which must be a gea::value_error quoting it.
std::string parse_error(const std::string& text) {
  try {
    gea::parse_ui_action(text);
  } catch (const gea::value_error& e) {
    const std::string msg = e.what();
    REQUIRE_THAT(msg, Contains("gea::parse_ui_action(): "));
    REQUIRE_THAT(msg, Contains("in " + gea::detail::quote_excerpt(text)));
    return msg;
  }
  FAIL("no error for \"" << text << "\"");
  return "";
}

}  // namespace

TEST_CASE("format_ui_action writes the grammar, parse_ui_action reads it back", "[gui]") {
  for (const Case& c : every_type()) {
    INFO(c.text);
    REQUIRE(gea::format_ui_action(c.action) == c.text);
    const UiAction back = gea::parse_ui_action(c.text);
    REQUIRE(back == c.action);
    REQUIRE(back.type == c.action.type);
  }
}

TEST_CASE("parse_ui_action is tolerant of case, spacing and trailing text", "[gui]") {
  using gea::parse_ui_action;
  REQUIRE(parse_ui_action("CLICK 12 31") == UiAction::click({12, 31}));
  REQUIRE(parse_ui_action("  \n click   12 \t 31   ") == UiAction::click({12, 31}));
  REQUIRE(parse_ui_action("Long_Press 3 4") == UiAction::long_press({3, 4}));
  REQUIRE(parse_ui_action("long  press 3 4") == UiAction::long_press({3, 4}));  // a space for the underscore
  REQUIRE(parse_ui_action("click 12 31<|im_end|>") == UiAction::click({12, 31}));
  REQUIRE(parse_ui_action("click 12 31. Then wait.") == UiAction::click({12, 31}));
  REQUIRE(parse_ui_action("click +7 008") == UiAction::click({7, 8}));
  REQUIRE(parse_ui_action("wait\nclick 1 2") == UiAction::wait());
  REQUIRE(parse_ui_action("Scroll DOWN.") == UiAction::scroll(ScrollDirection::down));
  REQUIRE(parse_ui_action("navigate   Back") == UiAction::navigate_back());
  REQUIRE(parse_ui_action("NAVIGATE_HOME</s>") == UiAction::navigate_home());
  REQUIRE(parse_ui_action("open_app \"Google Maps\" and then") == UiAction::open_app("Google Maps"));
  REQUIRE(parse_ui_action("Open App \"Google Maps\"") == UiAction::open_app("Google Maps"));
  // Unquoted, the argument runs to the end of the line.
  REQUIRE(parse_ui_action("open_app Google Maps  \nnext") == UiAction::open_app("Google Maps"));
  REQUIRE(parse_ui_action("input text hello there\r\n") == UiAction::input_text("hello there"));
  // Escaped quotes and backslashes inside the text; the case of the text is kept.
  REQUIRE(parse_ui_action(R"(input_text "say \"Hi\" \\ bye" trailing)") ==
          UiAction::input_text(R"(say "Hi" \ bye)"));
  REQUIRE(parse_ui_action(R"(input_text "a\nb\tc\rd")") == UiAction::input_text("a\nb\tc\rd"));
  // A backslash before another character is kept as written.
  REQUIRE(parse_ui_action(R"(input_text "C:\path")") == UiAction::input_text(R"(C:\path)"));
  REQUIRE(parse_ui_action(R"(input_text "")") == UiAction::input_text(""));
}

TEST_CASE("text actions round-trip any text, escapes included", "[gui]") {
  gea::Rng rng(5);
  const std::string alphabet = "ab Z9\"\\\n\t\r'{}<>|";
  for (int trial = 0; trial < 300; ++trial) {
    std::string s;
    const auto n = rng.below(12);
    for (std::uint64_t i = 0; i < n; ++i) s += alphabet[rng.below(alphabet.size())];
    const UiAction a = UiAction::input_text(s);
    const std::string text = gea::format_ui_action(a);
    INFO(text);
    REQUIRE(text.find('\n') == std::string::npos);  // one line, always
    REQUIRE(gea::parse_ui_action(text) == a);
    if (!s.empty()) REQUIRE(gea::parse_ui_action(gea::format_ui_action(UiAction::open_app(s))) == UiAction::open_app(s));
  }
}

namespace {
// A grid of cols x rows patches without a screen size: the text grammar reads none.
gea::TapGrid patches(std::int32_t cols, std::int32_t rows) {
  gea::TapGrid g;
  g.cols = cols;
  g.rows = rows;
  return g;
}
}  // namespace

TEST_CASE("parse_ui_action reads patch indices against the grid size", "[gui]") {
  REQUIRE(gea::parse_ui_action("click 9 3", patches(10, 4)) == UiAction::click({9, 3}));
  REQUIRE_THAT(
      [] {
        try {
          gea::parse_ui_action("click 10 3", patches(10, 4));
        } catch (const gea::value_error& e) {
          return std::string(e.what());
        }
        return std::string();
      }(),
      Contains("column 10 is outside [0, 10)"));
  REQUIRE(gea::format_ui_action(UiAction::click({9, 3}), patches(10, 4)) == "click 9 3");
  GEA_REQUIRE_THROWS(gea::format_ui_action(UiAction::click({9, 4}), patches(10, 4)), gea::value_error,
                     Contains("gea::format_ui_action(): patch (9, 4) is outside the 10 x 4 grid"));
  GEA_REQUIRE_THROWS(gea::parse_ui_action("wait", patches(0, 4)), gea::value_error,
                     Contains("gea::parse_ui_action(): the grid must have positive cols and rows, got 0 x 4"));
  GEA_REQUIRE_THROWS(gea::format_ui_action(UiAction::wait(), patches(5, -1)), gea::value_error,
                     Contains("gea::format_ui_action(): the grid must have positive"));
  // A whole screen's grid (what a dataset step carries) reads the same: only cols and rows count.
  const gea::TapGrid screen = gea::TapGrid::screen(1080, 2400);
  REQUIRE(gea::format_ui_action(UiAction::click({49, 49}), screen) == "click 49 49");
  REQUIRE(gea::parse_ui_action("long_press 49 0", screen) == UiAction::long_press({49, 0}));
  GEA_REQUIRE_THROWS(gea::parse_ui_action("click 50 0", screen), gea::value_error,
                     Contains("column 50 is outside [0, 50)"));
}

TEST_CASE("parse_ui_action is strict about meaning", "[gui]") {
  const std::string verbs =
      "(expected click, long_press, scroll, open_app, input_text, navigate_home, navigate_back or wait in the "
      "android_control wording)";
  // Unknown verbs.
  REQUIRE_THAT(parse_error("tap 3 4"), Contains("unknown verb 'tap' " + verbs));
  REQUIRE_THAT(parse_error("waiting"), Contains("unknown verb 'waiting'"));
  REQUIRE_THAT(parse_error("click12 31"), Contains("unknown verb 'click12'"));
  REQUIRE_THAT(parse_error("long 3 4"), Contains("unknown verb 'long 3'"));
  REQUIRE_THAT(parse_error("long tap 3 4"), Contains("unknown verb 'long tap'"));
  REQUIRE_THAT(parse_error("long_tap 3 4"), Contains("unknown verb 'long_tap'"));
  REQUIRE_THAT(parse_error("open Gmail"), Contains("unknown verb 'open gmail'"));
  REQUIRE_THAT(parse_error("input \"x\""), Contains("unknown verb 'input'"));
  REQUIRE_THAT(parse_error("navigate_up"), Contains("unknown verb 'navigate_up'"));
  REQUIRE_THAT(parse_error("*click 3 4"), Contains("no verb"));
  REQUIRE_THAT(parse_error(""), Contains("no action in \"\""));
  REQUIRE_THAT(parse_error(" \n\t "), Contains("no action"));
  // Patch indices outside the grid.
  REQUIRE_THAT(parse_error("click 50 3"), Contains("column 50 is outside [0, 50)"));
  REQUIRE_THAT(parse_error("click 3 50"), Contains("row 50 is outside [0, 50)"));
  REQUIRE_THAT(parse_error("long_press -1 2"), Contains("column -1 is outside [0, 50)"));
  REQUIRE_THAT(parse_error("click 99999999999999999999999 3"), Contains("column 99999999999999999999999 is outside [0, 50)"));
  // Missing or malformed arguments.
  REQUIRE_THAT(parse_error("click"), Contains("missing column (expected an integer)"));
  REQUIRE_THAT(parse_error("click 12"), Contains("missing row"));
  REQUIRE_THAT(parse_error("click 12, 31"), Contains("bad row ','"));
  REQUIRE_THAT(parse_error("click x 3"), Contains("bad column 'x'"));
  REQUIRE_THAT(parse_error("click 12 31x"), Contains("bad row '31x'"));
  REQUIRE_THAT(parse_error("click 1.5 3"), Contains("bad column '1.5'"));
  REQUIRE_THAT(parse_error("click 12 31.5"), Contains("bad row '31.5'"));
  REQUIRE_THAT(parse_error("click - 3"), Contains("bad column '-'"));
  REQUIRE_THAT(parse_error("scroll"), Contains("missing scroll direction"));
  REQUIRE_THAT(parse_error("scroll sideways"), Contains("unknown scroll direction 'sideways' (expected up, down, left or right)"));
  REQUIRE_THAT(parse_error("scroll downward"), Contains("unknown scroll direction 'downward'"));
  REQUIRE_THAT(parse_error("open_app"), Contains("missing app name"));
  REQUIRE_THAT(parse_error("open_app   \nGmail"), Contains("missing app name"));
  REQUIRE_THAT(parse_error("open_app \"\""), Contains("empty app name"));
  REQUIRE_THAT(parse_error("input_text"), Contains("missing text"));
  REQUIRE_THAT(parse_error("input_text \"abc"), Contains("unterminated quoted text"));
  REQUIRE_THAT(parse_error(R"(input_text "abc\")"), Contains("unterminated quoted text"));
  REQUIRE_THAT(parse_error("open_app \"Gmail"), Contains("unterminated quoted app name"));
  REQUIRE_THAT(parse_error("navigate"), Contains("navigate needs home or back"));
  REQUIRE_THAT(parse_error("navigate up"), Contains("unknown navigation 'up' (expected home or back)"));
}

TEST_CASE("parse errors quote long or multi-line text briefly", "[gui]") {
  const std::string msg = parse_error("jump\n" + std::string(500, 'x'));
  REQUIRE_THAT(msg, Contains("in \"jump\\nxxx"));
  REQUIRE_THAT(msg, Contains("xxx\"... (505 bytes)"));
  REQUIRE(msg.size() < 400);
}

TEST_CASE("format_ui_action refuses actions that would not parse back", "[gui]") {
  GEA_REQUIRE_THROWS(gea::format_ui_action(UiAction::click({50, 0})), gea::value_error,
                     Contains("patch (50, 0) is outside the 50 x 50 grid"));
  GEA_REQUIRE_THROWS(gea::format_ui_action(UiAction::long_press({0, -2})), gea::value_error,
                     Contains("patch (0, -2)"));
  GEA_REQUIRE_THROWS(gea::format_ui_action(UiAction::open_app("")), gea::value_error,
                     Contains("gea::format_ui_action(): open_app has an empty app name"));
}

TEST_CASE("UiAction equality looks only at the fields of its type", "[gui]") {
  UiAction a = UiAction::wait(), b = UiAction::wait();
  b.patch = {3, 3};
  b.text = "ignored";
  REQUIRE(a == b);
  REQUIRE(UiAction::click({1, 2}) != UiAction::long_press({1, 2}));
  REQUIRE(UiAction::click({1, 2}) != UiAction::click({2, 1}));
  REQUIRE(UiAction::open_app("A") != UiAction::input_text("A"));
  REQUIRE(UiAction::scroll(ScrollDirection::up) != UiAction::scroll(ScrollDirection::down));
}

TEST_CASE("action type and direction names follow Android Control", "[gui]") {
  for (UiActionType t : gea::ui_action_types) REQUIRE(gea::from_string<gea::UiActionType>(gea::to_string(t)) == t);
  REQUIRE(std::string(gea::to_string(UiActionType::long_press)) == "long_press");
  GEA_REQUIRE_THROWS(gea::from_string<gea::UiActionType>("swipe"), gea::value_error,
                     Contains("gea::from_string<gea::UiActionType>(): 'swipe' is not one of click, long_press, scroll, open_app, input_text, "
                              "navigate_home, navigate_back, wait"));
  REQUIRE(gea::from_string<gea::ScrollDirection>("left") == ScrollDirection::left);
  GEA_REQUIRE_THROWS(gea::from_string<gea::ScrollDirection>("Up"), gea::value_error,
                     Contains("gea::from_string<gea::ScrollDirection>(): 'Up' is not one of up, down, left, right"));
}

TEST_CASE("the text actions start with the android_control domain's action words", "[gui]") {
  // The constrained decoder lets a mixed action start only with one of these
  // words, so every formatted action must, with the word of its own type.
  const gea::Domain& d = gea::builtin_domains().at("android_control");
  REQUIRE(d.action_words.size() == gea::ui_action_types.size());
  for (const Case& c : every_type()) {
    const std::string text = gea::format_ui_action(c.action);
    const std::string word = gea::to_string(c.action.type);
    INFO(text);
    REQUIRE(std::find(d.action_words.begin(), d.action_words.end(), word) != d.action_words.end());
    REQUIRE(text.compare(0, word.size(), word) == 0);
    REQUIRE((text.size() == word.size() || text[word.size()] == ' '));
  }
}

TEST_CASE("format_ui_action rejects an action type outside the enum", "[gui]") {
  gea::UiAction bad;
  bad.type = static_cast<gea::UiActionType>(42);
  GEA_REQUIRE_THROWS(gea::format_ui_action(bad), gea::value_error,
                     Catch::Contains("gea::format_ui_action(): action type 42"));
}

TEST_CASE("The paper's wording: tap, long press, input text, ...", "[gui]") {
  using gea::UiActionWording;
  const UiActionWording paper = UiActionWording::paper;
  const std::vector<std::pair<UiAction, std::string>> cases = {
      {UiAction::click({46, 46}), "tap 46 46"},
      {UiAction::long_press({3, 4}), "long press 3 4"},
      {UiAction::scroll(gea::ScrollDirection::up), "scroll up"},
      {UiAction::open_app("Google Maps"), "open app \"Google Maps\""},
      {UiAction::input_text("hello"), "input text \"hello\""},
      {UiAction::navigate_home(), "navigate home"},
      {UiAction::navigate_back(), "navigate back"},
      {UiAction::wait(), "wait"}};
  for (const auto& [action, text] : cases) {
    CHECK(gea::format_ui_action(action, gea::TapGrid{}, paper) == text);
    CHECK(gea::parse_ui_action(text, gea::TapGrid{}, paper) == action);
  }
  // The paper's example: the action type's name, then the arguments.
  CHECK(gea::parse_ui_action("Tap 46 46", gea::TapGrid{}, paper) == UiAction::click({46, 46}));
  // The click's word is the wording's; the others read in either spelling.
  CHECK(gea::parse_ui_action("long_press 1 2", gea::TapGrid{}, paper) == UiAction::long_press({1, 2}));
  GEA_REQUIRE_THROWS(gea::parse_ui_action("click 1 2", gea::TapGrid{}, paper), gea::value_error,
                     Contains("unknown verb 'click' (expected tap, long press, scroll, open app, input text, "
                              "navigate home, navigate back or wait in the paper wording)"));
  GEA_REQUIRE_THROWS(gea::parse_ui_action("tap 46 46"), gea::value_error, Contains("unknown verb 'tap'"));
  CHECK(gea::format_ui_action(UiAction::click({46, 46})) == "click 46 46");  // the default: android_control
  CHECK(std::string(gea::ui_action_verb(gea::UiActionType::input_text, paper)) == "input text");
  CHECK(std::string(gea::ui_action_verb(gea::UiActionType::input_text, UiActionWording::android_control)) ==
        "input_text");
  CHECK(gea::from_string<gea::UiActionWording>("paper") == paper);
  GEA_REQUIRE_THROWS(gea::from_string<gea::UiActionWording>("tap"), gea::value_error, Contains("gea::from_string<gea::UiActionWording>(): 'tap' is not one of android_control, paper"));
}
