// gea/tokenizer.hpp: GEA's continuous action tokenizer: padding, token ids, the model, training, checkpoints.
//
// The umbrella of gea/tokenizer/: every header of the folder that needs no optional
// library. Include one of them alone to compile only that part:
//   gea/tokenizer/action.hpp        continuous actions of any embodiment, padded to one width
//   gea/tokenizer/config.hpp        TokenizerConfig: the tokenizer's shape and behaviour
//   gea/tokenizer/decoder_bf16.hpp  TokenizerDecoderBf16: detokenization with bfloat16 weights
//   gea/tokenizer/encoder_bf16.hpp  TokenizerEncoderBf16: tokenization with bfloat16 weights
//   gea/tokenizer/io.hpp            checkpoints and the config as JSON
//   gea/tokenizer/model.hpp         TokenizerModel: const, shareable inference
//   gea/tokenizer/tokens.hpp        mapping RVQ codes to LLM token ids and back
//   gea/tokenizer/training.hpp      ActionTokenizerT, the action tokenizer with its training
#pragma once

#include "gea/tokenizer/action.hpp"
#include "gea/tokenizer/config.hpp"
#include "gea/tokenizer/decoder_bf16.hpp"
#include "gea/tokenizer/encoder_bf16.hpp"
#include "gea/tokenizer/io.hpp"
#include "gea/tokenizer/model.hpp"
#include "gea/tokenizer/tokens.hpp"
#include "gea/tokenizer/training.hpp"
