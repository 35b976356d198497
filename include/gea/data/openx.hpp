// gea/data/openx.hpp: Open X-Embodiment episodes (RLDS in TFRecord files).
//
// An RLDS dataset as TensorFlow Datasets writes it is a folder holding
// features.json (the feature spec), dataset_info.json and shards named
// <name>-<split>.tfrecord-<i>-of-<n>. Each record is one episode: a
// tf.train.Example whose step features are flattened over the steps, e.g.
// steps/action is a float list of N * 7 values for N steps of a 7-d action.
// The action's shape comes from features.json:
//   featuresDict.features.steps.sequence.feature.featuresDict.features.action
// is either a Tensor (tensor.shape.dimensions, e.g. ["7"]) or a FeaturesDict
// of Tensors (fractal's world_vector, rotation_delta, ...), which gea
// flattens into one row per step in the alphabetical order of the field names
// (gea's choice; the field order of such actions is not fixed by RLDS), the
// features named steps/action/<field>. Float fields are float lists, integer
// and bool fields int64 lists. When steps/is_first is present its length must
// equal the step count. Every error names the file, the record and the embodiment.
//
// Link gea::tfrecord for this header.
#pragma once

#include <algorithm>
#include <dirent.h>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "gea/data/dataset.hpp"
#include "gea/data/example_proto.hpp"
#include "gea/data/tfrecord.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"

namespace gea {

struct OpenXOptions {
  /// The step feature that holds the action (RLDS: "action").
  std::string action_key = "action";
  TFRecordOptions tfrecord;
};

/// One field of an RLDS action: its feature name in the records and its size per step.
struct RldsActionField {
  std::string feature;  ///< e.g. "steps/action" or "steps/action/world_vector"
  Index size = 0;
  bool is_float = true;  ///< float list (float16/32/64) or int64 list (integers, bool)
};

namespace detail {

inline std::string dirname_of(const std::string& path) {
  const auto slash = path.find_last_of('/');
  return slash == std::string::npos ? std::string(".") : path.substr(0, slash);
}

inline bool is_directory(const std::string& path) {
  DIR* d = opendir(path.c_str());
  if (!d) return false;
  closedir(d);
  return true;
}

// Files of `dir` whose name contains ".tfrecord", sorted by name.
inline std::vector<std::string> tfrecord_shards(const std::string& dir) {
  std::vector<std::string> out;
  if (DIR* d = opendir(dir.c_str())) {
    while (const dirent* e = readdir(d)) {
      const std::string name = e->d_name;
      if (name.find(".tfrecord") != std::string::npos) out.push_back(dir + "/" + name);
    }
    closedir(d);
  }
  std::sort(out.begin(), out.end());
  return out;
}

inline RldsActionField rlds_tensor_field(const nlohmann::json& node, const std::string& feature,
                                         const std::string& context) {
  const auto bad = [&](const std::string& what) {
    fail<format_error>(context, ": features.json: '", feature, "' ", what);
  };
  if (!node.is_object() || !node.contains("tensor") || !node["tensor"].is_object())
    bad("is not a Tensor feature (no \"tensor\")");
  const nlohmann::json& t = node["tensor"];
  Index size = 1;
  if (t.contains("shape")) {
    const nlohmann::json& shape = t["shape"];
    if (!shape.is_object()) bad("has a \"shape\" that is not an object");
    if (shape.contains("dimensions")) {
      const nlohmann::json& dims = shape["dimensions"];
      if (!dims.is_array()) bad("has \"dimensions\" that are not a list");
      for (const auto& d : dims) {
        long long v = -1;
        if (d.is_number_integer()) v = d.get<long long>();
        else if (d.is_string()) {
          const std::string s = d.get<std::string>();
          if (s.empty() || s.size() > 9 || s.find_first_not_of("0123456789") != std::string::npos) bad("has a dimension '" + s + "' that is not a fixed size");
          v = std::stoll(s);
        }
        if (v < 1 || v > (1 << 20)) bad("has a dimension that is not a fixed positive size: " + d.dump());
        size *= Index(v);
        if (size > (Index(1) << 20)) bad("has more than 2^20 values per step");
      }
    }
  }
  const std::string dtype = t.contains("dtype") && t["dtype"].is_string() ? t["dtype"].get<std::string>() : "";
  bool is_float = false;
  if (dtype == "float16" || dtype == "float32" || dtype == "float64") is_float = true;
  else if (dtype == "bool" || dtype.rfind("int", 0) == 0 || dtype.rfind("uint", 0) == 0) is_float = false;
  else bad("has dtype '" + dtype + "', expected a float, integer or bool type");
  return {feature, size, is_float};
}

}  // namespace detail

/// The action fields of an RLDS features.json, in the order gea reads them.
inline std::vector<RldsActionField> rlds_action_fields(const std::string& features_json_path,
                                                       const std::string& action_key = "action") {
  const std::string context = "gea::rlds_action_fields(): '" + features_json_path + "'";
  std::ifstream in(features_json_path);
  if (!in) detail::fail<io_error>(context, ": cannot open the file");
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(in);
  } catch (const nlohmann::json::exception& e) {
    detail::fail<format_error>(context, ": invalid JSON: ", e.what());
  }
  const nlohmann::json* node = &j;
  std::string at;
  for (const char* key : {"featuresDict", "features", "steps", "sequence", "feature", "featuresDict", "features"}) {
    at += std::string("/") + key;
    if (!node->is_object() || !node->contains(key))
      detail::fail<format_error>(context, ": no ", at, " (expected an RLDS episode with a steps sequence)");
    node = &(*node)[key];
  }
  if (!node->is_object() || !node->contains(action_key))
    detail::fail<format_error>(context, ": the steps have no feature '", action_key, "'");
  const nlohmann::json& action = (*node)[action_key];
  const std::string base = "steps/" + action_key;
  std::vector<RldsActionField> out;
  if (action.is_object() && action.contains("featuresDict")) {
    const nlohmann::json& fd = action["featuresDict"];
    if (!fd.is_object() || !fd.contains("features") || !fd["features"].is_object())
      detail::fail<format_error>(context, ": '", base, "' is a FeaturesDict without \"features\"");
    // nlohmann::json keeps object keys sorted: the alphabetical order documented above.
    for (const auto& kv : fd["features"].items())
      out.push_back(detail::rlds_tensor_field(kv.value(), base + "/" + kv.key(), context));
    if (out.empty()) detail::fail<format_error>(context, ": '", base, "' has no fields");
  } else {
    out.push_back(detail::rlds_tensor_field(action, base, context));
  }
  return out;
}

/// Decodes one RLDS episode record into its N x d actions.
inline RowMatrix<float> rlds_episode_actions(std::string_view record, const std::vector<RldsActionField>& fields,
                                             const std::string& context) {
  const Features ex = parse_example(record, context);
  Index dim = 0, steps = -1;
  for (const auto& f : fields) {
    const Feature& feat = ex.get(f.feature, f.is_float ? Feature::Kind::floats : Feature::Kind::int64s, context);
    const Index n = Index(feat.size());
    if (n % f.size != 0)
      detail::fail<format_error>(context, ": '", f.feature, "' holds ", n, " values, not a multiple of its ", f.size,
                                 " per step");
    if (steps >= 0 && n / f.size != steps)
      detail::fail<format_error>(context, ": '", f.feature, "' has ", n / f.size, " steps, '", fields[0].feature,
                                 "' has ", steps);
    steps = n / f.size;
    dim += f.size;
  }
  if (ex.contains("steps/is_first")) {
    const Index firsts = Index(ex.by_name.at("steps/is_first").size());
    if (firsts != steps)
      detail::fail<format_error>(context, ": steps/is_first has ", firsts, " steps, the action has ", steps);
  }
  RowMatrix<float> out(steps, dim);
  Index col = 0;
  for (const auto& f : fields) {
    const Feature& feat = ex.by_name.at(f.feature);
    for (Index s = 0; s < steps; ++s)
      for (Index k = 0; k < f.size; ++k) {
        const std::size_t i = std::size_t(s * f.size + k);
        out(s, col + k) = f.is_float ? feat.floats[i] : float(feat.int64s[i]);
      }
    col += f.size;
  }
  return out;
}

/// The episodes of an Open X-Embodiment (RLDS) dataset: a folder with
/// features.json and its TFRecord shards, or one shard whose folder holds
/// features.json. Every episode is decoded when the dataset opens (only the
/// actions are kept).
class OpenXEpisodes : public DemoDataset {
 public:
  OpenXEpisodes(std::string path, std::string embodiment, OpenXOptions options = {})
      : path_(std::move(path)), embodiment_(std::move(embodiment)) {
    static constexpr const char* where = "gea::OpenXEpisodes";
    const bool dir = detail::is_directory(path_);
    const std::string folder = dir ? path_ : detail::dirname_of(path_);
    fields_ = rlds_action_fields(folder + "/features.json", options.action_key);
    for (const auto& f : fields_) dim_ += f.size;
    shards_ = dir ? detail::tfrecord_shards(path_) : std::vector<std::string>{path_};
    if (shards_.empty()) detail::fail<format_error>(where, ": ", describe(), ": the folder holds no *.tfrecord* shard");
    for (const auto& shard : shards_) {
      TFRecordReader reader(shard, options.tfrecord);
      const std::string name = shard.substr(shard.find_last_of('/') + 1);
      for (std::string record; reader.next(record);) {
        const std::string context = detail::cat(where, ": ", reader.describe_record(), " (embodiment ", embodiment_, ")");
        actions_.push_back(rlds_episode_actions(record, fields_, context));
        episodes_.push_back(name + " record " + std::to_string(reader.index()));
      }
    }
    if (episodes_.empty()) detail::fail<format_error>(where, ": ", describe(), ": the shards hold no episode");
  }

  const std::string& path() const override { return path_; }
  const std::string& embodiment() const override { return embodiment_; }
  const std::vector<std::string>& episodes() const override { return episodes_; }
  Index action_dim() const override { return dim_; }
  RowMatrix<float> actions(Index episode) const override {
    check_episode(episode, "gea::OpenXEpisodes::actions()");
    return actions_[std::size_t(episode)];
  }

  const std::vector<RldsActionField>& action_fields() const { return fields_; }
  const std::vector<std::string>& shards() const { return shards_; }

 private:
  std::string path_, embodiment_;
  std::vector<RldsActionField> fields_;
  std::vector<std::string> shards_, episodes_;
  std::vector<RowMatrix<float>> actions_;
  Index dim_ = 0;
};

}  // namespace gea
