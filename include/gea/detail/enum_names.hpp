// gea/detail/enum_names.hpp: the one enum <-> string trait.
//
// Each enum E that has a string form specialises gea::enum_names<E> next to
// its definition with its name and its table of values and strings; then
// gea::to_string(E) and gea::from_string<E>(text) give both directions, with
// one error form for an unknown string everywhere:
//   gea::from_string<gea::CodebookUpdate>(): 'foo' is not one of ema, gradient
// Users include the enum's header, which includes this one.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>
#include <type_traits>

#include "gea/detail/quote.hpp"
#include "gea/error.hpp"

namespace gea {

namespace detail {
template <class E>
struct EnumName {
  E value;
  const char* name;
};
}  // namespace detail

/// Specialised for each enum with a string form:
///   template <> struct enum_names<E> {
///     static constexpr const char* type = "gea::E";
///     static constexpr detail::EnumName<E> table[] = {{E::a, "a"}, ...};
///   };
template <class E>
struct enum_names;

namespace detail {
template <class E, class = void>
struct has_enum_names : std::false_type {};
template <class E>
struct has_enum_names<E, std::void_t<decltype(enum_names<E>::table)>> : std::true_type {};
}  // namespace detail

namespace detail {
/// Whether `value` is one of its enum's named values (not an integer cast into it).
template <class E>
bool is_named(E value) {
  for (const auto& n : enum_names<E>::table)
    if (n.value == value) return true;
  return false;
}

/// Every string form of E, in its table's order: "ema, gradient".
template <class E>
std::string enum_string_list() {
  std::string out;
  for (const auto& n : enum_names<E>::table) {
    if (!out.empty()) out += ", ";
    out += n.name;
  }
  return out;
}

/// The options' value_error for an enum field holding an unnamed value.
template <class E>
void require_named(E value, const char* where, const char* field) {
  if (!is_named(value))
    fail<value_error>(where, ": ", field, " must be one of ", enum_string_list<E>(), ", got ",
                      static_cast<long long>(value));
}
}  // namespace detail

/// The string form of `value`; "?" for a value outside its enum's table (a cast integer).
template <class E, std::enable_if_t<detail::has_enum_names<E>::value, int> = 0>
const char* to_string(E value) {
  for (const auto& n : enum_names<E>::table)
    if (n.value == value) return n.name;
  return "?";
}

/// The value whose string form is `text`; otherwise a value_error naming the
/// enum and every string it accepts.
template <class E, std::enable_if_t<detail::has_enum_names<E>::value, int> = 0>
E from_string(std::string_view text) {
  for (const auto& n : enum_names<E>::table)
    if (text == n.name) return n.value;
  const std::string accepted = detail::enum_string_list<E>();
  detail::fail<value_error>("gea::from_string<", enum_names<E>::type, ">(): ", detail::quote_excerpt(text, '\''),
                            " is not one of ", accepted);
}

}  // namespace gea
