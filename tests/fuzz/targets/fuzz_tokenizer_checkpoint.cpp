// The tokenizer checkpoint loader on arbitrary bytes (gea.config and every
// tensor), then, when a file loads, one encode and decode per embodiment.
#include <gea/tokenizer.hpp>

#include "../fuzz.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return gea_fuzz::run([&] {
    const auto f = gea::SafetensorsFile::parse(std::vector<unsigned char>(data, data + size), "fuzz.safetensors");
    const auto model = gea::TokenizerModel::load(f);
    for (const auto& name : model.embodiments().names()) {
      const gea::Index dim = model.embodiments().get(name).dim;
      const gea::IndexMatrix ids = model.encode(gea::RowMatrix<float>::Constant(2, dim, 0.5f), name);
      (void)model.decode(ids, name);
    }
  });
}
