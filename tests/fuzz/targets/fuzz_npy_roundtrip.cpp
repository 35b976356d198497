// save_npy(): an array that parses is read as double (or, with flag 1, as
// float), its first value replaced by the change's first 8 (or 4) bytes as
// they are (any bit pattern: NaN payloads, infinities, subnormals), written
// and read back: the values must come back bit for bit.
#include <gea/io/npy.hpp>

#include <cstdio>
#include <cstring>

#include "../fuzz.hpp"

namespace {

template <class S>
void round_trip(const gea_fuzz::WriterInput& in) {
  gea::RowMatrix<S> m = gea::parse_npy<S>(in.file, "fuzz.npy");
  if (m.size() > 0 && in.change.size() >= sizeof(S)) std::memcpy(m.data(), in.change.data(), sizeof(S));
  const std::string path = gea_fuzz::temp_path("array.npy");
  try {
    gea::save_npy(path, m);
  } catch (const gea::error&) {
    return;
  }
  gea_fuzz::must("fuzz_npy_roundtrip", [&] {
    const gea::RowMatrix<S> back = gea::load_npy<S>(path);
    std::remove(path.c_str());
    return back.rows() == m.rows() && back.cols() == m.cols() &&
           (m.size() == 0 || std::memcmp(back.data(), m.data(), sizeof(S) * std::size_t(m.size())) == 0);
  });
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return gea_fuzz::run_round_trip(data, size, [&](const gea_fuzz::WriterInput& in) { in.flag1 ? round_trip<float>(in) : round_trip<double>(in); });
}
