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
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "gea/data/dataset.hpp"
#include "gea/data/example_proto.hpp"
#include "gea/detail/read_text.hpp"
#include "gea/data/tfrecord.hpp"
#include "gea/detail/json_reader.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"

namespace gea {

struct OpenXOptions {
  /// The step feature that holds the action (RLDS: "action").
  std::string action_key = "action";
  TFRecordOptions tfrecord;

  void validate() const {
    if (action_key.empty())
      detail::fail<value_error>("gea::OpenXOptions::validate(): action_key must be a feature name, got ''");
    tfrecord.validate();
  }
};

/// One field of an RLDS action: its feature name in the records and its size per step.
struct RldsActionField {
  std::string feature;  ///< e.g. "steps/action" or "steps/action/world_vector"
  Index size = 0;
  bool is_float = true;  ///< float list (float16/32/64) or int64 list (integers, bool)
};

namespace detail {

inline std::string dirname_of(const std::string& path) {
  const std::string parent = std::filesystem::path(path).parent_path().string();
  return parent.empty() ? std::string(".") : parent;
}

inline bool is_directory(const std::string& path) {
  std::error_code ec;
  return std::filesystem::is_directory(path, ec);
}

// Files of `dir` whose name contains ".tfrecord", sorted by name.
inline std::vector<std::string> tfrecord_shards(const std::string& dir) {
  std::vector<std::string> out;
  std::error_code ec;
  for (const auto& entry : std::filesystem::directory_iterator(dir, ec))
    if (entry.path().filename().string().find(".tfrecord") != std::string::npos) out.push_back(entry.path().string());
  std::sort(out.begin(), out.end());
  return out;
}

inline RldsActionField rlds_tensor_field(const JsonReader& r, const nlohmann::json& node, const std::string& path,
                                         const std::string& feature) {
  r.object(node, path);
  const nlohmann::json* t = r.optional(node, path, "tensor");
  if (!t) r.fail(path, "'", feature, "' is not a Tensor feature (no \"tensor\")");
  const std::string tp = json_child(path, "tensor");
  Index size = 1;
  if (const nlohmann::json* shape = r.optional(*t, tp, "shape")) {
    const std::string sp = json_child(tp, "shape");
    if (const nlohmann::json* dims = r.optional(*shape, sp, "dimensions")) {
      const std::string dp = json_child(sp, "dimensions");
      if (!dims->is_array()) r.fail(dp, "expected an array of sizes, got ", describe_json(*dims));
      for (std::size_t i = 0; i < dims->size(); ++i) {
        const nlohmann::json& d = (*dims)[i];
        // TFDS writes dimensions as strings of digits ("7"); -1 is a variable size.
        std::int64_t v = -1;
        if (d.is_string()) {
          const std::string s = d.get<std::string>();
          if (!s.empty() && s.size() <= 7 && s.find_first_not_of("0123456789") == std::string::npos) v = std::stoll(s);
        } else if (d.is_number_integer()) {
          v = d.get<std::int64_t>();
        }
        if (v < 1 || v > (1 << 20))
          r.fail(json_child(dp, i), "expected a fixed size in [1, 2^20], got ", describe_json(d));
        size *= Index(v);
        if (size > (Index(1) << 20)) r.fail(dp, "more than 2^20 values per step");
      }
    }
  }
  const std::string dtype = r.string(*t, tp, "dtype");
  bool is_float = false;
  if (dtype == "float16" || dtype == "float32" || dtype == "float64") is_float = true;
  else if (dtype == "bool" || dtype.rfind("int", 0) == 0 || dtype.rfind("uint", 0) == 0) is_float = false;
  else r.fail(json_child(tp, "dtype"), "expected a float, integer or bool type, got ", quote_excerpt(dtype));
  return {feature, size, is_float};
}

}  // namespace detail

/// The action fields of an RLDS features.json, in the order gea reads them.
inline std::vector<RldsActionField> rlds_action_fields(const std::string& features_json_path,
                                                       const std::string& action_key = "action") {
  static constexpr const char* where = "gea::rlds_action_fields()";
  const std::string text = detail::read_text_file(features_json_path, where);
  const nlohmann::json j = detail::parse_json(text, where, features_json_path);
  const detail::JsonReader r(where, features_json_path);
  const nlohmann::json* node = &j;
  std::string path;
  for (const char* key : {"featuresDict", "features", "steps", "sequence", "feature", "featuresDict", "features"}) {
    node = &r.member(*node, path, key);
    path = detail::json_child(path, key);
  }
  const nlohmann::json* action = r.optional(*node, path, action_key.c_str());
  if (!action) r.fail(path, "the steps have no feature '", action_key, "'");
  path = detail::json_child(path, action_key);
  const std::string base = "steps/" + action_key;
  std::vector<RldsActionField> out;
  if (const nlohmann::json* fd = action->is_object() ? r.optional(*action, path, "featuresDict") : nullptr) {
    const std::string fp = detail::json_child(detail::json_child(path, "featuresDict"), "features");
    const nlohmann::json& fields = r.object(r.member(*fd, detail::json_child(path, "featuresDict"), "features"), fp);
    // nlohmann::json keeps object keys sorted: the alphabetical order documented above.
    for (const auto& kv : fields.items())
      out.push_back(detail::rlds_tensor_field(r, kv.value(), detail::json_child(fp, kv.key()), base + "/" + kv.key()));
    if (out.empty()) r.fail(fp, "the action FeaturesDict has no fields");
  } else {
    out.push_back(detail::rlds_tensor_field(r, *action, path, base));
  }
  return out;
}

/// Decodes one RLDS episode record into its N x d actions.
inline RowMatrix<float> rlds_episode_actions(std::string_view record, const std::vector<RldsActionField>& fields,
                                             const std::string& context) {
  const ProtoFeatures ex = parse_example(record, context);
  Index dim = 0, steps = -1;
  for (const auto& f : fields) {
    const ProtoFeature& feat = ex.get(f.feature, f.is_float ? ProtoFeature::Kind::floats : ProtoFeature::Kind::int64s, context);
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
    const ProtoFeature& feat = ex.by_name.at(f.feature);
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
    options.validate();
    const bool dir = detail::is_directory(path_);
    const std::string folder = dir ? path_ : detail::dirname_of(path_);
    fields_ = rlds_action_fields(folder + "/features.json", options.action_key);
    for (const auto& f : fields_) dim_ += f.size;
    shards_ = dir ? detail::tfrecord_shards(path_) : std::vector<std::string>{path_};
    if (shards_.empty()) detail::fail<format_error>(where, ": ", describe(), ": the folder holds no *.tfrecord* shard");
    for (const auto& shard : shards_) {
      TFRecordReader reader(shard, options.tfrecord);
      const std::string name = std::filesystem::path(shard).filename().string();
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
