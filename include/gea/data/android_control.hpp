// gea/data/android_control.hpp: Android Control's released episodes.
//
// Android Control (Li et al. 2024) ships GZIP-compressed TFRecord shards of
// tf.train.Example, one episode each, with the features
//   episode_id (int64), goal (bytes), screenshots (bytes list, PNG, one per
//   screen), accessibility_trees (bytes list, one per screen),
//   screenshot_widths / screenshot_heights (int64 lists, one per screen),
//   actions (bytes list of JSON strings, one fewer than the screens: action i
//   is taken on screen i), step_instructions (bytes list, one per action).
// Each action is parsed with <gea/gui/android_control_json.hpp> on a TapGrid
// of its screen's size, so taps become GEA's 50 x 50 patches and the episode
// can be scored with the step metric of <gea/gui/step_metric.hpp>. Decoding the PNG screenshots needs
// OpenCV and is in <gea/data/android_control_images.hpp>.
//
// Every error names the file, the record and, once read, the episode id and
// the step. Link gea::tfrecord for this header.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "gea/data/example_proto.hpp"
#include "gea/data/tfrecord.hpp"
#include "gea/error.hpp"
#include "gea/gui/android_control_json.hpp"
#include "gea/gui/tap_grid.hpp"
#include "gea/gui/ui_action.hpp"
#include "gea/limits.hpp"

namespace gea {

struct AndroidControlEpisode {
  std::int64_t episode_id = 0;
  std::string goal;
  std::vector<TapGrid> screens;  ///< each screen's size, GEA's 50 x 50 grid over it
  std::vector<std::string> screenshots;  ///< encoded images (PNG), one per screen; empty unless kept
  std::vector<std::string> accessibility_trees;  ///< serialised trees, one per screen; empty unless kept
  std::vector<std::string> action_json;  ///< the dataset's JSON text of each action
  std::vector<UiAction> actions;  ///< actions[i] was taken on screens[i]
  std::vector<std::string> step_instructions;  ///< one per action (empty when the record has none)
  std::string source;  ///< "'PATH' record I (byte B)"

  std::size_t num_steps() const { return actions.size(); }
  /// The training target of step i: GEA's text for the action ("click 12 31").
  std::string target_text(std::size_t i) const {
    if (i >= actions.size())
      detail::fail<value_error>("gea::AndroidControlEpisode::target_text(): step ", i, " of episode ", episode_id,
                                " is outside [0, ", actions.size(), ")");
    return format_ui_action(actions[i], screens[i]);
  }
};

struct AndroidControlOptions {
  bool keep_screenshots = true;
  bool keep_accessibility_trees = false;
  /// A tap outside its screen: an error (default) or moved to the nearest edge.
  OutOfScreen off_screen = OutOfScreen::error;
  TFRecordOptions tfrecord;

  void validate() const {
    detail::require_named(off_screen, "gea::AndroidControlOptions::validate()", "off_screen");
    tfrecord.validate();
  }
};

/// Decodes one record of an Android Control shard; `context` names the record.
inline AndroidControlEpisode parse_android_control_episode(std::string_view record, const std::string& context,
                                                           const AndroidControlOptions& options = {}) {
  options.validate();
  const ProtoFeatures f = parse_example(record, context);
  AndroidControlEpisode ep;
  ep.source = context;
  ep.episode_id = f.int64("episode_id", context);
  const std::string ctx = detail::cat(context, " (episode ", ep.episode_id, ")");
  ep.goal = f.string("goal", ctx);
  const auto& widths = f.int64s("screenshot_widths", ctx);
  const auto& heights = f.int64s("screenshot_heights", ctx);
  const auto& shots = f.bytes("screenshots", ctx);
  const auto& actions = f.bytes("actions", ctx);
  if (widths.size() != shots.size() || heights.size() != shots.size())
    detail::fail<format_error>(ctx, ": ", shots.size(), " screenshots but ", widths.size(), " widths and ",
                               heights.size(), " heights");
  if (actions.size() + 1 != shots.size())
    detail::fail<format_error>(ctx, ": ", actions.size(), " actions for ", shots.size(),
                               " screenshots, expected one fewer action than screenshots");
  for (std::size_t i = 0; i < shots.size(); ++i) {
    if (widths[i] < 1 || widths[i] > max_screen_side || heights[i] < 1 || heights[i] > max_screen_side)
      detail::fail<format_error>(ctx, ": screenshot ", i, " is ", widths[i], " x ", heights[i],
                                 ", expected sides in [1, ", max_screen_side, "]");
    ep.screens.push_back(TapGrid::screen(std::int32_t(widths[i]), std::int32_t(heights[i])));
  }
  if (f.contains("step_instructions")) {
    ep.step_instructions = f.bytes("step_instructions", ctx);
    if (ep.step_instructions.size() != actions.size())
      detail::fail<format_error>(ctx, ": ", ep.step_instructions.size(), " step instructions for ", actions.size(),
                                 " actions");
  }
  if (options.keep_accessibility_trees && f.contains("accessibility_trees")) {
    ep.accessibility_trees = f.bytes("accessibility_trees", ctx);
    if (ep.accessibility_trees.size() != shots.size())
      detail::fail<format_error>(ctx, ": ", ep.accessibility_trees.size(), " accessibility trees for ", shots.size(),
                                 " screenshots");
  }
  for (std::size_t i = 0; i < actions.size(); ++i) {
    try {
      ep.actions.push_back(parse_android_control_action(actions[i], ep.screens[i], options.off_screen));
    } catch (const format_error& e) {
      detail::fail<format_error>(ctx, " step ", i, ": ", e.what());
    } catch (const value_error& e) {
      detail::fail<format_error>(ctx, " step ", i, ": ", e.what());
    }
  }
  ep.action_json = actions;
  if (options.keep_screenshots) ep.screenshots = shots;
  return ep;
}

/// Reads the episodes of one shard in order.
class AndroidControlReader {
 public:
  explicit AndroidControlReader(std::string path, AndroidControlOptions options = {})
      : options_(detail::validated(std::move(options))), reader_(std::move(path), options_.tfrecord) {}

  /// The next episode; false at the end of the shard.
  bool next(AndroidControlEpisode& episode) {
    if (!reader_.next(record_)) return false;
    episode = parse_android_control_episode(
        record_, "gea::AndroidControlReader::next(): " + reader_.describe_record(), options_);
    return true;
  }
  const std::string& path() const { return reader_.path(); }

 private:
  AndroidControlOptions options_;
  TFRecordReader reader_;
  std::string record_;
};

/// Every episode of a shard.
inline std::vector<AndroidControlEpisode> read_android_control(const std::string& path,
                                                               const AndroidControlOptions& options = {}) {
  options.validate();
  AndroidControlReader reader(path, options);
  std::vector<AndroidControlEpisode> out;
  for (AndroidControlEpisode ep; reader.next(ep);) out.push_back(std::move(ep));
  return out;
}

}  // namespace gea
