// gea/gui/android_control_json.hpp: Android Control's raw JSON actions <-> gea::UiAction.
//
// Android Control (Li et al. 2024) stores each step's action as a JSON object:
// `action_type` (click, long_press, scroll, open_app, input_text,
// navigate_home, navigate_back, wait), `x` and `y` in pixels for click and
// long_press, `direction` (up, down, left, right) for scroll, `app_name` for
// open_app and `text` for input_text (docs/paper.md, "Android Control"). Taps
// become patches of a TapGrid built from that screenshot's size. This header
// is apart from <gea/gui/ui_action.hpp> because it includes nlohmann/json.
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>

#include "gea/detail/json_reader.hpp"
#include "gea/detail/json_writer.hpp"
#include "gea/error.hpp"
#include "gea/gui/tap_grid.hpp"
#include "gea/gui/ui_action.hpp"

namespace gea {

/// The action of one Android Control step. Taps are mapped to the patch of
/// `grid` (the step's screen size) that holds (x, y); a tap off the screen is
/// a value_error, or is clamped with OutOfScreen::clamp. A malformed object
/// (no or unknown action_type, a missing or mistyped argument, an empty app
/// name) is a format_error whose message gives the JSON pointer. Other fields
/// are ignored: the dataset's records carry more than gea reads (element_id),
/// so this reader alone in gea is not strict about unknown keys.
inline UiAction action_from_android_control(const nlohmann::json& j, const TapGrid& grid,
                                            OutOfScreen off_screen = OutOfScreen::error) {
  static constexpr const char* where = "gea::action_from_android_control()";
  grid.validate(where);
  const detail::JsonReader r(where, "");
  r.object(j, "");  // not only_keys(): the dataset's records carry more fields (element_id)
  const std::string name = r.string(j, "", "action_type");
  const UiActionType type = r.convert("/action_type", [&] { return from_string<UiActionType>(name); });
  auto require = [&](const char* key) {
    if (!r.optional(j, "", key)) r.fail(detail::json_child("", key), "is missing (", name, " needs it)");
  };
  switch (type) {
    case UiActionType::click:
    case UiActionType::long_press: {
      require("x");
      require("y");
      const double x = r.number(j, "", "x");
      const double y = r.number(j, "", "y");
      TapPatch p;
      try {
        p = grid.patch(x, y, off_screen);
      } catch (const value_error& e) {
        detail::fail<value_error>(where, ": ", e.what());
      }
      return type == UiActionType::click ? UiAction::click(p) : UiAction::long_press(p);
    }
    case UiActionType::scroll: {
      require("direction");
      const std::string dir = r.string(j, "", "direction");
      return UiAction::scroll(r.convert("/direction", [&] { return from_string<ScrollDirection>(dir); }));
    }
    case UiActionType::open_app: {
      require("app_name");
      std::string app = r.string(j, "", "app_name");
      if (app.empty()) r.fail("/app_name", "open_app has an empty app name");
      return UiAction::open_app(std::move(app));
    }
    case UiActionType::input_text:
      require("text");
      return UiAction::input_text(r.string(j, "", "text"));
    case UiActionType::navigate_home: return UiAction::navigate_home();
    case UiActionType::navigate_back: return UiAction::navigate_back();
    case UiActionType::wait: return UiAction::wait();
  }
  detail::fail<logic_error>(where, ": unhandled action type ", name);
}

/// The TapGrid (GEA's 50 x 50) of step `step` of an Android Control episode
/// object, from its "screenshot_widths" and "screenshot_heights" arrays. A
/// missing array, a step past its end, or a size that is not an integer in
/// [1, 2^31 - 1] (1e300, 1080.5, -1, a string) is a format_error naming the
/// JSON pointer: sizes never reach an int conversion unchecked.
inline TapGrid screen_from_android_control(const nlohmann::json& episode, std::size_t step) {
  static constexpr const char* where = "gea::screen_from_android_control()";
  const detail::JsonReader r(where, "");
  r.object(episode, "");
  auto size = [&](const char* key) {
    const nlohmann::json& a = r.member(episode, "", key);
    const std::string path = detail::json_child("", key);
    if (!a.is_array()) r.fail(path, "expected an array, got ", detail::describe_json(a));
    if (step >= a.size()) r.fail(path, "has ", a.size(), " entries, no step ", step);
    return std::int32_t(r.integer_value(a[step], path + "/" + std::to_string(step), 1,
                                        std::numeric_limits<std::int32_t>::max()));
  };
  const std::int32_t width = size("screenshot_widths");
  const std::int32_t height = size("screenshot_heights");
  return TapGrid::screen(width, height);
}

/// action_from_android_control() on the JSON text of one action (as the
/// dataset stores it); invalid JSON is a format_error.
inline UiAction parse_android_control_action(std::string_view json_text, const TapGrid& grid,
                                             OutOfScreen off_screen = OutOfScreen::error) {
  const nlohmann::json j = detail::parse_json(json_text, "gea::parse_android_control_action()",
                                              detail::quote_excerpt(json_text));
  return action_from_android_control(j, grid, off_screen);
}

/// `action` as an Android Control JSON object; a tap goes to its patch's
/// centre rounded to whole pixels, which stays in the patch whenever patches
/// are wider than a pixel. A text or app name that is not valid UTF-8 is a
/// value_error here rather than nlohmann's type_error at the caller's dump().
inline nlohmann::json action_to_android_control(const UiAction& action, const TapGrid& grid) {
  static constexpr const char* where = "gea::action_to_android_control()";
  grid.validate(where);
  nlohmann::json j = {{"action_type", to_string(action.type)}};
  switch (action.type) {
    case UiActionType::click:
    case UiActionType::long_press: {
      ScreenPixel c;
      try {
        c = grid.centre(action.patch);
      } catch (const value_error& e) {
        detail::fail<value_error>(where, ": ", e.what());
      }
      j["x"] = std::lround(c.x);
      j["y"] = std::lround(c.y);
      break;
    }
    case UiActionType::scroll: j["direction"] = to_string(action.direction); break;
    case UiActionType::open_app:
      if (action.text.empty()) detail::fail<value_error>(where, ": open_app has an empty app name");
      detail::require_utf8(action.text, where, "app name");
      j["app_name"] = action.text;
      break;
    case UiActionType::input_text:
      detail::require_utf8(action.text, where, "text");
      j["text"] = action.text;
      break;
    default: break;
  }
  return j;
}

}  // namespace gea
