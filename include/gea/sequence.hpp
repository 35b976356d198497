// gea/sequence.hpp: kept so that existing includes keep working; it lives in
// <gea/prompt/sequence.hpp>.
#pragma once

#include "gea/prompt/sequence.hpp"
