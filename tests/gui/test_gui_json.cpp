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

struct SequenceStep {
  const char* json;
  UiAction action;
  const char* text;
};

// One step of every type, on a 1080 x 2400 screen (patches 21.6 x 48 px).
std::vector<SequenceStep> every_type() {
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
  for (const SequenceStep& s : every_type()) {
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
  for (const SequenceStep& s : every_type()) {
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
  REQUIRE_THAT(error_of(R"({"action_type": "swipe"})"), Contains("/action_type: gea::from_string<gea::UiActionType>(): 'swipe' is not one of click, long_press, scroll, open_app, input_text, navigate_home, navigate_back, wait"));
  REQUIRE_THAT(error_of(R"({"action_type": "click", "y": 4})"), Contains("/x: is missing (click needs it)"));
  REQUIRE_THAT(error_of(R"({"action_type": "long_press", "x": 4})"), Contains("/y: is missing (long_press needs it)"));
  REQUIRE_THAT(error_of(R"({"action_type": "click", "x": "4", "y": 4})"), Contains("/x: expected a number, got string \"4\""));
  REQUIRE_THAT(error_of(R"({"action_type": "scroll"})"), Contains("/direction: is missing (scroll needs it)"));
  REQUIRE_THAT(error_of(R"({"action_type": "scroll", "direction": "sideways"})"), Contains("/direction: gea::from_string<gea::ScrollDirection>(): 'sideways' is not one of up, down, left, right"));
  REQUIRE_THAT(error_of(R"({"action_type": "scroll", "direction": 1})"), Contains("/direction: expected a string, got number 1"));
  REQUIRE_THAT(error_of(R"({"action_type": "open_app"})"), Contains("/app_name: is missing (open_app needs it)"));
  REQUIRE_THAT(error_of(R"({"action_type": "open_app", "app_name": ""})"), Contains("/app_name: open_app has an empty app name"));
  REQUIRE_THAT(error_of(R"({"action_type": "input_text", "text": null})"), Contains("/text: expected a string, got null"));
  REQUIRE_THAT(error_of(R"({"action_type": "input_text"})"), Contains("/text: is missing (input_text needs it)"));
  // Fields another type uses, or that gea does not read, are ignored.
  REQUIRE(gea::parse_android_control_action(R"({"action_type": "wait", "x": 3, "element_id": 7})", grid) ==
          UiAction::wait());
}

TEST_CASE("Android Control JSON: numbers outside int range are errors, never a conversion", "[gui][json][errors]") {
  const TapGrid g = TapGrid::screen(1080, 2400);
  // Coordinates: huge, negative huge, beyond double (the parser), NaN and Inf in memory.
  for (const char* x : {"1e300", "-1e300", "18446744073709551615", "-9223372036854775808"})
    GEA_REQUIRE_THROWS(gea::parse_android_control_action(std::string(R"({"action_type":"click","x":)") + x +
                                                             R"(,"y":5})", g),
                       gea::value_error, Contains("outside the screen"));
  REQUIRE(gea::parse_android_control_action(R"({"action_type":"click","x":1e300,"y":-1e300})", g,
                                            OutOfScreen::clamp) == UiAction::click({49, 0}));
  GEA_REQUIRE_THROWS(gea::parse_android_control_action(R"({"action_type":"click","x":1e400,"y":5})", g),
                     gea::format_error, Contains("gea::parse_android_control_action()"));
  for (double bad : {double(NAN), double(INFINITY), -double(INFINITY)}) {
    const nlohmann::json j = {{"action_type", "click"}, {"x", bad}, {"y", 5}};
    GEA_REQUIRE_THROWS(gea::action_from_android_control(j, g, OutOfScreen::clamp), gea::value_error,
                       Contains("is not finite"));
  }
  // Screen sizes from an episode: integers in [1, 2^31 - 1] only.
  const auto episode = [](const char* w, const char* h) {
    return nlohmann::json::parse(std::string(R"({"screenshot_widths":[1080, )") + w +
                                 R"(], "screenshot_heights":[2400, )" + h + "]}");
  };
  const TapGrid s = gea::screen_from_android_control(episode("720", "1280"), 1);
  REQUIRE(s.width == 720);
  REQUIRE(s.height == 1280);
  REQUIRE(s.cols == 50);
  REQUIRE(gea::screen_from_android_control(episode("720", "1280"), 0).width == 1080);
  for (const char* w : {"1e300", "4294967297", "2147483648", "0", "-1", "1080.5", "\"1080\"", "null"})
    GEA_REQUIRE_THROWS(gea::screen_from_android_control(episode(w, "1280"), 1), gea::format_error,
                       Contains("/screenshot_widths/1"));
  GEA_REQUIRE_THROWS(gea::screen_from_android_control(episode("720", "-9223372036854775808"), 1),
                     gea::format_error, Contains("/screenshot_heights/1: expected an integer in [1, 2147483647]"));
  GEA_REQUIRE_THROWS(gea::screen_from_android_control(episode("720", "1280"), 2), gea::format_error,
                     Contains("has 2 entries, no step 2"));
  GEA_REQUIRE_THROWS(gea::screen_from_android_control(nlohmann::json::parse(R"({"screenshot_widths":7})"), 0),
                     gea::format_error, Contains("/screenshot_widths: expected an array"));
  GEA_REQUIRE_THROWS(gea::screen_from_android_control(nlohmann::json::parse(R"({"screenshot_widths":[1]})"), 0),
                     gea::format_error, Contains("screenshot_heights"));
  // A grid far finer than the screen, and the screen at int's limit, stay exact.
  TapGrid big;
  big.cols = big.rows = std::numeric_limits<std::int32_t>::max();
  big.width = big.height = std::numeric_limits<std::int32_t>::max();
  REQUIRE(big.patch(1e300, 0.0, OutOfScreen::clamp) == gea::TapPatch{big.cols - 1, 0});
  REQUIRE(big.patch(double(big.width), double(big.height)) == gea::TapPatch{big.cols - 1, big.rows - 1});
}
