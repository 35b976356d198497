// tests/fuzz/fuzz.hpp: what every fuzz target shares. A target feeds the bytes
// to one gea entry point; a gea::error is the expected answer to bad input,
// anything else (another exception, a sanitizer report, a crash, a timeout or
// an allocation past libFuzzer's limit) is a finding.
//
// A round-trip target (fuzz_*_roundtrip) also writes what it loaded, after a
// change taken from the input (WriterInput), and reads it back: the writer
// may refuse with a gea::error, but a file it writes must load back equal
// (must()); a foreign exception from the writer is a finding as anywhere.
#pragma once

#include <gea/error.hpp>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>
#include <string_view>
#include <vector>

#include <unistd.h>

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

/// A round-trip target's input: byte 0 holds the length of the change (its
/// low 6 bits) and two flags, the change's bytes follow, then the file.
struct WriterInput {
  std::string change;
  bool flag1 = false, flag2 = false;
  std::vector<unsigned char> file;

  /// False when the input is too short to hold its own change.
  bool split(const std::uint8_t* data, std::size_t size) {
    if (size == 0) return false;
    const std::size_t n = data[0] & 63u;
    if (size < 1 + n) return false;
    flag1 = (data[0] & 64u) != 0;
    flag2 = (data[0] & 128u) != 0;
    change.assign(reinterpret_cast<const char*>(data + 1), n);
    file.assign(data + 1 + n, data + size);
    return true;
  }
};

/// run() of `f(input)` for a round-trip target, on an input that splits.
template <class F>
int run_round_trip(const std::uint8_t* data, std::size_t size, F&& f) {
  WriterInput in;
  if (!in.split(data, size)) return 0;
  return run([&] { f(static_cast<const WriterInput&>(in)); });
}

/// A file name for this process's round trips: in /dev/shm where there is
/// one, where the writer's fsync costs nothing.
inline std::string temp_path(const char* name) {
  static const std::string dir = ::access("/dev/shm", W_OK) == 0 ? "/dev/shm" : "/tmp";
  return dir + "/gea_fuzz_" + std::to_string(::getpid()) + "_" + name;
}

/// Runs `f`, which reads back what a writer wrote and compares it: every
/// exception (a gea::error too: gea wrote a file it refuses) and a false
/// result are findings.
template <class F>
void must(const char* what, F&& f) {
  bool ok = false;
  try {
    ok = f();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: the written file does not load back: %s\n", what, e.what());
    std::abort();
  }
  if (!ok) {
    std::fprintf(stderr, "%s: the written file loads back different\n", what);
    std::abort();
  }
}

}  // namespace gea_fuzz
