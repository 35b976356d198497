// gea/gea.hpp: every core header of gea. <gea/vision.hpp> (OpenCV) is not
// included here; include it yourself and link gea::vision.
#pragma once

#include "gea/error.hpp"
#include "gea/lora.hpp"
#include "gea/matrix.hpp"
#include "gea/mlp.hpp"
#include "gea/optim.hpp"
#include "gea/ppo.hpp"
#include "gea/random.hpp"
#include "gea/safetensors.hpp"
#include "gea/scores.hpp"
#include "gea/tokens.hpp"
