// gea/scores.hpp: kept so that existing includes keep working; benchmark
// scores live in <gea/rl/scores.hpp>.
#pragma once

#include "gea/rl/scores.hpp"
