// gea/error.hpp's messages: detail::cat() and detail::fail() write every
// argument as operator<< on a default ostream writes it.
#include <catch2/catch.hpp>

#include <cmath>
#include <complex>
#include <cstdint>
#include <limits>
#include <sstream>
#include <string>
#include <string_view>

#include "gea/error.hpp"
#include "gea_test.hpp"

namespace {

template <class... Args>
std::string streamed(const Args&... args) {
  std::ostringstream os;
  (os << ... << args);
  return os.str();
}

enum Plain { plain_three = 3 };

}  // namespace

TEST_CASE("cat writes each argument as a default ostream does", "[error]") {
  const char* null_text = nullptr;
  char buffer[] = "buf";
  char* text = buffer;
  const std::string s = "str";
  const std::string_view v = "view";
  const std::complex<double> z(1.5, -2.0);
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  REQUIRE(gea::detail::cat() == std::string());
  REQUIRE(gea::detail::cat("a", 'b', true, false, s, v, text, buffer) == streamed("a", 'b', true, false, s, v, text, buffer));
  REQUIRE(gea::detail::cat(null_text, "|") == "|");
  REQUIRE(gea::detail::cat(short(-7), -42, -42L, -(std::int64_t(1) << 62), std::numeric_limits<long long>::min()) ==
          streamed(short(-7), -42, -42L, -(std::int64_t(1) << 62), std::numeric_limits<long long>::min()));
  REQUIRE(gea::detail::cat((unsigned short)7, 42u, 42UL, std::numeric_limits<unsigned long long>::max()) ==
          streamed((unsigned short)7, 42u, 42UL, std::numeric_limits<unsigned long long>::max()));
  REQUIRE(gea::detail::cat((signed char)'x', (unsigned char)'y', std::uint8_t('z')) ==
          streamed((signed char)'x', (unsigned char)'y', std::uint8_t('z')));
  for (const double d : {0.0, -0.0, 1.0, 0.1, 1e-5, 123456.0, 1234567.0, 3.14159265, -2.5e300, 1e-320})
    REQUIRE(gea::detail::cat(d, " ", float(d)) == streamed(d, " ", float(d)));
  REQUIRE(gea::detail::cat(nan, " ", inf, " ", -inf) == streamed(nan, " ", inf, " ", -inf));
  // Other types go through a stream.
  REQUIRE(gea::detail::cat(z, " ", plain_three, " ", 2.5L) == streamed(z, " ", plain_three, " ", 2.5L));
}

TEST_CASE("fail throws the exception type asked with the message of its arguments", "[error]") {
  GEA_REQUIRE_THROWS(gea::detail::fail<gea::shape_error>("f(): got ", 3, " x ", 4L, ", ", 0.5), gea::shape_error,
                     Catch::Equals("f(): got 3 x 4, 0.5"));
  GEA_REQUIRE_THROWS(gea::detail::fail("plain"), gea::error, Catch::Equals("plain"));
  GEA_REQUIRE_THROWS(gea::detail::fail<gea::value_error>(), gea::value_error, Catch::Equals(""));
}
