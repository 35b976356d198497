// gea/detail/enum_names.hpp: one table per enum gives both directions of its
// string form, and the same error for an unknown name everywhere.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>

#include "gea/error.hpp"

namespace gea::detail {

template <class E>
struct EnumName {
  E value;
  const char* name;
};

template <class E, std::size_t N>
const char* enum_to_string(E value, const EnumName<E> (&names)[N]) {
  for (const auto& n : names)
    if (n.value == value) return n.name;
  return "?";
}

/// The value named `s`; otherwise a value_error such as
///   gea::activation_from_string(): unknown activation 'swish' (expected identity, relu, ... or tanh)
template <class E, std::size_t N>
E enum_from_string(std::string_view s, const EnumName<E> (&names)[N], const char* where, const char* what) {
  for (const auto& n : names)
    if (s == n.name) return n.value;
  std::string expected;
  for (std::size_t i = 0; i < N; ++i) {
    if (i) expected += i + 1 == N ? " or " : ", ";
    expected += names[i].name;
  }
  fail<value_error>(where, ": unknown ", what, " '", s, "' (expected ", expected, ")");
}

}  // namespace gea::detail
