// gea/distributed/mpi.hpp: MpiCommunicator, gea's Communicator (gea/distributed/communicator.hpp) over
// MPI, for data-parallel training across processes and hosts launched with
// mpirun. Link gea::mpi (defined when CMake finds MPI); no other gea header
// includes this one.
//
// Failures end the job instead of hanging it (gea's choices):
//  - MPI calls return their errors (MPI_ERRORS_RETURN on a duplicate of the
//    communicator) and they become gea::io_error with MPI's error string.
//  - A killed rank: Open MPI's mpirun ends the whole job.
//  - A rank that throws: abort() ends the job; so does the destructor when an
//    exception unwinds past the communicator, or after any collective failed,
//    instead of MPI_Finalize, which would wait for the others forever.
//  - A rank that stops calling (stuck, or out of step): with
//    MpiOptions::timeout_seconds, each collective gives up after that long
//    with an io_error. With check_calls (the default) every collective first
//    agrees on its kind, count, root and sequence number across the ranks, so
//    ranks out of step get a logic_error or shape_error instead of a
//    collective that matches the wrong call.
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
#include <climits>
#include <cstddef>
#include <cstdint>
#include <exception>
#include <string>
#include <string_view>
#include <thread>

#include "gea/distributed/communicator.hpp"
#include "gea/error.hpp"

namespace gea {

struct MpiOptions {
  /// Each collective gives up with an io_error after this many seconds
  /// (non-blocking MPI calls polled until then); 0 waits as long as MPI does.
  double timeout_seconds = 0.0;
  /// Before each collective, one all-reduce of 8 integers checks that every
  /// rank makes the same call (kind, count, root, sequence number).
  bool check_calls = true;
};

class MpiCommunicator final : public Communicator {
 public:
  /// Initialises MPI if it is not yet (and then finalises it in the
  /// destructor), on a duplicate of MPI_COMM_WORLD.
  explicit MpiCommunicator(MpiOptions options = {}) : MpiCommunicator(nullptr, nullptr, options) {}
  MpiCommunicator(int* argc, char*** argv, MpiOptions options = {}) : options_(options) {
    static constexpr const char* where = "gea::MpiCommunicator::MpiCommunicator()";
    check_options(where);
    int initialized = 0, finalized = 0;
    MPI_Initialized(&initialized);
    MPI_Finalized(&finalized);
    if (finalized) detail::fail<logic_error>(where, ": MPI was already finalised");
    if (!initialized) {
      const int rc = MPI_Init(argc, argv);
      if (rc != MPI_SUCCESS) detail::fail<io_error>(where, ": MPI_Init failed: ", error_string(rc));
      owns_mpi_ = true;
    }
    attach(MPI_COMM_WORLD, where);
  }
  /// Attaches to `comm` of an MPI the caller initialised (and finalises).
  explicit MpiCommunicator(MPI_Comm comm, MpiOptions options = {}) : options_(options) {
    static constexpr const char* where = "gea::MpiCommunicator::MpiCommunicator(MPI_Comm)";
    check_options(where);
    int initialized = 0, finalized = 0;
    MPI_Initialized(&initialized);
    MPI_Finalized(&finalized);
    if (!initialized || finalized)
      detail::fail<logic_error>(where, ": MPI is not initialised (or already finalised)");
    attach(comm, where);
  }

  /// Frees the duplicate and finalises MPI if this object initialised it; but
  /// aborts the job when an exception is unwinding through here or a
  /// collective failed, since the other ranks could be waiting in one.
  ~MpiCommunicator() override {
    if (failed_ || std::uncaught_exceptions() > uncaught_at_start_) {
      std::fprintf(stderr, "gea: rank %d of %d aborts the job: %s\n", rank_, size_,
                   failed_ ? "a collective failed" : "an exception left the MpiCommunicator's scope");
      std::fflush(stderr);
      MPI_Abort(comm_, 1);
    }
    MPI_Comm_free(&comm_);
    if (owns_mpi_) MPI_Finalize();
  }

  int rank() const override { return rank_; }
  int size() const override { return size_; }
  const MpiOptions& options() const { return options_; }
  /// The duplicate communicator, for calls of the caller's own.
  MPI_Comm comm() const { return comm_; }
  /// Whether a collective failed (the destructor then aborts).
  bool failed() const { return failed_; }

 protected:
  void do_all_reduce_sum(float* data, std::size_t count, std::string_view) override {
    reduce(data, count, MPI_FLOAT, sizeof(float), kReduceFloat, "all_reduce_sum(float)");
  }
  void do_all_reduce_sum(double* data, std::size_t count, std::string_view) override {
    reduce(data, count, MPI_DOUBLE, sizeof(double), kReduceDouble, "all_reduce_sum(double)");
  }
  void do_broadcast(float* data, std::size_t count, int root, std::string_view) override {
    bcast(data, count, MPI_FLOAT, sizeof(float), root, kBroadcastFloat, "broadcast(float)");
  }
  void do_broadcast(double* data, std::size_t count, int root, std::string_view) override {
    bcast(data, count, MPI_DOUBLE, sizeof(double), root, kBroadcastDouble, "broadcast(double)");
  }
  void do_broadcast_bytes(void* data, std::size_t bytes, int root, std::string_view) override {
    bcast(data, bytes, MPI_BYTE, 1, root, kBroadcastBytes, "broadcast_bytes()");
  }
  void do_barrier(std::string_view) override {
    static constexpr const char* what = "barrier()";
    agree(kBarrier, 0, -1, what);
    run([&] { return MPI_Barrier(comm_); }, [&](MPI_Request* r) { return MPI_Ibarrier(comm_, r); }, what);
  }
  [[noreturn]] void do_abort(int code) override {
    MPI_Abort(comm_, code);
    std::_Exit(code);  // MPI_Abort does not return; this keeps the promise if it did
  }

 private:
  enum Kind : std::int64_t { kReduceFloat = 1, kReduceDouble, kBroadcastFloat, kBroadcastDouble, kBroadcastBytes, kBarrier };
  static const char* kind_name(std::int64_t k) {
    switch (k) {
      case kReduceFloat: return "all_reduce_sum(float)";
      case kReduceDouble: return "all_reduce_sum(double)";
      case kBroadcastFloat: return "broadcast(float)";
      case kBroadcastDouble: return "broadcast(double)";
      case kBroadcastBytes: return "broadcast_bytes()";
      case kBarrier: return "barrier()";
      default: return "?";
    }
  }
  // MPI counts are ints: larger buffers go in pieces of this many elements.
  static constexpr std::size_t kMaxPiece = std::size_t(1) << 30;

  void check_options(const char* where) const {
    if (!(options_.timeout_seconds >= 0.0))
      detail::fail<value_error>(where, ": timeout_seconds must be >= 0, got ", options_.timeout_seconds);
  }

  void attach(MPI_Comm comm, const char* where) {
    uncaught_at_start_ = std::uncaught_exceptions();
    int rc = MPI_Comm_dup(comm, &comm_);
    if (rc != MPI_SUCCESS) detail::fail<io_error>(where, ": MPI_Comm_dup failed: ", error_string(rc));
    MPI_Comm_set_errhandler(comm_, MPI_ERRORS_RETURN);
    MPI_Comm_rank(comm_, &rank_);
    MPI_Comm_size(comm_, &size_);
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
  // algorithms), else the non-blocking one polled until the deadline.
  template <class Blocking, class Start>
  void run(Blocking blocking, Start start, const char* what) {
    if (options_.timeout_seconds <= 0.0) {
      call(blocking(), what);
      return;
    }
    MPI_Request request;
    call(start(&request), what);
    wait(request, what);
  }

  void wait(MPI_Request& request, const char* what) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(options_.timeout_seconds);
    for (;;) {
      int done = 0;
      call(MPI_Test(&request, &done, MPI_STATUS_IGNORE), what);
      if (done) return;
      if (std::chrono::steady_clock::now() > deadline) {
        failed_ = true;  // the request stays pending: the destructor aborts rather than finalises
        detail::fail<io_error>(where(what), ": no answer from the other ranks within ", options_.timeout_seconds,
                               " s (a rank failed, is stuck, or makes other calls)");
      }
      std::this_thread::yield();
    }
  }

  // Every rank states kind, count, root and its call number; the max of each
  // and of its negation give the range across ranks, equal only if all agree.
  void agree(std::int64_t kind, std::size_t count, int root, const char* what) {
    require_usable(what);
    ++sequence_;
    if (!options_.check_calls) return;
    const std::int64_t mine[4] = {kind, std::int64_t(count), root, sequence_};
    std::int64_t range[8];
    for (int i = 0; i < 4; ++i) range[2 * i] = mine[i], range[2 * i + 1] = -mine[i];
    run([&] { return MPI_Allreduce(MPI_IN_PLACE, range, 8, MPI_INT64_T, MPI_MAX, comm_); },
        [&](MPI_Request* r) { return MPI_Iallreduce(MPI_IN_PLACE, range, 8, MPI_INT64_T, MPI_MAX, comm_, r); }, what);
    const bool same_kind = range[0] == -range[1], same_count = range[2] == -range[3];
    const bool same_root = range[4] == -range[5], same_sequence = range[6] == -range[7];
    if (same_kind && same_count && same_root && same_sequence) return;
    failed_ = true;
    const std::string head = where(what) + ": the ranks make different calls: ";
    if (!same_kind || !same_sequence)
      detail::fail<logic_error>(head, "this is call #", sequence_, " here, calls #", -range[7], " to #", range[6],
                                " across the ranks, of kinds ", kind_name(-range[1]), " to ", kind_name(range[0]),
                                " (every rank must make the same collectives in the same order)");
    if (!same_count)
      detail::fail<shape_error>(head, "this rank passes ", count, " elements, the ranks pass ", -range[3], " to ",
                                range[2], " (every rank must pass the same count)");
    detail::fail<value_error>(head, "this rank names root ", root, ", the ranks name ", -range[5], " to ", range[4]);
  }

  void reduce(void* data, std::size_t count, MPI_Datatype type, std::size_t width, Kind kind, const char* what) {
    agree(kind, count, -1, what);
    for (std::size_t at = 0; at < count; at += kMaxPiece) {
      const int n = int(std::min(kMaxPiece, count - at));
      void* piece = static_cast<char*>(data) + at * width;
      run([&] { return MPI_Allreduce(MPI_IN_PLACE, piece, n, type, MPI_SUM, comm_); },
          [&](MPI_Request* r) { return MPI_Iallreduce(MPI_IN_PLACE, piece, n, type, MPI_SUM, comm_, r); }, what);
    }
  }

  void bcast(void* data, std::size_t count, MPI_Datatype type, std::size_t width, int root, Kind kind,
             const char* what) {
    agree(kind, count, root, what);
    for (std::size_t at = 0; at < count; at += kMaxPiece) {
      const int n = int(std::min(kMaxPiece, count - at));
      void* piece = static_cast<char*>(data) + at * width;
      run([&] { return MPI_Bcast(piece, n, type, root, comm_); },
          [&](MPI_Request* r) { return MPI_Ibcast(piece, n, type, root, comm_, r); }, what);
    }
  }

  MpiOptions options_;
  MPI_Comm comm_ = MPI_COMM_NULL;
  int rank_ = 0, size_ = 1;
  bool owns_mpi_ = false, failed_ = false;
  int uncaught_at_start_ = 0;
  std::int64_t sequence_ = 0;
};

}  // namespace gea
