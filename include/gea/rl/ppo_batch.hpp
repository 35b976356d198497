// gea/rl/ppo_batch.hpp: one PPO minibatch as views over the caller's storage, and
// the gather that copies a minibatch's entries of a rollout into reused buffers.
//
// GEA's RL stage (docs/paper.md, "RL stage"): PPO over 2 epochs of 6
// minibatches of each rollout. A minibatch refers to its numbers rather than
// owning them, so forming one costs no allocation.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "gea/error.hpp"
#include "gea/matrix.hpp"

namespace gea {

namespace detail {

/// A pointer and a length over contiguous values of type T, read in memory
/// order: the fields of PpoBatchT.
template <class T>
class ListView {
 public:
  ListView() = default;
  ListView(const T* data, Index size) : data_(data), size_(size) {
    if (size < 0 || (size > 0 && data == nullptr))
      detail::fail<value_error>("gea::PpoBatch::View::View(): need a non-null pointer for ", size, " values");
  }
  ListView(const Vector<T>& v) : data_(v.data()), size_(v.size()) {}  // NOLINT: implicit on purpose; exact type
  /// A T x E rollout array, flat in t * E + e order (its row-major memory order).
  ListView(const RowMatrix<T>& m) : data_(m.data()), size_(m.size()) {}  // NOLINT
  /// A Map, a Ref or a segment: a view of storage held elsewhere. A vector
  /// with a stride, or a matrix not contiguous in row-major order, is a
  /// shape_error (convention: a list is never read out of t * E + e order).
  template <class Derived>
  ListView(const Eigen::MapBase<Derived, Eigen::ReadOnlyAccessors>& m)  // NOLINT
      : data_(m.data()), size_(m.size()) {
    const bool vector = m.rows() == 1 || m.cols() == 1;
    const bool contiguous = vector ? m.size() <= 1 || m.innerStride() == 1
                                   : bool(Derived::IsRowMajor) && m.innerStride() == 1 && m.outerStride() == m.cols();
    if (!contiguous)
      detail::fail<shape_error>("gea::PpoBatch::View::View(): a ", m.rows(), " x ", m.cols(),
                                " block with strides (", m.innerStride(), ", ", m.outerStride(),
                                ") is not a contiguous list in row-major order");
  }
  // A view of a temporary would dangle as soon as the statement ends.
  ListView(Vector<T>&&) = delete;
  ListView(const Vector<T>&&) = delete;
  ListView(RowMatrix<T>&&) = delete;
  ListView(const RowMatrix<T>&&) = delete;

  const T* data() const { return data_; }
  Index size() const { return size_; }
  bool empty() const { return size_ == 0; }
  T operator()(Index i) const { return data_[i]; }
  Eigen::Map<const Vector<T>> map() const { return {data_, size_}; }

 private:
  const T* data_ = nullptr;
  Index size_ = 0;
};

}  // namespace detail

/// One minibatch of S steps, each field a read-only view of S values held by
/// the caller (a head's log-probs, a value MLP's output, the buffers of
/// gather_ppo_batch_into()). returns and values may be empty with
/// ValueLoss::none, old_values unless the value loss is clipped, entropies
/// when entropy_coef is 0, max_entropies unless the entropy is normalised,
/// task_ids unless PpoOptions::num_tasks is set.
/// A view binds to storage that outlives it: a temporary vector does not
/// compile (it would dangle), a Map or a contiguous segment does.
template <class Scalar>
struct PpoBatchT {
  using View = detail::ListView<Scalar>;
  /// The same over task ids (std::int32_t, e.g. a TaskIdVector).
  using IdView = detail::ListView<std::int32_t>;

  View log_probs;      // log pi_new(a | s): a step's summed token log-probs
  View old_log_probs;  // log pi_old(a | s) recorded at rollout
  View advantages;     // GAE advantages (normalised by ppo_loss() when asked)
  View returns;        // value targets
  View values;         // current value predictions
  View old_values;     // value predictions at rollout
  View entropies;      // a step's summed token entropies
  View max_entropies;  // a step's maximum entropy (EntropyNormalization::max_entropy only), > 0
  IdView task_ids;     // the task of each step in [0, PpoOptions::num_tasks): advantages normalised per task
};
using PpoBatch = PpoBatchT<float>;
using PpoBatchD = PpoBatchT<double>;

/// The caller-owned storage of gather_ppo_batch_into(): one buffer per field
/// of PpoBatchT, resized on the first minibatch of a size and reused after.
template <class Scalar>
struct PpoBatchBuffersT {
  Vector<Scalar> log_probs, old_log_probs, advantages, returns, values, old_values, entropies, max_entropies;
  Vector<std::int32_t> task_ids;
};
using PpoBatchBuffers = PpoBatchBuffersT<float>;
using PpoBatchBuffersD = PpoBatchBuffersT<double>;

/// The entries `indices` (flat t * E + e, as MinibatchSampler gives them) of
/// every non-empty field of `rollout`, copied into `buffers` with `batch`'s
/// field pointed at its buffer. A field empty in `rollout` is left as `batch`
/// has it, so the policy's own numbers (log_probs, entropies, values of the
/// minibatch) are set on `batch` before or after. After the first minibatch
/// of a size nothing is allocated. The non-empty fields of `rollout` must
/// have one size, and every index must lie in it.
template <class Scalar>
void gather_ppo_batch_into(const PpoBatchT<Scalar>& rollout, const std::vector<Index>& indices,
                           PpoBatchT<Scalar>& batch, PpoBatchBuffersT<Scalar>& buffers) {
  static constexpr const char* where = "gea::gather_ppo_batch_into()";
  using View = typename PpoBatchT<Scalar>::View;
  View PpoBatchT<Scalar>::*const fields[] = {
      &PpoBatchT<Scalar>::log_probs, &PpoBatchT<Scalar>::old_log_probs, &PpoBatchT<Scalar>::advantages,
      &PpoBatchT<Scalar>::returns,   &PpoBatchT<Scalar>::values,        &PpoBatchT<Scalar>::old_values,
      &PpoBatchT<Scalar>::entropies, &PpoBatchT<Scalar>::max_entropies};
  Vector<Scalar>* storage[] = {&buffers.log_probs, &buffers.old_log_probs, &buffers.advantages,
                               &buffers.returns,   &buffers.values,        &buffers.old_values,
                               &buffers.entropies, &buffers.max_entropies};
  Index samples = -1;
  for (const auto field : fields) {
    const View& v = rollout.*field;
    if (v.empty()) continue;
    if (samples >= 0 && v.size() != samples)
      detail::fail<shape_error>(where, ": the rollout's fields have ", samples, " and ", v.size(),
                                " entries, expected one size");
    samples = v.size();
  }
  if (!rollout.task_ids.empty()) {
    if (samples >= 0 && rollout.task_ids.size() != samples)
      detail::fail<shape_error>(where, ": the rollout's fields have ", samples, " entries and task_ids ",
                                rollout.task_ids.size(), ", expected one size");
    samples = rollout.task_ids.size();
  }
  if (samples < 0) detail::fail<shape_error>(where, ": every field of the rollout is empty");
  for (std::size_t k = 0; k < indices.size(); ++k)
    if (indices[k] < 0 || indices[k] >= samples)
      detail::fail<value_error>(where, ": index ", indices[k], " at position ", k, " is outside the rollout's [0, ",
                                samples, ")");
  const Index n = Index(indices.size());
  for (std::size_t f = 0; f < sizeof fields / sizeof fields[0]; ++f) {
    const View& from = rollout.*fields[f];
    if (from.empty()) continue;
    Vector<Scalar>& to = *storage[f];
    to.resize(n);
    for (Index i = 0; i < n; ++i) to(i) = from(indices[std::size_t(i)]);
    batch.*fields[f] = View(to);
  }
  if (!rollout.task_ids.empty()) {
    buffers.task_ids.resize(n);
    for (Index i = 0; i < n; ++i) buffers.task_ids(i) = rollout.task_ids(indices[std::size_t(i)]);
    batch.task_ids = typename PpoBatchT<Scalar>::IdView(buffers.task_ids);
  }
}

}  // namespace gea
