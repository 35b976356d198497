// gea/rl.hpp: GEA's RL stage: GAE, the token head, the PPO loss, PopArt, the value head.
//
// The umbrella of gea/rl/: every header of the folder that needs no optional
// library. Include one of them alone to compile only that part:
//   gea/rl/allowed_tokens.hpp  the token ids a constrained decoder may emit
//   gea/rl/distributed.hpp     PPO data-parallel over a Communicator (the collective loss, PopArt)
//   gea/rl/gae.hpp             generalised advantage estimation over a T x E rollout
//   gea/rl/minibatch.hpp       epochs x minibatches over a T x E rollout
//   gea/rl/popart.hpp          PopArt return normalisation for the value head, one task or several
//   gea/rl/ppo_batch.hpp       a PPO minibatch as views, gathered from a rollout
//   gea/rl/ppo_loss.hpp        the clipped PPO objective, value loss, diagnostics, gradients
//   gea/rl/preset.hpp          GEA's RL hyperparameters as the RL headers' options
//   gea/rl/sft_loss.hpp        the SFT term kept during RL (token cross-entropy)
//   gea/rl/step_tokens.hpp     which token rows make up each step of a rollout
//   gea/rl/token_head.hpp      the token policy head
//   gea/rl/types.hpp           the id columns and flag matrix the RL headers share
//   gea/rl/value_head.hpp      GEA's value function
#pragma once

#include "gea/rl/allowed_tokens.hpp"
#include "gea/rl/distributed.hpp"
#include "gea/rl/gae.hpp"
#include "gea/rl/minibatch.hpp"
#include "gea/rl/popart.hpp"
#include "gea/rl/ppo_batch.hpp"
#include "gea/rl/ppo_loss.hpp"
#include "gea/rl/preset.hpp"
#include "gea/rl/sft_loss.hpp"
#include "gea/rl/step_tokens.hpp"
#include "gea/rl/token_head.hpp"
#include "gea/rl/types.hpp"
#include "gea/rl/value_head.hpp"
