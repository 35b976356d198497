// gea/nn.hpp: layers and training: the MLP, its bfloat16 copy, LoRA, AdamW and schedules.
//
// The umbrella of gea/nn/: every header of the folder that needs no optional
// library. Include one of them alone to compile only that part:
//   gea/nn/lora.hpp      a LoRA adapter on a frozen Linear layer
//   gea/nn/mlp.hpp       a multi-layer perceptron with backprop, laid out like PyTorch
//   gea/nn/mlp_bf16.hpp  MlpBf16: an inference copy of an Mlp with bfloat16 weights
//   gea/nn/optim.hpp     AdamW, learning-rate schedules, gradient clipping
#pragma once

#include "gea/nn/lora.hpp"
#include "gea/nn/mlp.hpp"
#include "gea/nn/mlp_bf16.hpp"
#include "gea/nn/optim.hpp"
