// gea/gea.hpp: every core header of gea. Two headers are not included here:
// <gea/vision.hpp> (OpenCV; link gea::vision) and <gea/domains.hpp> (reads
// data/domains.json with nlohmann/json); <gea/builtin_domains.hpp> holds the
// same domain table without JSON.
#pragma once

#include "gea/builtin_domains.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/mlp.hpp"
#include "gea/prompt.hpp"
#include "gea/random.hpp"
#include "gea/sampling.hpp"
#include "gea/sequence.hpp"
#include "gea/tokens.hpp"
