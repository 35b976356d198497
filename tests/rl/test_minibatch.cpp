#include <catch2/catch.hpp>

#include <gea/rl/minibatch.hpp>
#include <gea/random.hpp>

#include <algorithm>
#include <set>
#include <vector>

#include "gea_test.hpp"

TEST_CASE("Minibatches over samples partition the rollout each epoch", "[ppo][minibatch]") {
  const gea::Index t = 7, e = 6;  // 42 samples into 6 minibatches of 7
  const gea::MinibatchSampler sampler(t, e, {2, 5, gea::MinibatchOver::samples});
  gea::Rng rng(9);
  const auto schedule = sampler.schedule(rng);
  REQUIRE(schedule.size() == 10);
  for (int epoch = 0; epoch < 2; ++epoch) {
    std::vector<int> seen(t * e, 0);
    for (int k = 0; k < 5; ++k) {
      const auto& mb = schedule[std::size_t(epoch * 5 + k)];
      REQUIRE((mb.size() == 8 || mb.size() == 9));  // 42 / 5
      for (auto i : mb) seen[std::size_t(i)]++;
    }
    REQUIRE(std::all_of(seen.begin(), seen.end(), [](int c) { return c == 1; }));
  }
  REQUIRE(schedule[0] != schedule[5]);  // reshuffled each epoch
  gea::Rng same(9), other(10);
  REQUIRE(sampler.schedule(same) == schedule);
  REQUIRE(sampler.schedule(other) != schedule);
  const gea::MinibatchOptions gea_default;
  REQUIRE(gea_default.epochs == 2);
  REQUIRE(gea_default.minibatches == 6);
}

TEST_CASE("Minibatches over environments keep each environment's steps together", "[ppo][minibatch]") {
  const gea::Index t = 5, e = 6;
  const gea::MinibatchSampler sampler(t, e, {2, 3, gea::MinibatchOver::environments});
  gea::Rng rng(1);
  std::set<gea::Index> envs_seen;
  for (const auto& mb : sampler.next_epoch(rng)) {
    REQUIRE(mb.size() == std::size_t(2 * t));
    for (std::size_t j = 0; j < mb.size(); j += std::size_t(t)) {
      const gea::Index env = mb[j] % e;
      envs_seen.insert(env);
      for (gea::Index s = 0; s < t; ++s) REQUIRE(mb[j + std::size_t(s)] == s * e + env);  // time order
    }
  }
  REQUIRE(envs_seen.size() == 6);
  REQUIRE_THROWS_AS(gea::MinibatchSampler(t, e, {2, 7, gea::MinibatchOver::environments}), gea::value_error);
  REQUIRE_THROWS_AS(gea::MinibatchSampler(0, e), gea::shape_error);
  GEA_REQUIRE_THROWS(gea::MinibatchSampler(t, e, {0, 6, gea::MinibatchOver::samples}), gea::value_error,
                     Catch::Contains("gea::MinibatchOptions::validate(): epochs must be > 0, got 0"));
}

TEST_CASE("MinibatchOptions::validate() names the field", "[ppo][minibatch][errors]") {
  REQUIRE_NOTHROW(gea::MinibatchOptions{}.validate());
  GEA_REQUIRE_THROWS((gea::MinibatchOptions{2, -1}.validate()), gea::value_error,
                     Catch::Contains("gea::MinibatchOptions::validate(): minibatches must be > 0, got -1"));
  gea::MinibatchOptions bad;
  bad.over = gea::MinibatchOver(7);
  GEA_REQUIRE_THROWS(gea::MinibatchSampler(4, 4, bad), gea::value_error,
                     Catch::Contains("over must be samples or environments, got 7"));
}

TEST_CASE("MinibatchOver has string forms", "[ppo][minibatch]") {
  for (auto v : {gea::MinibatchOver::samples, gea::MinibatchOver::environments})
    REQUIRE(gea::from_string<gea::MinibatchOver>(gea::to_string(v)) == v);
  GEA_REQUIRE_THROWS(gea::from_string<gea::MinibatchOver>("steps"), gea::value_error,
                     Catch::Contains("gea::from_string<gea::MinibatchOver>(): 'steps' is not one of samples, environments"));
}
