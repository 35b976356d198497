// gea/rvq.hpp: residual vector quantisation, everything in gea/rvq/:
//   gea/rvq/options.hpp    RvqOptions, CodebookUpdate, CodebookInit
//   gea/rvq/quantizer.hpp  ResidualVQT<S> / ResidualVQ: encode, decode, training, metrics
//   gea/rvq/kmeans.hpp     k-means++ seeding and Lloyd updates (codebook init)
//   gea/rvq/beam.hpp       beam search over the levels
#pragma once

#include "gea/rvq/beam.hpp"
#include "gea/rvq/kmeans.hpp"
#include "gea/rvq/options.hpp"
#include "gea/rvq/quantizer.hpp"
