// gea/ppo.hpp: the RL umbrella, every header of GEA's RL stage under gea/rl/.
// Include one of them alone to compile only that concept:
//   gea/rl/gae.hpp             generalised advantage estimation
//   gea/rl/allowed_tokens.hpp  AllowedTokens, RowSets: constrained decoding's sets
//   gea/rl/step_tokens.hpp     which token rows make up each step
//   gea/rl/token_head.hpp      the token policy head (log-probs, entropy, sampling, gradients)
//   gea/rl/ppo_loss.hpp        the clipped PPO loss, value losses, explained variance
//   gea/rl/minibatch.hpp       epochs x minibatches over a rollout
//   gea/rl/popart.hpp          PopArt return normalisation
//   gea/rl/sft_loss.hpp        the SFT term kept during RL
//   gea/rl/value_head.hpp      the value function's input and MLP
//   gea/rl/types.hpp           IdVector, FlagMatrix
// LoRA (gea/rl/lora.hpp) and benchmark scores (gea/rl/scores.hpp) have their
// own umbrellas, <gea/lora.hpp> and <gea/scores.hpp>.
#pragma once

#include "gea/rl/allowed_tokens.hpp"
#include "gea/rl/gae.hpp"
#include "gea/rl/minibatch.hpp"
#include "gea/rl/popart.hpp"
#include "gea/rl/ppo_loss.hpp"
#include "gea/rl/preset.hpp"
#include "gea/rl/sft_loss.hpp"
#include "gea/rl/step_tokens.hpp"
#include "gea/rl/token_head.hpp"
#include "gea/rl/types.hpp"
#include "gea/rl/value_head.hpp"
