// gea/error.hpp: the one exception family gea throws, and GEA_ASSERT.
//
// Every public entry point reports bad input as a gea::error whose message
// names the entry point, what was expected and what came, e.g.
//   gea::ActionTokenizer::decode(): token 30517 at position 3 is outside [30000, 30512)
#pragma once

#include <array>
#include <charconv>
#include <cstddef>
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

// Every distinct argument list of fail() is an instantiation, and a
// translation unit has dozens: if each built its own message (a stream, or
// the number formatting inlined once per argument), the error paths would
// cost more compile time than the code they guard. So an instantiation only
// records what each argument is (MessagePart: a few stores) and calls
// message_of(), one plain function that writes them all, exactly as
// operator<< on a default ostream writes them (integers in decimal, floating
// point as %g with 6 digits in the classic locale, characters as themselves,
// bool as 0 or 1). Anything else still goes through a stream, through a
// function made per type.
struct MessagePart {
  enum class Kind : unsigned char { text, signed_integer, unsigned_integer, floating, character, streamed };
  Kind kind = Kind::text;
  union {
    struct {
      const char* data;
      std::size_t size;
    } text;
    long long signed_integer;
    unsigned long long unsigned_integer;
    double floating;
    char character;
    struct {
      const void* object;
      void (*write)(std::string&, const void*);
    } streamed;
  };
};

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
void append_streamed(std::string& s, const void* v) {
  std::ostringstream os;
  os << *static_cast<const T*>(v);
  s += os.str();
}

template <class T>
MessagePart message_part(const T& v) {
  using D = std::decay_t<T>;
  using Kind = MessagePart::Kind;
  MessagePart p;
  if constexpr (std::is_same_v<D, bool>) {
    p.kind = Kind::character;
    p.character = v ? '1' : '0';
  } else if constexpr (std::is_same_v<D, char> || std::is_same_v<D, signed char> ||
                       std::is_same_v<D, unsigned char>) {
    p.kind = Kind::character;
    p.character = static_cast<char>(v);
  } else if constexpr (std::is_same_v<D, int> || std::is_same_v<D, long> || std::is_same_v<D, long long> ||
                       std::is_same_v<D, short>) {
    p.kind = Kind::signed_integer;
    p.signed_integer = static_cast<long long>(v);
  } else if constexpr (std::is_same_v<D, unsigned> || std::is_same_v<D, unsigned long> ||
                       std::is_same_v<D, unsigned long long> || std::is_same_v<D, unsigned short>) {
    p.kind = Kind::unsigned_integer;
    p.unsigned_integer = static_cast<unsigned long long>(v);
  } else if constexpr (std::is_same_v<D, float> || std::is_same_v<D, double>) {
    p.kind = Kind::floating;
    p.floating = static_cast<double>(v);
  } else if constexpr (std::is_same_v<T, const char*> || std::is_same_v<T, char*>) {
    // A stream writes nothing for a null string either.
    const std::string_view t = v ? std::string_view(v) : std::string_view();
    p.text = {t.data(), t.size()};
  } else if constexpr (std::is_convertible_v<const T&, std::string_view>) {
    const std::string_view t = v;
    p.text = {t.data(), t.size()};
  } else {
    p.kind = Kind::streamed;
    p.streamed = {&v, &append_streamed<T>};
  }
  return p;
}

/// The message the `n` parts at `parts` stand for.
inline std::string message_of(const MessagePart* parts, std::size_t n) {
  using Kind = MessagePart::Kind;
  std::string s;
  for (const MessagePart* p = parts; p != parts + n; ++p) {
    switch (p->kind) {
      case Kind::text: s.append(p->text.data, p->text.size); break;
      case Kind::signed_integer: append_number(s, p->signed_integer); break;
      case Kind::unsigned_integer: append_number(s, p->unsigned_integer); break;
      case Kind::floating: append_number(s, p->floating); break;
      case Kind::character: s += p->character; break;
      case Kind::streamed: p->streamed.write(s, p->streamed.object); break;
    }
  }
  return s;
}

template <class... Args>
std::string cat(const Args&... args) {
  const std::array<MessagePart, sizeof...(Args)> parts = {message_part(args)...};
  return message_of(parts.data(), parts.size());
}

/// Throws E with the message of the `n` parts at `parts`: one per exception type.
template <class E>
[[noreturn]] void fail_parts(const MessagePart* parts, std::size_t n) {
  throw E(message_of(parts, n));
}

/// Throws E with the concatenation of `args` as its message.
template <class E = error, class... Args>
[[noreturn]] void fail(const Args&... args) {
  const std::array<MessagePart, sizeof...(Args)> parts = {message_part(args)...};
  fail_parts<E>(parts.data(), parts.size());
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
