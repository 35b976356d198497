// examples/common/launch.hpp: runs an example on every process of an mpirun
// job when its CMakeLists found gea::mpi (and defined GEA_EXAMPLE_MPI), else
// in this process alone. Started without mpirun, an MPI build is one rank.
//
//   return gea_example::launch(argc, argv, [&](gea::Communicator& comm) { ...; return 0; });
//
// A gea::error on any rank ends every rank with its message (exit status 1)
// instead of leaving the others waiting in a collective.
#pragma once

#include <gea/distributed/communicator.hpp>
#include <gea/error.hpp>

#ifdef GEA_EXAMPLE_MPI
#include <gea/distributed/mpi.hpp>
#endif

#include <cstdio>

#include "args.hpp"

namespace gea_example {

template <class Body>
int launch(int& argc, char**& argv, Body body) {
#ifdef GEA_EXAMPLE_MPI
  gea::MpiCommunicator comm(&argc, &argv);
#else
  (void)argc;
  (void)argv;
  gea::SingleProcess comm;
#endif
  try {
    return body(static_cast<gea::Communicator&>(comm));
  } catch (const gea::error& e) {
    if (comm.size() > 1) comm.abort(exit_failure, e.what());
    std::fprintf(stderr, "error: %s\n", e.what());
    return exit_failure;
  }
}

}  // namespace gea_example
