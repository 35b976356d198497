// gea/rl/preset.hpp: GEA's RL hyperparameters in one place, as the options of
// the RL headers take them.
//
// docs/paper.md, "RL stage": PPO with 128-step rollouts, AdamW at 3e-4 without
// a schedule, entropy coefficient 1e-4 on an entropy normalised per
// environment, 2 epochs x 6 minibatches, clip 0.2, GAE tau 0.95 and gamma
// 0.999, the SFT loss kept with weight 0.1. RlPreset::gea() holds exactly
// these; every other field is gea's default and says so.
#pragma once

#include <cmath>
#include <cstdint>

#include "gea/error.hpp"
#include "gea/rl/gae.hpp"
#include "gea/rl/minibatch.hpp"
#include "gea/rl/ppo_loss.hpp"

namespace gea {

struct RlPreset {
  std::int32_t rollout_steps = 128;  ///< steps per environment between updates
  /// AdamW's learning rate for the policy (LoRA) parameters, constant.
  double learning_rate = 3e-4;
  /// The paper's "value function learning loss of 1.5e-4" read as the value
  /// MLP's own AdamW learning rate (a loss is not a hyperparameter with such a
  /// value; the value head is a separate MLP): gea's reading.
  double value_learning_rate = 1.5e-4;
  PpoOptions ppo;
  GaeOptions gae;
  MinibatchOptions minibatches;
  double sft_weight = 0.1;  ///< PPO + 0.1 SFT (SftLossT::gea_weight)

  /// Its own fields, then those of ppo, gae and minibatches.
  void validate() const {
    static constexpr const char* where = "gea::RlPreset::validate()";
    if (rollout_steps <= 0) detail::fail<value_error>(where, ": rollout_steps must be > 0, got ", rollout_steps);
    auto positive = [&](const char* name, double v) {
      if (!(v > 0.0) || !std::isfinite(v))
        detail::fail<value_error>(where, ": ", name, " must be finite and > 0, got ", v);
    };
    positive("learning_rate", learning_rate);
    positive("value_learning_rate", value_learning_rate);
    if (!(sft_weight >= 0.0) || !std::isfinite(sft_weight))
      detail::fail<value_error>(where, ": sft_weight must be finite and >= 0, got ", sft_weight);
    ppo.validate();
    gae.validate();
    minibatches.validate();
  }

  /// GEA's values. Of PpoOptions, clip (0.2), entropy_coef (1e-4) and the
  /// normalisation of the entropy are the paper's; value_loss (mse) and
  /// value_coef (0.5) are gea's defaults, since the paper gives neither;
  /// advantage normalisation per minibatch is gea's default too.
  static RlPreset gea() {
    RlPreset p;
    p.ppo.clip = 0.2;
    p.ppo.entropy_coef = 1e-4;
    p.ppo.entropy_normalization = EntropyNormalization::max_entropy;
    p.gae.gamma = 0.999;
    p.gae.lambda = 0.95;
    p.minibatches.epochs = 2;
    p.minibatches.minibatches = 6;
    return p;
  }
};

}  // namespace gea
