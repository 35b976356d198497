// What the mpirun equivalence programs share: the world communicator, the
// comparison, and a main() that passes only if every rank's session passed.
#pragma once

#include <catch2/catch.hpp>

#include <gea/matrix.hpp>
#include <gea/distributed/mpi.hpp>

namespace gea_mpi_test {

inline gea::MpiCommunicator* world = nullptr;
using Matrix = gea::RowMatrix<float>;

inline double max_abs_diff(const gea::Vector<float>& a, const gea::Vector<float>& b) {
  return (a.cast<double>() - b.cast<double>()).cwiseAbs().maxCoeff();
}

inline int run_session(int argc, char** argv) {
  gea::MpiCommunicator comm(&argc, &argv);
  world = &comm;
  const int result = Catch::Session().run(argc, argv);
  double failed = result != 0 ? 1.0 : 0.0;
  comm.all_reduce_sum(&failed, 1);
  return failed > 0 ? 1 : 0;
}

}  // namespace gea_mpi_test
