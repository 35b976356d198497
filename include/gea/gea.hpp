// gea/gea.hpp: every core header of gea. <gea/vision.hpp> (OpenCV) and
// <gea/mpi.hpp> (MPI) are not included here; include them yourself and link
// gea::vision or gea::mpi.
#pragma once

#include "gea/action.hpp"
#include "gea/builtin_domains.hpp"
#include "gea/distributed.hpp"
#include "gea/domains.hpp"
#include "gea/error.hpp"
#include "gea/gui.hpp"
#include "gea/gui_json.hpp"
#include "gea/lora.hpp"
#include "gea/matrix.hpp"
#include "gea/mlp.hpp"
#include "gea/npy.hpp"
#include "gea/optim.hpp"
#include "gea/ppo.hpp"
#include "gea/prompt.hpp"
#include "gea/random.hpp"
#include "gea/rl/distributed.hpp"
#include "gea/rvq.hpp"
#include "gea/safetensors.hpp"
#include "gea/sampling.hpp"
#include "gea/scores.hpp"
#include "gea/sequence.hpp"
#include "gea/tokenizer.hpp"
#include "gea/tokens.hpp"
#include "gea/visual_tokens.hpp"
