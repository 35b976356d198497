// gea/prompt.hpp: kept so that existing includes keep working; it lives in
// <gea/prompt/prompt.hpp>.
#pragma once

#include "gea/prompt/prompt.hpp"
