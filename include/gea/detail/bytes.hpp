// gea/detail/bytes.hpp: byte order, shared by every binary reader and writer
// (.npy, safetensors, TFRecord).
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <utility>

namespace gea::detail {

/// bfloat16 bits -> the float32 they stand for (exact: the top half of its bits).
inline float bf16_to_float(std::uint16_t b) {
  const std::uint32_t bits = std::uint32_t(b) << 16;
  float f;
  std::memcpy(&f, &bits, 4);
  return f;
}

inline bool host_is_little_endian() {
  const std::uint16_t one = 1;
  unsigned char first = 0;
  std::memcpy(&first, &one, 1);
  return first == 1;
}

/// Reverses n bytes in place (n <= 16).
inline void reverse_bytes(unsigned char* p, std::size_t n) {
  for (std::size_t a = 0, b = n; a + 1 < b; ++a, --b) std::swap(p[a], p[b - 1]);
}

/// An unsigned little-endian integer of `n` bytes (n <= 8) at p, on any host.
inline std::uint64_t load_le(const unsigned char* p, std::size_t n) {
  std::uint64_t v = 0;
  for (std::size_t i = 0; i < n; ++i) v |= std::uint64_t(p[i]) << (8 * i);
  return v;
}

/// A T stored little-endian at p (any alignment), on a little-endian host:
/// callers check host_is_little_endian() once before they read.
template <class T>
T load_le(const unsigned char* p) {
  T v;
  std::memcpy(&v, p, sizeof(T));
  return v;
}

}  // namespace gea::detail
