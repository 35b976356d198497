// gea/lora.hpp: kept so that existing includes keep working; LoRA lives in
// <gea/rl/lora.hpp>.
#pragma once

#include "gea/rl/lora.hpp"
