// gea/distributed.hpp: data-parallel training: the Communicator, gradient averaging, replica checks.
//
// The umbrella of gea/distributed/: every header of the folder that needs no optional
// library. Include one of them alone to compile only that part:
//   gea/distributed/communicator.hpp  the communicator data-parallel training speaks to
// Not included here, each needing an optional library (link the CMake target):
//   gea/distributed/mpi.hpp           MpiCommunicator, gea's Communicator
// Targets: gea::mpi (MPI).
#pragma once

#include "gea/distributed/communicator.hpp"
