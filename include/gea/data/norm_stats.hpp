// gea/data/norm_stats.hpp: per-embodiment action statistics as OpenVLA and
// LeRobot store them, and the gea::Normalizer they give.
//
// OpenVLA's dataset_statistics.json holds, per dataset name,
//   {"action": {"mean", "std", "min", "max", "q01", "q99": [d numbers],
//               "mask": [d bools]}, "num_transitions": N, "num_trajectories": M, ...}
// (OpenVLA normalises with q01 / q99 to [-1, 1] and clips; mask false leaves
// a dim, the gripper, as it is). LeRobot's meta/stats.json holds
//   {"action": {"mean", "std", "min", "max" (and in newer versions "q01", "q99",
//               "count")}, "observation.state": {...}, ...}
// for one dataset. load_action_statistics() reads either; save writes
// OpenVLA's layout, which LeRobot's "action" entry is a subset of. Statistics
// computed by gea use numpy's conventions: the population std and linearly
// interpolated quantiles (the same as Normalizer::fit_min_max).
//
// ActionStatistics::normalizer() evaluates OpenVLA's own formulas by default
// (NormFormula::openvla; normalize_action_and_proprio in
// prismatic/vla/datasets/rlds/utils/data_utils.py, the inverse of
// predict_action), so that OpenVLA's statistics reproduce OpenVLA's actions:
//   bounds (q01_q99, min_max): y = clip(2 (x - low) / (high - low + 1e-8) - 1, -1, 1)
//     where mask is true, x where it is false; then y = 0 on every dim whose
//     min == max, masked or not. Inverse: 0.5 (y + 1) (q99 - q01) + q01 where
//     mask is true, unclipped.
//   mean_std: (x - mean) / (std + 1e-8) where mask is true, no zeroing.
// NormFormula::gea (gea's choice) maps a dim whose bounds coincide to 0 and
// back to its bound, and zeroes nothing else.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <cmath>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "gea/tokenizer/action.hpp"
#include "gea/detail/file.hpp"
#include "gea/detail/read_text.hpp"
#include "gea/detail/json_reader.hpp"
#include "gea/detail/json_writer.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"

namespace gea {

/// Which statistics a Normalizer is built from.
enum class StatisticsNorm {
  q01_q99,   ///< min_max on [q01, q99] (OpenVLA's "bounds_q99")
  min_max,   ///< min_max on [min, max]
  mean_std   ///< (x - mean) / std
};

/// One embodiment's action statistics; a field not in the file is empty.
struct ActionStatistics {
  Vector<double> mean, std, min, max, q01, q99;
  std::vector<bool> mask;  ///< OpenVLA: false = leave the dim as it is; empty = normalise every dim
  std::int64_t num_transitions = -1;   ///< -1: unknown
  std::int64_t num_trajectories = -1;  ///< -1: unknown

  Index dim() const {
    for (const Vector<double>* v : {&mean, &std, &min, &max, &q01, &q99})
      if (v->size() > 0) return v->size();
    return Index(mask.size());
  }

  /// Every statistic of `actions` (N x d): mean, population std, min, max,
  /// 1st and 99th percentiles; num_transitions = N.
  template <class Derived>
  static ActionStatistics compute(const Eigen::MatrixBase<Derived>& actions, std::int64_t trajectories = -1) {
    ActionStatistics s;
    // True percentiles, binary dims included (fit_min_max's default would give them min and max).
    MinMaxFitOptions percentiles;
    percentiles.keep_binary = false;
    const Normalizer q = Normalizer::fit_min_max(actions, percentiles);  // checks the data too
    const Normalizer m = Normalizer::fit_mean_std(actions);
    const Eigen::MatrixXd x = actions.template cast<double>();
    s.q01 = q.first();
    s.q99 = q.second();
    s.mean = m.first();
    s.std = m.second();
    s.min = x.colwise().minCoeff().transpose();
    s.max = x.colwise().maxCoeff().transpose();
    s.num_transitions = std::int64_t(actions.rows());
    s.num_trajectories = trajectories;
    return s;
  }

  /// The normaliser these statistics give; dims whose mask is false pass
  /// through. NormFormula::openvla (the default) is OpenVLA's formula, its
  /// zeroing of dims whose min == max included (the bounds then need min and
  /// max); NormFormula::gea is gea's choice (see the top of this header).
  Normalizer normalizer(StatisticsNorm how = StatisticsNorm::q01_q99, OutOfRange policy = OutOfRange::clip,
                        NormFormula formula = NormFormula::openvla) const {
    static constexpr const char* where = "gea::ActionStatistics::normalizer()";
    const auto need = [&](const Vector<double>& v, const char* name) {
      if (v.size() == 0) detail::fail<value_error>(where, ": the statistics have no '", name, "'");
    };
    const auto need_for_zeroing = [&](const Vector<double>& v, const char* name, Index dim) {
      if (v.size() == 0)
        detail::fail<value_error>(where, ": the statistics have no '", name,
                                  "', which OpenVLA's formula needs to zero dims whose min == max (NormFormula::gea "
                                  "does without)");
      if (v.size() != dim)
        detail::fail<shape_error>(where, ": '", name, "' has ", v.size(), " dims, the bounds ", dim);
    };
    Normalizer n;
    switch (how) {
      case StatisticsNorm::q01_q99:
        need(q01, "q01");
        need(q99, "q99");
        n = Normalizer::min_max(q01, q99, policy, formula);
        break;
      case StatisticsNorm::min_max:
        need(min, "min");
        need(max, "max");
        n = Normalizer::min_max(min, max, policy, formula);
        break;
      case StatisticsNorm::mean_std:
        need(mean, "mean");
        need(std, "std");
        n = Normalizer::mean_std(mean, std, formula);
        break;
    }
    if (formula == NormFormula::openvla && how != StatisticsNorm::mean_std) {
      need_for_zeroing(min, "min", n.dim());
      need_for_zeroing(max, "max", n.dim());
      for (Index j = 0; j < n.dim(); ++j)
        if (min(j) == max(j)) n.set_zero(j);
    }
    if (!mask.empty() && Index(mask.size()) != n.dim())
      detail::fail<shape_error>(where, ": the mask has ", mask.size(), " dims, the statistics ", n.dim());
    for (std::size_t j = 0; j < mask.size(); ++j)
      if (!mask[j]) n.set_passthrough(Index(j));
    return n;
  }
};

namespace detail {

inline ActionStatistics statistics_from_json(const JsonReader& r, const nlohmann::json& j, const std::string& at) {
  // OpenVLA's keys and LeRobot's (whose newer files add count and more quantiles, not read here).
  r.only_keys(j, at, {"mean", "std", "min", "max", "q01", "q99", "mask", "count", "q10", "q50", "q90"});
  ActionStatistics s;
  Index dim = -1;
  const auto numbers = [&](const char* key, Vector<double>& out) {
    if (!r.optional(j, at, key)) return;
    out = r.numbers(j, at, key);
    const std::string path = json_child(at, key);
    for (Index i = 0; i < out.size(); ++i)
      if (!std::isfinite(out(i))) r.fail(json_child(path, std::size_t(i)), "expected a finite number");
    if (dim >= 0 && out.size() != dim) r.fail(path, "has ", out.size(), " dims, the other statistics ", dim);
    dim = out.size();
  };
  numbers("mean", s.mean);
  numbers("std", s.std);
  numbers("min", s.min);
  numbers("max", s.max);
  numbers("q01", s.q01);
  numbers("q99", s.q99);
  if (dim < 0) r.fail(at, "has none of mean, std, min, max, q01, q99");
  if (const nlohmann::json* m = r.optional(j, at, "mask")) {
    const std::string mp = json_child(at, "mask");
    if (!m->is_array() || Index(m->size()) != dim)
      r.fail(mp, "expected an array of ", dim, " booleans, got ", describe_json(*m));
    for (std::size_t i = 0; i < m->size(); ++i) {
      if (!(*m)[i].is_boolean()) r.fail(json_child(mp, i), "expected true or false, got ", describe_json((*m)[i]));
      s.mask.push_back((*m)[i].get<bool>());
    }
  }
  return s;
}

inline std::int64_t optional_count(const JsonReader& r, const nlohmann::json& j, const std::string& at, const char* key) {
  const nlohmann::json* v = r.optional(j, at, key);
  if (!v) return -1;
  // LeRobot writes counts as [n]; OpenVLA as n.
  if (v->is_array() && v->size() == 1) return r.integer_value((*v)[0], json_child(json_child(at, key), 0), 0);
  return r.integer_value(*v, json_child(at, key), 0);
}

}  // namespace detail

/// Reads OpenVLA's dataset_statistics.json (every dataset in it, by name) or
/// LeRobot's stats.json (its "action" entry, under the name `lerobot_name`).
inline std::map<std::string, ActionStatistics> load_action_statistics(const std::string& path,
                                                                      const std::string& lerobot_name = "action") {
  static constexpr const char* where = "gea::load_action_statistics()";
  const nlohmann::json j = detail::parse_json(detail::read_text_file(path, where), where, path);
  const detail::JsonReader r(where, path);
  r.object(j, "");
  std::map<std::string, ActionStatistics> out;
  const auto is_stats = [](const nlohmann::json& v) {
    return v.is_object() && (v.contains("mean") || v.contains("min") || v.contains("q01"));
  };
  if (j.contains("action") && is_stats(j["action"])) {  // LeRobot: one dataset
    ActionStatistics s = detail::statistics_from_json(r, j["action"], "/action");
    s.num_transitions = detail::optional_count(r, j["action"], "/action", "count");
    out[lerobot_name] = std::move(s);
    return out;
  }
  for (const auto& kv : j.items()) {  // OpenVLA: datasets by name
    const std::string at = detail::json_child("", kv.key());
    const nlohmann::json& d = kv.value();
    if (!d.is_object() || !d.contains("action"))
      r.fail(at, "expected OpenVLA's {name: {\"action\": {...}}} or LeRobot's {\"action\": {...}}, got ",
             detail::describe_json(d), d.is_object() ? " without \"action\"" : "");
    r.only_keys(d, at, {"action", "proprio", "num_transitions", "num_trajectories"});
    ActionStatistics s = detail::statistics_from_json(r, d["action"], detail::json_child(at, "action"));
    s.num_transitions = detail::optional_count(r, d, at, "num_transitions");
    s.num_trajectories = detail::optional_count(r, d, at, "num_trajectories");
    out[kv.key()] = std::move(s);
  }
  if (out.empty()) r.fail("", "the file holds no statistics");
  return out;
}

/// Writes statistics in OpenVLA's layout (mask written as all true when empty,
/// as OpenVLA does for datasets without a gripper flag).
inline void save_action_statistics(const std::string& path, const std::map<std::string, ActionStatistics>& stats) {
  const std::string where = "gea::save_action_statistics(): '" + path + "'";
  nlohmann::json j = nlohmann::json::object();
  for (const auto& named : stats) {
    // Named references, not a structured binding: C++17 lambdas cannot capture those.
    const std::string& name = named.first;
    const ActionStatistics& s = named.second;
    const Index d = s.dim();
    nlohmann::json a = nlohmann::json::object();
    const auto put = [&](const char* key, const Vector<double>& v) {
      if (v.size() == 0) return;
      if (v.size() != d) detail::fail<shape_error>(where, ": '", name, "' has ", v.size(), " ", key, " for ", d, " dims");
      a[key] = std::vector<double>(v.data(), v.data() + v.size());
    };
    put("mean", s.mean);
    put("std", s.std);
    put("max", s.max);
    put("min", s.min);
    put("q01", s.q01);
    put("q99", s.q99);
    std::vector<bool> mask = s.mask.empty() ? std::vector<bool>(std::size_t(d), true) : s.mask;
    if (Index(mask.size()) != d) detail::fail<shape_error>(where, ": '", name, "' has a mask of ", mask.size(), " for ", d, " dims");
    a["mask"] = mask;
    nlohmann::json entry = {{"action", a}};
    if (s.num_transitions >= 0) entry["num_transitions"] = s.num_transitions;
    if (s.num_trajectories >= 0) entry["num_trajectories"] = s.num_trajectories;
    j[name] = entry;
  }
  detail::write_file_atomic(path, detail::json_text(j, "gea::save_action_statistics()", "statistics", 2) + '\n',
                            "gea::save_action_statistics()");
}

}  // namespace gea
