// gea/io.hpp: tensor files: safetensors checkpoints and NumPy .npy arrays.
//
// The umbrella of gea/io/: every header of the folder that needs no optional
// library. Include one of them alone to compile only that part:
//   gea/io/npy.hpp          reading and writing 2-d NumPy .npy files (format versions 1-3)
//   gea/io/safetensors.hpp  reading and writing safetensors checkpoints
#pragma once

#include "gea/io/npy.hpp"
#include "gea/io/safetensors.hpp"
