#include <catch2/catch.hpp>

#include <gea/data/example_proto.hpp>
#include <gea/data/tfrecord.hpp>
#include <gea/random.hpp>
#include <string>

#include "gea_test.hpp"

using Catch::Contains;

namespace {

std::string varint(std::uint64_t v) {
  std::string out;
  do {
    unsigned char b = v & 0x7f;
    v >>= 7;
    if (v) b |= 0x80;
    out += char(b);
  } while (v);
  return out;
}
std::string field(int number, int wire, const std::string& payload) {
  return varint(std::uint64_t(number) << 3 | unsigned(wire)) + (wire == 2 ? varint(payload.size()) : "") + payload;
}
std::string entry(const std::string& key, const std::string& feature) {
  return field(1, 2, field(1, 2, key) + field(2, 2, feature));
}
std::string example(const std::string& entries) { return field(1, 2, entries); }

}  // namespace

TEST_CASE("parse_example reads what protobuf serialised", "[example_proto]") {
  const auto records = gea::read_tfrecords(gea_test::data("openx_toy/openx_toy-train.tfrecord-00000-of-00002"));
  const gea::ProtoFeatures f = gea::parse_example(records[0]);
  REQUIRE(f.int64s("steps/is_first", "t") == std::vector<std::int64_t>{1, 0, 0, 0, 0});
  REQUIRE(f.floats("steps/action", "t").size() == 5 * 7);
  REQUIRE(f.bytes("steps/language_instruction", "t")[4] == "pick up the block");
  REQUIRE(f.string("episode_metadata/file_path", "t") == "/data/episode_0.npy");
  REQUIRE(f.bytes("steps/observation/image", "t")[0].substr(1, 3) == "PNG");
}

TEST_CASE("parse_example: both encodings of repeated scalars, negatives, unknown fields", "[example_proto]") {
  float one = 1.5f, two = -2.25f;
  std::string f1(4, '\0'), f2(4, '\0');
  std::memcpy(&f1[0], &one, 4);
  std::memcpy(&f2[0], &two, 4);
  // Unpacked floats (wire type 5), packed int64s with -1 (a 10-byte varint),
  // an unknown field in the Example and in a Feature, and a key given twice.
  const std::string floats = field(2, 2, field(1, 5, f1) + field(1, 5, f2));
  const std::string ints = field(3, 2, field(1, 2, varint(7) + varint(std::uint64_t(-1)) + varint(300)));
  const std::string unknown = field(9, 0, varint(5)) + field(10, 5, "abcd") + field(11, 1, "12345678");
  const std::string rec = example(entry("f", floats) + entry("i", unknown + ints) + entry("i", ints)) + unknown;
  const gea::ProtoFeatures f = gea::parse_example(rec);
  REQUIRE(f.floats("f", "t") == std::vector<float>{1.5f, -2.25f});
  REQUIRE(f.int64s("i", "t") == std::vector<std::int64_t>{7, -1, 300});
  REQUIRE(f.by_name.size() == 2);
}

TEST_CASE("parse_sequence_example reads context and feature lists", "[example_proto]") {
  const std::string feat = field(3, 2, field(1, 2, varint(4) + varint(5)));
  const std::string ctx = field(1, 2, entry("length", field(3, 2, field(1, 2, varint(2)))));
  const std::string lists = field(2, 2, field(1, 2, field(1, 2, "action") + field(2, 2, field(1, 2, feat) + field(1, 2, feat))));
  const gea::SequenceExample s = gea::parse_sequence_example(ctx + lists);
  REQUIRE(s.context.int64("length", "t") == 2);
  REQUIRE(s.feature_lists.at("action").size() == 2);
  REQUIRE(s.feature_lists.at("action")[1].int64s == std::vector<std::int64_t>{4, 5});
}

TEST_CASE("typed look-ups name the feature, what it is and what was expected", "[example_proto][errors]") {
  const gea::ProtoFeatures f = gea::parse_example(example(entry("goal", field(3, 2, field(1, 2, varint(1))))));
  GEA_REQUIRE_THROWS(f.bytes("goal", "'x' record 2"), gea::format_error,
                     Contains("'x' record 2: feature 'goal' is a int64_list, expected a bytes_list"));
  GEA_REQUIRE_THROWS(f.bytes("nope", "ctx"), gea::format_error, Contains("no feature 'nope' (features: goal)"));
}

TEST_CASE("parse_example rejects malformed bytes with a format_error, never worse", "[example_proto][errors]") {
  GEA_REQUIRE_THROWS(gea::parse_example(field(1, 2, "") .substr(0, 1) + varint(50) + "abc", "ctx"), gea::format_error,
                     Contains("ctx: malformed protocol buffer at byte 1: a field claims 50 bytes but only 3 remain"));
  GEA_REQUIRE_THROWS(gea::parse_example(std::string(11, '\xff')), gea::format_error, Contains("varint"));
  GEA_REQUIRE_THROWS(gea::parse_example(field(1, 3, "")), gea::format_error, Contains("wire type 3"));
  GEA_REQUIRE_THROWS(gea::parse_example(example(entry("f", field(2, 2, field(1, 2, "abcde"))))), gea::format_error,
                     Contains("not a multiple of 4"));
  GEA_REQUIRE_THROWS(gea::parse_example(example(entry("f", field(2, 0, varint(1))))), gea::format_error,
                     Contains("wire type 0, expected 2"));

  // Every prefix and seeded byte damage of a real record: parsed or a format_error.
  const std::string rec = gea::read_tfrecords(gea_test::data("openx_toy/openx_toy-train.tfrecord-00000-of-00002"))[1];
  std::size_t rejected = 0;
  for (std::size_t n = 0; n < rec.size(); n += 7) {
    try {
      gea::parse_example(std::string_view(rec).substr(0, n));
    } catch (const gea::format_error&) {
      ++rejected;
    }
  }
  REQUIRE(rejected > rec.size() / 14);
  gea::Rng rng(13);
  for (int trial = 0; trial < 300; ++trial) {
    std::string bad = rec;
    for (int k = 0; k < 3; ++k) bad[std::size_t(rng.below(bad.size()))] = char(rng.below(256));
    try {
      gea::parse_example(bad);
    } catch (const gea::format_error&) {
    }
  }
}

TEST_CASE("ProtoFeature::Kind has the proto's field names in both directions", "[example_proto]") {
  using Kind = gea::ProtoFeature::Kind;
  for (Kind k : {Kind::none, Kind::bytes, Kind::floats, Kind::int64s}) REQUIRE(gea::from_string<Kind>(gea::to_string(k)) == k);
  REQUIRE(gea::to_string(Kind::floats) == std::string("float_list"));
  GEA_REQUIRE_THROWS(gea::from_string<Kind>("floats"), gea::value_error,
                     Catch::Equals("gea::from_string<gea::ProtoFeature::Kind>(): 'floats' is not one of none, "
                                   "bytes_list, float_list, int64_list"));
}
