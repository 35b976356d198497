// gea/gui/step_metric.hpp: Android Control's per-step accuracy.
//
// A step is scored correct under the dataset's rules (docs/paper.md, "Android
// Control"): a tap within 5 patches horizontally and vertically of the truth,
// text when either string contains the other.
#pragma once

#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "gea/error.hpp"
#include "gea/gui/tap_grid.hpp"
#include "gea/gui/ui_action.hpp"

namespace gea {

namespace detail {
namespace ui {

inline bool contains(std::string_view hay, std::string_view needle, bool ignore_case) {
  if (!ignore_case) return hay.find(needle) != std::string_view::npos;
  return lowered(hay).find(lowered(needle)) != std::string::npos;
}

}  // namespace ui
}  // namespace detail

/// When a predicted action counts as correct (Android Control's step metric).
struct StepMatchOptions {
  /// A tap or long press is correct when both patch coordinates are within
  /// this many patches of the truth (GEA: 5).
  std::int32_t tap_tolerance = 5;
  /// Whether input text is compared ignoring ASCII case. The rule ("either
  /// string contains the other") does not say; false reads it literally.
  bool text_ignore_case = false;

  void validate() const {
    if (tap_tolerance < 0)
      detail::fail<value_error>("gea::StepMatchOptions::validate(): tap_tolerance must be >= 0, got ",
                                tap_tolerance);
  }
};

/// Whether `predicted` is a correct step for `truth`: the types match and,
/// for taps and long presses, both coordinates are within the tolerance; for
/// input text, either string contains the other (so an empty string matches
/// any, as the rule reads); for scroll, the direction matches; for open app,
/// the names match ignoring ASCII case.
inline bool step_correct(const UiAction& predicted, const UiAction& truth, const StepMatchOptions& match = {}) {
  match.validate();
  if (predicted.type != truth.type) return false;
  switch (truth.type) {
    case UiActionType::click:
    case UiActionType::long_press:
      return patch_distance(predicted.patch, truth.patch) <= match.tap_tolerance;
    case UiActionType::scroll: return predicted.direction == truth.direction;
    case UiActionType::open_app: return detail::ui::equal_ignoring_case(predicted.text, truth.text);
    case UiActionType::input_text:
      return detail::ui::contains(predicted.text, truth.text, match.text_ignore_case) ||
             detail::ui::contains(truth.text, predicted.text, match.text_ignore_case);
    default: return true;
  }
}

/// Per-step accuracy, overall and per action type of the truth.
class StepAccuracy {
 public:
  struct Count {
    std::int64_t correct = 0;
    std::int64_t total = 0;
    /// correct / total; NaN when no step was counted.
    double rate() const { return total == 0 ? std::nan("") : double(correct) / double(total); }
  };

  explicit StepAccuracy(StepMatchOptions match = {}) : match_(match) { match.validate(); }

  /// Scores one step and returns whether it was correct.
  bool add(const UiAction& predicted, const UiAction& truth) {
    const bool ok = step_correct(predicted, truth, match_);
    count(truth.type, ok);
    return ok;
  }
  /// Counts a step whose prediction could not be read as an action: wrong.
  void add_unparsed(const UiAction& truth) { count(truth.type, false); }

  /// Adds another accumulator's counts (e.g. one per worker).
  void merge(const StepAccuracy& other) {
    for (std::size_t i = 0; i < by_type_.size(); ++i) {
      by_type_[i].correct += other.by_type_[i].correct;
      by_type_[i].total += other.by_type_[i].total;
    }
  }

  Count overall() const {
    Count c;
    for (const Count& t : by_type_) {
      c.correct += t.correct;
      c.total += t.total;
    }
    return c;
  }
  Count of(UiActionType t) const { return by_type_[std::size_t(t)]; }
  const StepMatchOptions& match() const { return match_; }

 private:
  void count(UiActionType t, bool ok) {
    Count& c = by_type_[std::size_t(t)];
    c.correct += ok ? 1 : 0;
    ++c.total;
  }

  StepMatchOptions match_;
  std::array<Count, ui_action_types.size()> by_type_{};
};

}  // namespace gea
