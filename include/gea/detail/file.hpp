// gea/detail/file.hpp: the one way gea reads a whole input file. A path that
// does not exist, is a directory or anything else but a regular file, or
// cannot be read is an io_error naming the entry point and the path.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <system_error>
#include <vector>

#include "gea/error.hpp"

namespace gea::detail {

/// Fails with io_error unless `path` names a regular file (after symlinks).
inline void require_regular_file(const std::string& path, const char* where) {
  std::error_code ec;
  const auto status = std::filesystem::status(path, ec);
  if (ec || !std::filesystem::exists(status)) fail<io_error>(where, ": cannot open '", path, "': no such file");
  if (!std::filesystem::is_regular_file(status))
    fail<io_error>(where, ": cannot open '", path, "': ",
                   std::filesystem::is_directory(status) ? "it is a directory" : "it is not a regular file");
}

/// The bytes of the regular file `path`.
template <class Byte = unsigned char>
std::vector<Byte> read_file(const std::string& path, const char* where) {
  static_assert(sizeof(Byte) == 1, "read_file(): a byte type");
  require_regular_file(path, where);
  std::ifstream in(path, std::ios::binary);
  if (!in) fail<io_error>(where, ": cannot open '", path, "'");
  in.seekg(0, std::ios::end);
  const std::streamoff size = in.tellg();
  if (size < 0) fail<io_error>(where, ": cannot read '", path, "'");
  in.seekg(0);
  std::vector<Byte> bytes(static_cast<std::size_t>(size));
  if (size > 0 && !in.read(reinterpret_cast<char*>(bytes.data()), std::streamsize(size)))
    fail<io_error>(where, ": cannot read '", path, "'");
  return bytes;
}

}  // namespace gea::detail
