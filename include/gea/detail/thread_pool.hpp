// gea/detail/thread_pool.hpp: the worker pool behind gea/threads.hpp.
//
// One pool per program, started on the first parallel call. parallel_for(parts,
// f) runs f(0) ... f(parts - 1), part 0 in the caller and the rest on workers,
// and returns when all are done. The job is passed by reference (no
// std::function, nothing allocated per call). If the pool is busy with another
// caller, or the caller is one of its workers, every part runs in the caller,
// in order: the result is the same, only slower.
//
// A pool can also be owned (gea::InferenceExecutor, gea/threads.hpp): its own
// workers, optionally pinned to CPUs, spinning for a set time before they
// sleep. ThreadPool::current() is the pool the products of the calling thread
// go to: the program's pool, or, inside a call given an executor, that
// executor's (a thread-local scope the call opens and closes; nothing global
// changes).
#pragma once

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <cstdlib>
#include <limits>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>
#include <vector>

#include "gea/error.hpp"

#if defined(__unix__)
#include <unistd.h>
#endif
#if defined(__linux__)
#include <pthread.h>
#include <sched.h>
#endif

namespace gea {
namespace detail {

/// How many CPUs this process may run on: the size of its affinity mask on
/// Linux (what mpirun --bind-to core, taskset or a cpuset leave it), else
/// std::thread::hardware_concurrency(). A rank bound to one core that started
/// a worker per core of the machine would run them all on that core.
inline int available_cpus() {
#if defined(__linux__)
  cpu_set_t set;
  CPU_ZERO(&set);
  if (sched_getaffinity(0, sizeof set, &set) == 0) return std::max(1, CPU_COUNT(&set));
  // More CPUs than a cpu_set_t holds: ask with larger masks.
  for (int cpus = 2 * CPU_SETSIZE; cpus <= (1 << 16); cpus *= 2) {
    cpu_set_t* big = CPU_ALLOC(cpus);
    if (big == nullptr) break;
    const std::size_t bytes = CPU_ALLOC_SIZE(cpus);
    CPU_ZERO_S(bytes, big);
    const bool ok = sched_getaffinity(0, bytes, big) == 0;
    const int n = ok ? CPU_COUNT_S(bytes, big) : 0;
    CPU_FREE(big);
    if (ok) return std::max(1, n);
  }
#endif
  return int(std::max(1u, std::thread::hardware_concurrency()));
}

/// Whether `cpu` is in this process's affinity mask (false off Linux).
inline bool cpu_allowed(int cpu) {
#if defined(__linux__)
  if (cpu < 0 || cpu >= CPU_SETSIZE) return false;
  cpu_set_t set;
  CPU_ZERO(&set);
  return sched_getaffinity(0, sizeof set, &set) == 0 && CPU_ISSET(cpu, &set);
#else
  (void)cpu;
  return false;
#endif
}

class ThreadPool {
 public:
  static ThreadPool& instance() {
    static ThreadPool pool;
    return pool;
  }

  /// The pool the calling thread's products go to: the one a Scope set, else
  /// instance().
  static ThreadPool& current() {
    ThreadPool* p = scoped();
    return p ? *p : instance();
  }

  /// Routes the calling thread's products to `pool` until the scope ends
  /// (then back to whatever was routed before).
  class Scope {
   public:
    explicit Scope(ThreadPool& pool) : saved_(scoped()) { scoped() = &pool; }
    ~Scope() { scoped() = saved_; }
    Scope(const Scope&) = delete;
    Scope& operator=(const Scope&) = delete;

   private:
    ThreadPool* saved_;
  };

  /// An owned pool of `threads` (the caller counted) whose workers spin for
  /// `spin` before sleeping and run pinned, worker i to cpus[i], when `cpus`
  /// is not empty. The workers start with the pool, so that no call pays for
  /// their start. The caller checks the arguments (gea::InferenceExecutor).
  ThreadPool(int threads, std::chrono::nanoseconds spin, std::vector<int> cpus)
      : threads_(threads), spin_(spin), cpus_(std::move(cpus)) {
    if (threads > 1) {
      std::lock_guard<std::mutex> busy(run_mutex_);
      start_workers(threads - 1);
    }
  }
  ThreadPool(const ThreadPool&) = delete;
  ThreadPool& operator=(const ThreadPool&) = delete;

  int threads() const { return threads_.load(std::memory_order_relaxed); }

  void set_threads(int n) {
    if (n < 1) fail<value_error>("gea::set_num_threads(): need at least 1 thread, got ", n);
    std::lock_guard<std::mutex> busy(run_mutex_);  // never resize under a running job
    if (n != threads()) stop_workers();
    threads_.store(n, std::memory_order_relaxed);
  }

  /// f(part) for part in [0, parts), spread over the pool. f must not throw.
  template <class F>
  void parallel_for(int parts, const F& f) {
    if (parts <= 1 || in_worker()) {
      for (int p = 0; p < parts; ++p) f(p);
      return;
    }
    std::unique_lock<std::mutex> busy(run_mutex_, std::try_to_lock);
    if (!busy.owns_lock() || forked()) {
      for (int p = 0; p < parts; ++p) f(p);
      return;
    }
    const int helpers = std::min(parts, threads()) - 1;
    if (helpers <= 0) {
      for (int p = 0; p < parts; ++p) f(p);
      return;
    }
    start_workers(helpers);
    Job job{&f, [](const void* fn, int part) { (*static_cast<const F*>(fn))(part); }, parts};
    job.next.store(1, std::memory_order_relaxed);
    {
      std::lock_guard<std::mutex> lock(mutex_);
      job_ = &job;
      pending_.store(int(workers_.size()), std::memory_order_relaxed);
      generation_.fetch_add(1, std::memory_order_release);
    }
    wake_.notify_all();
    work(job);  // the caller takes parts too; part 0 is always its own
    // The workers usually finish just after the caller: spin a
    // little before sleeping, so a chain of products (an MLP's layers) does
    // not pay a sleep and a wake-up per layer.
    spin_while([&] { return pending_.load(std::memory_order_acquire) != 0; });
    if (pending_.load(std::memory_order_acquire) != 0) {
      std::unique_lock<std::mutex> lock(mutex_);
      done_.wait(lock, [&] { return pending_.load(std::memory_order_acquire) == 0; });
    }
    job_ = nullptr;
  }

  ~ThreadPool() { stop_workers(); }

 private:
  struct Job {
    const void* fn;
    void (*call)(const void*, int);
    int parts;
    std::atomic<int> next{0};
  };

  ThreadPool() : threads_(initial_threads()) {}

  static int initial_threads() {
    if (const char* env = std::getenv("GEA_NUM_THREADS")) {
      char* end = nullptr;
      const long n = std::strtol(env, &end, 10);
      if (end != env && *end == '\0' && n >= 1 && n <= 4096) return int(n);
      fail<value_error>("gea: GEA_NUM_THREADS must be a whole number in [1, 4096], got '", env, "'");
    }
    return available_cpus();
  }

  // A child of fork() has none of its parent's workers: it runs every part
  // itself rather than wait for threads that do not exist.
  bool forked() const {
#if defined(__unix__)
    return !workers_.empty() && ::getpid() != owner_pid_;
#else
    return false;
#endif
  }

  // The program's pool spins 2^14 pause instructions (a fixed count, so its
  // timing is what it always was); an owned pool spins for its set time,
  // reading the clock every 64 pauses.
  static constexpr int spin_rounds = 1 << 14;
  template <class Busy>
  void spin_while(const Busy& busy) const {
    if (!spin_) {
      for (int i = 0; i < spin_rounds && busy(); ++i) pause();
      return;
    }
    if (spin_->count() <= 0) return;
    const auto until = std::chrono::steady_clock::now() + *spin_;
    while (busy()) {
      for (int i = 0; i < 64; ++i) pause();
      if (std::chrono::steady_clock::now() >= until) return;
    }
  }
  static void pause() {
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#else
    std::this_thread::yield();
#endif
  }

  static ThreadPool*& scoped() {
    thread_local ThreadPool* pool = nullptr;
    return pool;
  }

  static bool& in_worker() {
    thread_local bool flag = false;
    return flag;
  }

  void work(Job& job) {
    // Part 0 first, in the caller; the rest go to whoever is free.
    if (!in_worker()) job.call(job.fn, 0);
    for (int p; (p = job.next.fetch_add(1, std::memory_order_relaxed)) < job.parts;) job.call(job.fn, p);
  }

  void start_workers(int helpers) {
    if (int(workers_.size()) >= helpers) return;
    stop_workers();
    stopping_ = false;
#if defined(__unix__)
    // Before any worker starts, so that a failure below joins the workers
    // already started (stop_workers() lets go of them only in a fork child).
    owner_pid_ = ::getpid();
#endif
    // No job runs now (the caller holds run_mutex_), so generation_ is still:
    // a worker that starts late still sees the next job as new.
    const unsigned long seen = generation_.load(std::memory_order_relaxed);
    try {
      for (int i = 0; i < helpers; ++i) {
        workers_.emplace_back([this, seen] { worker_loop(seen); });  // std::system_error when no thread starts
        if (std::size_t(i) < cpus_.size() && !pin(workers_.back(), cpus_[std::size_t(i)]))
          fail<error>("gea::InferenceExecutor: could not pin a worker to CPU ", cpus_[std::size_t(i)]);
      }
    } catch (...) {
      stop_workers();  // joins those started: none is left running on a pool about to go
      throw;
    }
  }

  static bool pin(std::thread& t, int cpu) {
#if defined(__linux__)
    cpu_set_t set;
    CPU_ZERO(&set);
    CPU_SET(cpu, &set);
    return pthread_setaffinity_np(t.native_handle(), sizeof set, &set) == 0;
#else
    (void)t;
    (void)cpu;
    return false;
#endif
  }

  void stop_workers() {
#if defined(__unix__)
    if (!workers_.empty() && ::getpid() != owner_pid_) {
      // In a child of fork() the threads are not there to join: their
      // handles are let go instead.
      for (auto& t : workers_) t.detach();
      workers_.clear();
      return;
    }
#endif
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stopping_ = true;
      generation_.fetch_add(1, std::memory_order_release);  // ends a worker's spin too
    }
    wake_.notify_all();
    for (auto& t : workers_) t.join();
    workers_.clear();
  }

  void worker_loop(unsigned long seen) {
    in_worker() = true;
    for (;;) {
      // Spin for the next job for a while (the program's pool: about a third
      // of a millisecond) before sleeping on the condition variable.
      spin_while([&] { return generation_.load(std::memory_order_acquire) == seen; });
      Job* job = nullptr;
      {
        std::unique_lock<std::mutex> lock(mutex_);
        wake_.wait(lock, [&] { return stopping_ || generation_.load(std::memory_order_relaxed) != seen; });
        if (stopping_) return;
        seen = generation_.load(std::memory_order_relaxed);
        job = job_;
      }
      work(*job);
      if (pending_.fetch_sub(1, std::memory_order_acq_rel) == 1) {
        std::lock_guard<std::mutex> lock(mutex_);  // orders the notify after the caller's check
        done_.notify_one();
      }
    }
  }

  std::atomic<int> threads_;
  std::mutex run_mutex_;  // held by the one caller whose job the pool runs
  std::mutex mutex_;      // guards the fields below
  std::condition_variable wake_, done_;
  Job* job_ = nullptr;
  std::atomic<unsigned long> generation_{0};  // written under mutex_, read by spinning workers too
  std::atomic<int> pending_{0};               // workers still in the current job
  bool stopping_ = false;
  std::vector<std::thread> workers_;
  std::optional<std::chrono::nanoseconds> spin_;  // unset: the program pool's spin_rounds
  std::vector<int> cpus_;                         // worker i runs on cpus_[i] (empty: anywhere)
#if defined(__unix__)
  pid_t owner_pid_ = 0;
#endif
};

/// A range [0, size) cut into `parts` slices for the pool, each starting on a
/// multiple of `grain` entries, so that a kernel working `grain` entries at a
/// time runs the same path on every slice as on the uncut range.
struct Slices {
  std::ptrdiff_t size = 0, grain = 1;
  int parts = 1;

  std::ptrdiff_t begin(int part) const {
    const std::ptrdiff_t grains = (size + grain - 1) / grain;
    return std::min(size, grains * part / parts * grain);
  }
  std::ptrdiff_t end(int part) const { return begin(part + 1); }
};

/// How to cut `size` entries that hold `work` units of work: one slice per
/// `min_work_per_part` units (below that, the hand-off to a worker costs more
/// than it saves), at most one per `grain` entries, per thread of the pool
/// and `max_parts`; a single slice under two slices' worth of work.
inline Slices slice_work(std::ptrdiff_t size, std::ptrdiff_t grain, double work, double min_work_per_part,
                         int max_parts = std::numeric_limits<int>::max()) {
  Slices s{size, grain, 1};
  const int threads = ThreadPool::current().threads();
  if (threads > 1 && work >= 2 * min_work_per_part) {
    const double by_work = work / min_work_per_part, by_size = double((size + grain - 1) / grain);
    s.parts = int(std::max(1.0, std::min({double(threads), double(max_parts), by_work, by_size})));
  }
  return s;
}

}  // namespace detail
}  // namespace gea
