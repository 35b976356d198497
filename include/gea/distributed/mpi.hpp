// gea/distributed/mpi.hpp: MpiCommunicator, gea's Communicator (gea/distributed/communicator.hpp) over
// MPI, for data-parallel training across processes and hosts launched with
// mpirun. Link gea::mpi (defined when CMake finds MPI); no other gea header
// includes this one.
//
// A data-parallel run ends instead of hanging (gea's choices, docs/distributed.md):
//  - MPI calls return their errors (MPI_ERRORS_RETURN on a duplicate of the
//    communicator) and they become gea::io_error with MPI's error string.
//  - A killed rank: Open MPI's mpirun ends the whole job.
//  - A rank that throws: abort() ends the job; so does the destructor when an
//    exception unwinds past the communicator, or after any collective failed,
//    instead of MPI_Finalize, which would wait for the others forever.
//  - Ranks out of step: with check_calls (the default) every collective
//    first agrees on its kind, count, root and a 64-bit hash of its tag
//    across the ranks, so ranks that make different calls (even of the same
//    kind and size) get an error naming every rank's call instead of a
//    collective that sums unrelated buffers.
//  - A rank that leaves normally (a caught error, `return 1` in main) while
//    the others wait in a collective: the destructor's last agreement, of
//    kind "finalize", meets theirs, so they get a logic_error naming the rank
//    that left, and the leaving rank ends the job with MPI_Abort. Ranks that
//    all reach their destructors agree and finalise. A rank that never comes
//    back (stuck in computation) is bounded by
//    MpiOptions::finalize_timeout_seconds on the leaving side.
//  - A rank stuck while the others wait in a collective: with
//    MpiOptions::timeout_seconds, each collective gives up after that long
//    with an io_error.
//
// Threads: MPI is initialised at MPI_THREAD_FUNNELED (only the thread that
// initialised MPI calls it; gea's worker threads never do), and an MPI the
// caller initialised must provide at least that, unless gea runs one thread
// per rank (gea/threads.hpp).
#pragma once

// Open MPI's and MPICH's mpi.h otherwise pull in the deprecated C++ bindings,
// which need their own library; gea uses the C API only.
#ifndef OMPI_SKIP_MPICXX
#define OMPI_SKIP_MPICXX 1
#endif
#ifndef MPICH_SKIP_MPICXX
#define MPICH_SKIP_MPICXX 1
#endif
#include <mpi.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <exception>
#include <mutex>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include "gea/distributed/communicator.hpp"
#include "gea/error.hpp"
#include "gea/threads.hpp"

namespace gea {

struct MpiOptions {
  /// Each collective gives up with an io_error after this many seconds
  /// (non-blocking MPI calls polled until then); 0 waits as long as MPI does.
  double timeout_seconds = 0.0;
  /// Before each collective, one all-reduce of 10 integers checks that every
  /// rank makes the same call (kind, count, root, hash of the tag).
  bool check_calls = true;
  /// How long the destructor waits for the other ranks to reach theirs (or a
  /// collective, which tells it that they are still training) before it ends
  /// the job with MPI_Abort; 0 waits as long as MPI does. It bounds the one
  /// wait the call check cannot see: a rank that left while another computes
  /// and never arrives. A rank that legitimately works on alone at the end (a
  /// long evaluation or save on rank 0) needs it larger than that work
  /// (gea's choice of default: 10 minutes).
  double finalize_timeout_seconds = 600.0;

  /// Throws value_error `gea::MpiOptions::validate(): <field> must be <rule>, got <value>`.
  void validate() const {
    static constexpr const char* where = "gea::MpiOptions::validate()";
    if (!(timeout_seconds >= 0.0) || !std::isfinite(timeout_seconds))
      detail::fail<value_error>(where, ": timeout_seconds must be finite and >= 0, got ", timeout_seconds);
    if (!(finalize_timeout_seconds >= 0.0) || !std::isfinite(finalize_timeout_seconds))
      detail::fail<value_error>(where, ": finalize_timeout_seconds must be finite and >= 0, got ",
                                finalize_timeout_seconds);
  }
};

class MpiCommunicator final : public Communicator {
 public:
  /// Initialises MPI if it is not yet, at MPI_THREAD_FUNNELED (and then
  /// finalises it in the destructor), on a duplicate of MPI_COMM_WORLD.
  explicit MpiCommunicator(MpiOptions options = {}) : MpiCommunicator(nullptr, nullptr, options) {}
  MpiCommunicator(int* argc, char*** argv, MpiOptions options = {}) : options_(options) {
    static constexpr const char* where = "gea::MpiCommunicator::MpiCommunicator()";
    options_.validate();
    int initialized = 0, finalized = 0;
    MPI_Initialized(&initialized);
    MPI_Finalized(&finalized);
    if (finalized) detail::fail<logic_error>(where, ": MPI was already finalised");
    if (!initialized) {
      int provided = MPI_THREAD_SINGLE;
      const int rc = MPI_Init_thread(argc, argv, MPI_THREAD_FUNNELED, &provided);
      if (rc != MPI_SUCCESS) detail::fail<io_error>(where, ": MPI_Init_thread failed: ", error_string(rc));
      owns_mpi_ = true;
    }
    try {
      check_thread_level(where);
    } catch (...) {
      if (owns_mpi_) MPI_Finalize();  // every rank refuses alike: none waits for another
      throw;
    }
    attach(MPI_COMM_WORLD, where);
  }
  /// Attaches to `comm` of an MPI the caller initialised (and finalises); it
  /// must provide MPI_THREAD_FUNNELED or more unless gea runs one thread.
  explicit MpiCommunicator(MPI_Comm comm, MpiOptions options = {}) : options_(options) {
    static constexpr const char* where = "gea::MpiCommunicator::MpiCommunicator(MPI_Comm)";
    options_.validate();
    int initialized = 0, finalized = 0;
    MPI_Initialized(&initialized);
    MPI_Finalized(&finalized);
    if (!initialized || finalized)
      detail::fail<logic_error>(where, ": MPI is not initialised (or already finalised)");
    check_thread_level(where);
    attach(comm, where);
  }

  /// Agrees with the other ranks that every one is leaving (the "finalize"
  /// call, see the header), frees the duplicate and finalises MPI if this
  /// object initialised it. Ends the job with MPI_Abort instead when an
  /// exception is unwinding through here, a collective failed, another rank
  /// is still making collectives, or no rank answers within
  /// MpiOptions::finalize_timeout_seconds.
  ~MpiCommunicator() override {
    if (failed_ || std::uncaught_exceptions() > uncaught_at_start_)
      abort(1, failed_ ? "a collective failed" : "an exception left the MpiCommunicator's scope");
    if (size_ > 1) {
      try {
        agree_to_finalize();
      } catch (const std::exception& e) {
        abort(1, e.what());
      }
    }
    if (finalize_comm_ != MPI_COMM_NULL) MPI_Comm_free(&finalize_comm_);
    MPI_Comm_free(&comm_);
    if (owns_mpi_) MPI_Finalize();
  }

  int rank() const override { return rank_; }
  int size() const override { return size_; }
  const MpiOptions& options() const { return options_; }
  /// The duplicate communicator, for calls of the caller's own (which the
  /// call check does not see).
  MPI_Comm comm() const { return comm_; }
  /// Whether a collective failed (the destructor then aborts).
  bool failed() const { return failed_; }

 protected:
  void do_all_reduce_sum(float* data, std::size_t count, std::string_view tag) override {
    reduce(data, count, MPI_FLOAT, sizeof(float), kReduceFloat, tag);
  }
  void do_all_reduce_sum(double* data, std::size_t count, std::string_view tag) override {
    reduce(data, count, MPI_DOUBLE, sizeof(double), kReduceDouble, tag);
  }
  void do_broadcast(float* data, std::size_t count, int root, std::string_view tag) override {
    bcast(data, count, MPI_FLOAT, sizeof(float), root, kBroadcastFloat, tag);
  }
  void do_broadcast(double* data, std::size_t count, int root, std::string_view tag) override {
    bcast(data, count, MPI_DOUBLE, sizeof(double), root, kBroadcastDouble, tag);
  }
  void do_broadcast_bytes(void* data, std::size_t bytes, int root, std::string_view tag) override {
    bcast(data, bytes, MPI_BYTE, 1, root, kBroadcastBytes, tag);
  }
  void do_barrier(std::string_view tag) override {
    const char* what = kind_name(kBarrier);
    agree(kBarrier, 0, -1, tag);
    run([&] { return MPI_Barrier(comm_); }, [&](MPI_Request* r) { return MPI_Ibarrier(comm_, r); }, what);
  }
  [[noreturn]] void do_abort(int code) override {
    MPI_Abort(comm_, code);
    std::_Exit(code);  // MPI_Abort does not return; this keeps the promise if it did
  }

 private:
  enum Kind : std::int64_t {
    kReduceFloat = 1,
    kReduceDouble,
    kBroadcastFloat,
    kBroadcastDouble,
    kBroadcastBytes,
    kBarrier,
    kFinalize
  };
  static const char* kind_name(std::int64_t k) {
    switch (k) {
      case kReduceFloat: return "all_reduce_sum(float)";
      case kReduceDouble: return "all_reduce_sum(double)";
      case kBroadcastFloat: return "broadcast(float)";
      case kBroadcastDouble: return "broadcast(double)";
      case kBroadcastBytes: return "broadcast_bytes()";
      case kBarrier: return "barrier()";
      case kFinalize: return "~MpiCommunicator()";
      default: return "?";
    }
  }
  // MPI counts are ints: larger buffers go in pieces of this many elements.
  static constexpr std::size_t kMaxPiece = std::size_t(1) << 30;
  // The part of a tag that an error message quotes (the hash covers all of it).
  static constexpr std::size_t kTagBytes = 64;

  // One rank's side of a collective, as the call check gathers it when the
  // ranks disagree.
  struct Call {
    std::int64_t kind, count, root, tag_length;
    char tag[kTagBytes];
  };

  void check_thread_level(const char* where) const {
    int provided = MPI_THREAD_SINGLE;
    MPI_Query_thread(&provided);
    if (provided >= MPI_THREAD_FUNNELED || num_threads() == 1) return;
    detail::fail<logic_error>(where, ": MPI provides ", thread_level_name(provided),
                              ", below the MPI_THREAD_FUNNELED gea needs with ", num_threads(),
                              " threads per rank (its worker threads never call MPI, but run beside it); "
                              "initialise MPI with MPI_Init_thread(&argc, &argv, MPI_THREAD_FUNNELED, &provided), "
                              "or run one thread per rank: gea::set_num_threads(1) or GEA_NUM_THREADS=1");
  }
  static const char* thread_level_name(int level) {
    if (level == MPI_THREAD_SINGLE) return "MPI_THREAD_SINGLE";
    if (level == MPI_THREAD_FUNNELED) return "MPI_THREAD_FUNNELED";
    if (level == MPI_THREAD_SERIALIZED) return "MPI_THREAD_SERIALIZED";
    if (level == MPI_THREAD_MULTIPLE) return "MPI_THREAD_MULTIPLE";
    return "an unknown thread level";
  }

  void attach(MPI_Comm comm, const char* where) {
    uncaught_at_start_ = std::uncaught_exceptions();
    int rc = MPI_Comm_dup(comm, &comm_);
    if (rc != MPI_SUCCESS) detail::fail<io_error>(where, ": MPI_Comm_dup failed: ", error_string(rc));
    MPI_Comm_set_errhandler(comm_, MPI_ERRORS_RETURN);
    MPI_Comm_rank(comm_, &rank_);
    MPI_Comm_size(comm_, &size_);
    // Without the call check, the destructor cannot meet the others'
    // collectives on comm_ (a barrier there could match a reduction): it
    // waits on a communicator of its own, which only destructors use.
    if (!options_.check_calls && size_ > 1) {
      rc = MPI_Comm_dup(comm, &finalize_comm_);
      if (rc != MPI_SUCCESS) detail::fail<io_error>(where, ": MPI_Comm_dup failed: ", error_string(rc));
      MPI_Comm_set_errhandler(finalize_comm_, MPI_ERRORS_RETURN);
    }
  }

  static std::string error_string(int rc) {
    char text[MPI_MAX_ERROR_STRING];
    int len = 0;
    if (MPI_Error_string(rc, text, &len) != MPI_SUCCESS) return "MPI error " + std::to_string(rc);
    return std::string(text, std::size_t(len)) + " (MPI error " + std::to_string(rc) + ")";
  }

  std::string where(const char* what) const {
    return detail::cat("gea::MpiCommunicator::", what, " on rank ", rank_, " of ", size_);
  }

  void require_usable(const char* what) const {
    if (failed_)
      detail::fail<logic_error>(where(what), ": an earlier collective failed; the communicator cannot be used again");
  }

  void call(int rc, const char* what) {
    if (rc == MPI_SUCCESS) return;
    failed_ = true;
    detail::fail<io_error>(where(what), ": ", error_string(rc));
  }

  // Runs a collective: the blocking call without a timeout (MPI's tuned
  // algorithms), else the non-blocking one polled until `timeout` (the
  // options' unless given). Every rank makes the same choice (MpiOptions
  // must be the same on every rank), which matters: a blocking collective
  // never matches a non-blocking one.
  template <class Blocking, class Start>
  void run(Blocking blocking, Start start, const char* what, double timeout = -1, bool patient = false) {
    if (options_.timeout_seconds <= 0.0) {
      call(blocking(), what);
      return;
    }
    poll(start, what, timeout < 0 ? options_.timeout_seconds : timeout, patient);
  }

  // Runs a collective in its non-blocking form, polled until done or
  // `timeout` seconds (0: no limit).
  template <class Start>
  void poll(Start start, const char* what, double timeout, bool patient = false) {
    MPI_Request request;
    call(start(&request), what);
    wait(request, what, timeout, patient);
  }

  // Polls `request` until done or `timeout` seconds (0: no limit). The first
  // 10 ms spin on MPI_Test alone, as MPI's blocking calls do (MPI's progress
  // happens inside MPI_Test, and yielding on a busy machine can cost a whole
  // time slice per poll); later polls yield, or, in a patient wait (the
  // destructor's, which may last minutes while another rank computes), sleep
  // a millisecond so as not to take that rank's core.
  void wait(MPI_Request& request, const char* what, double timeout, bool patient) {
    const auto start = std::chrono::steady_clock::now();
    const auto deadline = start + std::chrono::duration<double>(timeout);
    for (;;) {
      int done = 0;
      call(MPI_Test(&request, &done, MPI_STATUS_IGNORE), what);
      if (done) return;
      const auto now = std::chrono::steady_clock::now();
      if (timeout > 0.0 && now > deadline) {
        failed_ = true;  // the request stays pending: the destructor aborts rather than finalises
        if (patient) detail::fail<io_error>(where(what), ": ", finalize_timeout_text(timeout));
        detail::fail<io_error>(where(what), ": no answer from the other ranks within ", timeout,
                               " s (a rank failed, is stuck, or makes other calls)");
      }
      if (now - start < std::chrono::milliseconds(10)) continue;
      if (patient)
        std::this_thread::sleep_for(std::chrono::milliseconds(1));
      else
        std::this_thread::yield();
    }
  }

  // Every rank states kind, count, root and its tag's hash (two 32-bit
  // halves, so that negating them is exact); the max of each and of its
  // negation give the range across ranks, equal only if all agree.
  void agree(Kind kind, std::size_t count, int root, std::string_view tag, double timeout = -1,
             bool patient = false) {
    const char* what = kind_name(kind);
    require_usable(what);
    if (!options_.check_calls) return;
    const std::uint64_t hash = detail::fnv1a64(tag);
    const std::int64_t mine[5] = {kind, std::int64_t(count), root, std::int64_t(hash >> 32),
                                  std::int64_t(hash & 0xffffffffu)};
    std::int64_t range[10];
    for (int i = 0; i < 5; ++i) range[2 * i] = mine[i], range[2 * i + 1] = -mine[i];
    run([&] { return MPI_Allreduce(MPI_IN_PLACE, range, 10, MPI_INT64_T, MPI_MAX, comm_); },
        [&](MPI_Request* r) { return MPI_Iallreduce(MPI_IN_PLACE, range, 10, MPI_INT64_T, MPI_MAX, comm_, r); },
        what, timeout, patient);
    const auto same = [&](int i) { return range[2 * i] == -range[2 * i + 1]; };
    if (same(0) && same(1) && same(2) && same(3) && same(4)) return;
    failed_ = true;
    // Every rank saw the same ranges, so every rank is here: gather the calls.
    Call call_here{kind, std::int64_t(count), root, std::int64_t(tag.size()), {}};
    if (!tag.empty()) std::memcpy(call_here.tag, tag.data(), std::min(tag.size(), kTagBytes));
    std::vector<Call> calls(static_cast<std::size_t>(size_));
    const int bytes = int(sizeof(Call));
    run([&] { return MPI_Allgather(&call_here, bytes, MPI_BYTE, calls.data(), bytes, MPI_BYTE, comm_); },
        [&](MPI_Request* r) {
          return MPI_Iallgather(&call_here, bytes, MPI_BYTE, calls.data(), bytes, MPI_BYTE, comm_, r);
        },
        what, timeout, patient);
    const std::string text = where(what) + ": the ranks make different calls: " + describe(calls);
    const bool left = std::any_of(calls.begin(), calls.end(), [](const Call& c) { return c.kind == kFinalize; });
    if (left)
      detail::fail<logic_error>(text, " (a rank that stops early, e.g. after catching an error, ends the job)");
    if (!same(0) || !same(3) || !same(4))
      detail::fail<logic_error>(text, " (every rank must make the same collectives, with the same tags, in the same order)");
    if (!same(1)) detail::fail<shape_error>(text, " (every rank must pass the same count)");
    detail::fail<value_error>(text, " (every rank must name the same root)");
  }

  // "rank 0 reduces 'policy.gradients' (all_reduce_sum(float), 1000
  // elements), rank 1 left (destroyed its MpiCommunicator)": ranks with the
  // same call are listed together.
  static std::string describe(const std::vector<Call>& calls) {
    const auto equal = [](const Call& a, const Call& b) {
      return a.kind == b.kind && a.count == b.count && a.root == b.root && a.tag_length == b.tag_length &&
             std::memcmp(a.tag, b.tag, kTagBytes) == 0;
    };
    std::string out;
    std::vector<bool> told(calls.size(), false);
    for (std::size_t r = 0; r < calls.size(); ++r) {
      if (told[r]) continue;
      std::vector<std::size_t> ranks;
      for (std::size_t q = r; q < calls.size(); ++q)
        if (!told[q] && equal(calls[q], calls[r])) ranks.push_back(q), told[q] = true;
      if (!out.empty()) out += ", ";
      out += ranks.size() == 1 ? "rank " : "ranks ";
      for (std::size_t i = 0; i < ranks.size(); ++i) out += (i ? ", " : "") + std::to_string(ranks[i]);
      out += ranks.size() == 1 ? " " : " each ";
      out += describe(calls[r], ranks.size() == 1);
    }
    return out;
  }
  static std::string describe(const Call& c, bool one) {
    const std::size_t shown = std::min<std::size_t>(std::size_t(c.tag_length), kTagBytes);
    const std::string tag = c.tag_length == 0 ? std::string("an untagged buffer")
                                              : "'" + std::string(c.tag, shown) +
                                                    (std::size_t(c.tag_length) > kTagBytes ? "...'" : "'");
    const std::string kind = kind_name(c.kind);
    switch (c.kind) {
      case kReduceFloat:
      case kReduceDouble:
        return detail::cat(one ? "reduces " : "reduce ", tag, " (", kind, ", ", c.count, " elements)");
      case kBroadcastFloat:
      case kBroadcastDouble:
      case kBroadcastBytes:
        return detail::cat(one ? "broadcasts " : "broadcast ", tag, " from rank ", c.root, " (", kind, ", ", c.count,
                           c.kind == kBroadcastBytes ? " bytes)" : " elements)");
      case kBarrier:
        return detail::cat(one ? "waits" : "wait", " at barrier ", c.tag_length == 0 ? std::string("(untagged)") : tag);
      case kFinalize:
        return "left (destroyed its MpiCommunicator)";
      default:
        return detail::cat("makes call kind ", c.kind);
    }
  }

  // The destructor's last collective. With the call check it is one more
  // agreement, which matches the other ranks' destructors or fails against
  // their next collective; without, a barrier on a communicator that only
  // destructors use. Either is bounded by the finalize timeout: a polled
  // wait, or, where the agreements block (no timeout_seconds), a watchdog
  // thread that ends this process (which makes mpirun end the job) without
  // an MPI call of its own, as MPI_THREAD_FUNNELED requires.
  void agree_to_finalize() {
    const double timeout = options_.finalize_timeout_seconds;
    const char* what = kind_name(kFinalize);
    if (!options_.check_calls) {
      poll([&](MPI_Request* r) { return MPI_Ibarrier(finalize_comm_, r); }, what, timeout, true);
      return;
    }
    if (options_.timeout_seconds > 0.0 || timeout <= 0.0) {
      agree(kFinalize, 0, -1, {}, timeout, true);
      return;
    }
    std::mutex mutex;
    std::condition_variable agreed;
    bool done = false;
    const std::string message = detail::cat("gea: rank ", rank_, " of ", size_, " aborts the job: ", where(what),
                                            ": ", finalize_timeout_text(timeout), "\n");
    std::thread watchdog([&] {
      std::unique_lock<std::mutex> lock(mutex);
      if (agreed.wait_for(lock, std::chrono::duration<double>(timeout), [&] { return done; })) return;
      std::fputs(message.c_str(), stderr);
      std::fflush(stderr);
      std::_Exit(1);
    });
    const auto stop = [&] {
      {
        std::lock_guard<std::mutex> lock(mutex);
        done = true;
      }
      agreed.notify_one();
      watchdog.join();
    };
    try {
      agree(kFinalize, 0, -1, {});
    } catch (...) {
      stop();
      throw;
    }
    stop();
  }

  static std::string finalize_timeout_text(double timeout) {
    return detail::cat("the other ranks did not reach their MpiCommunicator's end within ", timeout,
                       " s (MpiOptions::finalize_timeout_seconds: a rank is stuck, works on alone for longer, or "
                       "waits in a collective this rank left; raise it, or 0 waits as long as MPI does)");
  }

  void reduce(void* data, std::size_t count, MPI_Datatype type, std::size_t width, Kind kind, std::string_view tag) {
    const char* what = kind_name(kind);
    agree(kind, count, -1, tag);
    for (std::size_t at = 0; at < count; at += kMaxPiece) {
      const int n = int(std::min(kMaxPiece, count - at));
      void* piece = static_cast<char*>(data) + at * width;
      run([&] { return MPI_Allreduce(MPI_IN_PLACE, piece, n, type, MPI_SUM, comm_); },
          [&](MPI_Request* r) { return MPI_Iallreduce(MPI_IN_PLACE, piece, n, type, MPI_SUM, comm_, r); }, what);
    }
  }

  void bcast(void* data, std::size_t count, MPI_Datatype type, std::size_t width, int root, Kind kind,
             std::string_view tag) {
    const char* what = kind_name(kind);
    agree(kind, count, root, tag);
    for (std::size_t at = 0; at < count; at += kMaxPiece) {
      const int n = int(std::min(kMaxPiece, count - at));
      void* piece = static_cast<char*>(data) + at * width;
      run([&] { return MPI_Bcast(piece, n, type, root, comm_); },
          [&](MPI_Request* r) { return MPI_Ibcast(piece, n, type, root, comm_, r); }, what);
    }
  }

  MpiOptions options_;
  MPI_Comm comm_ = MPI_COMM_NULL;
  MPI_Comm finalize_comm_ = MPI_COMM_NULL;
  int rank_ = 0, size_ = 1;
  bool owns_mpi_ = false, failed_ = false;
  int uncaught_at_start_ = 0;
};

}  // namespace gea
