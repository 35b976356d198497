// gea/error.hpp: the one exception family gea throws, and GEA_ASSERT.
//
// Every public entry point reports bad input as a gea::error whose message
// names the entry point, what was expected and what came, e.g.
//   gea::ActionTokenizer::decode(): token 30517 at position 3 is outside [30000, 30512)
#pragma once

#include <charconv>
#include <sstream>
#include <stdexcept>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>

namespace gea {

/// Base of every exception gea throws.
class error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// A matrix, tensor or sequence of the wrong size, rank or shape.
class shape_error : public error {
 public:
  using error::error;
};

/// A value out of range: NaN or Inf, an id outside its vocabulary, a bad option.
class value_error : public error {
 public:
  using error::error;
};

/// A malformed file or document: safetensors, JSON config, .npy.
class format_error : public error {
 public:
  using error::error;
};

/// A file that cannot be opened, read or written.
class io_error : public error {
 public:
  using error::error;
};

/// An object used out of order or outside its protocol: backward() before
/// forward(), add_gradient() before evaluate(), training a model that was
/// loaded for inference only. GEA_ASSERT also raises it, with "internal check
/// failed" in the message: then the fault is gea's, not the caller's.
class logic_error : public error {
 public:
  using error::error;
};

namespace detail {

// Every distinct argument list of fail() is an instantiation of cat(), and a
// translation unit has dozens: with an ostringstream in each, the error paths
// cost more compile time than the code they guard. The common argument types
// go through a few plain functions instead, written exactly as operator<< on
// a default ostream writes them (integers in decimal, floating point as %g
// with 6 digits in the classic locale, characters as themselves, bool as 0 or
// 1); anything else still goes through a stream.
inline void append_text(std::string& s, std::string_view v) { s.append(v.data(), v.size()); }

template <class T>
void append_number(std::string& s, T v) {
  char buf[64];
  std::to_chars_result r;
  if constexpr (std::is_floating_point_v<T>)
    r = std::to_chars(buf, buf + sizeof buf, v, std::chars_format::general, 6);
  else
    r = std::to_chars(buf, buf + sizeof buf, v);
  s.append(buf, r.ptr);
}

template <class T>
void append_arg(std::string& s, const T& v) {
  using D = std::decay_t<T>;
  if constexpr (std::is_same_v<D, bool>)
    s += v ? '1' : '0';
  else if constexpr (std::is_same_v<D, char> || std::is_same_v<D, signed char> ||
                     std::is_same_v<D, unsigned char>)
    s += static_cast<char>(v);
  else if constexpr (std::is_same_v<D, int> || std::is_same_v<D, long> || std::is_same_v<D, long long> ||
                     std::is_same_v<D, short>)
    append_number(s, static_cast<long long>(v));
  else if constexpr (std::is_same_v<D, unsigned> || std::is_same_v<D, unsigned long> ||
                     std::is_same_v<D, unsigned long long> || std::is_same_v<D, unsigned short>)
    append_number(s, static_cast<unsigned long long>(v));
  else if constexpr (std::is_same_v<D, float> || std::is_same_v<D, double>)
    append_number(s, static_cast<double>(v));
  else if constexpr (std::is_same_v<T, const char*> || std::is_same_v<T, char*>) {
    if (v) append_text(s, v);  // a stream writes nothing for a null string either
  } else if constexpr (std::is_convertible_v<const T&, std::string_view>)
    append_text(s, v);
  else {
    std::ostringstream os;
    os << v;
    s += os.str();
  }
}

template <class... Args>
std::string cat(Args&&... args) {
  std::string s;
  (append_arg(s, args), ...);
  return s;
}

/// Throws E with the concatenation of `args` as its message.
template <class E = error, class... Args>
[[noreturn]] void fail(Args&&... args) {
  throw E(cat(std::forward<Args>(args)...));
}

/// `options` once its validate() passed: for a constructor's initialiser list,
/// where the options must be checked before a member is built from them.
template <class Options>
Options validated(Options options) {
  options.validate();
  return options;
}

}  // namespace detail
}  // namespace gea

// GEA_ASSERT checks internal invariants (never caller input, which gets a
// gea::error with a message). Define GEA_ASSERT before including gea to route
// it elsewhere, or as nothing to compile it out.
#ifndef GEA_ASSERT
#define GEA_ASSERT(cond)                                                            \
  do {                                                                              \
    if (!(cond))                                                                    \
      ::gea::detail::fail<::gea::logic_error>(__FILE__, ":", __LINE__,              \
                                              ": internal check failed: " #cond);   \
  } while (0)
#endif
