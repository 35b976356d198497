// gea/tokenizer.hpp: GEA's continuous action tokenizer, everything in
// gea/tokenizer/ (gea_facts.md, "Action tokenizer"):
//   gea/tokenizer/action.hpp    padding to 21 dims, Normalizer, Embodiment, EmbodimentRegistry
//   gea/tokenizer/tokens.hpp    TokenMap: RVQ codes <-> LLM token ids from 30000
//   gea/tokenizer/config.hpp    TokenizerConfig (no JSON)
//   gea/tokenizer/model.hpp     TokenizerModelT / TokenizerModel: const, shareable inference
//   gea/tokenizer/training.hpp  ActionTokenizerT / ActionTokenizer: training on top of the model
//   gea/tokenizer/io.hpp        checkpoints and config JSON (the one with nlohmann/json)
// Encoding and decoding alone need only gea/tokenizer/model.hpp (and io.hpp to load).
#pragma once

#include "gea/tokenizer/action.hpp"
#include "gea/tokenizer/config.hpp"
#include "gea/tokenizer/io.hpp"
#include "gea/tokenizer/model.hpp"
#include "gea/tokenizer/tokens.hpp"
#include "gea/tokenizer/training.hpp"
