#include <catch2/catch.hpp>

#include <cstdio>
#include <fstream>
#include <iterator>
#include <gea/prompt/builtin_domains.hpp>
#include <gea/prompt/domains_json.hpp>
#include <string>

#include "gea_test.hpp"

using Catch::Contains;

namespace {

const std::string domains_json = std::string(GEA_TEST_DATA_DIR) + "/../../data/domains.json";

// A valid document with one domain of each kind, to break one piece at a time.
std::string doc(const std::string& babyai_action = R"({"kind": "discrete", "words": ["left", "right"]})",
                const std::string& extra_key = "") {
  return R"({"version": 1, "domains": {
    "arm": {"agent": "an arm", "actions": "3 values", "simulator": "sim", "camera": "cam",
            "action": {"kind": "continuous", "dim": 3, "embodiment": "arm"},
            "observation": {"width": 64, "height": 48}, "fields": {"robot_id": "7"}},
    "openx/x": {"agent": "a", "actions": "", "simulator": "s", "camera": "c",
                "action": {"kind": "continuous", "dim": 7, "embodiment": "x"}},
    "babyai": {"agent": "a", "actions": "b", "simulator": "c", "camera": "d", )" +
         extra_key + R"("action": )" + babyai_action + "}}}";
}

}  // namespace

TEST_CASE("data/domains.json and the compiled-in table are the same", "[domains]") {
  const gea::DomainTable file = gea::load_domains(domains_json);
  REQUIRE(file.size() == gea::builtin_domains().size());
  for (const std::string& name : file.names()) {
    INFO(name);
    CHECK(file.at(name) == gea::builtin_domains().at(name));
  }
  CHECK(file == gea::builtin_domains());
}

TEST_CASE("parse_domains reads every field", "[domains]") {
  const gea::DomainTable t = gea::parse_domains(doc());
  REQUIRE(t.names() == std::vector<std::string>{"arm", "babyai", "openx/x"});
  const gea::Domain& arm = t.at("arm");
  CHECK(arm.agent == "an arm");
  CHECK(arm.actions == "3 values");
  CHECK(arm.simulator == "sim");
  CHECK(arm.camera == "cam");
  CHECK(arm.action_kind == gea::ActionKind::continuous);
  CHECK(arm.action_dim == 3);
  CHECK(arm.embodiment == "arm");
  CHECK((arm.observation == gea::ImageSize{64, 48}));
  CHECK(arm.fields.at("robot_id") == "7");
  CHECK((t.at("openx/x").observation == gea::ImageSize{0, 0}));
  const gea::Domain& b = t.at("babyai");
  CHECK(b.action_kind == gea::ActionKind::discrete);
  CHECK(b.action_words == std::vector<std::string>{"left", "right"});
}

TEST_CASE("A malformed domains.json names the JSON path", "[domains][errors]") {
  using gea::format_error;
  using gea::parse_domains;
  GEA_REQUIRE_THROWS(parse_domains("{\"version\": 1, \"domains\": {", "d.json"), format_error,
                     Contains("gea::parse_domains(): d.json: not valid JSON (byte"));
  GEA_REQUIRE_THROWS(parse_domains("[]"), format_error, Contains("<string>: /: expected an object"));
  GEA_REQUIRE_THROWS(parse_domains(R"({"domains": {}})"), format_error,
                     Contains("/version: is missing"));
  GEA_REQUIRE_THROWS(parse_domains(R"({"version": 2, "domains": {}})"), format_error,
                     Contains("/version: expected 1, got 2"));
  GEA_REQUIRE_THROWS(parse_domains(R"({"version": 1, "domain": {}})"), format_error,
                     Contains("/domain: unknown key"));
  GEA_REQUIRE_THROWS(parse_domains(R"({"version": 1, "domains": []})"), format_error,
                     Contains("/domains: expected an object, got an array"));
  GEA_REQUIRE_THROWS(parse_domains(doc(R"({"kind": "discrete", "words": ["left", 3]})")),
                     format_error,
                     Contains("/domains/babyai/action/words/1: expected a string, got number"));
  GEA_REQUIRE_THROWS(parse_domains(doc(R"({"kind": "discrete", "words": "left"})")), format_error,
                     Contains("/domains/babyai/action/words: expected an array of strings"));
  GEA_REQUIRE_THROWS(parse_domains(doc(R"({"kind": "discrete"})")), format_error,
                     Contains("/domains/babyai/action/words: is missing"));
  GEA_REQUIRE_THROWS(parse_domains(doc(R"({"kind": "hybrid", "words": []})")), format_error,
                     Contains("/domains/babyai/action/kind: unknown action kind \"hybrid\""));
  GEA_REQUIRE_THROWS(parse_domains(doc(R"({"kind": "discrete", "words": ["a"], "dim": 2})")),
                     format_error, Contains("/domains/babyai/action/dim: unknown key"));
  GEA_REQUIRE_THROWS(parse_domains(doc(R"({"kind": "continuous", "dim": 2.5, "embodiment": "e"})")),
                     format_error, Contains("/domains/babyai/action/dim: expected an integer, got number 2.5"));
  GEA_REQUIRE_THROWS(
      parse_domains(doc(R"({"kind": "continuous", "dim": 4294967296, "embodiment": "e"})")),
      format_error, Contains("/domains/babyai/action/dim: expected an integer in [-2147483648, 2147483647], got 4294967296"));
  GEA_REQUIRE_THROWS(parse_domains(doc(R"({"kind": "continuous", "dim": 0, "embodiment": "e"})")),
                     format_error, Contains("/domains/babyai: domain 'babyai': a continuous domain needs action_dim > 0"));
  GEA_REQUIRE_THROWS(parse_domains(doc(R"({"kind": "discrete", "words": ["a", "a"]})")),
                     format_error, Contains("/domains/babyai: domain 'babyai': action word 'a' appears twice"));
  GEA_REQUIRE_THROWS(parse_domains(doc(R"("discrete")")), format_error,
                     Contains("/domains/babyai/action: expected an object, got string"));
  GEA_REQUIRE_THROWS(parse_domains(doc(R"({"kind": "discrete", "words": ["a"]})", R"("camra": "x", )")),
                     format_error, Contains("/domains/babyai/camra: unknown key (expected one of: agent, actions"));
  GEA_REQUIRE_THROWS(parse_domains(doc(R"({"kind": "discrete", "words": ["a"]})", R"("observation": {"width": 3}, )")),
                     format_error, Contains("/domains/babyai/observation/height: is missing"));
  GEA_REQUIRE_THROWS(parse_domains(doc(R"({"kind": "discrete", "words": ["a"]})", R"("fields": {"k": 1}, )")),
                     format_error, Contains("/domains/babyai/fields/k: expected a string, got number"));
  // A "/" in a name is escaped as ~1 in the JSON pointer (RFC 6901).
  GEA_REQUIRE_THROWS(
      parse_domains(R"({"version": 1, "domains": {"openx/x": {"agent": 1}}})"), format_error,
      Contains("/domains/openx~1x/agent: expected a string, got number"));
  GEA_REQUIRE_THROWS(
      parse_domains(R"({"version": 1, "domains": {"openx/x": {"agent": "a"}}})"), format_error,
      Contains("/domains/openx~1x/actions: is missing"));
}

TEST_CASE("load_domains reports files it cannot read", "[domains][errors]") {
  GEA_REQUIRE_THROWS(gea::load_domains("/nonexistent/domains.json"), gea::io_error,
                     Contains("gea::load_domains(): cannot open '/nonexistent/domains.json'"));
  GEA_REQUIRE_THROWS(gea::load_domains(GEA_TEST_DATA_DIR), gea::io_error, Contains("it is a directory"));
  GEA_REQUIRE_THROWS(gea::parse_domains(std::string(1000, '{')), gea::format_error,
                     Contains("JSON nests deeper than 64 levels"));
  const std::string path = gea_test::temp_path("bad_domains.json");
  {
    std::ofstream out(path);
    out << R"({"version": 1, "domains": {"x": 3}})";
  }
  GEA_REQUIRE_THROWS(gea::load_domains(path), gea::format_error,
                     Contains("gea::load_domains(): " + path + ": /domains/x: expected an object"));
  std::remove(path.c_str());
}

TEST_CASE("A domain's description labels where its strings come from", "[domains]") {
  // A string description is documentation; anything else is a format_error.
  REQUIRE(gea::parse_domains(doc(R"({"kind": "discrete", "words": ["left"]})", R"("description": "gea's", )"))
              .at("babyai")
              .agent == "a");
  GEA_REQUIRE_THROWS(gea::parse_domains(doc(R"({"kind": "discrete", "words": ["left"]})", R"("description": 3, )")),
                     gea::format_error, Contains("/domains/babyai/description: expected a string"));
  // The shipped table says its strings are gea's defaults, and labels the
  // entries that are gea's own (the Bridge subset, the Android wording).
  std::ifstream in(domains_json);
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const nlohmann::json j = nlohmann::json::parse(text);
  REQUIRE_THAT(j.at("description").get<std::string>(), Contains("is gea's default"));
  REQUIRE_THAT(j.at("domains").at("openx/bridge").at("description").get<std::string>(),
               Contains("not one of the 16 OpenX subsets the paper lists"));
  REQUIRE_THAT(j.at("domains").at("android_control").at("description").get<std::string>(),
               Contains("UiActionWording::android_control"));
}
