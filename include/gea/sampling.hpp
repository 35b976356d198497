// gea/sampling.hpp: kept so that existing includes keep working; it lives in
// <gea/prompt/sampling.hpp>.
#pragma once

#include "gea/prompt/sampling.hpp"
