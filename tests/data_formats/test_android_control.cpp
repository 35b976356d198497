#include <catch2/catch.hpp>

#include <cstdio>
#include <fstream>
#include <gea/data/android_control.hpp>
#include <gea/data/android_control_images.hpp>
#include <gea/gui/step_metric.hpp>
#include <nlohmann/json.hpp>

#include "data_test.hpp"
#include "gea_test.hpp"

using Catch::Contains;

TEST_CASE("Android Control shards become UiActions and GEA's target text", "[android_control]") {
  const auto episodes = gea::read_android_control(gea_test::data("android_control_toy.tfrecord.gz"));
  std::ifstream in(gea_test::data("android_control_toy_expected.json"));
  const nlohmann::json expected = nlohmann::json::parse(in);
  REQUIRE(episodes.size() == expected.size());
  gea::StepAccuracy acc;
  for (std::size_t e = 0; e < episodes.size(); ++e) {
    const auto& ep = episodes[e];
    const auto& want = expected[e];
    REQUIRE(ep.episode_id == want["episode_id"].get<std::int64_t>());
    REQUIRE(ep.goal == want["goal"].get<std::string>());
    REQUIRE(ep.screens.size() == ep.num_steps() + 1);
    REQUIRE(ep.screens[0].width == want["width"].get<int>());
    REQUIRE(ep.step_instructions.size() == ep.num_steps());
    REQUIRE(ep.screenshots.size() == ep.screens.size());
    REQUIRE(ep.accessibility_trees.empty());  // not kept by default
    const auto targets = want["targets"].get<std::vector<std::string>>();
    REQUIRE(ep.num_steps() == targets.size());
    for (std::size_t i = 0; i < ep.num_steps(); ++i) {
      REQUIRE(ep.target_text(i) == targets[i]);
      acc.add(gea::parse_ui_action(ep.target_text(i)), ep.actions[i]);
    }
  }
  REQUIRE(acc.overall().total == 12);
  REQUIRE(acc.overall().correct == 12);
  GEA_REQUIRE_THROWS(episodes[2].target_text(1), gea::value_error, Contains("step 1 of episode 3003 is outside [0, 1)"));
  // The far corner of a 108 x 240 screen is in the last patch.
  REQUIRE(episodes[0].actions[4] == gea::UiAction::click({49, 49}));
}

TEST_CASE("Android Control screenshots decode to the recorded sizes", "[android_control]") {
  gea::AndroidControlOptions opt;
  opt.keep_accessibility_trees = true;
  gea::AndroidControlReader reader(gea_test::data("android_control_toy.tfrecord.gz"), opt);
  gea::AndroidControlEpisode ep;
  REQUIRE(reader.next(ep));
  REQUIRE(reader.next(ep));  // the second episode: 120 x 200 screens
  REQUIRE(ep.accessibility_trees[2] == "forest 3002 screen 2");
  const cv::Mat img = gea::decode_screenshot(ep, 2);
  REQUIRE(img.cols == 120);
  REQUIRE(img.rows == 200);
  // The generator's pattern: RGB ((20 (y / 8) + 40 i) mod 256, 25 (x / 12) mod 256, 200); OpenCV gives BGR.
  const cv::Vec3b px = img.at<cv::Vec3b>(17, 30);
  REQUIRE(int(px[2]) == (20 * 2 + 40 * 2) % 256);
  REQUIRE(int(px[1]) == 25 * 2);
  REQUIRE(int(px[0]) == 200);
  GEA_REQUIRE_THROWS(gea::decode_screenshot(ep, 9), gea::value_error, Contains("holds 5 screenshots"));
  gea::AndroidControlEpisode broken = ep;
  broken.screenshots[1] = broken.screenshots[1].substr(0, 20);
  GEA_REQUIRE_THROWS(gea::decode_screenshot(broken, 1), gea::format_error,
                     Contains("record 1") && Contains("episode 3002") && Contains("screenshot 1"));
  broken = ep;
  broken.screens[0].width = 121;
  GEA_REQUIRE_THROWS(gea::decode_screenshot(broken, 0), gea::format_error,
                     Contains("the image is 120 x 200, the record says 121 x 200"));
  broken = ep;
  broken.screens.resize(2);  // fewer screen sizes than screenshots: was std::out_of_range from .at()
  GEA_REQUIRE_THROWS(gea::decode_screenshot(broken, 3), gea::value_error, Contains("holds 2 screen sizes"));
  REQUIRE(reader.next(ep));
  REQUIRE_FALSE(reader.next(ep));
}

TEST_CASE("Android Control: bad shards name the file, record, episode and step", "[android_control][errors]") {
  GEA_REQUIRE_THROWS(gea::read_android_control(gea_test::data("android_control_wrong_type.tfrecord.gz")),
                     gea::format_error,
                     Contains("android_control_wrong_type.tfrecord.gz' record 1") && Contains("(episode 3003)") &&
                         Contains("feature 'goal' is a int64_list, expected a bytes_list"));
  GEA_REQUIRE_THROWS(gea::read_android_control(gea_test::data("android_control_bad_counts.tfrecord.gz")),
                     gea::format_error, Contains("1 actions for 1 screenshots, expected one fewer action"));
  GEA_REQUIRE_THROWS(gea::read_android_control(gea_test::data("android_control_bad_crc.tfrecord.gz")),
                     gea::format_error, Contains("record 1") && Contains("corrupt data"));
  const std::string gz = data_test::read_bytes(gea_test::data("android_control_toy.tfrecord.gz"));
  const std::string cut = data_test::write_bytes("cut_ac.tfrecord.gz", gz.substr(0, gz.size() - 40));
  GEA_REQUIRE_THROWS(gea::read_android_control(cut), gea::format_error, Contains(cut));
  std::remove(cut.c_str());

  // A tap off the screen, and an unknown action type, written by gea's own writer.
  const std::string good = gea::read_tfrecords(gea_test::data("android_control_toy.tfrecord.gz"))[2];
  std::string off = good;
  const std::string from = "{\"action_type\":\"open_app\",\"app_name\":\"Clock\"}";
  const std::string tap = "{\"action_type\":\"click\",\"x\":500,\"y\":1.0000000}";  // same length
  REQUIRE(from.size() == tap.size());
  off.replace(off.find(from), from.size(), tap);
  const std::string path = gea_test::temp_path("off.tfrecord");
  gea::TFRecordWriter w(path);
  w.write(off);
  w.close();
  GEA_REQUIRE_THROWS(gea::read_android_control(path), gea::format_error,
                     Contains("record 0") && Contains("(episode 3003) step 0") && Contains("x = 500 is outside"));
  gea::AndroidControlOptions clamp;
  clamp.off_screen = gea::OutOfScreen::clamp;
  REQUIRE(gea::read_android_control(path, clamp)[0].actions[0] == gea::UiAction::click({49, 0}));
  std::remove(path.c_str());
}

TEST_CASE("AndroidControlOptions are validated before any record is read", "[android_control][errors]") {
  gea::AndroidControlOptions a;
  a.off_screen = static_cast<gea::OutOfScreen>(9);
  GEA_REQUIRE_THROWS(gea::AndroidControlReader("/nonexistent/x.tfrecord", a), gea::value_error,
                     Catch::Equals("gea::AndroidControlOptions::validate(): off_screen must be one of error, clamp, "
                                   "got 9"));
  GEA_REQUIRE_THROWS(gea::parse_android_control_episode("", "ctx", a), gea::value_error, Contains("off_screen"));
  REQUIRE_NOTHROW(gea::AndroidControlOptions{}.validate());
}
