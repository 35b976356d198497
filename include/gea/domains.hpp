// gea/domains.hpp: kept so that existing includes keep working; reading a
// domain table from JSON lives in <gea/prompt/domains_json.hpp>.
#pragma once

#include "gea/prompt/domains_json.hpp"
