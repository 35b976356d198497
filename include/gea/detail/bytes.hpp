// gea/detail/bytes.hpp: byte order and element decoding, shared by every
// binary reader and writer (.npy, safetensors, TFRecord).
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

/// IEEE half-precision bits -> the float32 they stand for (exact).
inline float half_to_float(std::uint16_t h) {
  const std::uint32_t sign = std::uint32_t(h & 0x8000u) << 16;
  std::uint32_t exp = (h >> 10) & 0x1fu;
  std::uint32_t mant = h & 0x3ffu;
  std::uint32_t bits;
  if (exp == 0x1f) {
    bits = sign | 0x7f800000u | (mant << 13);  // Inf or NaN
  } else if (exp != 0) {
    bits = sign | ((exp + 112u) << 23) | (mant << 13);
  } else if (mant == 0) {
    bits = sign;  // +-0
  } else {        // subnormal half: normalise
    exp = 113;
    while ((mant & 0x400u) == 0) {
      mant <<= 1;
      --exp;
    }
    bits = sign | (exp << 23) | ((mant & 0x3ffu) << 13);
  }
  float f;
  std::memcpy(&f, &bits, 4);
  return f;
}

/// The element types the binary readers convert: safetensors' dtypes and the
/// .npy kinds among them.
enum class ElementType { f64, f32, f16, bf16, i64, i32, i16, i8, u64, u32, u16, u8, boolean };

/// Converts n elements of `type` at p (any alignment) to S, each cast straight
/// from its stored type. The elements are in the host's byte order, or in the
/// other one when `swap`.
template <class S>
void decode_elements(ElementType type, const unsigned char* p, std::size_t n, bool swap, S* out) {
  auto each = [&](auto tag, auto value_of) {
    using T = decltype(tag);
    for (std::size_t i = 0; i < n; ++i) {
      unsigned char b[sizeof(T)];
      std::memcpy(b, p + i * sizeof(T), sizeof(T));
      if (swap) reverse_bytes(b, sizeof(T));
      T x;
      std::memcpy(&x, b, sizeof(T));
      out[i] = static_cast<S>(value_of(x));
    }
  };
  const auto same = [](auto x) { return x; };
  switch (type) {
    case ElementType::f64: return each(double{}, same);
    case ElementType::f32: return each(float{}, same);
    case ElementType::f16: return each(std::uint16_t{}, half_to_float);
    case ElementType::bf16: return each(std::uint16_t{}, bf16_to_float);
    case ElementType::i64: return each(std::int64_t{}, same);
    case ElementType::i32: return each(std::int32_t{}, same);
    case ElementType::i16: return each(std::int16_t{}, same);
    case ElementType::i8: return each(std::int8_t{}, same);
    case ElementType::u64: return each(std::uint64_t{}, same);
    case ElementType::u32: return each(std::uint32_t{}, same);
    case ElementType::u16: return each(std::uint16_t{}, same);
    case ElementType::u8: return each(std::uint8_t{}, same);
    case ElementType::boolean: return each(std::uint8_t{}, [](std::uint8_t x) { return x != 0; });
  }
}

}  // namespace gea::detail
