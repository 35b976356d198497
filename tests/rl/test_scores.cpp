#include <catch2/catch.hpp>

#include <gea/eval/scores.hpp>

#include <cstdio>
#include <fstream>
#include <sstream>

#include "gea_test.hpp"

namespace {

// tests/data/atari_scores.csv and procgen_scores.csv are copies of the
// reference tables the header's constants were compiled from.
std::vector<std::vector<std::string>> read_csv(const std::string& name) {
  std::ifstream in(gea_test::data(name));
  REQUIRE(in.good());
  std::vector<std::vector<std::string>> rows;
  std::string line;
  std::getline(in, line);  // header
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    std::vector<std::string> cells;
    std::stringstream ss(line);
    std::string cell;
    while (std::getline(ss, cell, ',')) cells.push_back(cell);
    rows.push_back(cells);
  }
  return rows;
}

}  // namespace

TEST_CASE("Atari table equals atari_scores.csv", "[scores]") {
  const auto rows = read_csv("atari_scores.csv");
  REQUIRE(rows.size() == 44);
  const auto& games = gea::atari_games();
  for (std::size_t i = 0; i < rows.size(); ++i) {
    INFO("row " << i << ": " << rows[i][0]);
    REQUIRE(rows[i].size() == 4);
    REQUIRE(rows[i][0] == games[i].name);
    REQUIRE(rows[i][1] == games[i].ale_id);
    REQUIRE(std::stod(rows[i][2]) == games[i].random);
    REQUIRE(std::stod(rows[i][3]) == games[i].human);
  }
}

TEST_CASE("Procgen table equals procgen_scores.csv", "[scores]") {
  const auto rows = read_csv("procgen_scores.csv");
  REQUIRE(rows.size() == 16);
  const auto& games = gea::procgen_games();
  for (std::size_t i = 0; i < rows.size(); ++i) {
    INFO("row " << i << ": " << rows[i][0]);
    REQUIRE(rows[i].size() == 5);
    REQUIRE(rows[i][0] == games[i].name);
    REQUIRE(std::stod(rows[i][1]) == games[i].easy_min);
    REQUIRE(std::stod(rows[i][2]) == games[i].easy_max);
    REQUIRE(std::stod(rows[i][3]) == games[i].hard_min);
    REQUIRE(std::stod(rows[i][4]) == games[i].hard_max);
  }
}

TEST_CASE("Human-normalised Atari scores", "[scores]") {
  // Pong: random -20.7, human 14.6.
  REQUIRE(gea::atari_human_normalized("Pong", 14.6) == Approx(1.0));
  REQUIRE(gea::atari_human_normalized("PongNoFrameskip-v4", -20.7) == 0.0);
  REQUIRE(gea::atari_human_normalized("Pong", -21.0) == Approx(-0.3 / 35.3));
  REQUIRE(gea::atari_human_normalized("Pong", -21.0, gea::AtariNumerator::absolute) == Approx(0.3 / 35.3));
  const double mean = gea::mean_atari_human_normalized({{"Pong", 14.6}, {"Breakout", 1.7}});
  REQUIRE(mean == Approx(0.5));
  GEA_REQUIRE_THROWS(gea::atari_human_normalized("Carnival", 1.0), gea::value_error,
                     Catch::Contains("not one of the 44 Atari games"));
  REQUIRE_THROWS_AS(gea::atari_human_normalized("Pong", NAN), gea::value_error);
  REQUIRE_THROWS_AS(gea::mean_atari_human_normalized({}), gea::value_error);
}

TEST_CASE("Procgen min-max normalisation, easy and hard", "[scores]") {
  // caveflyer: easy [3.5, 12], hard [2, 13.4]
  REQUIRE(gea::procgen_normalized("caveflyer", 12.0) == 1.0);
  REQUIRE(gea::procgen_normalized("caveflyer", 7.75) == Approx(0.5));
  REQUIRE(gea::procgen_normalized("caveflyer", 2.0, gea::ProcgenMode::hard) == 0.0);
  REQUIRE(gea::mean_procgen_normalized({{"coinrun", 10}, {"coinrun", 5}}) == Approx(0.5));
  REQUIRE_THROWS_AS(gea::procgen_normalized("CoinRun", 1.0), gea::value_error);
}

TEST_CASE("Wilson 95% interval", "[scores]") {
  const auto w = gea::wilson_interval(8, 10);
  REQUIRE(w.low == Approx(0.49016247153664183));
  REQUIRE(w.high == Approx(0.9433178485456247));
  REQUIRE(gea::wilson_interval(0, 10).low == 0.0);
  REQUIRE(gea::wilson_interval(0, 10).high == Approx(0.2775327998628892));
  REQUIRE(gea::wilson_interval(10, 10).high <= 1.0);
  REQUIRE_THROWS_AS(gea::wilson_interval(3, 2), gea::value_error);
  REQUIRE_THROWS_AS(gea::wilson_interval(0, 0), gea::value_error);
}

TEST_CASE("Evaluation of success rates prints a per-task table", "[scores][eval]") {
  gea::BenchmarkEvaluation ev("Habitat", gea::EvalMetric::success_rate);
  for (int i = 0; i < 10; ++i) ev.add_success("pick", i < 8);
  for (int i = 0; i < 4; ++i) ev.add_success("place", i < 1);
  const auto tasks = ev.tasks();
  REQUIRE(tasks.size() == 2);
  REQUIRE(tasks[0].name == "pick");  // first-seen order
  REQUIRE(tasks[0].episodes == 10);
  REQUIRE(tasks[0].score == 0.8);
  REQUIRE(tasks[0].ci95.low == Approx(0.49016247153664183));
  REQUIRE(ev.mean() == Approx((0.8 + 0.25) / 2));
  REQUIRE(ev.markdown() ==
          "| Habitat task | Episodes | Success (%) | 95% CI (%) |\n"
          "|---|---:|---:|---|\n"
          "| pick | 10 | 80.0 | [49.0, 94.3] |\n"
          "| place | 4 | 25.0 | [4.6, 69.9] |\n"
          "| **Mean** (2 tasks) | | **52.5** | |\n");
  const std::string json = ev.json();
  REQUIRE(json.rfind("{\"benchmark\": \"Habitat\", \"metric\": \"success_rate\", \"mean\": 0.525", 0) == 0);
  REQUIRE(json.find("{\"task\": \"pick\", \"episodes\": 10, \"mean_value\": 0.80000000000000004, \"score\": "
                    "0.80000000000000004, \"ci95\": [0.4901624715366418") != std::string::npos);
  REQUIRE_THROWS_AS(ev.add("pick", 0.5), gea::value_error);
  REQUIRE_THROWS_AS(ev.add("", 1), gea::value_error);
  REQUIRE_THROWS_AS(ev.add("pick", NAN), gea::value_error);
}

TEST_CASE("Evaluation of normalised scores", "[scores][eval]") {
  gea::BenchmarkEvaluation atari("Atari", gea::EvalMetric::atari_absolute);
  atari.add("Pong", -21.0);
  atari.add("Pong", -20.4);  // mean -20.7: the random score
  atari.add("Breakout", 30.5);
  REQUIRE(atari.tasks()[0].mean_value == Approx(-20.7));
  REQUIRE(atari.tasks()[0].score == Approx(0.0).margin(1e-12));
  REQUIRE(atari.mean() == Approx(0.5));
  REQUIRE(atari.markdown().find("| Breakout | 1 | 30.50 | 100.0 |") != std::string::npos);
  REQUIRE(atari.markdown().find("| **Mean** (2 tasks) | | | **50.0** |") != std::string::npos);
  REQUIRE_THROWS_AS(atari.add("Pooyan", 1.0), gea::value_error);
  gea::BenchmarkEvaluation procgen("Procgen", gea::EvalMetric::procgen_easy);
  procgen.add("bigfish", 40);
  REQUIRE(procgen.mean() == 1.0);
  REQUIRE_THROWS_AS(procgen.add("Alien", 1.0), gea::value_error);
  gea::BenchmarkEvaluation raw("CartPole \"v1\"", gea::EvalMetric::mean_return);
  REQUIRE_THROWS_AS(raw.mean(), gea::value_error);
  REQUIRE(raw.json() == "{\"benchmark\": \"CartPole \\\"v1\\\"\", \"metric\": \"mean_return\", \"mean\": null, \"tasks\": []}");
  raw.add("balance", 500);
  REQUIRE(raw.mean() == 500);
}

TEST_CASE("Score enums have string forms", "[scores]") {
  for (auto m : {gea::EvalMetric::success_rate, gea::EvalMetric::atari, gea::EvalMetric::atari_absolute,
                 gea::EvalMetric::procgen_easy, gea::EvalMetric::procgen_hard, gea::EvalMetric::mean_return})
    REQUIRE(gea::from_string<gea::EvalMetric>(gea::to_string(m)) == m);
  REQUIRE(std::string(gea::to_string(gea::EvalMetric::atari_absolute)) == "atari_absolute");
  for (auto a : {gea::AtariNumerator::difference, gea::AtariNumerator::absolute})
    REQUIRE(gea::from_string<gea::AtariNumerator>(gea::to_string(a)) == a);
  for (auto p : {gea::ProcgenMode::easy, gea::ProcgenMode::hard})
    REQUIRE(gea::from_string<gea::ProcgenMode>(gea::to_string(p)) == p);
  GEA_REQUIRE_THROWS(gea::from_string<gea::EvalMetric>("elo"), gea::value_error,
                     Catch::Contains("gea::from_string<gea::EvalMetric>(): 'elo' is not one of success_rate, atari, atari_absolute, "
                                     "procgen_easy, procgen_hard, mean_return"));
  REQUIRE_THROWS_AS(gea::from_string<gea::ProcgenMode>("medium"), gea::value_error);
}

namespace {
std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}
}  // namespace

// The tables are written through the atomic writer: the file holds exactly the
// text, an existing file is replaced whole, and a path that cannot be written
// is an io_error naming the entry point and the path that leaves no file behind.
TEST_CASE("BenchmarkEvaluation writes its tables as files", "[scores][eval][io]") {
  gea::BenchmarkEvaluation ev("Habitat", gea::EvalMetric::success_rate);
  for (int i = 0; i < 5; ++i) ev.add_success("pick", i < 3);
  const std::string md = gea_test::temp_path("scores.md"), json = gea_test::temp_path("scores.json");
  {
    std::ofstream old(md);
    old << "an older, much longer table that the new one must replace entirely\n";
  }
  ev.write_markdown(md);
  REQUIRE(read_text(md) == ev.markdown());
  ev.write_json(json);
  REQUIRE(read_text(json) == ev.json() + "\n");
  std::remove(md.c_str());
  std::remove(json.c_str());
  const std::string missing = gea_test::temp_path("no_such_dir") + "/scores.json";
  GEA_REQUIRE_THROWS(ev.write_json(missing), gea::io_error,
                     Catch::Contains("gea::BenchmarkEvaluation::write_json()") && Catch::Contains(missing));
  GEA_REQUIRE_THROWS(ev.write_markdown(missing), gea::io_error,
                     Catch::Contains("gea::BenchmarkEvaluation::write_markdown()"));
  REQUIRE(!std::ifstream(missing));
}
