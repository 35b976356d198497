#include <catch2/catch.hpp>

#include <gea/gui/android_control_json.hpp>
#include <gea_test.hpp>
#include <string>
#include <vector>

using gea::OutOfScreen;
using gea::ScrollDirection;
using gea::TapGrid;
using gea::UiAction;
using Catch::Contains;

namespace {

struct Step {
  const char* json;
  UiAction action;
  const char* text;
};

// One step of every type, on a 1080 x 2400 screen (patches 21.6 x 48 px).
std::vector<Step> every_type() {
  return {
      {R"({"action_type":"click","x":561,"y":535})", UiAction::click({25, 11}), "click 25 11"},
      {R"({"action_type":"long_press","x":10,"y":2399})", UiAction::long_press({0, 49}), "long_press 0 49"},
      {R"({"action_type":"scroll","direction":"up"})", UiAction::scroll(ScrollDirection::up), "scroll up"},
      {R"({"action_type":"scroll","direction":"down"})", UiAction::scroll(ScrollDirection::down), "scroll down"},
      {R"({"action_type":"scroll","direction":"left"})", UiAction::scroll(ScrollDirection::left), "scroll left"},
      {R"({"action_type":"scroll","direction":"right"})", UiAction::scroll(ScrollDirection::right), "scroll right"},
      {R"({"action_type":"open_app","app_name":"Zoho Meeting"})", UiAction::open_app("Zoho Meeting"),
       R"(open_app "Zoho Meeting")"},
      {R"({"action_type":"input_text","text":"say \"hi\""})", UiAction::input_text("say \"hi\""),
       R"(input_text "say \"hi\"")"},
      {R"({"action_type":"navigate_home"})", UiAction::navigate_home(), "navigate_home"},
      {R"({"action_type":"navigate_back"})", UiAction::navigate_back(), "navigate_back"},
      {R"({"action_type":"wait"})", UiAction::wait(), "wait"},
  };
}

}  // namespace

TEST_CASE("Android Control JSON -> action -> text -> action, every type", "[gui]") {
  const TapGrid grid = TapGrid::screen(1080, 2400);
  for (const Step& s : every_type()) {
    INFO(s.json);
    const UiAction a = gea::parse_android_control_action(s.json, grid);
    REQUIRE(a == s.action);
    const std::string text = gea::format_ui_action(a);
    REQUIRE(text == s.text);
    REQUIRE(gea::parse_ui_action(text) == a);
  }
}

TEST_CASE("action -> Android Control JSON -> action, every type", "[gui]") {
  const TapGrid grid = TapGrid::screen(1080, 2400);
  for (const Step& s : every_type()) {
    const nlohmann::json j = gea::action_to_android_control(s.action, grid);
    INFO(j.dump());
    REQUIRE(j.at("action_type") == gea::to_string(s.action.type));
    REQUIRE(gea::action_from_android_control(j, grid) == s.action);
  }
  // A tap goes to its patch's centre in whole pixels.
  const nlohmann::json tap = gea::action_to_android_control(UiAction::click({25, 11}), grid);
  REQUIRE(tap.at("x") == 551);  // 25.5 * 21.6 = 550.8
  REQUIRE(tap.at("y") == 552);  // 11.5 * 48
  for (std::int32_t c = 0; c < 50; ++c)
    for (std::int32_t r = 0; r < 50; ++r) {
      const UiAction a = UiAction::long_press({c, r});
      REQUIRE(gea::action_from_android_control(gea::action_to_android_control(a, grid), grid) == a);
    }
  GEA_REQUIRE_THROWS(gea::action_to_android_control(UiAction::click({50, 1}), grid), gea::value_error,
                     Contains("gea::action_to_android_control(): gea::TapGrid::centre(): patch (50, 1)"));
  GEA_REQUIRE_THROWS(gea::action_to_android_control(UiAction::open_app(""), grid), gea::value_error,
                     Contains("empty app name"));
}

TEST_CASE("Android Control taps use the screenshot's own size", "[gui]") {
  const std::string tap = R"({"action_type":"click","x":540,"y":1200})";
  REQUIRE(gea::parse_android_control_action(tap, TapGrid::screen(1080, 2400)) == UiAction::click({25, 25}));
  REQUIRE(gea::parse_android_control_action(tap, TapGrid::screen(1080, 1920)) == UiAction::click({25, 31}));
  // Fractional pixels and extra fields are fine.
  REQUIRE(gea::parse_android_control_action(
              R"({"action_type":"click","x":21.7,"y":0.0,"element_id":3})",
              TapGrid::screen(1080, 1920)) == UiAction::click({1, 0}));
}

TEST_CASE("Android Control taps off the screen: an error, or clamped by option", "[gui]") {
  const TapGrid grid = TapGrid::screen(1080, 1920);
  const std::string off = R"({"action_type":"click","x":1200,"y":100})";
  GEA_REQUIRE_THROWS(gea::parse_android_control_action(off, grid), gea::value_error,
                     Contains("gea::action_from_android_control(): gea::TapGrid::patch(): x = 1200 is outside the screen [0, 1080]"));
  REQUIRE(gea::parse_android_control_action(off, grid, OutOfScreen::clamp) == UiAction::click({49, 2}));
  GEA_REQUIRE_THROWS(gea::parse_android_control_action(off, TapGrid{}), gea::value_error,
                     Contains("gea::action_from_android_control(): the screen must have a positive width"));
}

TEST_CASE("malformed Android Control actions are format errors", "[gui]") {
  const TapGrid grid = TapGrid::screen(1080, 1920);
  const auto error_of = [&](const std::string& json) {
    try {
      gea::parse_android_control_action(json, grid);
    } catch (const gea::format_error& e) {
      const std::string msg = e.what();
      REQUIRE_THAT(msg, Contains("gea::action_from_android_control(): "));
      return msg;
    }
    FAIL("no format_error for " << json);
    return std::string();
  };
  GEA_REQUIRE_THROWS(gea::parse_android_control_action(R"({"action_type": "click", "x": 3)", grid),
                     gea::format_error,
                     Contains(R"(gea::parse_android_control_action(): "{\"action_type\": \"click\", \"x\": 3": not valid JSON (byte )"));
  REQUIRE_THAT(error_of("[1, 2]"), Contains("/: expected an object, got an array of 2 values"));
  REQUIRE_THAT(error_of(R"({"x": 3, "y": 4})"), Contains("/action_type: is missing"));
  REQUIRE_THAT(error_of(R"({"action_type": 3})"), Contains("/action_type: expected a string, got number 3"));
  REQUIRE_THAT(error_of(R"({"action_type": "swipe"})"), Contains("/action_type: gea::action_type_from_string(): unknown action type 'swipe'"));
  REQUIRE_THAT(error_of(R"({"action_type": "click", "y": 4})"), Contains("/x: is missing (click needs it)"));
  REQUIRE_THAT(error_of(R"({"action_type": "long_press", "x": 4})"), Contains("/y: is missing (long_press needs it)"));
  REQUIRE_THAT(error_of(R"({"action_type": "click", "x": "4", "y": 4})"), Contains("/x: expected a number, got string \"4\""));
  REQUIRE_THAT(error_of(R"({"action_type": "scroll"})"), Contains("/direction: is missing (scroll needs it)"));
  REQUIRE_THAT(error_of(R"({"action_type": "scroll", "direction": "sideways"})"), Contains("/direction: gea::scroll_direction_from_string(): unknown direction 'sideways'"));
  REQUIRE_THAT(error_of(R"({"action_type": "scroll", "direction": 1})"), Contains("/direction: expected a string, got number 1"));
  REQUIRE_THAT(error_of(R"({"action_type": "open_app"})"), Contains("/app_name: is missing (open_app needs it)"));
  REQUIRE_THAT(error_of(R"({"action_type": "open_app", "app_name": ""})"), Contains("/app_name: open_app has an empty app name"));
  REQUIRE_THAT(error_of(R"({"action_type": "input_text", "text": null})"), Contains("/text: expected a string, got null"));
  REQUIRE_THAT(error_of(R"({"action_type": "input_text"})"), Contains("/text: is missing (input_text needs it)"));
  // Fields another type uses, or that gea does not read, are ignored.
  REQUIRE(gea::parse_android_control_action(R"({"action_type": "wait", "x": 3, "element_id": 7})", grid) ==
          UiAction::wait());
}
