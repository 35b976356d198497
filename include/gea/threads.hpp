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
//
// A latency mode, for a caller that plans for the tail of single calls (a
// control loop decoding one action at a time): an InferenceExecutor owns its
// own workers, started with it, optionally pinned to CPUs, that spin for a set
// time before sleeping, and an inference call given one
// (TokenizerModel::decode_into(..., executor), Mlp::predict_into(...,
// executor), their bf16 twins) runs its products on them instead of on the
// program's pool. With 0 workers every product runs in the calling thread: no
// hand-off at all. The option belongs to the call, not to the program: other
// calls keep the shared pool. The products are cut as at the same thread
// count of the shared pool (one slice per thread, on the same boundaries), and
// the cut never changes a sum's order, so every mode gives the same bits.
// With GEA_USE_CBLAS the float32 GEMMs are the BLAS's, on its own threads, in
// every mode; the bfloat16 products and gea's other passes follow the executor.
// docs/conventions.md ("Latency mode") gives the measured effect.
#pragma once

#include <chrono>
#include <cmath>
#include <memory>
#include <vector>

#include "gea/detail/thread_pool.hpp"
#include "gea/error.hpp"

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

/// How an InferenceExecutor runs the products of a call (gea/threads.hpp).
/// The defaults are gea's choice: one worker beside the caller, spinning 2 ms
/// for the next product (longer than a GEA-size decode, shorter than a
/// control loop's 10-100 ms period, so an idle loop does not keep a core
/// busy), unpinned.
struct InferenceOptions {
  /// Threads beside the caller, in [0, 255]; 0 runs every product in the
  /// calling thread.
  int workers = 1;
  /// How long a worker spins for the next product before it sleeps, in
  /// microseconds, in [0, 1e6].
  double spin_us = 2000;
  /// Worker i runs on CPU cpus[i]: empty (not pinned) or one CPU per worker,
  /// each one this process may run on (Linux only).
  std::vector<int> cpus;

  /// Every product in the calling thread.
  static InferenceOptions single_thread() {
    InferenceOptions o;
    o.workers = 0;
    o.spin_us = 0;
    return o;
  }
};

/// Workers owned by one caller for latency-bound inference (gea/threads.hpp).
/// Several threads may pass one executor at once: a call that finds its
/// workers busy with another thread's product runs its own in its own thread,
/// as with the shared pool (same results). Destroy it only when no call uses
/// it. Movable, not copyable.
class InferenceExecutor {
 public:
  explicit InferenceExecutor(InferenceOptions options = {}) : options_(checked(std::move(options))) {
    pool_ = std::make_unique<detail::ThreadPool>(
        options_.workers + 1,
        std::chrono::nanoseconds(static_cast<long long>(std::llround(options_.spin_us * 1000.0))), options_.cpus);
  }

  const InferenceOptions& options() const { return options_; }
  /// Threads a product may use, the caller counted.
  int threads() const { return options_.workers + 1; }

  /// Routes the calling thread's products to this executor's workers until
  /// the returned scope ends (what the inference calls given an executor do).
  /// The scope must end before the executor does (as in the inference calls,
  /// which hold it for their own duration).
  [[nodiscard]] detail::ThreadPool::Scope scope() const {
    if (!pool_) detail::fail<logic_error>("gea::InferenceExecutor: used after it was moved from");
    return detail::ThreadPool::Scope(*pool_);
  }

 private:
  static InferenceOptions checked(InferenceOptions o) {
    static constexpr const char* where = "gea::InferenceExecutor::InferenceExecutor()";
    if (o.workers < 0 || o.workers > 255)
      detail::fail<value_error>(where, ": workers must be in [0, 255], got ", o.workers);
    if (!(o.spin_us >= 0 && o.spin_us <= 1e6))
      detail::fail<value_error>(where, ": spin_us must be in [0, 1e6] microseconds, got ", o.spin_us);
    if (!o.cpus.empty() && o.cpus.size() != std::size_t(o.workers))
      detail::fail<value_error>(where, ": cpus must be empty or name one CPU per worker (", o.workers, "), got ",
                                o.cpus.size());
    for (std::size_t i = 0; i < o.cpus.size(); ++i) {
      if (!detail::cpu_allowed(o.cpus[i]))
        detail::fail<value_error>(where, ": CPU ", o.cpus[i], " is not one this process may run on");
      for (std::size_t j = 0; j < i; ++j)
        if (o.cpus[j] == o.cpus[i])
          detail::fail<value_error>(where, ": CPU ", o.cpus[i], " is named twice in cpus (workers ", j, " and ", i,
                                    "): two spinning workers would share one core");
    }
    return o;
  }

  InferenceOptions options_;
  std::unique_ptr<detail::ThreadPool> pool_;
};

}  // namespace gea
