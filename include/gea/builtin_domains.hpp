// gea/builtin_domains.hpp: kept so that existing includes keep working; the
// compiled-in domain table lives in <gea/prompt/builtin_domains.hpp>.
#pragma once

#include "gea/prompt/builtin_domains.hpp"
