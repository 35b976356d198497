// The .npy reader on arbitrary bytes.
#include <gea/io/npy.hpp>

#include "../fuzz.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return gea_fuzz::run([&] { (void)gea::parse_npy<float>(std::vector<unsigned char>(data, data + size), "fuzz.npy"); });
}
