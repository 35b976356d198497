// gea/action.hpp: action padding, normalisers and embodiments; the content
// lives in gea/tokenizer/action.hpp.
#pragma once

#include "gea/tokenizer/action.hpp"
