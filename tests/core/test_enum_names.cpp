// The one enum <-> string trait: both directions from one table, one error form.
#include <catch2/catch.hpp>

#include <string>

#include "gea/nn/mlp.hpp"
#include "gea_test.hpp"

using Catch::Contains;

TEST_CASE("to_string and from_string are inverse over an enum's table", "[enum_names]") {
  for (const auto& n : gea::enum_names<gea::Activation>::table) {
    REQUIRE(gea::to_string(n.value) == std::string(n.name));
    REQUIRE(gea::from_string<gea::Activation>(n.name) == n.value);
  }
  REQUIRE(gea::to_string(static_cast<gea::Activation>(99)) == std::string("?"));
}

TEST_CASE("from_string names the enum and every accepted string", "[enum_names][errors]") {
  GEA_REQUIRE_THROWS(gea::from_string<gea::Activation>("swish"), gea::value_error,
                     Catch::Equals("gea::from_string<gea::Activation>(): 'swish' is not one of identity, relu, gelu, "
                                   "gelu_tanh, silu, tanh"));
  // Case matters, and text from a file is quoted with its control bytes escaped.
  REQUIRE_THROWS_AS(gea::from_string<gea::Activation>("ReLU"), gea::value_error);
  GEA_REQUIRE_THROWS(gea::from_string<gea::Activation>(std::string("re\nlu\x01", 6)), gea::value_error,
                     Contains("'re\\nlu\\x01' is not one of"));
  GEA_REQUIRE_THROWS(gea::from_string<gea::Activation>(""), gea::value_error, Contains("(): '' is not one of"));
}
