// gea/prompt.hpp: GEA's prompt, its domain table, training sequences and their sampling.
//
// The umbrella of gea/prompt/: every header of the folder that needs no optional
// library. Include one of them alone to compile only that part:
//   gea/prompt/builtin_domains.hpp  gea's default domain table for GEA's domains
//   gea/prompt/domain_table.hpp     what GEA's prompt says about each domain
//   gea/prompt/domains_json.hpp     reads a domain table (gea's data/domains.json) into a gea::DomainTable
//   gea/prompt/prompt.hpp           the per-domain prompt GEA puts before every sequence
//   gea/prompt/sampling.hpp         which steps go into a training sequence
//   gea/prompt/sequence.hpp         one GEA training sequence, token ids and labels
#pragma once

#include "gea/prompt/builtin_domains.hpp"
#include "gea/prompt/domain_table.hpp"
#include "gea/prompt/domains_json.hpp"
#include "gea/prompt/prompt.hpp"
#include "gea/prompt/sampling.hpp"
#include "gea/prompt/sequence.hpp"
