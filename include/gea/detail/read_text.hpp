// gea/detail/read_text.hpp: a whole text file (features.json, statistics
// JSON) for the data readers, through gea's one file reader.
#pragma once

#include <string>

#include "gea/detail/file.hpp"

namespace gea::detail {

inline std::string read_text_file(const std::string& path, const char* where) {
  const std::vector<char> bytes = read_file<char>(path, where);
  return std::string(bytes.begin(), bytes.end());
}

}  // namespace gea::detail
