// tests/fuzz/fuzz.hpp: what every fuzz target shares. A target feeds the bytes
// to one gea entry point; a gea::error is the expected answer to bad input,
// anything else (another exception, a sanitizer report, a crash, a timeout or
// an allocation past libFuzzer's limit) is a finding.
#pragma once

#include <gea/error.hpp>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string_view>

namespace gea_fuzz {

template <class F>
int run(F&& f) {
  try {
    f();
  } catch (const gea::error&) {
    // bad input, reported the way gea promises
  } catch (const std::exception& e) {
    std::fprintf(stderr, "foreign exception escaped gea: %s\n", e.what());
    std::abort();
  }
  return 0;
}

inline std::string_view text(const std::uint8_t* data, std::size_t size) {
  return {reinterpret_cast<const char*>(data), size};
}

}  // namespace gea_fuzz
