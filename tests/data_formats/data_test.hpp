// Byte-level helpers for the data-format tests: copy a fixture, damage it.
#pragma once

#include <fstream>
#include <iterator>
#include <string>

#include "gea_test.hpp"

namespace data_test {

inline std::string read_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), {});
}

inline std::string write_bytes(const std::string& name, const std::string& bytes) {
  const std::string path = gea_test::temp_path(name);
  std::ofstream(path, std::ios::binary | std::ios::trunc).write(bytes.data(), std::streamsize(bytes.size()));
  return path;
}

}  // namespace data_test
