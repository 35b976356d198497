// Threads per rank, under mpirun:
//   mpi_threads          MPI initialised by gea: MPI_THREAD_FUNNELED or more,
//                        and gea's pool sized to the CPUs this rank may use
//                        (GEA_TEST_EXPECT_THREADS, when set, is the count
//                        expected: the ctest runs it under taskset -c 0);
//   mpi_threads single   MPI initialised by the caller with MPI_Init: gea
//                        refuses to attach with a pool of several threads
//                        when MPI grants less than MPI_THREAD_FUNNELED, and
//                        attaches with one thread.
// Every rank checks; the job passes only if every rank passed.
#include <gea/distributed/communicator.hpp>
#include <gea/distributed/mpi.hpp>
#include <gea/threads.hpp>

#include <cstdio>
#include <cstdlib>
#include <string>

namespace {

int failures = 0;

void check(bool ok, const std::string& what) {
  if (!ok) {
    ++failures;
    std::fprintf(stderr, "FAILED: %s\n", what.c_str());
  }
}

int world_rank() {
  int r = 0;
  MPI_Comm_rank(MPI_COMM_WORLD, &r);
  return r;
}

void gea_initialises(gea::MpiCommunicator& comm) {
  int provided = MPI_THREAD_SINGLE;
  MPI_Query_thread(&provided);
  check(provided >= MPI_THREAD_FUNNELED, "MPI initialised by gea provides MPI_THREAD_FUNNELED or more, got level " +
                                             std::to_string(provided));
  const int cpus = gea::detail::available_cpus(), threads = gea::num_threads();
  std::printf("rank %d: %d CPUs in its affinity mask, %d gea threads, MPI thread level %d\n", comm.rank(), cpus,
              threads, provided);
  if (const char* expect = std::getenv("GEA_TEST_EXPECT_THREADS"))
    check(threads == std::atoi(expect), "gea threads " + std::to_string(threads) + ", expected " + expect);
  else if (!std::getenv("GEA_NUM_THREADS"))
    check(threads == cpus, "gea threads " + std::to_string(threads) + " = CPUs in the mask " + std::to_string(cpus));
}

void caller_initialises() {
  int provided = MPI_THREAD_SINGLE;
  MPI_Query_thread(&provided);
  if (provided >= MPI_THREAD_FUNNELED) {
    std::printf("rank %d: MPI_Init granted level %d, nothing to refuse\n", world_rank(), provided);
    return;
  }
  const int before = gea::num_threads();
  gea::set_num_threads(2);
  try {
    gea::MpiCommunicator refused(MPI_COMM_WORLD);
    check(false, "attaching to MPI_THREAD_SINGLE with 2 threads is refused");
  } catch (const gea::logic_error& e) {
    const std::string text = e.what();
    check(text.find("MPI provides MPI_THREAD_SINGLE, below the MPI_THREAD_FUNNELED gea needs with 2 threads") !=
              std::string::npos,
          "the refusal names the levels: " + text);
    check(text.find("gea::set_num_threads(1)") != std::string::npos, "the refusal says how to fix it: " + text);
  }
  gea::set_num_threads(1);
  {
    gea::MpiCommunicator one_thread(MPI_COMM_WORLD);
    double x[1] = {1.0};
    one_thread.all_reduce_sum(x, 1, "threads.single");
    check(x[0] == double(one_thread.size()), "one thread per rank works on MPI_THREAD_SINGLE");
  }
  gea::set_num_threads(before);
}

}  // namespace

int main(int argc, char** argv) {
  const bool single = argc > 1 && std::string(argv[1]) == "single";
  double failed = 0;
  if (single) {
    MPI_Init(&argc, &argv);
    caller_initialises();
    failed = failures;
    MPI_Allreduce(MPI_IN_PLACE, &failed, 1, MPI_DOUBLE, MPI_SUM, MPI_COMM_WORLD);
    MPI_Finalize();
  } else {
    gea::MpiCommunicator comm(&argc, &argv);
    gea_initialises(comm);
    failed = failures;
    comm.all_reduce_sum(&failed, 1, "threads.failures");
  }
  return failed > 0 ? 1 : 0;
}
