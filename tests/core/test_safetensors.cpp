#include <catch2/catch.hpp>

#include <cstdio>
#include <fstream>
#include <gea/io/safetensors.hpp>

#include "gea_test.hpp"

namespace {

// A file from a header text and a data section.
std::vector<unsigned char> make_file(const std::string& header, std::size_t data_bytes,
                                     std::int64_t length_override = -1) {
  std::vector<unsigned char> out(8 + header.size() + data_bytes, 0);
  const std::uint64_t n = length_override >= 0 ? std::uint64_t(length_override) : header.size();
  std::memcpy(out.data(), &n, 8);
  std::memcpy(out.data() + 8, header.data(), header.size());
  return out;
}

void require_format_error(const std::string& header, std::size_t data_bytes, const std::string& fragment,
                          std::int64_t length_override = -1) {
  INFO("header " << header);
  GEA_REQUIRE_THROWS(gea::SafetensorsFile::parse(make_file(header, data_bytes, length_override), "bad.st"),
                         gea::format_error,
                         Catch::Contains(fragment) && Catch::Contains("bad.st"));
}

}  // namespace

TEST_CASE("safetensors round trip of every written dtype", "[safetensors]") {
  gea::RowMatrix<float> a = gea::RowMatrix<float>::Random(3, 5);
  gea::RowMatrix<double> b = gea::RowMatrix<double>::Random(2, 2);
  gea::Vector<std::int32_t> c(4);
  c << 1, -2, 3, 2147483647;
  Eigen::Matrix<std::int64_t, 2, 3, Eigen::RowMajor> d;
  d << 1, 2, 3, -4, 5, 6000000000LL;
  Eigen::MatrixXf colmajor = Eigen::MatrixXf::Random(3, 2);
  gea::SafetensorsWriter w;
  w.add("a", a);
  w.add("b", b);
  w.add_vector("c", c);
  w.add("d", d);
  w.add("colmajor", colmajor);
  const float cube[8] = {0, 1, 2, 3, 4, 5, 6, 7};
  w.add_tensor<float>("cube", {2, 2, 2}, cube);
  w.set_metadata("gea.config", "{\"x\": 1}");
  const std::string path = gea_test::temp_path("roundtrip.safetensors");
  w.save(path);
  const auto f = gea::SafetensorsFile::load(path);
  std::remove(path.c_str());
  REQUIRE(f.matrix<float>("a") == a);
  REQUIRE(f.matrix<double>("b") == b);
  REQUIRE(f.vector<std::int32_t>("c") == c);
  REQUIRE(f.matrix<std::int64_t>("d") == d);
  REQUIRE(f.matrix<float>("colmajor") == colmajor);  // stored row-major, same values
  REQUIRE(f.dtype("b") == "F64");
  REQUIRE(f.shape("cube") == std::vector<std::int64_t>{2, 2, 2});
  REQUIRE(f.tensor<float>("cube") == std::vector<float>(cube, cube + 8));
  REQUIRE(f.metadata().at("gea.config") == "{\"x\": 1}");
  // Zero-copy views of matching dtypes.
  const float* view = f.data<float>("a");
  REQUIRE(Eigen::Map<const gea::RowMatrix<float>>(view, 3, 5) == a);
  REQUIRE_THROWS_AS(f.data<double>("a"), gea::format_error);
  // Integers read as floats; floats never read as integers.
  REQUIRE(f.vector<double>("c")(1) == -2.0);
  REQUIRE_THROWS_AS(f.matrix<std::int32_t>("a"), gea::format_error);
}

TEST_CASE("safetensors reads PyTorch's F16, BF16 and integer tensors", "[safetensors][golden]") {
  const auto f = gea::SafetensorsFile::load(gea_test::data("dtypes.safetensors"));
  const auto expected = f.matrix<double>("expected");
  for (const char* name : {"f32", "f16", "bf16", "f64"}) {
    INFO(name);
    const auto m = f.matrix<double>(name);
    // bf16 keeps 8 significant bits: 65504 rounds to 65536.
    REQUIRE(gea_test::rel_err(m, expected) < (std::string(name) == "bf16" ? 1e-2 : 1e-12));
  }
  REQUIRE(f.dtype("bf16") == "BF16");
  const auto ints = f.matrix<std::int64_t>("ints");
  for (const char* name : {"i32", "i64", "i8"}) REQUIRE(f.matrix<std::int64_t>(name) == ints);
  const auto sub = f.vector<float>("f16_subnormal");
  REQUIRE(sub(0) == std::ldexp(1.0f, -24));
  REQUIRE(sub(1) == -std::ldexp(1.0f, -20));
  REQUIRE(std::isinf(sub(2)));
}

TEST_CASE("safetensors rejects malformed files with a format_error", "[safetensors][errors]") {
  const std::string ok = R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}})";
  REQUIRE_NOTHROW(gea::SafetensorsFile::parse(make_file(ok, 8), "bad.st"));

  SECTION("shorter than the length field") {
    REQUIRE_THROWS_AS(gea::SafetensorsFile::parse({1, 2, 3}, "bad.st"), gea::format_error);
  }
  SECTION("header length larger than the file") { require_format_error(ok, 8, "larger than the file", 1 << 20); }
  SECTION("invalid JSON") { require_format_error(R"({"a": {"dtype": )", 0, "not valid JSON"); }
  SECTION("header not an object") { require_format_error("[1, 2]", 0, "JSON object"); }
  SECTION("unknown dtype") {
    require_format_error(R"({"a":{"dtype":"F33","shape":[2],"data_offsets":[0,8]}})", 8, "unknown dtype");
  }
  SECTION("shape x dtype size differs from the byte range") {
    require_format_error(R"({"a":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}})", 8, "byte range of 8");
  }
  SECTION("negative shape") {
    require_format_error(R"({"a":{"dtype":"F32","shape":[-2],"data_offsets":[0,8]}})", 8, "non-negative");
  }
  SECTION("overlapping ranges") {
    require_format_error(R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},
                            "b":{"dtype":"F32","shape":[2],"data_offsets":[4,12]}})",
                         12, "overlaps");
  }
  SECTION("a gap between ranges") {
    require_format_error(R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},
                            "b":{"dtype":"F32","shape":[1],"data_offsets":[8,12]}})",
                         12, "gap");
  }
  SECTION("bytes after the last tensor") { require_format_error(ok, 12, "cover 8"); }
  SECTION("a range past the end of the file") {
    require_format_error(R"({"a":{"dtype":"F32","shape":[4],"data_offsets":[0,16]}})", 8, "past the end");
  }
  SECTION("a truncated file") {
    auto bytes = make_file(ok, 8);
    bytes.resize(bytes.size() - 3);
    REQUIRE_THROWS_WITH(gea::SafetensorsFile::parse(bytes, "bad.st"), Catch::Contains("past the end"));
  }
  SECTION("duplicate names") {
    require_format_error(R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},
                            "a":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}})",
                         8, "appears twice");
  }
  SECTION("offsets that run backwards") {
    require_format_error(R"({"a":{"dtype":"F32","shape":[0],"data_offsets":[8,0]}})", 8, "backwards");
  }
  SECTION("metadata that is not strings") {
    require_format_error(R"({"__metadata__":{"k":1},"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}})", 8,
                         "not a string");
  }
  SECTION("duplicate keys inside an entry or the metadata") {
    require_format_error(R"({"a":{"dtype":"F32","dtype":"F32","shape":[2],"data_offsets":[0,8]}})", 8,
                         "key 'dtype' appears twice");
    require_format_error(R"({"__metadata__":{"k":"1","k":"2"},"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}})",
                         8, "key 'k' appears twice");
  }
  SECTION("deep nesting is rejected before the document is built") {
    const std::string deep = R"({"a":)" + std::string(100000, '[') + std::string(100000, ']') + "}";
    require_format_error(deep, 0, "nests deeper than 64 levels");
  }
  SECTION("a long hostile name is quoted in part") {
    const std::string name(100000, 'n');
    try {
      gea::SafetensorsFile::parse(make_file("{\"" + name + "\":{\"dtype\":\"X\",\"shape\":[0],\"data_offsets\":[0,0]}}", 0),
                                  "bad.st");
      FAIL("no error");
    } catch (const gea::format_error& e) {
      REQUIRE(std::string(e.what()).size() < 400);
      REQUIRE_THAT(e.what(), Catch::Contains("(100000 bytes)") && Catch::Contains("unknown dtype 'X'"));
    }
  }
  SECTION("missing fields") {
    require_format_error(R"({"a":{"shape":[2],"data_offsets":[0,8]}})", 8, "dtype");
    require_format_error(R"({"a":{"dtype":"F32","shape":[2]}})", 8, "data_offsets");
  }
}

TEST_CASE("a header of 100,000 tensors parses with every name kept", "[safetensors]") {
  gea::SafetensorsWriter w;
  const gea::Vector<float> one = gea::Vector<float>::Zero(1);
  for (int i = 0; i < 100000; ++i) w.add_tensor<float>("t" + std::to_string(i), {1}, one.data());
  const auto f = gea::SafetensorsFile::parse(w.serialize(), "many.st");  // its speed is a benchmark matter, not asserted here
  REQUIRE(f.names().size() == 100000);
}

TEST_CASE("safetensors names the tensor a request does not fit", "[safetensors][errors]") {
  gea::SafetensorsWriter w;
  w.add("w", gea::RowMatrix<float>::Zero(2, 3));
  w.add_vector("b", gea::Vector<float>::Zero(2));
  const auto f = gea::SafetensorsFile::parse(w.serialize(), "model.st");
  GEA_REQUIRE_THROWS(f.matrix<float>("v"), gea::format_error,
                         Catch::Contains("'v'") && Catch::Contains("missing") &&
                             Catch::Contains("model.st"));
  REQUIRE_THROWS_WITH(f.matrix<float>("b"), Catch::Contains("rank 1, expected 2"));
  REQUIRE_THROWS_WITH(f.matrix<float>("w", 3, 2), Catch::Contains("[2, 3]"));
  REQUIRE_THROWS_WITH(f.vector<float>("b", 5), Catch::Contains("expected [5]"));
  REQUIRE_THROWS_AS(f.require_shape("w", {3, 2}), gea::format_error);
  REQUIRE_NOTHROW(f.require_shape("w", {2, 3}));
  REQUIRE_THROWS_AS(gea::SafetensorsFile::load("/nonexistent/x.safetensors"), gea::io_error);
  GEA_REQUIRE_THROWS(gea::SafetensorsFile::load(GEA_TEST_DATA_DIR), gea::io_error, Catch::Contains("it is a directory"));
  GEA_REQUIRE_THROWS(gea::SafetensorsFile::load("/dev/null"), gea::io_error, Catch::Contains("not a regular file"));
  GEA_REQUIRE_THROWS(w.add_vector("bad\xff", gea::Vector<float>::Zero(2)), gea::value_error,
                     Catch::Contains("is not valid UTF-8 (byte 3)"));
  GEA_REQUIRE_THROWS(w.set_metadata("k", "\xc0\x80"), gea::value_error, Catch::Contains("value"));
  REQUIRE_THROWS_AS(w.add_vector("w2", gea::RowMatrix<float>::Zero(2, 2)), gea::shape_error);
  REQUIRE_THROWS_AS(w.add("w", gea::RowMatrix<float>::Zero(1, 1)), gea::value_error);
}

TEST_CASE("SafetensorsWriter::add_vector takes a list: a 2 x 3 matrix is a shape_error", "[safetensors][errors]") {
  gea::SafetensorsWriter w;
  gea::RowMatrix<float> m(2, 3);
  m << 1, 2, 3, 4, 5, 6;
  GEA_REQUIRE_THROWS(w.add_vector("m", m), gea::shape_error,
                     Catch::Equals("gea::SafetensorsWriter::add_vector(): 'm' must be a vector (one row or one "
                                   "column), got 2 x 3"));
  w.add_vector("row", m.row(1));
  const gea::SafetensorsFile f = gea::SafetensorsFile::parse(w.serialize());
  REQUIRE(f.shape("row") == std::vector<std::int64_t>{3});
  REQUIRE(f.vector<float>("row") == m.row(1).transpose());
}
