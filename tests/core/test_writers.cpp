// gea's writers validate what they write: a string that is not UTF-8, a
// number JSON cannot hold or a size the reader would refuse is a gea::error
// naming the entry point, raised before anything is written.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <gea/detail/json_writer.hpp>
#include <gea/eval/scores.hpp>
#include <gea/gui/android_control_json.hpp>
#include <gea/io/npy.hpp>
#include <gea/io/safetensors.hpp>
#include <iterator>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "gea_test.hpp"

using Catch::Contains;

namespace {

std::string bytes_of(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

}  // namespace

TEST_CASE("json_text() refuses what JSON text cannot hold, naming the value's JSON pointer", "[json][writer][errors]") {
  using nlohmann::json;
  const auto text = [](const json& j) { return gea::detail::json_text(j, "gea::f()", "doc"); };
  REQUIRE(text(json{{"a", {1.5, "x"}}}) == R"({"a":[1.5,"x"]})");
  GEA_REQUIRE_THROWS(text(json{{"a", {1.0, std::nan("")}}}), gea::value_error,
                     Contains("gea::f(): doc /a/1: the number nan is not finite"));
  GEA_REQUIRE_THROWS(text(json{{"a", -std::numeric_limits<double>::infinity()}}), gea::value_error,
                     Contains("doc /a: the number -inf is not finite"));
  GEA_REQUIRE_THROWS(text(json{{"k", "ok\xff"}}), gea::value_error,
                     Contains("doc /k: the string \"ok\\xff\" is not valid UTF-8 (byte 2)"));
  GEA_REQUIRE_THROWS(text(json{{"\xe2\x82", 1}}), gea::value_error, Contains("doc /: the key"));
  json deep = 1;
  for (std::size_t i = 0; i < gea::max_json_depth; ++i) deep = json::array({deep});
  REQUIRE_NOTHROW(text(deep));  // exactly max_json_depth levels: the reader takes it
  GEA_REQUIRE_THROWS(text(json::array({deep})), gea::value_error, Contains("nests deeper than 64 levels"));
  // What json_text() accepts, parse_json() reads back.
  REQUIRE(gea::detail::parse_json(text(deep), "gea::f()", "doc") == deep);
}

TEST_CASE("SafetensorsWriter refuses sizes its reader would refuse", "[safetensors][writer][errors]") {
  gea::SafetensorsWriter w;
  const float x = 1;
  const std::int64_t big = std::int64_t(1) << 40;
  GEA_REQUIRE_THROWS(w.add_tensor<float>("huge", {big, big, big}, &x), gea::shape_error,
                     Contains("gea::SafetensorsWriter::add_tensor(): 'huge' has a shape too large to address"));
  GEA_REQUIRE_THROWS(w.add_tensor<float>("null", {2}, nullptr), gea::value_error, Contains("a null pointer"));
  REQUIRE_NOTHROW(w.add_tensor<float>("empty", {0, 3}, nullptr));
  GEA_REQUIRE_THROWS(w.set_metadata("k\xff", "v"), gea::value_error,
                     Contains("gea::SafetensorsWriter::set_metadata(): the key 'k\\xff' is not valid UTF-8 (byte 1)"));
  // Nothing refused was added: the file holds the one good tensor and no metadata.
  const auto f = gea::SafetensorsFile::parse(w.serialize());
  REQUIRE(f.names() == std::vector<std::string>{"empty"});
  REQUIRE(f.metadata().empty());
}

TEST_CASE("parse_npy reads the item size strictly", "[npy][errors]") {
  const auto npy = [](const std::string& descr) {
    std::string header = "{'descr': '" + descr + "', 'fortran_order': False, 'shape': (1, 1), }";
    header.append((64 - (10 + header.size() + 1) % 64) % 64, ' ');
    header.push_back('\n');
    std::string b("\x93NUMPY\x01\x00", 8);
    b.push_back(char(header.size() & 0xff));
    b.push_back(char(header.size() >> 8));
    b += header;
    b.append(4, '\0');
    return std::vector<unsigned char>(b.begin(), b.end());
  };
  REQUIRE(gea::parse_npy<float>(npy("<f4"))(0, 0) == 0.0f);
  for (const char* bad : {"<f4x", "<f", "<f04 ", "<f99999999999999999999"})
    GEA_REQUIRE_THROWS(gea::parse_npy<float>(npy(bad)), gea::format_error, Contains("unsupported dtype"));
}

TEST_CASE("save_npy writes NaN and Inf as they are: .npy holds any IEEE value", "[npy][writer]") {
  gea::RowMatrix<double> m(1, 3);
  m << std::nan(""), std::numeric_limits<double>::infinity(), -0.0;
  const std::string path = gea_test::temp_path("nan.npy");
  gea::save_npy(path, m);
  const auto back = gea::load_npy<double>(path);
  REQUIRE(std::isnan(back(0, 0)));
  REQUIRE(back(0, 1) == m(0, 1));
  REQUIRE(std::signbit(back(0, 2)));
  std::remove(path.c_str());
}

TEST_CASE("BenchmarkEvaluation::json() refuses a name that is not UTF-8, and write_json() writes nothing",
          "[scores][writer][errors]") {
  const std::string path = gea_test::temp_path("scores.json");
  gea::BenchmarkEvaluation good("meta_world", gea::EvalMetric::success_rate);
  good.add("reach", 1);
  good.write_json(path);
  const std::string before = bytes_of(path);
  gea::BenchmarkEvaluation bad("meta_world", gea::EvalMetric::success_rate);
  bad.add("re\xe9" "ch", 1);  // Latin-1
  GEA_REQUIRE_THROWS(bad.write_json(path), gea::value_error,
                     Contains("gea::BenchmarkEvaluation::json(): the task name 're\\xe9ch' is not valid UTF-8 (byte 2)"));
  REQUIRE(bytes_of(path) == before);
  REQUIRE_NOTHROW(bad.markdown());  // Markdown has no such rule
  gea::BenchmarkEvaluation bad_name("bench\xff", gea::EvalMetric::mean_return);
  GEA_REQUIRE_THROWS(bad_name.json(), gea::value_error, Contains("the benchmark name"));
  std::remove(path.c_str());
}

TEST_CASE("action_to_android_control() refuses text that is not UTF-8 rather than leave it to dump()",
          "[gui][writer][errors]") {
  const gea::TapGrid grid = gea::TapGrid::screen(1080, 1920);
  GEA_REQUIRE_THROWS(gea::action_to_android_control(gea::UiAction::input_text("caf\xe9"), grid), gea::value_error,
                     Contains("gea::action_to_android_control(): the text 'caf\\xe9' is not valid UTF-8 (byte 3)"));
  GEA_REQUIRE_THROWS(gea::action_to_android_control(gea::UiAction::open_app("\xff"), grid), gea::value_error,
                     Contains("the app name"));
  const nlohmann::json ok = gea::action_to_android_control(gea::UiAction::input_text("caf\xc3\xa9"), grid);
  REQUIRE(ok.dump() == R"({"action_type":"input_text","text":"café"})");
}
