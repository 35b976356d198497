// gea/threads.hpp: how many threads gea's large products use.
//
// gea splits one large product (an MLP layer, the RVQ distances, the batch-1
// matrix-vector products of a decoder) across a small pool of worker threads
// that it starts on first use. The count is one setting for the whole
// program, as torch.set_num_threads() is for libtorch:
//   - gea::set_num_threads(n) sets it (n >= 1; 1 means every product runs in
//     the calling thread and no worker is started);
//   - otherwise the environment variable GEA_NUM_THREADS, read once;
//   - otherwise the CPUs the process may run on: its affinity mask on Linux
//     (so a rank that mpirun --bind-to core or taskset gives one core runs
//     one thread), std::thread::hardware_concurrency() elsewhere (gea's
//     choice, as libtorch and OpenBLAS default to the cores they may use).
// Products too small to gain from a second thread run in the caller. A call
// made while another thread's product holds the pool, or from inside a
// worker, runs in its own thread: several threads may share one model, each
// with its own workspace, as before. The split never changes the k-order of
// a sum, so results do not depend on the thread count (tests/core checks it).
//
// With GEA_USE_CBLAS the products belong to the BLAS, which threads them
// itself; set_num_threads() then also sets OpenBLAS's count when the program
// is linked with OpenBLAS.
#pragma once

#include "gea/detail/thread_pool.hpp"

#if defined(GEA_USE_CBLAS) && defined(__GNUC__)
// OpenBLAS's own setter, when the program is linked with OpenBLAS (weak: a
// null address when it is not).
extern "C" void openblas_set_num_threads(int) __attribute__((weak));
#endif

namespace gea {

/// Sets how many threads gea's large products use (gea/threads.hpp).
inline void set_num_threads(int n) {
  detail::ThreadPool::instance().set_threads(n);
#if defined(GEA_USE_CBLAS) && defined(__GNUC__)
  if (openblas_set_num_threads) openblas_set_num_threads(n);
#endif
}

/// How many threads gea's large products use.
inline int num_threads() { return detail::ThreadPool::instance().threads(); }

}  // namespace gea
