// gea/random.hpp: a seeded, platform-independent random generator.
//
// The standard distributions (std::uniform_int_distribution, std::normal_distribution)
// give different streams on different standard libraries, so gea draws every
// random number itself: xoshiro256** seeded through splitmix64, integers by
// Lemire's unbiased multiply-and-reject, normals by Box-Muller. The same seed
// gives the same numbers on every compiler and machine.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>

#include "gea/error.hpp"

namespace gea {

/// Everything an Rng draws from next: its four xoshiro words and the spare
/// normal of the last Box-Muller pair. Checkpoints save it so that training
/// resumes with the numbers it would have drawn.
struct RngState {
  std::array<std::uint64_t, 4> words{};
  bool has_spare = false;
  double spare = 0.0;
};

class Rng {
 public:
  explicit Rng(std::uint64_t seed = 0) { reseed(seed); }

  void reseed(std::uint64_t seed) {
    std::uint64_t x = seed;
    for (auto& s : s_) s = splitmix64(x);
    has_spare_ = false;
  }

  RngState state() const { return {{s_[0], s_[1], s_[2], s_[3]}, has_spare_, spare_}; }

  /// Continues from a state() taken earlier. All-zero words are xoshiro's one
  /// fixed point (it would draw zeros forever) and a value_error.
  void set_state(const RngState& st) {
    if (st.words[0] == 0 && st.words[1] == 0 && st.words[2] == 0 && st.words[3] == 0)
      detail::fail<value_error>("gea::Rng::set_state(): the state words must not all be 0");
    if (st.has_spare && !std::isfinite(st.spare))
      detail::fail<value_error>("gea::Rng::set_state(): the spare normal must be finite, got ", st.spare);
    for (int i = 0; i < 4; ++i) s_[i] = st.words[std::size_t(i)];
    has_spare_ = st.has_spare;
    spare_ = st.has_spare ? st.spare : 0.0;
  }

  /// 64 uniformly random bits.
  std::uint64_t next_u64() {
    const std::uint64_t result = rotl(s_[1] * 5, 7) * 9;
    const std::uint64_t t = s_[1] << 17;
    s_[2] ^= s_[0];
    s_[3] ^= s_[1];
    s_[1] ^= s_[2];
    s_[0] ^= s_[3];
    s_[2] ^= t;
    s_[3] = rotl(s_[3], 45);
    return result;
  }

  /// Uniform in [0, 1) with 53 random bits.
  double uniform01() { return static_cast<double>(next_u64() >> 11) * 0x1.0p-53; }

  /// Uniform in [lo, hi).
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform01(); }

  /// Uniform integer in [0, n), without modulo bias. n must be positive.
  std::uint64_t below(std::uint64_t n) {
    if (n == 0) detail::fail<value_error>("gea::Rng::below(): n must be positive, got 0");
    // Lemire (2019): take the high word of the 128-bit product, reject the
    // few low words that would bias it.
    std::uint64_t hi = 0, lo = 0;
    mul128(next_u64(), n, hi, lo);
    if (lo < n) {
      const std::uint64_t threshold = (0 - n) % n;
      while (lo < threshold) mul128(next_u64(), n, hi, lo);
    }
    return hi;
  }

  /// Standard normal by Box-Muller (the second value of each pair is kept).
  double normal() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    double u1 = uniform01();
    while (u1 <= 0.0) u1 = uniform01();
    const double u2 = uniform01();
    const double r = std::sqrt(-2.0 * std::log(u1));
    const double theta = 6.283185307179586476925 * u2;
    spare_ = r * std::sin(theta);
    has_spare_ = true;
    return r * std::cos(theta);
  }

  double normal(double mean, double stddev) { return mean + stddev * normal(); }

  /// Fisher-Yates shuffle of [first, last).
  template <class It>
  void shuffle(It first, It last) {
    const auto n = static_cast<std::uint64_t>(last - first);
    for (std::uint64_t i = n; i > 1; --i) {
      const auto j = below(i);
      using std::swap;
      swap(first[i - 1], first[j]);
    }
  }

 private:
  // 64 x 64 -> 128-bit product in standard C++.
  static void mul128(std::uint64_t a, std::uint64_t b, std::uint64_t& hi, std::uint64_t& lo) {
    const std::uint64_t a_lo = a & 0xffffffffULL, a_hi = a >> 32;
    const std::uint64_t b_lo = b & 0xffffffffULL, b_hi = b >> 32;
    const std::uint64_t p0 = a_lo * b_lo, p1 = a_lo * b_hi, p2 = a_hi * b_lo, p3 = a_hi * b_hi;
    const std::uint64_t mid = (p0 >> 32) + (p1 & 0xffffffffULL) + (p2 & 0xffffffffULL);
    lo = (mid << 32) | (p0 & 0xffffffffULL);
    hi = p3 + (p1 >> 32) + (p2 >> 32) + (mid >> 32);
  }
  static std::uint64_t rotl(std::uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  static std::uint64_t splitmix64(std::uint64_t& x) {
    std::uint64_t z = (x += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
  }

  std::uint64_t s_[4]{};
  double spare_ = 0.0;
  bool has_spare_ = false;
};

}  // namespace gea
