// gea/io/npy.hpp: reading and writing 2-d NumPy .npy files (format versions 1-3).
//
// Action datasets are often dumped from Python as one [N, d] array per
// embodiment; load_npy() reads float32 / float64 / int32 / int64 arrays in
// either byte order and C or Fortran order into a row-major matrix. Anything
// else (other dtypes, ranks other than 1 or 2, a short file) is a
// gea::format_error naming the file.
#pragma once

#include <Eigen/Core>
#include <cctype>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "gea/detail/bytes.hpp"
#include "gea/detail/file.hpp"
#include "gea/detail/quote.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"

namespace gea {

namespace detail {

struct NpyHeader {
  char byte_order = '<';  // '<', '>' or '|'
  char kind = 'f';        // 'f' float, 'i' signed int
  std::size_t item = 4;
  bool fortran = false;
  std::vector<std::int64_t> shape;
};

// Parses the Python-literal header dict: {'descr': '<f4', 'fortran_order': False, 'shape': (3, 4), }
inline NpyHeader parse_npy_header(const std::string& h, const std::string& path, const char* where) {
  auto bad = [&](const std::string& what) -> void {
    fail<format_error>(where, ": '", path, "': ", what, " in header ", quote_excerpt(h));
  };
  auto value_of = [&](const std::string& key) -> std::string {
    const auto k = h.find("'" + key + "'");
    if (k == std::string::npos) bad("no '" + key + "'");
    auto colon = h.find(':', k);
    if (colon == std::string::npos) bad("no value for '" + key + "'");
    ++colon;
    while (colon < h.size() && std::isspace(static_cast<unsigned char>(h[colon]))) ++colon;
    std::size_t end = colon;
    if (colon < h.size() && h[colon] == '(') {
      end = h.find(')', colon);
      if (end == std::string::npos) bad("unterminated shape");
      return h.substr(colon, end - colon + 1);
    }
    if (colon < h.size() && h[colon] == '\'') {
      end = h.find('\'', colon + 1);
      if (end == std::string::npos) bad("unterminated string");
      return h.substr(colon + 1, end - colon - 1);
    }
    while (end < h.size() && h[end] != ',' && h[end] != '}') ++end;
    return h.substr(colon, end - colon);
  };
  NpyHeader out;
  const std::string descr = value_of("descr");
  // The item size is one or two digits ("<f4"); std::atoi would take "<f4x"
  // as f4.
  if (descr.size() < 3 || descr.size() > 4 || descr.find_first_not_of("0123456789", 2) != std::string::npos)
    bad("unsupported dtype " + quote_excerpt(descr, '\'') + " (gea reads f4, f8, i4, i8)");
  out.byte_order = descr[0];
  out.kind = descr[1];
  out.item = 0;
  for (std::size_t k = 2; k < descr.size(); ++k) out.item = out.item * 10 + std::size_t(descr[k] - '0');
  const bool ok = (out.byte_order == '<' || out.byte_order == '>' || out.byte_order == '|' ||
                   out.byte_order == '=') &&
                  ((out.kind == 'f' && (out.item == 4 || out.item == 8)) ||
                   (out.kind == 'i' && (out.item == 4 || out.item == 8)));
  if (!ok) bad("unsupported dtype " + quote_excerpt(descr, '\'') + " (gea reads f4, f8, i4, i8)");
  std::string fortran = value_of("fortran_order");
  while (!fortran.empty() && std::isspace(static_cast<unsigned char>(fortran.back()))) fortran.pop_back();
  if (fortran == "True") out.fortran = true;
  else if (fortran != "False") bad("fortran_order is neither True nor False");
  const std::string shape = value_of("shape");
  std::size_t i = 1;
  while (i < shape.size() && shape[i] != ')') {
    while (i < shape.size() && (shape[i] == ' ' || shape[i] == ',')) ++i;
    if (i >= shape.size() || shape[i] == ')') break;
    if (!std::isdigit(static_cast<unsigned char>(shape[i]))) bad("shape is not a tuple of integers");
    std::int64_t v = 0;
    while (i < shape.size() && std::isdigit(static_cast<unsigned char>(shape[i]))) {
      v = v * 10 + (shape[i] - '0');
      if (v > (std::int64_t(1) << 40)) bad("shape is too large");
      ++i;
    }
    out.shape.push_back(v);
  }
  return out;
}

}  // namespace detail

/// Reads the bytes of a 1-d (as N x 1) or 2-d .npy array into an N x d
/// row-major matrix of S; `path` names them in errors.
template <class S = float>
RowMatrix<S> parse_npy(const std::vector<unsigned char>& bytes, const std::string& path = "<memory>",
                       const char* where = "gea::parse_npy()") {
  auto bad = [&](const std::string& what) { detail::fail<format_error>(where, ": '", path, "': ", what); };
  if (bytes.size() < 10 || std::memcmp(bytes.data(), "\x93NUMPY", 6) != 0) bad("not a .npy file (no magic)");
  const int major = bytes[6];
  std::size_t header_len = 0, start = 0;
  if (major == 1) {
    header_len = std::size_t(detail::load_le(&bytes[8], 2));
    start = 10;
  } else if (major == 2 || major == 3) {
    if (bytes.size() < 12) bad("truncated header");
    header_len = std::size_t(detail::load_le(&bytes[8], 4));
    start = 12;
  } else {
    bad("unsupported format version " + std::to_string(major));
  }
  if (header_len > bytes.size() - start) bad("header runs past the end of the file");
  const std::string header(reinterpret_cast<const char*>(bytes.data() + start), header_len);
  const detail::NpyHeader h = detail::parse_npy_header(header, path, where);
  if (h.shape.empty() || h.shape.size() > 2)
    bad("array has rank " + std::to_string(h.shape.size()) + ", expected 1 or 2");
  const Index rows = Index(h.shape[0]), cols = h.shape.size() == 2 ? Index(h.shape[1]) : 1;
  const std::size_t data_at = start + header_len;
  // Each dim is below 2^40, but their product need not fit in 64 bits: compare
  // without multiplying past what the file can hold.
  const std::size_t have = bytes.size() - data_at;
  if (cols != 0 && std::size_t(rows) > have / h.item / std::size_t(cols) + 1)
    bad("shape (" + std::to_string(rows) + ", " + std::to_string(cols) + ") needs more bytes than the file's " +
        std::to_string(have));
  const std::size_t need = std::size_t(rows) * std::size_t(cols) * h.item;
  if (have != need)
    bad("data has " + std::to_string(bytes.size() - data_at) + " bytes, shape needs " + std::to_string(need));
  const bool host_little = detail::host_is_little_endian();
  const bool swap = (h.byte_order == '<' && !host_little) || (h.byte_order == '>' && host_little);
  const detail::ElementType type = h.kind == 'f' ? (h.item == 4 ? detail::ElementType::f32 : detail::ElementType::f64)
                                                 : (h.item == 4 ? detail::ElementType::i32 : detail::ElementType::i64);
  RowMatrix<S> out(rows, cols);
  if (!h.fortran) {
    detail::decode_elements(type, bytes.data() + data_at, std::size_t(rows * cols), swap, out.data());
  } else {  // column after column
    Eigen::Matrix<S, Eigen::Dynamic, Eigen::Dynamic, Eigen::ColMajor> by_column(rows, cols);
    detail::decode_elements(type, bytes.data() + data_at, std::size_t(rows * cols), swap, by_column.data());
    out = by_column;
  }
  return out;
}

/// Reads a 1-d (as N x 1) or 2-d .npy file into an N x d row-major matrix of S.
template <class S = float>
RowMatrix<S> load_npy(const std::string& path) {
  return parse_npy<S>(detail::read_file(path, "gea::load_npy()"), path, "gea::load_npy()");
}

/// Writes an N x d matrix as a C-order .npy file (version 1.0) of f4 or f8 in
/// the host's byte order, which the header states. NaN and Inf are written as
/// they are: .npy holds any IEEE value.
template <class Derived>
void save_npy(const std::string& path, const Eigen::MatrixBase<Derived>& m) {
  using S = typename Derived::Scalar;
  static_assert(std::is_same_v<S, float> || std::is_same_v<S, double>, "gea::save_npy(): float or double only");
  const char order = detail::host_is_little_endian() ? '<' : '>';
  std::string header = std::string("{'descr': '") + order + (sizeof(S) == 4 ? "f4" : "f8") +
                       "', 'fortran_order': False, 'shape': (" + std::to_string(m.rows()) + ", " +
                       std::to_string(m.cols()) + "), }";
  const std::size_t total = 10 + header.size() + 1;
  header.append((64 - total % 64) % 64, ' ');
  header.push_back('\n');
  const auto len = std::uint16_t(header.size());
  const char le[2] = {static_cast<char>(len & 0xff), static_cast<char>(len >> 8)};
  const RowMatrix<S> rm = m;
  std::string bytes("\x93NUMPY\x01\x00", 8);
  bytes.append(le, 2);
  bytes += header;
  bytes.append(reinterpret_cast<const char*>(rm.data()), sizeof(S) * std::size_t(rm.size()));
  detail::write_file_atomic(path, bytes, "gea::save_npy()");
}

}  // namespace gea
