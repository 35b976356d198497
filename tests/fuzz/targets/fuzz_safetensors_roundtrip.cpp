// SafetensorsWriter: every tensor of a file that parses (of the dtypes the
// writer takes) and its metadata are written again, with the input's change
// as a metadata key and value (its halves) or, with flag 1, as the first
// tensor's new name. The writer may refuse with a gea::error; what it
// serializes must parse back to the same names, shapes, bytes and metadata.
#include <gea/io/safetensors.hpp>

#include <cstring>
#include <map>
#include <string>
#include <vector>

#include "../fuzz.hpp"

namespace {

// Adds tensor `from` of `f` as `to` when the writer takes its dtype.
template <class S>
void copy(gea::SafetensorsWriter& w, const gea::SafetensorsFile& f, const std::string& from, const std::string& to) {
  const std::vector<S> values = f.tensor<S>(from);
  w.add_tensor<S>(to, f.shape(from), values.data());
}

template <class S>
bool same_values(const gea::SafetensorsFile& a, const std::string& an, const gea::SafetensorsFile& b,
                 const std::string& bn) {
  const std::vector<S> x = a.tensor<S>(an), y = b.tensor<S>(bn);
  return x.size() == y.size() && (x.empty() || std::memcmp(x.data(), y.data(), x.size() * sizeof(S)) == 0);
}

// Calls `f.template operator()<S>()` with S the C++ type of `dtype`; false for a dtype the writer does not take.
template <class F>
bool with_type(const std::string& dtype, F&& f) {
  if (dtype == "F32") return f(float{});
  if (dtype == "F64") return f(double{});
  if (dtype == "I32") return f(std::int32_t{});
  if (dtype == "I64") return f(std::int64_t{});
  if (dtype == "I8") return f(std::int8_t{});
  if (dtype == "U8") return f(std::uint8_t{});
  return false;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return gea_fuzz::run_round_trip(data, size, [&](const gea_fuzz::WriterInput& in) {
    const auto f = gea::SafetensorsFile::parse(in.file, "fuzz.safetensors");
    gea::SafetensorsWriter w;
    std::map<std::string, std::string> written;  // new name -> name in f
    for (const std::string& name : f.names()) {
      const std::string to = in.flag1 && written.empty() ? in.change : name;
      if (with_type(f.dtype(name), [&](auto s) {
            copy<decltype(s)>(w, f, name, to);
            return true;
          }))
        written[to] = name;
    }
    std::map<std::string, std::string> metadata = f.metadata();
    for (const auto& [k, v] : metadata) w.set_metadata(k, v);
    if (!in.flag1) {
      const std::string key = in.change.substr(0, in.change.size() / 2), value = in.change.substr(in.change.size() / 2);
      w.set_metadata(key, value);
      metadata[key] = value;
    }
    std::vector<unsigned char> bytes;
    try {
      bytes = w.serialize();
    } catch (const gea::error&) {
      return;
    }
    gea_fuzz::must("fuzz_safetensors_roundtrip", [&] {
      const auto back = gea::SafetensorsFile::parse(std::move(bytes), "fuzz.safetensors (written)");
      if (back.names().size() != written.size() || back.metadata() != metadata) return false;
      for (const auto& kv : written) {
        const std::string &to = kv.first, &from = kv.second;  // no structured binding: a lambda captures them
        if (!back.contains(to) || back.dtype(to) != f.dtype(from) || back.shape(to) != f.shape(from) ||
            !with_type(f.dtype(from), [&](auto s) { return same_values<decltype(s)>(f, from, back, to); }))
          return false;
      }
      return true;
    });
  });
}
