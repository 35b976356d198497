// gea/gui_json.hpp: Android Control's raw JSON actions <-> gea::UiAction.
//
// Android Control (Li et al. 2024) stores each step's action as a JSON object:
// `action_type` (click, long_press, scroll, open_app, input_text,
// navigate_home, navigate_back, wait), `x` and `y` in pixels for click and
// long_press, `direction` (up, down, left, right) for scroll, `app_name` for
// open_app and `text` for input_text (gea_facts.md, "Android Control"). Taps
// become patches of a TapGrid built from that screenshot's size. This header
// is apart from <gea/gui.hpp> because it includes nlohmann/json.
#pragma once

#include <cmath>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>

#include "gea/error.hpp"
#include "gea/gui.hpp"

namespace gea {

namespace detail {
namespace ui {

inline const nlohmann::json& json_field(const nlohmann::json& j, const char* key,
                                        const char* where) {
  const auto it = j.find(key);
  if (it == j.end())
    fail<format_error>(where, ": ", j.at("action_type").get<std::string>(), " needs '", key,
                       "', got ", j.dump());
  return *it;
}

inline std::string json_string(const nlohmann::json& j, const char* key, const char* where) {
  const nlohmann::json& v = json_field(j, key, where);
  if (!v.is_string())
    fail<format_error>(where, ": '", key, "' must be a string, got ", v.dump());
  return v.get<std::string>();
}

inline double json_number(const nlohmann::json& j, const char* key, const char* where) {
  const nlohmann::json& v = json_field(j, key, where);
  if (!v.is_number())
    fail<format_error>(where, ": '", key, "' must be a number, got ", v.dump());
  return v.get<double>();
}

}  // namespace ui
}  // namespace detail

/// The action of one Android Control step. Taps are mapped to the patch of
/// `grid` (the step's screen size) that holds (x, y); a tap off the screen is
/// a value_error, or is clamped with OutOfScreen::clamp. A malformed object
/// (no or unknown action_type, a missing or mistyped argument, an empty app
/// name) is a format_error. Fields the type does not use are ignored.
inline UiAction action_from_android_control(const nlohmann::json& j, const TapGrid& grid,
                                            OutOfScreen off_screen = OutOfScreen::error) {
  static constexpr const char* where = "gea::action_from_android_control()";
  grid.validate(where);
  if (!j.is_object()) detail::fail<format_error>(where, ": expected a JSON object, got ", j.dump());
  const auto type_it = j.find("action_type");
  if (type_it == j.end() || !type_it->is_string())
    detail::fail<format_error>(where, ": expected a string 'action_type', got ", j.dump());
  const std::string name = type_it->get<std::string>();
  ActionType type{};
  try {
    type = action_type_from_string(name);
  } catch (const value_error& e) {
    detail::fail<format_error>(where, ": ", e.what());
  }
  switch (type) {
    case ActionType::click:
    case ActionType::long_press: {
      const double x = detail::ui::json_number(j, "x", where);
      const double y = detail::ui::json_number(j, "y", where);
      Patch p;
      try {
        p = grid.patch(x, y, off_screen);
      } catch (const value_error& e) {
        detail::fail<value_error>(where, ": ", e.what());
      }
      return type == ActionType::click ? UiAction::click(p) : UiAction::long_press(p);
    }
    case ActionType::scroll: {
      const std::string dir = detail::ui::json_string(j, "direction", where);
      try {
        return UiAction::scroll(scroll_direction_from_string(dir));
      } catch (const value_error& e) {
        detail::fail<format_error>(where, ": ", e.what());
      }
    }
    case ActionType::open_app: {
      std::string app = detail::ui::json_string(j, "app_name", where);
      if (app.empty()) detail::fail<format_error>(where, ": open_app has an empty 'app_name'");
      return UiAction::open_app(std::move(app));
    }
    case ActionType::input_text:
      return UiAction::input_text(detail::ui::json_string(j, "text", where));
    case ActionType::navigate_home: return UiAction::navigate_home();
    case ActionType::navigate_back: return UiAction::navigate_back();
    case ActionType::wait: return UiAction::wait();
  }
  detail::fail<logic_error>(where, ": unhandled action type ", name);
}

/// action_from_android_control() on the JSON text of one action (as the
/// dataset stores it); invalid JSON is a format_error.
inline UiAction parse_android_control_action(std::string_view json_text, const TapGrid& grid,
                                             OutOfScreen off_screen = OutOfScreen::error) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(json_text.begin(), json_text.end());
  } catch (const nlohmann::json::exception& e) {
    detail::fail<format_error>("gea::parse_android_control_action(): invalid JSON ",
                               detail::ui::quote_for_message(json_text), ": ", e.what());
  }
  return action_from_android_control(j, grid, off_screen);
}

/// `action` as an Android Control JSON object; a tap goes to its patch's
/// centre rounded to whole pixels, which stays in the patch whenever patches
/// are wider than a pixel.
inline nlohmann::json action_to_android_control(const UiAction& action, const TapGrid& grid) {
  static constexpr const char* where = "gea::action_to_android_control()";
  grid.validate(where);
  nlohmann::json j = {{"action_type", to_string(action.type)}};
  switch (action.type) {
    case ActionType::click:
    case ActionType::long_press: {
      Pixel c;
      try {
        c = grid.centre(action.patch);
      } catch (const value_error& e) {
        detail::fail<value_error>(where, ": ", e.what());
      }
      j["x"] = std::lround(c.x);
      j["y"] = std::lround(c.y);
      break;
    }
    case ActionType::scroll: j["direction"] = to_string(action.direction); break;
    case ActionType::open_app:
      if (action.text.empty()) detail::fail<value_error>(where, ": open_app has an empty app name");
      j["app_name"] = action.text;
      break;
    case ActionType::input_text: j["text"] = action.text; break;
    default: break;
  }
  return j;
}

}  // namespace gea
