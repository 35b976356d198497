// gea/vision.hpp: image preprocessing with OpenCV, kept as an umbrella of
// <gea/vision/preprocess.hpp> (link gea::vision). Visual-token pooling needs
// no OpenCV and is in <gea/vision/visual_tokens.hpp> (or <gea/visual_tokens.hpp>).
#pragma once

#include "gea/vision/preprocess.hpp"
