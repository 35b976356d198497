// The shared JSON reader: JSON-pointer paths, strict keys, integer ranges,
// quoting caps and the nesting limit.
#include <catch2/catch.hpp>
#include <gea/detail/json_reader.hpp>
#include <string>

#include "gea_test.hpp"

using Catch::Contains;
using gea::format_error;
using gea::detail::JsonReader;

TEST_CASE("json_child builds RFC 6901 pointers", "[json]") {
  REQUIRE(gea::detail::json_child("", "a") == "/a");
  REQUIRE(gea::detail::json_child("/a", "b/c~d") == "/a/b~1c~0d");
  REQUIRE(gea::detail::json_child("/a", std::size_t(3)) == "/a/3");
}

TEST_CASE("JsonReader names the entry point, the source and the pointer", "[json]") {
  const JsonReader r("gea::f()", "cfg.json");
  const auto doc = gea::detail::parse_json(R"({"n": 3, "big": 4294967296, "neg": -1, "s": "x", "o": {"k": [1, "2"]}})",
                                           "gea::f()", "cfg.json");
  REQUIRE(r.integer(doc, "", "n", 0, 10) == 3);
  GEA_REQUIRE_THROWS(r.integer(doc, "", "big", 0, 2147483647), format_error,
                     Contains("gea::f(): cfg.json: /big: expected an integer in [0, 2147483647], got 4294967296"));
  GEA_REQUIRE_THROWS(r.integer(doc, "", "neg", 0, 5), format_error, Contains("/neg: expected an integer in [0, 5], got -1"));
  GEA_REQUIRE_THROWS(r.integer(doc, "", "n", 4, 5), format_error, Contains("/n: expected an integer in [4, 5], got 3"));
  GEA_REQUIRE_THROWS(r.integer(doc, "", "s"), format_error, Contains("/s: expected an integer, got string \"x\""));
  GEA_REQUIRE_THROWS(r.member(doc, "", "missing"), format_error, Contains("cfg.json: /missing: is missing"));
  GEA_REQUIRE_THROWS(r.numbers(doc["o"], "/o", "k"), format_error, Contains("/o/k/1: expected a number, got string \"2\""));
  GEA_REQUIRE_THROWS(r.only_keys(doc, "", {"n", "big", "neg", "s"}), format_error,
                     Contains("/o: unknown key (expected one of: n, big, neg, s)"));
  REQUIRE(r.optional(doc, "", "nothing") == nullptr);
  GEA_REQUIRE_THROWS(r.member(doc["n"], "/n", "x"), format_error, Contains("/n: expected an object, got number 3"));
}

TEST_CASE("errors quote at most max_quote_bytes of a value, escaped", "[json]") {
  const std::string big(100000, 'a');
  const auto doc = nlohmann::json{{"s", big + "\n"}};
  const JsonReader r("gea::f()", "");
  try {
    r.integer(doc, "", "s");
    FAIL("no error");
  } catch (const format_error& e) {
    const std::string msg = e.what();
    REQUIRE(msg.size() < gea::max_quote_bytes + 200);
    REQUIRE_THAT(msg, Contains("(100001 bytes)"));
    REQUIRE_THAT(msg, Contains("gea::f(): /s: expected an integer"));
  }
  REQUIRE(gea::detail::quote_excerpt("a\"b\\\n\x01\xff") == "\"a\\\"b\\\\\\n\\x01\\xff\"");
}

TEST_CASE("parse_json rejects deep nesting before parsing, and wraps parse errors", "[json]") {
  const std::string deep = std::string(100000, '[') + std::string(100000, ']');
  GEA_REQUIRE_THROWS(gea::detail::parse_json(deep, "gea::f()", "d.json"), format_error,
                     Contains("gea::f(): d.json: JSON nests deeper than 64 levels"));
  const std::string ok = std::string(64, '[') + std::string(64, ']');
  REQUIRE(gea::detail::parse_json(ok, "gea::f()", "d.json").is_array());
  // Brackets inside strings do not count.
  REQUIRE(gea::detail::parse_json("[\"" + std::string(1000, '[') + "\\\"\"]", "gea::f()", "d.json").is_array());
  GEA_REQUIRE_THROWS(gea::detail::parse_json("{\"a\": 1,}", "gea::f()", "d.json"), format_error,
                     Contains("gea::f(): d.json: not valid JSON (byte"));
  GEA_REQUIRE_THROWS(gea::detail::parse_json("\"\xff\"", "gea::f()", "d.json"), format_error,
                     Contains("not valid JSON"));
}
