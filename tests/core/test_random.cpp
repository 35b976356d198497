#include <catch2/catch.hpp>

#include <cmath>
#include <gea/random.hpp>
#include <vector>

TEST_CASE("Rng streams are fixed by the seed", "[random]") {
  gea::Rng a(42), b(42), c(43);
  for (int i = 0; i < 100; ++i) {
    const auto x = a.next_u64();
    REQUIRE(x == b.next_u64());
    (void)c;
  }
  gea::Rng d(42), e(43);
  int same = 0;
  for (int i = 0; i < 100; ++i) same += d.next_u64() == e.next_u64();
  REQUIRE(same == 0);
  // The first draws of seed 0 are pinned so that a change of generator shows.
  gea::Rng z(0);
  REQUIRE(z.next_u64() == 0x99ec5f36cb75f2b4ULL);
}

TEST_CASE("Rng::below is uniform and in range", "[random]") {
  gea::Rng rng(7);
  std::vector<int> counts(6, 0);
  const int n = 600000;
  for (int i = 0; i < n; ++i) {
    const auto v = rng.below(6);
    REQUIRE(v < 6);
    ++counts[v];
  }
  for (int k : counts) REQUIRE(std::abs(k - n / 6) < 5 * std::sqrt(n / 6.0));
  REQUIRE_THROWS_AS(rng.below(0), gea::value_error);
}

TEST_CASE("Rng::uniform01 and normal have the right moments", "[random]") {
  gea::Rng rng(1);
  double s = 0, s2 = 0, u = 0;
  const int n = 200000;
  for (int i = 0; i < n; ++i) {
    const double x = rng.normal();
    s += x;
    s2 += x * x;
    const double y = rng.uniform01();
    REQUIRE(y >= 0.0);
    REQUIRE(y < 1.0);
    u += y;
  }
  REQUIRE(std::abs(s / n) < 0.01);
  REQUIRE(std::abs(s2 / n - 1.0) < 0.02);
  REQUIRE(std::abs(u / n - 0.5) < 0.005);
}

TEST_CASE("Rng::shuffle is a permutation", "[random]") {
  gea::Rng rng(3);
  std::vector<int> v(50);
  for (int i = 0; i < 50; ++i) v[i] = i;
  rng.shuffle(v.begin(), v.end());
  std::vector<int> sorted = v;
  std::sort(sorted.begin(), sorted.end());
  for (int i = 0; i < 50; ++i) REQUIRE(sorted[i] == i);
  REQUIRE(v != sorted);
}

TEST_CASE("Rng::set_state continues the stream from a saved state", "[random]") {
  gea::Rng a(7);
  for (int i = 0; i < 5; ++i) a.next_u64();
  (void)a.normal();  // leaves the pair's second value spare
  const gea::RngState saved = a.state();
  REQUIRE(saved.has_spare);
  std::vector<double> expected;
  for (int i = 0; i < 9; ++i) expected.push_back(i % 3 ? a.normal() : double(a.below(1000)));
  gea::Rng b(123);
  b.set_state(saved);
  for (int i = 0; i < 9; ++i) REQUIRE((i % 3 ? b.normal() : double(b.below(1000))) == expected[std::size_t(i)]);

  gea::RngState zero;
  REQUIRE_THROWS_AS(b.set_state(zero), gea::value_error);
  REQUIRE_THROWS_WITH(b.set_state(zero), Catch::Contains("gea::Rng::set_state()"));
  gea::RngState nan_spare = saved;
  nan_spare.spare = std::nan("");
  REQUIRE_THROWS_AS(b.set_state(nan_spare), gea::value_error);
}
