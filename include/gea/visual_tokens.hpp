// gea/visual_tokens.hpp: kept so that existing includes keep working;
// visual-token pooling (Eigen only) lives in <gea/vision/visual_tokens.hpp>.
#pragma once

#include "gea/vision/visual_tokens.hpp"
