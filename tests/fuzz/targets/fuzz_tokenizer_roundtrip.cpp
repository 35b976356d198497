// The tokenizer's writers: a checkpoint that loads (as fuzz_tokenizer_checkpoint
// feeds it) gets an embodiment named by the input's change, added beside the
// first (or, with flag 2, the first renamed in place), and is saved as
// weights or (flag 1) as a training checkpoint. save() may refuse with a
// gea::error; what it writes must load back to the same tokenizer.
#include <gea/tokenizer.hpp>

#include <cstdio>

#include "../fuzz.hpp"

namespace {

bool same(const gea::ActionTokenizer& a, const gea::ActionTokenizer& b, bool checkpoint) {
  const bool ema = checkpoint || a.config().rvq.update == gea::CodebookUpdate::ema;
  return gea::to_json(a.config()) == gea::to_json(b.config()) && a.encoder().parameters() == b.encoder().parameters() &&
         a.decoder().parameters() == b.decoder().parameters() && a.rvq().codebooks() == b.rvq().codebooks() &&
         (!ema || (a.rvq().ema_counts() == b.rvq().ema_counts() && a.rvq().ema_sums() == b.rvq().ema_sums())) &&
         (!checkpoint || (a.steps_done() == b.steps_done() &&
                          gea::to_json(a.train_options()) == gea::to_json(b.train_options())));
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return gea_fuzz::run_round_trip(data, size, [&](const gea_fuzz::WriterInput& in) {
    const auto f = gea::SafetensorsFile::parse(in.file, "fuzz.safetensors");
    gea::ActionTokenizer t = gea::ActionTokenizer::load(f);
    const std::vector<std::string> names = t.embodiments().names();
    if (!names.empty() && in.flag2) {
      t.embodiments().get(names[0]).name = in.change;
    } else if (!names.empty()) {
      gea::Embodiment e = t.embodiments().get(names[0]);
      e.name = in.change;
      t.add_embodiment(e);
    }
    const std::string path = gea_fuzz::temp_path("tokenizer.safetensors");
    try {
      in.flag1 ? t.save_checkpoint(path) : t.save(path);
    } catch (const gea::error&) {
      return;  // refused: nothing written
    }
    gea_fuzz::must("fuzz_tokenizer_roundtrip", [&] {
      const gea::ActionTokenizer back = gea::ActionTokenizer::load(path);
      std::remove(path.c_str());
      return same(t, back, in.flag1);
    });
  });
}
