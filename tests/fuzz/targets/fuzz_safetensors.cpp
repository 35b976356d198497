// The safetensors reader on arbitrary bytes, then every tensor read back.
#include <gea/io/safetensors.hpp>

#include "../fuzz.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return gea_fuzz::run([&] {
    const auto f = gea::SafetensorsFile::parse(std::vector<unsigned char>(data, data + size), "fuzz.safetensors");
    for (const auto& name : f.names()) {
      const auto& info = f.info(name);
      if (info.shape.size() == 2) (void)f.matrix<float>(name);
      else if (info.shape.size() == 1) (void)f.vector<double>(name);
    }
  });
}
