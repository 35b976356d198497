// gea/gea.hpp: every core header of gea. <gea/vision.hpp> (OpenCV) is not
// included here; include it yourself and link gea::vision.
#pragma once

#include "gea/action.hpp"
#include "gea/builtin_domains.hpp"
#include "gea/domains.hpp"
#include "gea/error.hpp"
#include "gea/lora.hpp"
#include "gea/matrix.hpp"
#include "gea/mlp.hpp"
#include "gea/npy.hpp"
#include "gea/optim.hpp"
#include "gea/ppo.hpp"
#include "gea/prompt.hpp"
#include "gea/random.hpp"
#include "gea/safetensors.hpp"
#include "gea/sampling.hpp"
#include "gea/scores.hpp"
#include "gea/sequence.hpp"
#include "gea/tokens.hpp"
