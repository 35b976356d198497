// gea/gea.hpp: all of gea that needs no optional library (Eigen and nlohmann/json
// only): the union of the folder umbrellas and the foundation headers. The
// headers that need OpenCV, HDF5, zlib or MPI are listed in their folder's
// umbrella and are included one by one.
#pragma once

#include "gea/error.hpp"
#include "gea/fwd.hpp"
#include "gea/limits.hpp"
#include "gea/matrix.hpp"
#include "gea/random.hpp"
#include "gea/threads.hpp"
#include "gea/version.hpp"
#include "gea/data.hpp"
#include "gea/distributed.hpp"
#include "gea/eval.hpp"
#include "gea/gui.hpp"
#include "gea/io.hpp"
#include "gea/nn.hpp"
#include "gea/prompt.hpp"
#include "gea/rl.hpp"
#include "gea/rvq.hpp"
#include "gea/tokenizer.hpp"
#include "gea/vision.hpp"
