// gea/vision.hpp: images to visual tokens.
//
// The umbrella of gea/vision/: every header of the folder that needs no optional
// library. Include one of them alone to compile only that part:
//   gea/vision/visual_tokens.hpp  pooling visual tokens, with Eigen only (no OpenCV)
// Not included here, each needing an optional library (link the CMake target):
//   gea/vision/preprocess.hpp     observation images -> the float tensor a SigLIP encoder takes, with OpenCV
// Targets: gea::vision (OpenCV).
#pragma once

#include "gea/vision/visual_tokens.hpp"
