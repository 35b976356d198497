// gea/eval.hpp: benchmark score normalisation, Wilson intervals and evaluation tables.
//
// The umbrella of gea/eval/: every header of the folder that needs no optional
// library. Include one of them alone to compile only that part:
//   gea/eval/scores.hpp  score normalisation, Wilson intervals, evaluation tables
#pragma once

#include "gea/eval/scores.hpp"
