// The checkpoint's self-check (metadata gea.self_check): written by save()
// and save_checkpoint(), verified by load(), so that weights transposed or
// misordered on their way from another framework fail at load.
#include <catch2/catch.hpp>

#include <cstdio>
#include <functional>
#include <gea/tokenizer.hpp>
#include <map>
#include <set>
#include <nlohmann/json.hpp>
#include <string>

#include "gea_test.hpp"

namespace {

using Mat = gea::RowMatrix<float>;
using Catch::Matchers::Contains;

// A small trained tokenizer: 4 layers of hidden 16, so the encoder and the
// decoder each have square hidden x hidden weights (layers 1 and 2).
gea::ActionTokenizer trained() {
  gea::TokenizerConfig c;
  c.hidden = 16;
  c.latent = 8;
  c.rvq.codebook_size = 32;
  c.embodiments.add({"arm7", 7, gea::Normalizer::min_max(gea::Vector<double>::Constant(7, -2),
                                                        gea::Vector<double>::Constant(7, 3))});
  c.embodiments.add({"nav2", 2});
  gea::ActionTokenizer t(c, 5);
  gea::TokenizerTrainOptions o;
  o.total_steps = 4;
  t.set_train_options(o);
  gea::Rng rng(7);
  for (int step = 0; step < 4; ++step) {
    gea::ActionBatch b;
    for (const auto& [name, dim] : {std::pair<const char*, gea::Index>{"arm7", 7}, {"nav2", 2}}) {
      Mat m(64, dim);
      for (gea::Index k = 0; k < m.size(); ++k) m.data()[k] = float(rng.uniform(-1, 1));
      b.add(name, m);
    }
    t.train_step(b);
  }
  return t;
}

// `t` saved, then rewritten with `tensors` changing the tensors and `meta` the metadata.
std::string rewrite(const gea::ActionTokenizer& t, const std::string& name,
                    const std::function<void(std::map<std::string, Mat>&)>& tensors,
                    const std::function<void(std::map<std::string, std::string>&)>& meta = {}) {
  const std::string base = gea_test::temp_path(name + ".base");
  t.save(base);
  const auto f = gea::SafetensorsFile::load(base);
  std::remove(base.c_str());
  std::map<std::string, Mat> values;
  for (const auto& n : f.names()) {
    const auto shape = f.shape(n);
    const auto v = f.tensor<float>(n);
    // Matrices as they are, the codebooks [Q, K, D] as Q*K rows of D.
    if (shape.size() >= 2)
      values[n] = Eigen::Map<const Mat>(v.data(), gea::Index(v.size()) / shape.back(), shape.back());
  }
  tensors(values);
  gea::SafetensorsWriter w;
  for (const auto& n : f.names()) {
    if (values.count(n)) {
      w.add_tensor<float>(n, f.shape(n), values[n].data());
    } else {
      const auto v = f.tensor<float>(n);
      w.add_tensor<float>(n, f.shape(n), v.data());
    }
  }
  std::map<std::string, std::string> m = f.metadata();
  if (meta) meta(m);
  for (const auto& kv : m) w.set_metadata(kv.first, kv.second);
  const std::string path = gea_test::temp_path(name);
  w.save(path);
  return path;
}

void no_change(std::map<std::string, Mat>&) {}

nlohmann::json self_check_of(const gea::ActionTokenizer& t) {
  const std::string path = gea_test::temp_path("peek.safetensors");
  t.save(path);
  const auto f = gea::SafetensorsFile::load(path);
  std::remove(path.c_str());
  return nlohmann::json::parse(f.metadata().at("gea.self_check"));
}

}  // namespace

TEST_CASE("save() and save_checkpoint() write a self-check that load() verifies", "[tokenizer][self_check]") {
  const gea::ActionTokenizer t = trained();
  const nlohmann::json j = self_check_of(t);
  REQUIRE(j["embodiments"].size() == 2);
  REQUIRE(j["embodiments"][0]["actions"].size() == 4);
  REQUIRE(j["embodiments"][0]["ids"][0].size() == 2);
  // The centre and the corners of arm7's range [-2, 3], in raw units.
  REQUIRE(j["embodiments"][0]["name"] == "arm7");
  REQUIRE(j["embodiments"][0]["actions"][0][0].get<double>() == Approx(0.5));
  REQUIRE(j["embodiments"][0]["actions"][1][0].get<double>() == Approx(-2));
  REQUIRE(j["embodiments"][0]["actions"][2][0].get<double>() == Approx(3));

  for (bool checkpoint : {false, true}) {
    const std::string path = gea_test::temp_path("self_check.safetensors");
    checkpoint ? t.save_checkpoint(path) : t.save(path);
    gea::TokenizerLoadReport report;
    gea::TokenizerModel::load(path, &report);
    REQUIRE(report.self_checked);
    REQUIRE_THAT(report.summary(), Contains("self-check passed"));
    report = {};
    gea::ActionTokenizer::load(path, &report);
    REQUIRE(report.self_checked);
    report = {};
    gea::TokenizerModelD::load(path, &report);  // double arithmetic on float weights passes too
    REQUIRE(report.self_checked);
    report = {};
    gea::TokenizerModel::load(gea::SafetensorsFile::load(path), t.config(), &report);
    REQUIRE(report.self_checked);
    std::remove(path.c_str());
  }
}

TEST_CASE("a transposed encoder weight fails the self-check", "[tokenizer][self_check]") {
  const std::string path = rewrite(trained(), "transposed.safetensors", [](std::map<std::string, Mat>& v) {
    Mat& w = v.at("encoder.layers.1.weight");
    REQUIRE(w.rows() == w.cols());
    w = Mat(w.transpose());
  });
  REQUIRE_THROWS_AS(gea::TokenizerModel::load(path), gea::format_error);
  REQUIRE_THROWS_WITH(gea::TokenizerModel::load(path),
                      Contains("gea::TokenizerModel::load(): '" + path + "' self-check failed for embodiment '") &&
                          Contains("; the weights may be transposed or misordered"));
  REQUIRE_THROWS_WITH(gea::ActionTokenizer::load(path), Contains("gea::ActionTokenizer::load()") &&
                                                            Contains("self-check failed"));
  std::remove(path.c_str());
}

TEST_CASE("ids that differ from the stored ones only at a tie pass the self-check", "[tokenizer][self_check]") {
  // A copy of a stored level-0 code at a lower unused index: encode now picks
  // the copy (ties go to the lowest index) where the file says the original.
  const gea::ActionTokenizer t = trained();
  const nlohmann::json j = self_check_of(t);
  const std::int32_t offset = t.config().token_offset;
  std::set<std::int32_t> used;
  for (const auto& e : j["embodiments"])
    for (const auto& row : e["ids"]) used.insert(row[0].get<std::int32_t>() - offset);
  const std::int32_t original = *used.rbegin();
  std::int32_t copy = 0;
  while (used.count(copy)) ++copy;
  REQUIRE(copy < original);
  const std::string path = rewrite(t, "tie.safetensors", [&](std::map<std::string, Mat>& v) {
    Mat& books = v.at("rvq.codebooks");  // level 0 holds rows [0, K)
    books.row(copy) = books.row(original);
  });
  gea::TokenizerLoadReport report;
  const auto back = gea::TokenizerModel::load(path, &report);
  REQUIRE(report.self_checked);
  // The check did meet ids that differ: an example stored with the original now encodes to the copy.
  bool differs = false;
  for (const auto& e : j["embodiments"]) {
    const auto& rows = e["actions"];
    Mat actions(gea::Index(rows.size()), gea::Index(rows[0].size()));
    for (gea::Index r = 0; r < actions.rows(); ++r)
      for (gea::Index c = 0; c < actions.cols(); ++c) actions(r, c) = rows[std::size_t(r)][std::size_t(c)];
    const gea::IndexMatrix ids = back.encode(actions, e["name"].get<std::string>());
    for (gea::Index r = 0; r < ids.rows(); ++r)
      differs = differs || (e["ids"][std::size_t(r)][0] == original + offset && ids(r, 0) == copy + offset);
  }
  REQUIRE(differs);
  std::remove(path.c_str());
}

TEST_CASE("two swapped decoder layers fail the self-check; the opt-out loads them", "[tokenizer][self_check]") {
  const std::string path = rewrite(trained(), "swapped.safetensors", [](std::map<std::string, Mat>& v) {
    std::swap(v.at("decoder.layers.1.weight"), v.at("decoder.layers.2.weight"));
  });
  REQUIRE_THROWS_AS(gea::TokenizerModel::load(path), gea::format_error);
  REQUIRE_THROWS_WITH(gea::TokenizerModel::load(path),
                      Contains("self-check failed for embodiment 'arm7', example 0: decoded action differs by ") &&
                          Contains("(tolerance 1e-4); the weights may be transposed or misordered"));

  gea::TokenizerLoadOptions off;
  off.verify_self_check = false;
  gea::TokenizerLoadReport report;
  gea::TokenizerModel::load(path, off, &report);
  REQUIRE_FALSE(report.self_checked);
  gea::ActionTokenizer::load(gea::SafetensorsFile::load(path), off, &report);
  REQUIRE_FALSE(report.self_checked);
  gea::TokenizerModel::load(path, trained().config(), off, &report);
  REQUIRE_FALSE(report.self_checked);
  std::remove(path.c_str());
}

TEST_CASE("a malformed gea.self_check is a format_error", "[tokenizer][self_check]") {
  const gea::ActionTokenizer t = trained();
  const nlohmann::json good = self_check_of(t);
  const auto with = [&](const std::string& name, const std::string& text) {
    return rewrite(t, name, no_change, [&](std::map<std::string, std::string>& m) { m["gea.self_check"] = text; });
  };
  nlohmann::json short_row = good;
  short_row["embodiments"][0]["actions"][1].erase(0);
  nlohmann::json unknown = good;
  unknown["embodiments"][1]["name"] = "hand5";
  nlohmann::json bad_id = good;
  bad_id["embodiments"][0]["ids"][0][0] = 7;  // below the token offset
  const std::pair<std::string, std::string> cases[] = {
      {"{\"version\": 1, \"embodiments\": [", "gea.self_check"},
      {short_row.dump(), "/embodiments/0/actions/1: expected a row of 7 values"},
      {unknown.dump(), "/embodiments/1/name: embodiment 'hand5' is not in the config"},
      {bad_id.dump(), "/embodiments/0/ids"},
  };
  for (const auto& [text, message] : cases) {
    INFO(message);
    const std::string path = with("malformed.safetensors", text);
    REQUIRE_THROWS_AS(gea::TokenizerModel::load(path), gea::format_error);
    REQUIRE_THROWS_WITH(gea::TokenizerModel::load(path), Contains(message));
    std::remove(path.c_str());
  }
}

TEST_CASE("a file without gea.self_check loads and reports no check", "[tokenizer][self_check]") {
  const std::string path = rewrite(trained(), "no_check.safetensors", no_change,
                                   [](std::map<std::string, std::string>& m) { m.erase("gea.self_check"); });
  gea::TokenizerLoadReport report;
  gea::TokenizerModel::load(path, &report);
  REQUIRE_FALSE(report.self_checked);
  REQUIRE_THAT(report.summary(), !Contains("self-check"));
  std::remove(path.c_str());
}

TEST_CASE("a tokenizer without trained codebooks saves no self-check", "[tokenizer][self_check]") {
  gea::TokenizerConfig c;
  c.hidden = 16;
  c.latent = 8;
  c.rvq.codebook_size = 8;
  c.embodiments.add({"nav2", 2});
  const std::string path = gea_test::temp_path("untrained.safetensors");
  gea::TokenizerModel(c, 1).save(path);
  REQUIRE(gea::SafetensorsFile::load(path).metadata().count("gea.self_check") == 0);
  std::remove(path.c_str());
}
