// gea/io/safetensors.hpp: reading and writing safetensors checkpoints.
//
// The format: an unsigned 64-bit little-endian header length n, n bytes of
// JSON mapping each tensor name to {"dtype", "shape", "data_offsets": [begin,
// end)} (plus an optional "__metadata__" map of strings), then the tensors'
// raw little-endian row-major bytes, offsets counted from the end of the
// header. A rank-2 tensor maps onto gea::RowMatrix with no transpose, so a
// torch.nn.Linear weight [out, in] loads as it is.
//
// Loading validates the whole file before it returns, and never reads outside
// it: header length, JSON, dtypes, that shape x dtype size equals each byte
// range, that the ranges tile the data section with no overlap, gap or
// overrun, and that names are unique. Every failure is a gea::format_error
// naming the file and, where there is one, the tensor.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cstdint>
#include <cstring>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <type_traits>
#include <vector>

#include "gea/detail/bytes.hpp"
#include "gea/detail/file.hpp"
#include "gea/detail/json_reader.hpp"
#include "gea/detail/json_writer.hpp"
#include "gea/detail/quote.hpp"
#include "gea/error.hpp"
#include "gea/limits.hpp"
#include "gea/matrix.hpp"

namespace gea {

namespace detail {

struct DtypeInfo {
  const char* name;
  std::size_t size;
  bool is_float;
  bool readable;  // gea converts it on load
  ElementType type;  // when readable
};

inline const DtypeInfo* find_dtype(const std::string& name) {
  using E = ElementType;
  static const DtypeInfo table[] = {
      {"F64", 8, true, true, E::f64},      {"F32", 4, true, true, E::f32},       {"F16", 2, true, true, E::f16},
      {"BF16", 2, true, true, E::bf16},    {"I64", 8, false, true, E::i64},      {"I32", 4, false, true, E::i32},
      {"I16", 2, false, true, E::i16},     {"I8", 1, false, true, E::i8},        {"U64", 8, false, true, E::u64},
      {"U32", 4, false, true, E::u32},     {"U16", 2, false, true, E::u16},      {"U8", 1, false, true, E::u8},
      {"BOOL", 1, false, true, E::boolean}, {"F8_E4M3", 1, true, false, E::u8}, {"F8_E5M2", 1, true, false, E::u8},
  };
  for (const auto& d : table)
    if (name == d.name) return &d;
  return nullptr;
}

template <class S>
constexpr const char* dtype_of() {
  if constexpr (std::is_same_v<S, float>) return "F32";
  else if constexpr (std::is_same_v<S, double>) return "F64";
  else if constexpr (std::is_same_v<S, std::int32_t>) return "I32";
  else if constexpr (std::is_same_v<S, std::int64_t>) return "I64";
  else if constexpr (std::is_same_v<S, std::uint8_t>) return "U8";
  else if constexpr (std::is_same_v<S, std::int8_t>) return "I8";
  else static_assert(sizeof(S) == 0, "gea::SafetensorsWriter: unsupported element type");
}

// A SAX pass over a safetensors header: the first duplicate key of any object,
// nesting deeper than max_json_depth, or more than max_safetensors_tensors
// entries stop it with `problem` set.
struct SafetensorsHeaderCheck {
  std::vector<std::set<std::string>> keys;  // one set per open object (empty for arrays)
  std::vector<bool> is_object;
  std::size_t top_level_keys = 0;
  std::string problem;

  bool open(bool object) {
    if (is_object.size() >= max_json_depth) {
      problem = "header nests deeper than " + std::to_string(max_json_depth) + " levels (gea::max_json_depth)";
      return false;
    }
    is_object.push_back(object);
    keys.emplace_back();
    return true;
  }
  bool close() {
    is_object.pop_back();
    keys.pop_back();
    return true;
  }
  bool null() { return true; }
  bool boolean(bool) { return true; }
  bool number_integer(std::int64_t) { return true; }
  bool number_unsigned(std::uint64_t) { return true; }
  bool number_float(double, const std::string&) { return true; }
  bool string(std::string&) { return true; }
  bool binary(std::vector<std::uint8_t>&) { return true; }
  bool start_object(std::size_t) { return open(true); }
  bool end_object() { return close(); }
  bool start_array(std::size_t) { return open(false); }
  bool end_array() { return close(); }
  bool key(std::string& k) {
    if (is_object.size() == 1 && ++top_level_keys > max_safetensors_tensors + 1) {
      problem = "header holds more than gea::max_safetensors_tensors (" + std::to_string(max_safetensors_tensors) +
                ") tensors";
      return false;
    }
    if (!keys.back().insert(k).second) {
      problem = (is_object.size() == 1 ? "tensor name " : "key ") + quote_excerpt(k, '\'') + " appears twice in " +
                (is_object.size() == 1 ? "the header" : "an object of the header");
      return false;
    }
    return true;
  }
  bool parse_error(std::size_t position, const std::string&, const nlohmann::json::exception& e) {
    problem = "header is not valid JSON (byte " + std::to_string(position) + "): " + e.what();
    return false;
  }
};

inline std::string shape_string(const std::vector<std::int64_t>& shape) {
  std::string s = "[";
  for (std::size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  return s + "]";
}

}  // namespace detail

/// A safetensors file read into memory and validated.
class SafetensorsFile {
 public:
  struct TensorInfo {
    std::string dtype;
    std::vector<std::int64_t> shape;
    std::size_t begin = 0, end = 0;  // byte range inside the data section
  };

  /// Reads and validates `path`; throws io_error if it cannot be read and
  /// format_error if it is not a well-formed safetensors file.
  static SafetensorsFile load(const std::string& path) {
    return parse(detail::read_file(path, "gea::SafetensorsFile::load()"), path);
  }

  /// Validates an in-memory file; `name` is used in messages.
  static SafetensorsFile parse(std::vector<unsigned char> bytes, const std::string& name = "<memory>") {
    SafetensorsFile f;
    f.path_ = name;
    f.bytes_ = std::move(bytes);
    f.validate();
    return f;
  }

  const std::string& path() const { return path_; }
  bool contains(const std::string& name) const { return tensors_.count(name) != 0; }
  std::vector<std::string> names() const {
    std::vector<std::string> out;
    for (const auto& kv : tensors_) out.push_back(kv.first);
    return out;
  }
  const std::map<std::string, std::string>& metadata() const { return metadata_; }
  const TensorInfo& info(const std::string& name) const { return find(name, "info()"); }
  const std::vector<std::int64_t>& shape(const std::string& name) const { return info(name).shape; }
  const std::string& dtype(const std::string& name) const { return info(name).dtype; }

  /// Throws format_error unless tensor `name` has exactly `shape`.
  void require_shape(const std::string& name, const std::vector<std::int64_t>& shape) const {
    const TensorInfo& t = find(name, "require_shape()");
    if (t.shape != shape)
      fail("require_shape()", name, "has shape " + detail::shape_string(t.shape) + ", expected " +
                                        detail::shape_string(shape));
  }

  /// All elements of `name`, any rank, row-major, converted to S (integers to
  /// floats is allowed, floats to integers is not).
  template <class S>
  std::vector<S> tensor(const std::string& name) const {
    const TensorInfo& t = find(name, "tensor()");
    std::vector<S> out(element_count(t));
    convert(t, name, out.data());
    return out;
  }

  /// A rank-2 tensor as a row-major matrix; rows / cols of -1 accept any size.
  template <class S>
  RowMatrix<S> matrix(const std::string& name, Index rows = -1, Index cols = -1) const {
    const TensorInfo& t = find(name, "matrix()");
    if (t.shape.size() != 2)
      fail("matrix()", name, "has rank " + std::to_string(t.shape.size()) + ", expected 2");
    if ((rows >= 0 && t.shape[0] != rows) || (cols >= 0 && t.shape[1] != cols))
      fail("matrix()", name, "has shape " + detail::shape_string(t.shape) + ", expected [" +
                                 (rows >= 0 ? std::to_string(rows) : "any") + ", " +
                                 (cols >= 0 ? std::to_string(cols) : "any") + "]");
    RowMatrix<S> m(Index(t.shape[0]), Index(t.shape[1]));
    convert(t, name, m.data());
    return m;
  }

  /// A rank-1 tensor as a vector; size -1 accepts any length.
  template <class S>
  Vector<S> vector(const std::string& name, Index size = -1) const {
    const TensorInfo& t = find(name, "vector()");
    if (t.shape.size() != 1)
      fail("vector()", name, "has rank " + std::to_string(t.shape.size()) + ", expected 1");
    if (size >= 0 && t.shape[0] != size)
      fail("vector()", name, "has shape " + detail::shape_string(t.shape) + ", expected [" +
                                 std::to_string(size) + "]");
    Vector<S> v(Index(t.shape[0]));
    convert(t, name, v.data());
    return v;
  }

  /// Zero-copy view of a tensor stored exactly as S (e.g. F32 for float):
  /// map it with Eigen::Map. Valid while this object lives.
  template <class S>
  const S* data(const std::string& name) const {
    const TensorInfo& t = find(name, "data()");
    if (t.dtype != detail::dtype_of<S>())
      fail("data()", name, "is " + t.dtype + ", not " + detail::dtype_of<S>());
    const unsigned char* p = bytes_.data() + data_start_ + t.begin;
    if (reinterpret_cast<std::uintptr_t>(p) % alignof(S) != 0)
      fail("data()", name, "is not aligned for a zero-copy view; use tensor() instead");
    return reinterpret_cast<const S*>(p);
  }

 private:
  [[noreturn]] void fail(const char* entry, const std::string& tensor, const std::string& what) const {
    detail::fail<format_error>("gea::SafetensorsFile::", entry, ": '", path_, "': tensor ",
                               detail::quote_excerpt(tensor, '\''), " ", what);
  }
  [[noreturn]] void fail_file(const std::string& what) const {
    detail::fail<format_error>("gea::SafetensorsFile::load(): '", path_, "': ", what);
  }

  const TensorInfo& find(const std::string& name, const char* entry) const {
    auto it = tensors_.find(name);
    if (it == tensors_.end()) fail(entry, name, "is missing");
    return it->second;
  }

  static std::size_t element_count(const TensorInfo& t) {
    std::size_t n = 1;
    for (auto d : t.shape) n *= std::size_t(d);
    return n;
  }

  template <class S>
  void convert(const TensorInfo& t, const std::string& name, S* out) const {
    const detail::DtypeInfo* d = detail::find_dtype(t.dtype);
    GEA_ASSERT(d != nullptr);
    if (!d->readable) fail("tensor()", name, "has dtype " + t.dtype + ", which gea does not convert");
    if (d->is_float && !std::is_floating_point_v<S>)
      fail("tensor()", name, "is " + t.dtype + " and cannot be read as integers");
    // validate() refused a big-endian host: the data is in the host's order.
    detail::decode_elements(d->type, bytes_.data() + data_start_ + t.begin, element_count(t), false, out);
  }

  // The file's checks, in the order a reader depends on them: the header's
  // length, its JSON, every entry, and the entries' ranges tiling the data.
  void validate() {
    const std::size_t header_bytes = check_header_length();
    const nlohmann::json header = parse_header(header_bytes);
    read_entries(header, bytes_.size() - data_start_);
    check_tiling(bytes_.size() - data_start_);
  }

  /// Checks the 8-byte length field against the file and the limit; sets data_start_.
  std::size_t check_header_length() {
    if (!detail::host_is_little_endian())
      fail_file("gea reads safetensors only on little-endian machines");
    const std::uint64_t size = bytes_.size();
    if (size < 8) fail_file("file of " + std::to_string(size) + " bytes is shorter than the 8-byte header length");
    const auto n = detail::load_le<std::uint64_t>(bytes_.data());
    if (n > size - 8)
      fail_file("header length " + std::to_string(n) + " is larger than the file (" +
                std::to_string(size) + " bytes)");
    data_start_ = 8 + std::size_t(n);
    if (n > max_safetensors_header_bytes)
      fail_file("header of " + std::to_string(n) + " bytes is larger than gea::max_safetensors_header_bytes (" +
                std::to_string(max_safetensors_header_bytes) + ")");
    return std::size_t(n);
  }

  /// The header's JSON object, refused if it has a duplicate key, nests too
  /// deep or has too many entries.
  nlohmann::json parse_header(std::size_t n) const {
    // Duplicate keys are legal JSON that nlohmann would silently collapse, so a
    // linear SAX pass finds them (and bounds nesting and the tensor count)
    // before the document is built.
    const char* begin = reinterpret_cast<const char*>(bytes_.data() + 8);
    detail::SafetensorsHeaderCheck check;
    nlohmann::json header;
    try {
      nlohmann::json::sax_parse(begin, begin + n, &check);
      if (check.problem.empty()) header = nlohmann::json::parse(begin, begin + n);
    } catch (const nlohmann::json::exception& e) {
      fail_file(std::string("header is not valid JSON: ") + e.what());
    }
    if (!check.problem.empty()) fail_file(check.problem);
    if (!header.is_object()) fail_file("header must be a JSON object");
    return header;
  }

  /// __metadata__ into metadata_, every other entry into tensors_.
  void read_entries(const nlohmann::json& header, std::size_t data_size) {
    for (auto it = header.begin(); it != header.end(); ++it) {
      const std::string& name = it.key();
      const nlohmann::json& v = it.value();
      if (name == "__metadata__") {
        if (!v.is_object()) fail_file("__metadata__ must be an object of strings");
        for (auto m = v.begin(); m != v.end(); ++m) {
          if (!m.value().is_string())
            fail_file("__metadata__ value " + detail::quote_excerpt(m.key(), '\'') + " is not a string");
          metadata_[m.key()] = m.value().get<std::string>();
        }
        continue;
      }
      tensors_[name] = parse_entry(name, v, data_size);
    }
  }

  /// The tensors' byte ranges must tile the data section exactly: no overlap, no gap.
  void check_tiling(std::size_t data_size) const {
    std::vector<std::pair<const std::string*, const TensorInfo*>> order;
    for (const auto& kv : tensors_) order.emplace_back(&kv.first, &kv.second);
    std::sort(order.begin(), order.end(), [](const auto& a, const auto& b) {
      return a.second->begin != b.second->begin ? a.second->begin < b.second->begin
                                                : a.second->end < b.second->end;
    });
    std::size_t cursor = 0;
    for (const auto& [name, t] : order) {
      if (t->begin < cursor)
        fail("load()", *name, "overlaps the tensor before it (starts at byte " +
                                  std::to_string(t->begin) + ", previous ends at " + std::to_string(cursor) + ")");
      if (t->begin > cursor)
        fail("load()", *name, "leaves a gap before it (starts at byte " + std::to_string(t->begin) +
                                  ", previous ends at " + std::to_string(cursor) + ")");
      cursor = t->end;
    }
    if (cursor != data_size)
      fail_file("data section has " + std::to_string(data_size) + " bytes but the tensors cover " +
                std::to_string(cursor));
  }

  TensorInfo parse_entry(const std::string& name, const nlohmann::json& v, std::size_t data_size) const {
    if (!v.is_object()) fail("load()", name, "entry is not an object");
    if (!v.contains("dtype") || !v["dtype"].is_string()) fail("load()", name, "has no string 'dtype'");
    if (!v.contains("shape") || !v["shape"].is_array()) fail("load()", name, "has no array 'shape'");
    if (!v.contains("data_offsets") || !v["data_offsets"].is_array() || v["data_offsets"].size() != 2)
      fail("load()", name, "has no 'data_offsets' pair");
    TensorInfo t;
    t.dtype = v["dtype"].get<std::string>();
    const detail::DtypeInfo* d = detail::find_dtype(t.dtype);
    if (!d) fail("load()", name, "has unknown dtype " + detail::quote_excerpt(t.dtype, '\''));
    std::uint64_t count = 1;
    for (const auto& dim : v["shape"]) {
      if (!dim.is_number_unsigned()) fail("load()", name, "has a shape entry that is not a non-negative integer");
      const auto x = dim.get<std::uint64_t>();
      if (x != 0 && count > std::numeric_limits<std::uint64_t>::max() / 16 / x)
        fail("load()", name, "has a shape too large to address");
      count *= x;
      t.shape.push_back(std::int64_t(x));
    }
    for (const auto& o : v["data_offsets"])
      if (!o.is_number_unsigned()) fail("load()", name, "has a data offset that is not a non-negative integer");
    const auto b = v["data_offsets"][0].get<std::uint64_t>();
    const auto e = v["data_offsets"][1].get<std::uint64_t>();
    if (e < b) fail("load()", name, "has data_offsets [" + std::to_string(b) + ", " + std::to_string(e) + ") that run backwards");
    if (e > data_size)
      fail("load()", name, "runs past the end of the file (ends at data byte " + std::to_string(e) +
                               " of " + std::to_string(data_size) + ")");
    const std::uint64_t expected = count * d->size;
    if (e - b != expected)
      fail("load()", name, "has shape " + detail::shape_string(t.shape) + " x " + t.dtype + " = " +
                               std::to_string(expected) + " bytes but a byte range of " + std::to_string(e - b));
    t.begin = std::size_t(b);
    t.end = std::size_t(e);
    return t;
  }

  std::string path_;
  std::vector<unsigned char> bytes_;
  std::size_t data_start_ = 0;
  std::map<std::string, TensorInfo> tensors_;
  std::map<std::string, std::string> metadata_;
};

/// Collects tensors and writes one safetensors file (F32, F64, I32, I64, I8, U8).
class SafetensorsWriter {
 public:
  /// A rank-2 tensor from any Eigen matrix (stored row-major whatever its layout).
  template <class Derived>
  void add(const std::string& name, const Eigen::MatrixBase<Derived>& m) {
    using S = typename Derived::Scalar;
    const RowMatrix<S> rm = m;
    add_tensor<S>(name, {std::int64_t(rm.rows()), std::int64_t(rm.cols())}, rm.data());
  }

  /// A rank-1 tensor from an Eigen vector (row or column).
  template <class Derived>
  void add_vector(const std::string& name, const Eigen::MatrixBase<Derived>& v) {
    using S = typename Derived::Scalar;
    detail::require_vector(v, "gea::SafetensorsWriter::add_vector()", ("'" + name + "'").c_str());
    const Vector<S> c = v.reshaped();  // a vector: either order is its order
    add_tensor<S>(name, {std::int64_t(c.size())}, c.data());
  }

  /// Any rank from a row-major buffer of prod(shape) elements.
  template <class S>
  void add_tensor(const std::string& name, std::vector<std::int64_t> shape, const S* data) {
    static constexpr const char* where = "gea::SafetensorsWriter::add_tensor()";
    if (name.empty() || name == "__metadata__")
      detail::fail<value_error>(where, ": '", name, "' is not a valid tensor name");
    detail::require_utf8(name, where, "tensor name");
    if (names_.count(name)) detail::fail<value_error>(where, ": tensor '", name, "' was already added");
    if (names_.size() >= max_safetensors_tensors)
      detail::fail<value_error>(where, ": a file holds at most gea::max_safetensors_tensors (",
                                max_safetensors_tensors, ") tensors, as the reader requires");
    // The reader refuses a shape whose byte count does not fit in 64 bits
    // with room to spare; refuse it here, before the multiplication wraps.
    std::uint64_t count = 1;
    for (auto d : shape) {
      if (d < 0) detail::fail<shape_error>(where, ": '", name, "' has a negative dimension");
      if (d != 0 && count > std::numeric_limits<std::uint64_t>::max() / 16 / std::uint64_t(d))
        detail::fail<shape_error>(where, ": '", name, "' has a shape too large to address");
      count *= std::uint64_t(d);
    }
    if (count > 0 && data == nullptr) detail::fail<value_error>(where, ": '", name, "' has no data (a null pointer)");
    Entry e{name, detail::dtype_of<S>(), std::move(shape), {}};
    e.bytes.resize(count * sizeof(S));
    if (count) std::memcpy(e.bytes.data(), data, e.bytes.size());
    names_.insert(e.name);
    entries_.push_back(std::move(e));
  }

  /// Metadata entry `key` (replaced when set again); both must be valid
  /// UTF-8, as the header is JSON.
  void set_metadata(const std::string& key, const std::string& value) {
    detail::require_utf8(key, "gea::SafetensorsWriter::set_metadata()", "key");
    detail::require_utf8(value, "gea::SafetensorsWriter::set_metadata()", "value");
    metadata_[key] = value;
  }

  /// The file's bytes.
  std::vector<unsigned char> serialize() const {
    if (!detail::host_is_little_endian())
      detail::fail<format_error>("gea::SafetensorsWriter: writes only on little-endian machines");
    nlohmann::json header = nlohmann::json::object();
    std::size_t offset = 0;
    for (const auto& e : entries_) {
      header[e.name] = {{"dtype", e.dtype}, {"shape", e.shape}, {"data_offsets", {offset, offset + e.bytes.size()}}};
      offset += e.bytes.size();
    }
    if (!metadata_.empty()) header["__metadata__"] = metadata_;
    std::string text = detail::json_text(header, "gea::SafetensorsWriter::serialize()", "header");
    if (text.size() > max_safetensors_header_bytes)
      detail::fail<value_error>("gea::SafetensorsWriter::serialize(): the header of ", text.size(),
                                " bytes is larger than gea::max_safetensors_header_bytes (",
                                max_safetensors_header_bytes, "), which the reader refuses");
    text.append((8 - text.size() % 8) % 8, ' ');  // keep the data 8-byte aligned
    std::vector<unsigned char> out(8 + text.size() + offset);
    const std::uint64_t n = text.size();
    std::memcpy(out.data(), &n, 8);
    std::memcpy(out.data() + 8, text.data(), text.size());
    std::size_t at = 8 + text.size();
    for (const auto& e : entries_) {
      if (!e.bytes.empty()) std::memcpy(out.data() + at, e.bytes.data(), e.bytes.size());
      at += e.bytes.size();
    }
    return out;
  }

  /// Writes the file atomically: a failed write never leaves a truncated
  /// checkpoint at `path`.
  void save(const std::string& path) const {
    const std::vector<unsigned char> bytes = serialize();
    detail::write_file_atomic(path, bytes.data(), bytes.size(), "gea::SafetensorsWriter::save()");
  }

 private:
  struct Entry {
    std::string name, dtype;
    std::vector<std::int64_t> shape;
    std::vector<unsigned char> bytes;
  };
  std::vector<Entry> entries_;
  std::set<std::string> names_;  // entries_' names: a duplicate is found in log time, not by a scan
  std::map<std::string, std::string> metadata_;
};

}  // namespace gea
