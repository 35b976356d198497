// gea/eval/scores.hpp: benchmark score normalisation and an evaluation accumulator
// that prints per-task tables.
//
// GEA reports (docs/paper.md, "Scores"): Atari as the human-normalised score
// (score - random) / (human - random) per game, averaged over 44 games
// (Multi-Game Decision Transformer's 46 minus Carnival and Pooyan), printing
// |score - random| in the numerator; Procgen min-max normalised per game with
// Cobbe et al. 2020's constants (easy mode, 50 episodes per game); the other
// benchmarks as success rates. The tables below are compiled in from
// atari_scores.csv and procgen_scores.csv (copies in tests/data, checked by a test).
//
// JSON is written by hand here rather than through nlohmann/json: the output
// is one flat object, and an evaluation program should not pay nlohmann's
// compile time for it. Files are written through gea's one atomic writer.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <map>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "gea/detail/enum_names.hpp"
#include "gea/detail/file.hpp"
#include "gea/detail/quote.hpp"
#include "gea/detail/utf8.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"

namespace gea {

struct AtariGame {
  const char* name;    // e.g. "Alien"
  const char* ale_id;  // e.g. "AlienNoFrameskip-v4"
  double random;
  double human;
};

struct ProcgenGame {
  const char* name;  // e.g. "bigfish"
  double easy_min, easy_max;
  double hard_min, hard_max;
};

/// The 44 Atari games with their random-agent and human scores.
inline const std::array<AtariGame, 44>& atari_games() {
  static const std::array<AtariGame, 44> games = {{
      {"Alien", "AlienNoFrameskip-v4", 227.8, 7127.7},
      {"Amidar", "AmidarNoFrameskip-v4", 5.8, 1719.5},
      {"Assault", "AssaultNoFrameskip-v4", 222.4, 742.0},
      {"Asterix", "AsterixNoFrameskip-v4", 210.0, 8503.3},
      {"Atlantis", "AtlantisNoFrameskip-v4", 12850.0, 29028.1},
      {"BankHeist", "BankHeistNoFrameskip-v4", 14.2, 753.1},
      {"BattleZone", "BattleZoneNoFrameskip-v4", 2360.0, 37187.5},
      {"BeamRider", "BeamRiderNoFrameskip-v4", 363.9, 16926.5},
      {"Boxing", "BoxingNoFrameskip-v4", 0.1, 12.1},
      {"Breakout", "BreakoutNoFrameskip-v4", 1.7, 30.5},
      {"Centipede", "CentipedeNoFrameskip-v4", 2090.9, 12017.0},
      {"ChopperCommand", "ChopperCommandNoFrameskip-v4", 811.0, 7387.8},
      {"CrazyClimber", "CrazyClimberNoFrameskip-v4", 10780.5, 35829.4},
      {"DemonAttack", "DemonAttackNoFrameskip-v4", 152.1, 1971.0},
      {"DoubleDunk", "DoubleDunkNoFrameskip-v4", -18.6, -16.4},
      {"Enduro", "EnduroNoFrameskip-v4", 0.0, 860.5},
      {"FishingDerby", "FishingDerbyNoFrameskip-v4", -91.7, -38.7},
      {"Freeway", "FreewayNoFrameskip-v4", 0.0, 29.6},
      {"Frostbite", "FrostbiteNoFrameskip-v4", 65.2, 4334.7},
      {"Gopher", "GopherNoFrameskip-v4", 257.6, 2412.5},
      {"Gravitar", "GravitarNoFrameskip-v4", 173.0, 3351.4},
      {"Hero", "HeroNoFrameskip-v4", 1027.0, 30826.4},
      {"IceHockey", "IceHockeyNoFrameskip-v4", -11.2, 0.9},
      {"Jamesbond", "JamesbondNoFrameskip-v4", 29.0, 302.8},
      {"Kangaroo", "KangarooNoFrameskip-v4", 52.0, 3035.0},
      {"Krull", "KrullNoFrameskip-v4", 1598.0, 2665.5},
      {"KungFuMaster", "KungFuMasterNoFrameskip-v4", 258.5, 22736.3},
      {"MsPacman", "MsPacmanNoFrameskip-v4", 307.3, 6951.6},
      {"NameThisGame", "NameThisGameNoFrameskip-v4", 2292.3, 8049.0},
      {"Phoenix", "PhoenixNoFrameskip-v4", 761.4, 7242.6},
      {"Pong", "PongNoFrameskip-v4", -20.7, 14.6},
      {"Qbert", "QbertNoFrameskip-v4", 163.9, 13455.0},
      {"Riverraid", "RiverraidNoFrameskip-v4", 1338.5, 17118.0},
      {"RoadRunner", "RoadRunnerNoFrameskip-v4", 11.5, 7845.0},
      {"Robotank", "RobotankNoFrameskip-v4", 2.2, 11.9},
      {"Seaquest", "SeaquestNoFrameskip-v4", 68.4, 42054.7},
      {"SpaceInvaders", "SpaceInvadersNoFrameskip-v4", 148.0, 1668.7},
      {"StarGunner", "StarGunnerNoFrameskip-v4", 664.0, 10250.0},
      {"TimePilot", "TimePilotNoFrameskip-v4", 3568.0, 5229.2},
      {"UpNDown", "UpNDownNoFrameskip-v4", 533.4, 11693.2},
      {"VideoPinball", "VideoPinballNoFrameskip-v4", 16256.9, 17667.9},
      {"WizardOfWor", "WizardOfWorNoFrameskip-v4", 563.5, 4756.5},
      {"YarsRevenge", "YarsRevengeNoFrameskip-v4", 3092.9, 54576.9},
      {"Zaxxon", "ZaxxonNoFrameskip-v4", 32.5, 9173.3},
  }};
  return games;
}

/// The 16 Procgen games with Cobbe et al. 2020's normalisation constants.
inline const std::array<ProcgenGame, 16>& procgen_games() {
  static const std::array<ProcgenGame, 16> games = {{
      {"bigfish", 1, 40, 0, 40},
      {"bossfight", 0.5, 13, 0.5, 13},
      {"caveflyer", 3.5, 12, 2, 13.4},
      {"chaser", 0.5, 13, 0.5, 14.2},
      {"climber", 2, 12.6, 1, 12.6},
      {"coinrun", 5, 10, 5, 10},
      {"dodgeball", 1.5, 19, 1.5, 19},
      {"fruitbot", -1.5, 32.4, -0.5, 27.2},
      {"heist", 3.5, 10, 2, 10},
      {"jumper", 3, 10, 1, 10},
      {"leaper", 3, 10, 1.5, 10},
      {"maze", 5, 10, 4, 10},
      {"miner", 1.5, 13, 1.5, 20},
      {"ninja", 3.5, 10, 2, 10},
      {"plunder", 4.5, 30, 3, 30},
      {"starpilot", 2.5, 64, 1.5, 35},
  }};
  return games;
}

/// A game by name ("Alien") or ALE id ("AlienNoFrameskip-v4"); unknown names are a value_error.
inline const AtariGame& atari_game(std::string_view name) {
  for (const auto& g : atari_games())
    if (name == g.name || name == g.ale_id) return g;
  detail::fail<value_error>("gea::atari_game(): '", name, "' is not one of the 44 Atari games");
}

inline const ProcgenGame& procgen_game(std::string_view name) {
  for (const auto& g : procgen_games())
    if (name == g.name) return g;
  detail::fail<value_error>("gea::procgen_game(): '", name, "' is not one of the 16 Procgen games");
}

/// The numerator of the human-normalised score: score - random (the
/// standard), or |score - random| as GEA prints it.
enum class AtariNumerator { difference, absolute };

template <>
struct enum_names<AtariNumerator> {
  static constexpr const char* type = "gea::AtariNumerator";
  static constexpr detail::EnumName<AtariNumerator> table[] = {
      {AtariNumerator::difference, "difference"}, {AtariNumerator::absolute, "absolute"}
  };
};

namespace detail {
inline void require_finite_score(double score, const char* where) {
  if (!std::isfinite(score)) fail<value_error>(where, ": score must be finite, got ", score);
}
}  // namespace detail

inline double atari_human_normalized(std::string_view game, double score,
                                     AtariNumerator numerator = AtariNumerator::difference) {
  detail::require_finite_score(score, "gea::atari_human_normalized()");
  const AtariGame& g = atari_game(game);
  const double d = score - g.random;
  return (numerator == AtariNumerator::absolute ? std::abs(d) : d) / (g.human - g.random);
}

enum class ProcgenMode { easy, hard };

template <>
struct enum_names<ProcgenMode> {
  static constexpr const char* type = "gea::ProcgenMode";
  static constexpr detail::EnumName<ProcgenMode> table[] = {
      {ProcgenMode::easy, "easy"}, {ProcgenMode::hard, "hard"}
  };
};

/// (score - min) / (max - min) with the mode's constants.
inline double procgen_normalized(std::string_view game, double score, ProcgenMode mode = ProcgenMode::easy) {
  detail::require_finite_score(score, "gea::procgen_normalized()");
  const ProcgenGame& g = procgen_game(game);
  const double lo = mode == ProcgenMode::easy ? g.easy_min : g.hard_min;
  const double hi = mode == ProcgenMode::easy ? g.easy_max : g.hard_max;
  return (score - lo) / (hi - lo);
}

/// The mean over games of atari_human_normalized (one score per game).
inline double mean_atari_human_normalized(const std::vector<std::pair<std::string, double>>& scores,
                                          AtariNumerator numerator = AtariNumerator::difference) {
  if (scores.empty()) detail::fail<value_error>("gea::mean_atari_human_normalized(): no games");
  double sum = 0;
  for (const auto& s : scores) sum += atari_human_normalized(s.first, s.second, numerator);
  return sum / double(scores.size());
}

/// The mean over games of procgen_normalized (one score per game).
inline double mean_procgen_normalized(const std::vector<std::pair<std::string, double>>& scores,
                                      ProcgenMode mode = ProcgenMode::easy) {
  if (scores.empty()) detail::fail<value_error>("gea::mean_procgen_normalized(): no games");
  double sum = 0;
  for (const auto& s : scores) sum += procgen_normalized(s.first, s.second, mode);
  return sum / double(scores.size());
}

struct ConfidenceInterval {
  double low, high;
};

/// The Wilson score interval of a binomial proportion (95% for z = 1.96).
inline ConfidenceInterval wilson_interval(Index successes, Index trials, double z = 1.959963984540054) {
  if (trials <= 0 || successes < 0 || successes > trials)
    detail::fail<value_error>("gea::wilson_interval(): need 0 <= successes <= trials and trials > 0, got ",
                              successes, " of ", trials);
  const double n = double(trials), p = double(successes) / n, z2 = z * z;
  const double centre = (p + z2 / (2 * n)) / (1 + z2 / n);
  const double half = z * std::sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n);
  return {std::max(0.0, centre - half), std::min(1.0, centre + half)};
}

/// What an episode's value means and how a task's episodes become its score.
enum class EvalMetric {
  success_rate,     // value 0 or 1; the task's score is the success rate, with a Wilson 95% interval
  atari,            // value = episode return; score = human-normalised mean return
  atari_absolute,   // the same with GEA's |score - random| numerator
  procgen_easy,     // value = episode return; score = min-max normalised mean return
  procgen_hard,
  mean_return,      // value = episode return; score = its mean, unnormalised
};

template <>
struct enum_names<EvalMetric> {
  static constexpr const char* type = "gea::EvalMetric";
  static constexpr detail::EnumName<EvalMetric> table[] = {
      {EvalMetric::success_rate, "success_rate"}, {EvalMetric::atari, "atari"},
      {EvalMetric::atari_absolute, "atari_absolute"}, {EvalMetric::procgen_easy, "procgen_easy"},
      {EvalMetric::procgen_hard, "procgen_hard"}, {EvalMetric::mean_return, "mean_return"}
  };
};

/// Collects episodes per task and reports per-task scores and the benchmark
/// mean (the unweighted mean over tasks), as a Markdown table like the
/// paper's per-task tables or as JSON. Tasks keep the order they first appear in.
/// A normalised score is taken of the task's mean return.
class BenchmarkEvaluation {
 public:
  struct Task {
    std::string name;
    Index episodes = 0;
    double mean_value = 0;  // success rate, or mean return
    double score = 0;       // success rate or normalised score (a fraction: 1 = 100%)
    ConfidenceInterval ci95{std::nan(""), std::nan("")};  // Wilson interval for success rates, NaN otherwise
  };

  BenchmarkEvaluation(std::string benchmark, EvalMetric metric) : benchmark_(std::move(benchmark)), metric_(metric) {}

  const std::string& benchmark() const { return benchmark_; }
  EvalMetric metric() const { return metric_; }

  /// One episode of `task`: 0 or 1 for success_rate, the return otherwise.
  void add(const std::string& task, double value) {
    static constexpr const char* where = "gea::BenchmarkEvaluation::add()";
    if (task.empty()) detail::fail<value_error>(where, ": the task name is empty");
    if (!std::isfinite(value))
      detail::fail<value_error>(where, ": episode value for '", task, "' must be finite, got ", value);
    if (metric_ == EvalMetric::success_rate && value != 0.0 && value != 1.0)
      detail::fail<value_error>(where, ": a success is 0 or 1, got ", value, " for '", task, "'");
    if (metric_ == EvalMetric::atari || metric_ == EvalMetric::atari_absolute) atari_game(task);
    if (metric_ == EvalMetric::procgen_easy || metric_ == EvalMetric::procgen_hard) procgen_game(task);
    auto it = index_.find(task);
    if (it == index_.end()) {
      it = index_.emplace(task, sums_.size()).first;
      order_.push_back(task);
      sums_.push_back({0.0, 0});
    }
    sums_[it->second].first += value;
    sums_[it->second].second += 1;
  }
  void add_success(const std::string& task, bool success) { add(task, success ? 1.0 : 0.0); }

  std::vector<Task> tasks() const {
    std::vector<Task> out;
    for (std::size_t k = 0; k < order_.size(); ++k) {
      Task t;
      t.name = order_[k];
      t.episodes = sums_[k].second;
      t.mean_value = sums_[k].first / double(t.episodes);
      t.score = score_of(t.name, t.mean_value);
      if (metric_ == EvalMetric::success_rate)
        t.ci95 = wilson_interval(Index(std::llround(sums_[k].first)), t.episodes);
      out.push_back(std::move(t));
    }
    return out;
  }

  /// The unweighted mean of the tasks' scores.
  double mean() const {
    if (order_.empty()) detail::fail<value_error>("gea::BenchmarkEvaluation::mean(): no episodes were added");
    double sum = 0;
    for (const auto& t : tasks()) sum += t.score;
    return sum / double(order_.size());
  }

  /// | Task | Episodes | <score> (%) | ... | and a last row with the mean.
  std::string markdown() const {
    const bool success = metric_ == EvalMetric::success_rate;
    const bool normalised = !success && metric_ != EvalMetric::mean_return;
    std::string s = "| " + benchmark_ + " task | Episodes | ";
    if (success)
      s += "Success (%) | 95% CI (%) |\n|---|---:|---:|---|\n";
    else if (normalised)
      s += "Mean return | Normalised score (%) |\n|---|---:|---:|---:|\n";
    else
      s += "Mean return |\n|---|---:|---:|\n";
    for (const auto& t : tasks()) {
      s += "| " + t.name + " | " + std::to_string(t.episodes) + " | ";
      if (success)
        s += fixed(100 * t.score, 1) + " | [" + fixed(100 * t.ci95.low, 1) + ", " + fixed(100 * t.ci95.high, 1) + "] |\n";
      else if (normalised)
        s += fixed(t.mean_value, 2) + " | " + fixed(100 * t.score, 1) + " |\n";
      else
        s += fixed(t.mean_value, 2) + " |\n";
    }
    const std::string mean_text = order_.empty() ? "-" : (success || normalised ? fixed(100 * mean(), 1) : fixed(mean(), 2));
    const std::string count = std::to_string(order_.size()) + " tasks";
    if (success)
      s += "| **Mean** (" + count + ") | | **" + mean_text + "** | |\n";
    else if (normalised)
      s += "| **Mean** (" + count + ") | | | **" + mean_text + "** |\n";
    else
      s += "| **Mean** (" + count + ") | | **" + mean_text + "** |\n";
    return s;
  }

  /// markdown() as the file `path`, written atomically: a crash or a failed
  /// write leaves the old file or the complete new one. An io_error names the path.
  void write_markdown(const std::string& path) const {
    detail::write_file_atomic(path, markdown(), "gea::BenchmarkEvaluation::write_markdown()");
  }

  /// json() and a newline as the file `path`, written atomically as write_markdown().
  void write_json(const std::string& path) const {
    detail::write_file_atomic(path, json() + "\n", "gea::BenchmarkEvaluation::write_json()");
  }

  /// {"benchmark": ..., "metric": ..., "mean": ..., "tasks": [{"task", "episodes", "mean_value", "score", "ci95"}]}
  /// with scores as fractions; non-finite numbers are written as null. A
  /// benchmark or task name that is not valid UTF-8 is a value_error, as JSON
  /// text must be UTF-8.
  std::string json() const {
    static constexpr const char* where = "gea::BenchmarkEvaluation::json()";
    detail::require_utf8(benchmark_, where, "benchmark name");
    for (const auto& task : order_) detail::require_utf8(task, where, "task name");
    std::string s = "{\"benchmark\": " + quote(benchmark_) + ", \"metric\": " + quote(to_string(metric_)) +
                    ", \"mean\": " + (order_.empty() ? std::string("null") : number(mean())) + ", \"tasks\": [";
    bool first = true;
    for (const auto& t : tasks()) {
      s += first ? "" : ", ";
      first = false;
      s += "{\"task\": " + quote(t.name) + ", \"episodes\": " + std::to_string(t.episodes) +
           ", \"mean_value\": " + number(t.mean_value) + ", \"score\": " + number(t.score);
      if (metric_ == EvalMetric::success_rate) s += ", \"ci95\": [" + number(t.ci95.low) + ", " + number(t.ci95.high) + "]";
      s += "}";
    }
    return s + "]}";
  }

 private:
  double score_of(const std::string& task, double mean_value) const {
    switch (metric_) {
      case EvalMetric::success_rate:
      case EvalMetric::mean_return: return mean_value;
      case EvalMetric::atari: return atari_human_normalized(task, mean_value);
      case EvalMetric::atari_absolute: return atari_human_normalized(task, mean_value, AtariNumerator::absolute);
      case EvalMetric::procgen_easy: return procgen_normalized(task, mean_value, ProcgenMode::easy);
      case EvalMetric::procgen_hard: return procgen_normalized(task, mean_value, ProcgenMode::hard);
    }
    return mean_value;
  }

  static std::string fixed(double v, int digits) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.*f", digits, v);
    return buf;
  }
  static std::string number(double v) {
    if (!std::isfinite(v)) return "null";
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.17g", v);
    return buf;
  }
  static std::string quote(std::string_view text) {
    return detail::quote_escaped(text, detail::OtherControls::unicode_escape);
  }

  std::string benchmark_;
  EvalMetric metric_;
  std::vector<std::string> order_;
  std::map<std::string, std::size_t> index_;
  std::vector<std::pair<double, Index>> sums_;  // sum of values, episodes
};

}  // namespace gea
