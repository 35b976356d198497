// gea/rvq.hpp: residual vector quantisation: options, the quantiser, k-means initialisation.
//
// The umbrella of gea/rvq/: every header of the folder that needs no optional
// library. Include one of them alone to compile only that part:
//   gea/rvq/kmeans.hpp     k-means++ seeding and Lloyd iterations (codebook init)
//   gea/rvq/options.hpp    the residual quantiser's options, without the quantiser
//   gea/rvq/quantizer.hpp  ResidualVQ: encode, decode, training, metrics
#pragma once

#include "gea/rvq/kmeans.hpp"
#include "gea/rvq/options.hpp"
#include "gea/rvq/quantizer.hpp"
