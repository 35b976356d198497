#include <catch2/catch.hpp>

#include <gea/rl/allowed_tokens.hpp>
#include <gea/tokenizer/tokens.hpp>

#include "gea_test.hpp"

TEST_CASE("Allowed sets from a TokenMap", "[ppo][head]") {
  gea::TokenMap map;
  map.layout = gea::TokenLayout::per_level;
  gea::AllowedTokens allowed;
  const auto l0 = allowed.add_level(map, 0), l1 = allowed.add_level(map, 1);
  REQUIRE(allowed.size(l0) == 512);
  REQUIRE(allowed.ids(l1) == map.allowed_ids(1));
  REQUIRE_THROWS_AS(allowed.add_level(map, 2), gea::value_error);
}
