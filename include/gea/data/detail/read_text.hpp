// gea/data/detail/read_text.hpp: a whole text file (features.json, statistics
// JSON) for the data readers, with io_errors naming the entry point.
#pragma once

#include <fstream>
#include <sstream>
#include <string>

#include "gea/error.hpp"

namespace gea::detail {

inline std::string read_text_file(const std::string& path, const std::string& where) {
  std::ifstream in(path, std::ios::binary);
  if (!in) fail<io_error>(where, ": cannot open '", path, "'");
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) fail<io_error>(where, ": cannot read '", path, "'");
  return text.str();
}

}  // namespace gea::detail
