// gea/tokens.hpp: RVQ codes <-> LLM token ids; the content lives in
// gea/tokenizer/tokens.hpp.
#pragma once

#include "gea/tokenizer/tokens.hpp"
