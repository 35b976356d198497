// decode() of a small fixed tokenizer on token-id sequences from the bytes
// (any count): the flat-run overload, the N x Q overload, the compiled
// detokenizer and the precomputed first decoder layer. The first byte picks
// the embodiment and the path; then every 4 bytes give one id, mostly near
// the action-token range so that valid runs are common, or (top bit set) any
// int32.
#include <cstring>
#include <gea/tokenizer.hpp>

#include "../fuzz.hpp"

namespace {

enum class Path { mlp, first_layer, table };

gea::TokenizerModel make_model(Path path) {
  const bool compiled = path == Path::table;
  gea::TokenizerConfig c;
  c.hidden = 16;
  c.latent = 8;
  c.rvq.codebook_size = 8;
  c.rvq.levels = 2;
  c.token_layout = compiled ? gea::TokenLayout::per_level : gea::TokenLayout::shared;
  c.embodiments.add({"arm4", 4, gea::Normalizer::min_max(gea::Vector<double>::Constant(4, -2),
                                                        gea::Vector<double>::Constant(4, 2))});
  c.embodiments.add({"nav2", 2});
  gea::TokenizerModel m(c, 5);
  m.set_codebooks(gea::Vector<float>::Random(m.rvq().codebooks().size()));
  if (path == Path::first_layer) m.compile_decoder_input();
  if (compiled) m.compile_detokenizer();
  return m;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const gea::TokenizerModel shared = make_model(Path::mlp), first_layer = make_model(Path::first_layer),
                                   compiled = make_model(Path::table);
  if (size == 0) return 0;
  const std::uint8_t mode = data[0];
  const gea::TokenizerModel& m = (mode & 1) ? compiled : (mode & 16) ? first_layer : shared;
  const char* embodiment = (mode & 2) ? "nav2" : (mode & 4) ? "unknown" : "arm4";
  std::vector<std::int32_t> ids;
  for (std::size_t i = 1; i + 4 <= size; i += 4) {
    std::uint32_t u;
    std::memcpy(&u, data + i, 4);
    std::int32_t id;
    if (u & 0x80000000u)
      std::memcpy(&id, &u, 4);
    else
      id = m.token_map().first_id() - 2 + std::int32_t(u % std::uint32_t(m.token_map().id_count() + 4));
    ids.push_back(id);
  }
  return gea_fuzz::run([&] {
    if (mode & 8) {
      (void)m.decode(ids, embodiment);
    } else {
      const auto q = std::size_t(m.config().rvq.levels);
      const gea::Index rows = gea::Index(ids.size() / q);
      const Eigen::Map<const gea::IndexMatrix> mat(ids.data(), rows, gea::Index(q));
      gea::TokenizerWorkspace ws;
      gea::RowMatrix<float> out(rows, m.embodiments().contains(embodiment) ? m.embodiments().get(embodiment).dim : 1);
      m.decode_into(mat, embodiment, out, ws);
    }
  });
}
