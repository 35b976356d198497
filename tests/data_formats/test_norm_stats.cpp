#include <catch2/catch.hpp>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <gea/data/norm_stats.hpp>

#include "gea_test.hpp"

using Catch::Contains;

TEST_CASE("OpenVLA statistics give OpenVLA's normaliser", "[norm_stats]") {
  const auto stats = gea::load_action_statistics(gea_test::data("openvla_dataset_statistics.json"));
  REQUIRE(stats.size() == 1);
  const gea::ActionStatistics& s = stats.at("robomimic_lift");
  REQUIRE(s.dim() == 7);
  REQUIRE(s.num_transitions == 43);
  REQUIRE(s.num_trajectories == 4);
  REQUIRE(s.mask == std::vector<bool>{true, true, true, true, true, true, false});
  const gea::Normalizer n = s.normalizer();
  REQUIRE(n.kind() == gea::NormKind::min_max);
  REQUIRE(n.first() == s.q01);
  REQUIRE(n.second() == s.q99);
  REQUIRE(n.passthrough(6));
  REQUIRE_FALSE(n.passthrough(0));
  gea::RowMatrix<double> x(1, 7);
  x.row(0) = s.q99.transpose();
  x(0, 6) = -1.0;
  const gea::RowMatrix<double> y = n.normalize(x);
  REQUIRE(y.leftCols(6).isApproxToConstant(1.0));
  REQUIRE(y(0, 6) == -1.0);
  REQUIRE(s.normalizer(gea::StatisticsNorm::mean_std).first() == s.mean);
  REQUIRE(s.normalizer(gea::StatisticsNorm::min_max).second() == s.max);
}

TEST_CASE("LeRobot's stats.json loads under a name; quantiles it lacks are named", "[norm_stats]") {
  const auto stats = gea::load_action_statistics(gea_test::data("lerobot_stats.json"), "maniskill");
  const gea::ActionStatistics& s = stats.at("maniskill");
  REQUIRE(s.dim() == 8);
  REQUIRE(s.num_transitions == 26);
  REQUIRE(s.q01.size() == 0);
  GEA_REQUIRE_THROWS(s.normalizer(), gea::value_error, Contains("no 'q01'"));
  REQUIRE(s.normalizer(gea::StatisticsNorm::min_max).dim() == 8);
}

TEST_CASE("save_action_statistics round trips exactly", "[norm_stats]") {
  gea::RowMatrix<float> a(50, 3);
  for (int i = 0; i < 50; ++i) a.row(i) << float(i) * 0.1f, std::sin(float(i)), i % 2 ? 1.0f : -1.0f;
  gea::ActionStatistics s = gea::ActionStatistics::compute(a, 5);
  s.mask = {true, true, false};
  const std::string path = gea_test::temp_path("stats.json");
  gea::save_action_statistics(path, {{"mine", s}, {"other", gea::ActionStatistics::compute(a.leftCols(2))}});
  const auto back = gea::load_action_statistics(path);
  REQUIRE(back.size() == 2);
  const gea::ActionStatistics& b = back.at("mine");
  REQUIRE(b.q01 == s.q01);
  REQUIRE(b.q99 == s.q99);
  REQUIRE(b.mean == s.mean);
  REQUIRE(b.std == s.std);
  REQUIRE(b.min == s.min);
  REQUIRE(b.max == s.max);
  REQUIRE(b.mask == s.mask);
  REQUIRE(b.num_transitions == 50);
  REQUIRE(b.num_trajectories == 5);
  REQUIRE(back.at("other").mask == std::vector<bool>{true, true});
  // The 1st / 99th percentiles as numpy interpolates them: column 0 is 0, 0.1, ..., 4.9.
  REQUIRE(s.q01(0) == Approx(0.049).epsilon(1e-6));
  REQUIRE(s.q99(0) == Approx(4.851).epsilon(1e-6));
  std::remove(path.c_str());
}

TEST_CASE("save_action_statistics writes atomically: a failed save leaves the old file", "[norm_stats][errors]") {
  gea::RowMatrix<float> a(4, 2);
  a << 1, 2, 3, 4, 5, 6, 7, 8;
  const std::string dir = gea_test::temp_path("stats_dir");
  std::filesystem::create_directories(dir);
  GEA_REQUIRE_THROWS(gea::save_action_statistics(dir, {{"x", gea::ActionStatistics::compute(a)}}), gea::io_error,
                     Contains("gea::save_action_statistics(): cannot replace '" + dir + "'"));
  REQUIRE(std::filesystem::is_directory(dir));
  REQUIRE(std::filesystem::is_empty(dir));
  std::filesystem::remove(dir);
}

TEST_CASE("load_action_statistics rejects bad files with the JSON path", "[norm_stats][errors]") {
  const auto with = [](const std::string& text) {
    const std::string path = gea_test::temp_path("bad_stats.json");
    std::ofstream(path) << text;
    return path;
  };
  GEA_REQUIRE_THROWS(gea::load_action_statistics(with(R"({"d": {"action": {"mean": [1, 2], "std": [1]}}})")),
                     gea::format_error, Contains("/d/action/std: has 1 dims, the other statistics 2"));
  GEA_REQUIRE_THROWS(gea::load_action_statistics(with(R"({"d": {"action": {"q01": [1, "x"]}}})")), gea::format_error,
                     Contains("/d/action/q01/1: expected a number, got string"));
  GEA_REQUIRE_THROWS(gea::load_action_statistics(with(R"({"d": {"proprio": {}}})")), gea::format_error,
                     Contains("/d: expected OpenVLA's") && Contains("without \"action\""));
  GEA_REQUIRE_THROWS(gea::load_action_statistics(with(R"({"d": {"action": {"mean": [1], "mask": [1]}}})")),
                     gea::format_error, Contains("/d/action/mask/0: expected true or false, got number 1"));
  GEA_REQUIRE_THROWS(gea::load_action_statistics(with("{")), gea::format_error, Contains("not valid JSON"));
  GEA_REQUIRE_THROWS(gea::load_action_statistics(with(R"({"d": {"action": {"mean": [1], "meen": [1]}}})")),
                     gea::format_error, Contains("/d/action/meen: unknown key"));
  GEA_REQUIRE_THROWS(gea::load_action_statistics("/nonexistent.json"), gea::io_error, Contains("/nonexistent.json"));
  std::remove(gea_test::temp_path("bad_stats.json").c_str());
}
