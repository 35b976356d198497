// gea/error.hpp: the one exception family gea throws, and GEA_ASSERT.
//
// Every public entry point reports bad input as a gea::error whose message
// names the entry point, what was expected and what came, e.g.
//   gea::ActionTokenizer::decode(): token 30517 at position 3 is outside [30000, 30512)
#pragma once

#include <sstream>
#include <stdexcept>
#include <string>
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

template <class... Args>
std::string cat(Args&&... args) {
  std::ostringstream os;
  (os << ... << std::forward<Args>(args));
  return os.str();
}

/// Throws E with the concatenation of `args` as its message.
template <class E = error, class... Args>
[[noreturn]] void fail(Args&&... args) {
  throw E(cat(std::forward<Args>(args)...));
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
