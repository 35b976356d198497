// gea/distributed/communicator.hpp: the communicator data-parallel training speaks to.
//
// GEA trained its tokenizer on 8 GPUs and ran RL on 64 (docs/paper.md,
// "Action tokenizer", "RL stage"). gea spreads training over processes the
// same way: every rank holds the same parameters, computes gradients on its
// own shard of the batch, and the ranks average them before the optimiser
// step. Communicator is all that training needs for it: rank, size, in-place
// all-reduce of float and double buffers, broadcast from a root, barrier and
// abort. SingleProcess is the one-rank implementation; gea/distributed/mpi.hpp backs the
// interface with MPI, and docs/distributed.md shows NCCL or Gloo behind it.
//
// check_replicas() all-reduces a cheap checksum of the parameters, to catch
// ranks that drifted apart before they train on for hours;
// ranks_differing_from_root() compares digests of what every rank must share
// (a config, a normaliser) at the start. Every collective gea makes passes a
// tag naming what it reduces, and none throws on one rank alone before a
// collective the others enter: such errors travel to every rank through
// agree_across_ranks(). No dependency beyond Eigen/Core.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <algorithm>
#include <exception>
#include <initializer_list>
#include <string>
#include <string_view>
#include <vector>

#include "gea/error.hpp"
#include "gea/matrix.hpp"

namespace gea {

namespace detail {

/// FNV-1a over 64 bits, fed in a fixed order (integers as 8 little-endian
/// bytes, doubles by their bits with -0 as +0, text after its length): the
/// same digest on every platform. gea's fingerprint of collective tags and of
/// configs compared across ranks.
class Fnv1a {
 public:
  Fnv1a& bytes(const void* data, std::size_t n) {
    const auto* p = static_cast<const unsigned char*>(data);
    for (std::size_t i = 0; i < n; ++i) h_ = (h_ ^ p[i]) * 0x100000001b3ull;
    return *this;
  }
  Fnv1a& u64(std::uint64_t v) {
    unsigned char b[8];
    for (int i = 0; i < 8; ++i) b[i] = static_cast<unsigned char>(v >> (8 * i));
    return bytes(b, 8);
  }
  Fnv1a& i64(std::int64_t v) { return u64(static_cast<std::uint64_t>(v)); }
  Fnv1a& f64(double v) {
    if (v == 0) v = 0;
    std::uint64_t b;
    std::memcpy(&b, &v, 8);
    return u64(b);
  }
  Fnv1a& text(std::string_view s) { return u64(s.size()).bytes(s.data(), s.size()); }
  std::uint64_t value() const { return h_; }

 private:
  std::uint64_t h_ = 0xcbf29ce484222325ull;
};

/// The digest of a tag's bytes alone.
inline std::uint64_t fnv1a64(std::string_view s) { return Fnv1a().bytes(s.data(), s.size()).value(); }

}  // namespace detail

/// A group of `size()` processes that run the same program. Every call below
/// is collective: each rank makes the same calls in the same order, with the
/// same counts and root. Buffers are contiguous and reduced or broadcast in
/// place. Implementations override the protected do_*() members; the public
/// members check their arguments first.
class Communicator {
 public:
  Communicator() = default;
  Communicator(const Communicator&) = delete;
  Communicator& operator=(const Communicator&) = delete;
  virtual ~Communicator() = default;

  /// This process's rank in [0, size()).
  virtual int rank() const = 0;
  /// The number of processes.
  virtual int size() const = 0;
  bool is_root() const { return rank() == 0; }

  /// data[i] <- sum over ranks of data[i]. `tag` names what is reduced
  /// ("policy.gradients"): every rank passes the same tag to the same call,
  /// and an implementation that checks calls (MpiCommunicator) refuses ranks
  /// whose tags differ, which a count alone cannot tell apart (two buffers of
  /// the same size). gea's own collectives all pass one.
  void all_reduce_sum(float* data, std::size_t count, std::string_view tag = {}) {
    check_buffer(data, count, "all_reduce_sum");
    if (count > 0) do_all_reduce_sum(data, count, tag);
  }
  void all_reduce_sum(double* data, std::size_t count, std::string_view tag = {}) {
    check_buffer(data, count, "all_reduce_sum");
    if (count > 0) do_all_reduce_sum(data, count, tag);
  }
  /// data[i] <- mean over ranks of data[i] (the sum divided by size()).
  void all_reduce_mean(float* data, std::size_t count, std::string_view tag = {}) {
    all_reduce_sum(data, count, tag);
    divide(data, count);
  }
  void all_reduce_mean(double* data, std::size_t count, std::string_view tag = {}) {
    all_reduce_sum(data, count, tag);
    divide(data, count);
  }

  /// data <- root's data.
  void broadcast(float* data, std::size_t count, int root = 0, std::string_view tag = {}) {
    check_buffer(data, count, "broadcast");
    check_root(root, "broadcast");
    if (count > 0) do_broadcast(data, count, root, tag);
  }
  void broadcast(double* data, std::size_t count, int root = 0, std::string_view tag = {}) {
    check_buffer(data, count, "broadcast");
    check_root(root, "broadcast");
    if (count > 0) do_broadcast(data, count, root, tag);
  }
  void broadcast_bytes(void* data, std::size_t bytes, int root = 0, std::string_view tag = {}) {
    check_buffer(data, bytes, "broadcast_bytes");
    check_root(root, "broadcast_bytes");
    if (bytes > 0) do_broadcast_bytes(data, bytes, root, tag);
  }

  /// The same on a whole Eigen vector or matrix (contiguous by construction).
  template <class Derived>
  void all_reduce_sum(Eigen::PlainObjectBase<Derived>& x, std::string_view tag = {}) {
    all_reduce_sum(x.data(), std::size_t(x.size()), tag);
  }
  template <class Derived>
  void all_reduce_mean(Eigen::PlainObjectBase<Derived>& x, std::string_view tag = {}) {
    all_reduce_mean(x.data(), std::size_t(x.size()), tag);
  }
  template <class Derived>
  void broadcast(Eigen::PlainObjectBase<Derived>& x, int root = 0, std::string_view tag = {}) {
    broadcast(x.data(), std::size_t(x.size()), root, tag);
  }

  /// Returns once every rank has called it.
  void barrier(std::string_view tag = {}) { do_barrier(tag); }

  /// Ends every process of the group with exit status `code`, after printing
  /// `message` on this rank's stderr. For a rank that cannot go on (an
  /// exception it will not recover from): the others would otherwise wait in
  /// their next collective.
  [[noreturn]] void abort(int code, const std::string& message) {
    std::fprintf(stderr, "gea: rank %d of %d aborts the job: %s\n", rank(), size(), message.c_str());
    std::fflush(stderr);
    std::fflush(stdout);
    do_abort(code);
    std::_Exit(code);  // an implementation whose do_abort() returned breaks its contract: end this process at least
  }

 protected:
  virtual void do_all_reduce_sum(float* data, std::size_t count, std::string_view tag) = 0;
  virtual void do_all_reduce_sum(double* data, std::size_t count, std::string_view tag) = 0;
  virtual void do_broadcast(float* data, std::size_t count, int root, std::string_view tag) = 0;
  virtual void do_broadcast(double* data, std::size_t count, int root, std::string_view tag) = 0;
  virtual void do_broadcast_bytes(void* data, std::size_t bytes, int root, std::string_view tag) = 0;
  virtual void do_barrier(std::string_view tag) = 0;
  /// Must not return.
  [[noreturn]] virtual void do_abort(int code) = 0;

 private:
  static void check_buffer(const void* data, std::size_t count, const char* what) {
    if (data == nullptr && count > 0)
      detail::fail<value_error>("gea::Communicator::", what, "(): null buffer for ", count, " elements");
  }
  void check_root(int root, const char* what) const {
    if (root < 0 || root >= size())
      detail::fail<value_error>("gea::Communicator::", what, "(): root must be in [0, ", size(), "), got ", root);
  }
  template <class T>
  void divide(T* data, std::size_t count) const {
    const T p = T(size());
    if (p == T(1)) return;
    for (std::size_t i = 0; i < count; ++i) data[i] /= p;
  }
};

/// One process: rank 0 of 1. Reductions and broadcasts leave the buffers as
/// they are, so code written for a Communicator computes exactly what it
/// computes without one.
class SingleProcess final : public Communicator {
 public:
  int rank() const override { return 0; }
  int size() const override { return 1; }

 protected:
  void do_all_reduce_sum(float*, std::size_t, std::string_view) override {}
  void do_all_reduce_sum(double*, std::size_t, std::string_view) override {}
  void do_broadcast(float*, std::size_t, int, std::string_view) override {}
  void do_broadcast(double*, std::size_t, int, std::string_view) override {}
  void do_broadcast_bytes(void*, std::size_t, int, std::string_view) override {}
  void do_barrier(std::string_view) override {}
  [[noreturn]] void do_abort(int code) override { std::_Exit(code); }
};

/// Runs `f` and returns what it threw (null if nothing): how a rank holds its
/// error back until agree_across_ranks(), instead of throwing it past the
/// collectives the other ranks are about to make.
template <class F>
std::exception_ptr capture_error(F&& f) {
  try {
    f();
  } catch (...) {
    return std::current_exception();
  }
  return nullptr;
}

/// gea's one rank-failure protocol, collective: every rank calls it at the
/// same point with `failure` (what capture_error() caught since the last such
/// point, or null) and `count` values to be summed over the ranks alongside
/// (one all-reduce for both). A rank that failed rethrows its own error; the
/// others throw a value_error naming `where` and `when` ("at step 12"), so
/// every rank leaves together and none waits in a collective that a failed
/// rank never makes. Otherwise values[i] <- their sum over the ranks. A null
/// `values` with count > 0 is this rank's failure, shared the same way.
inline void agree_across_ranks(Communicator& comm, double* values, std::size_t count, std::exception_ptr failure,
                               const char* where, const std::string& when = {}, std::string_view tag = {}) {
  if (values == nullptr && count > 0 && !failure)
    failure = capture_error([&] {
      detail::fail<value_error>("gea::agree_across_ranks(): null buffer for ", count, " values");
    });
  std::vector<double> totals(count + 1, 0.0);
  if (values != nullptr) std::copy(values, values + count, totals.begin());
  totals.back() = failure ? 1.0 : 0.0;
  comm.all_reduce_sum(totals.data(), totals.size(), tag.empty() ? std::string_view(where) : tag);
  if (failure) std::rethrow_exception(failure);
  if (totals.back() > 0)
    detail::fail<value_error>(where, ": ", totals.back(), " other rank(s) failed", when, " (their errors say why)");
  if (values != nullptr) std::copy(totals.begin(), totals.end() - 1, values);
}

/// Collective: for each of `digests` (64-bit fingerprints of what every rank
/// must share: a config, a normaliser), the ranks whose digest differs from
/// rank 0's, ascending; empty where every rank holds rank 0's. One all-reduce
/// of 2 size() digests.size() doubles: each rank writes its digests, as
/// 32-bit halves (which a double holds exactly), into its own row of a table
/// that is zero elsewhere, so the sum is every rank's digests.
inline std::vector<std::vector<int>> ranks_differing_from_root(Communicator& comm,
                                                               const std::vector<std::uint64_t>& digests,
                                                               std::string_view tag = {}) {
  const std::size_t n = digests.size(), ranks = std::size_t(comm.size()), rank = std::size_t(comm.rank());
  std::vector<std::vector<int>> out(n);
  if (ranks == 1) return out;
  std::vector<double> table(2 * n * ranks, 0.0);
  for (std::size_t i = 0; i < n; ++i) {
    table[2 * (rank * n + i)] = double(digests[i] >> 32);
    table[2 * (rank * n + i) + 1] = double(digests[i] & 0xffffffffu);
  }
  comm.all_reduce_sum(table.data(), table.size(), tag.empty() ? std::string_view("gea::ranks_differing_from_root()") : tag);
  for (std::size_t r = 1; r < ranks; ++r)
    for (std::size_t i = 0; i < n; ++i)
      if (table[2 * (r * n + i)] != table[2 * i] || table[2 * (r * n + i) + 1] != table[2 * i + 1])
        out[i].push_back(int(r));
  return out;
}

/// Every buffer <- root's, in order: how training starts every rank from
/// rank 0's parameters. Buffer i is broadcast with the tag `name`[i]; a null
/// buffer on any rank is every rank's value_error.
template <class Scalar>
void broadcast_buffers(Communicator& comm, std::initializer_list<Vector<Scalar>*> buffers, int root = 0,
                       std::string_view name = "buffers") {
  static constexpr const char* where = "gea::broadcast_buffers()";
  const std::exception_ptr failure = capture_error([&] {
    for (const Vector<Scalar>* v : buffers)
      if (v == nullptr) detail::fail<value_error>(where, ": a buffer is null");
  });
  if (comm.size() == 1) {
    if (failure) std::rethrow_exception(failure);
    return;
  }
  agree_across_ranks(comm, nullptr, 0, failure, where, {}, detail::cat(name, ".buffers"));
  std::size_t i = 0;
  for (Vector<Scalar>* v : buffers) comm.broadcast(*v, root, detail::cat(name, "[", i++, "]"));
}

/// Averages a data-parallel step's gradients over the ranks so that every
/// rank holds the gradient one process would compute on the whole batch: each
/// rank's buffers hold the gradient of its mean loss over its `local_samples`
/// samples, and they become sum_r n_r g_r / sum_r n_r. When every rank has
/// the same count (one tiny all-reduce tells) that is a plain mean. One
/// all-reduce per buffer, tagged `name`[i] (name.samples for the counts); one
/// process leaves them untouched. A bad argument on any rank (a null buffer,
/// a negative or non-finite count) is every rank's value_error. Returns the
/// samples over all ranks.
template <class Scalar>
double average_gradients(Communicator& comm, std::initializer_list<Vector<Scalar>*> buffers, double local_samples,
                         std::string_view name = "gradients") {
  static constexpr const char* where = "gea::average_gradients()";
  const std::exception_ptr failure = capture_error([&] {
    for (const Vector<Scalar>* g : buffers)
      if (g == nullptr) detail::fail<value_error>(where, ": a gradient buffer is null");
    if (!(local_samples >= 0) || !std::isfinite(local_samples))
      detail::fail<value_error>(where, ": local_samples must be finite and >= 0, got ", local_samples);
  });
  if (comm.size() == 1) {
    if (failure) std::rethrow_exception(failure);
    return local_samples;
  }
  const double n = failure ? 0.0 : local_samples;
  double counts[2] = {n, n * n};
  agree_across_ranks(comm, counts, 2, failure, where, {}, detail::cat(name, ".samples"));
  if (!(counts[0] > 0)) detail::fail<value_error>(where, ": no rank has samples");
  const bool equal = double(comm.size()) * counts[1] == counts[0] * counts[0];
  std::size_t i = 0;
  for (Vector<Scalar>* g : buffers) {
    const std::string tag = detail::cat(name, "[", i++, "]");
    if (equal) {
      comm.all_reduce_mean(*g, tag);
    } else {
      *g *= Scalar(local_samples);
      comm.all_reduce_sum(*g, tag);
      *g /= Scalar(counts[0]);
    }
  }
  return counts[0];
}

/// A checksum of parameter buffers: equal on two ranks when their values are
/// bit for bit equal. `bits` is sum_i b_i (2 i + 1) mod 2^32 over the
/// buffers' bit patterns b_i taken as one sequence (any single changed value
/// changes it: odd factors are invertible mod 2^32), `sum` the values summed
/// in double in index order.
struct ReplicaChecksum {
  std::uint32_t bits = 0;
  double sum = 0;
  bool operator==(const ReplicaChecksum& o) const { return bits == o.bits && sum == o.sum; }
  bool operator!=(const ReplicaChecksum& o) const { return !(*this == o); }
};

template <class Scalar>
ReplicaChecksum replica_checksum(std::initializer_list<const Vector<Scalar>*> buffers) {
  static_assert(sizeof(Scalar) == 4 || sizeof(Scalar) == 8, "replica_checksum: float or double");
  ReplicaChecksum c;
  std::uint32_t index = 0;  // wraps mod 2^32 with the checksum
  for (const Vector<Scalar>* v : buffers) {
    if (v == nullptr) detail::fail<value_error>("gea::replica_checksum(): a buffer is null");
    const Scalar* x = v->data();
    const Index n = v->size();
    std::uint32_t bits = 0;
    double sum = 0;
    for (Index i = 0; i < n; ++i, ++index) {
      std::uint32_t b;
      if constexpr (sizeof(Scalar) == 4) {
        std::memcpy(&b, x + i, 4);
      } else {
        std::uint64_t w;
        std::memcpy(&w, x + i, 8);
        b = std::uint32_t(w) ^ std::uint32_t(w >> 32) * 0x9E3779B9u;
      }
      bits += b * (2u * index + 1u);
      sum += double(x[i]);
    }
    c.bits += bits;
    c.sum += sum;
  }
  return c;
}

/// Compares every rank's checksum of `buffers` with rank 0's (one broadcast
/// and one all-reduce of a few doubles, tagged check_replicas.`what`) and, if
/// any differs, raises a logic_error on every rank, naming `what` and `step`.
/// Ranks that run the same program on the same parameters and all-reduced
/// gradients stay bit for bit equal; a difference means they drifted apart (a
/// rank that skipped an update, ranks built with different instruction sets,
/// a bug in the caller's reductions). A null buffer on any rank is every
/// rank's value_error.
template <class Scalar>
void check_replicas(Communicator& comm, std::initializer_list<const Vector<Scalar>*> buffers, const std::string& what,
                    std::int64_t step) {
  static constexpr const char* where = "gea::check_replicas()";
  ReplicaChecksum mine;
  const std::exception_ptr failure = capture_error([&] { mine = replica_checksum<Scalar>(buffers); });
  const std::string tag = detail::cat("check_replicas.", what);
  double root[2] = {double(mine.bits), mine.sum};
  comm.broadcast(root, 2, 0, tag + ".root");
  const ReplicaChecksum theirs{std::uint32_t(root[0]), root[1]};
  double differ[1] = {!failure && mine != theirs ? 1.0 : 0.0};
  agree_across_ranks(comm, differ, 1, failure, where, detail::cat(" to check ", what, " at step ", step), tag);
  if (differ[0] > 0)
    detail::fail<logic_error>(where, ": ", what, " at step ", step, ": ", differ[0], " of ",
                              comm.size(), " ranks differ from rank 0 (rank ", comm.rank(), " has checksum ",
                              mine.bits, " / sum ", mine.sum, ", rank 0 ", theirs.bits, " / sum ", theirs.sum,
                              "); the ranks drifted apart");
}

/// check_replicas() every `interval` steps (0 never): cheap enough to run
/// often, since each check is a pass over the parameters and two tiny
/// collectives. Every rank must call it at every step.
class ReplicaCheck {
 public:
  explicit ReplicaCheck(std::int64_t interval = 100) : interval_(interval) {
    if (interval < 0) detail::fail<value_error>("gea::ReplicaCheck::ReplicaCheck(): interval must be >= 0, got ", interval);
  }
  std::int64_t interval() const { return interval_; }
  bool due(std::int64_t step) const { return interval_ > 0 && step % interval_ == 0; }

  /// Runs the check when due(step); returns whether it did.
  template <class Scalar>
  bool operator()(Communicator& comm, std::int64_t step, std::initializer_list<const Vector<Scalar>*> buffers,
                  const std::string& what = "parameters") const {
    if (!due(step)) return false;
    check_replicas<Scalar>(comm, buffers, what, step);
    return true;
  }

 private:
  std::int64_t interval_;
};

}  // namespace gea
