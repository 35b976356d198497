// gea/rl/distributed.hpp: PPO data-parallel over a Communicator.
//
// GEA ran its RL stage on 64 GPUs (docs/paper.md, "RL stage"). Here each rank
// steps its own environments and computes the PPO loss on its share of every
// minibatch; what one process with all the environments would compute over
// the whole minibatch comes from three reductions: the collective
// ppo_loss(comm, ...) normalises the advantages with the mean and standard
// deviation of every rank's share (per task with PpoOptions::num_tasks),
// gea::average_gradients() (gea/distributed/communicator.hpp) averages the
// gradients, and popart_update() feeds PopArt's statistics with every rank's
// returns.
//
// Every call here is collective and follows gea's one rank-failure protocol
// (gea::capture_error(), gea::agree_across_ranks()): a rank whose inputs are
// bad (NaN, wrong shape) throws its own error and every other rank a
// value_error naming the entry point, at the same point, so no rank is left
// waiting in a collective.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <exception>
#include <vector>

#include "gea/distributed/communicator.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/nn/mlp.hpp"
#include "gea/rl/popart.hpp"
#include "gea/rl/ppo_loss.hpp"

namespace gea {

/// The collective ppo_loss(): each rank passes its share of one minibatch.
/// With normalize_advantages (the default) the advantages are normalised with
/// the moments of every rank's share, in the two passes of the one-process
/// loss (one all-reduce for the sums and counts of every task, one for the
/// squared deviations), so 2 ranks at b compute what 1 process computes at
/// 2b; without it, one all-reduce of a failure flag. The losses, diagnostics
/// and gradients are then the rank's own (means over its steps): pass the
/// gradients through gea::average_gradients() with the rank's step count.
template <class Scalar>
void ppo_loss_into(Communicator& comm, const PpoBatchT<Scalar>& batch, const PpoOptions& options,
                   PpoResultT<Scalar>& out, PpoLossWorkspace& workspace) {
  static constexpr const char* where = "gea::ppo_loss()";
  detail::PpoTerms terms;
  const std::size_t sums = options.normalize_advantages ? std::size_t(2 * detail::task_count(options)) : 0;
  workspace.sums.setZero(Index(sums));
  const std::exception_ptr failure = capture_error([&] {
    options.validate();
    terms = detail::check_ppo_batch(batch, options, where);
    if (options.normalize_advantages) detail::local_advantage_sums(batch, options, workspace);
  });
  agree_across_ranks(comm, workspace.sums.data(), sums, failure, where, {}, "ppo.advantage_moments.sums");
  detail::AdvantageNormalizer norm;
  if (options.normalize_advantages) {
    detail::local_advantage_squares(batch, options, workspace);
    comm.all_reduce_sum(workspace.squares.data(), std::size_t(workspace.squares.size()),
                        "ppo.advantage_moments.squares");
    norm = detail::advantage_normalizer(batch, options, workspace.sums.data(), workspace.squares.data(),
                                        workspace.normalized, where, " over all ranks");
  }
  detail::ppo_loss_terms(batch, options, terms, norm, out, workspace);
}

template <class Scalar>
PpoResultT<Scalar> ppo_loss(Communicator& comm, const PpoBatchT<Scalar>& batch, const PpoOptions& options = {}) {
  PpoResultT<Scalar> r;
  PpoLossWorkspace ws;
  ppo_loss_into(comm, batch, options, r, ws);
  return r;
}

namespace detail {

// The two passes of the moments of every rank's values per task (one pool:
// no ids, 1 task), each one all-reduce; a bad input fails through the
// protocol before the first.
inline std::vector<AdvantageMoments> reduced_moments(Communicator& comm, const ConstVectorRef<double>& values,
                                                     const std::int32_t* ids, Index tasks,
                                                     std::exception_ptr failure, const char* where) {
  const Eigen::Map<const Vector<double>> v(values.data(), values.size());
  std::vector<double> sums(std::size_t(2 * tasks), 0.0), squares(std::size_t(tasks), 0.0);
  if (!failure) advantage_sums(v, ids, tasks, sums.data());
  agree_across_ranks(comm, sums.data(), sums.size(), failure, where, {}, "ppo.advantage_moments.sums");
  advantage_squares(v, ids, tasks, sums.data(), squares.data());
  comm.all_reduce_sum(squares.data(), squares.size(), "ppo.advantage_moments.squares");
  std::vector<AdvantageMoments> out;
  for (Index k = 0; k < tasks; ++k) out.push_back(moments_of(sums.data(), squares.data(), k));
  return out;
}

// popart_update()'s shape check of the output layer.
template <class Scalar>
void require_output_layer(const Eigen::Ref<RowMatrix<Scalar>>& weight, const VectorRef<Scalar>& bias,
                          Index outputs, const char* where) {
  if (bias.size() != weight.rows())
    fail<shape_error>(where, ": bias has ", bias.size(), " entries for a weight of ", weight.rows(), " rows");
  if (outputs > 0 && weight.rows() != outputs)
    fail<shape_error>(where, ": the output layer has ", weight.rows(), " outputs, expected one per task (", outputs,
                      ")");
}

template <class Scalar, class Derived>
void popart_update(Communicator& comm, PopArtT<Scalar>& popart, const Eigen::MatrixBase<Derived>& returns,
                   Eigen::Ref<RowMatrix<Scalar>> weight, VectorRef<Scalar> bias) {
  static constexpr const char* where = "gea::popart_update()";
  double moments[3] = {0, 0, 0};
  const std::exception_ptr failure = capture_error([&] {
    require_output_layer<Scalar>(weight, bias, 0, where);
    require_finite(returns.derived(), where, "returns");
    Eigen::ArrayXd g;
    flat_row_major_into(returns, g);
    moments[0] = double(g.size());
    moments[1] = g.sum();
    moments[2] = g.square().sum();
  });
  agree_across_ranks(comm, moments, 3, failure, where, {}, "popart.return_moments");
  if (moments[0] < 1) fail<shape_error>(where, ": no returns on any rank");
  popart.update(moments[1] / moments[0], moments[2] / moments[0], std::int64_t(moments[0]), weight, bias);
}

template <class Scalar, class DR, class DT>
void popart_update(Communicator& comm, MultiTaskPopArtT<Scalar>& popart, const Eigen::MatrixBase<DR>& returns,
                   const Eigen::MatrixBase<DT>& task_ids, Eigen::Ref<RowMatrix<Scalar>> weight,
                   VectorRef<Scalar> bias) {
  static constexpr const char* where = "gea::popart_update()";
  const Index tasks = popart.num_tasks();
  std::vector<double> moments(std::size_t(3 * tasks), 0.0);  // per task: count, sum, sum of squares
  const std::exception_ptr failure = capture_error([&] {
    require_output_layer<Scalar>(weight, bias, tasks, where);
    Vector<double> g;
    Vector<std::int32_t> ids;
    task_lists(returns, task_ids, std::int32_t(tasks), g, ids, where, "returns");
    task_return_sums(g, ids, moments.data(), tasks);
  });
  agree_across_ranks(comm, moments.data(), moments.size(), failure, where, {}, "popart.task_return_moments");
  popart.update(task_return_moments(moments.data(), tasks), weight, bias);
}

}  // namespace detail

/// The mean and unbiased standard deviation of every rank's advantages, in
/// the two passes ppo_loss() uses on one batch: one all-reduce for the sum
/// and count, one for the squared deviations. A T x E matrix is read row by
/// row. Needs at least 2 steps over all ranks.
template <class Derived>
AdvantageMoments advantage_moments(Communicator& comm, const Eigen::MatrixBase<Derived>& advantages) {
  static constexpr const char* where = "gea::advantage_moments()";
  Vector<double> a;
  const std::exception_ptr failure = capture_error([&] {
    detail::require_finite(advantages.derived(), where, "advantages");
    Eigen::ArrayXd flat;
    detail::flat_row_major_into(advantages, flat);
    a = flat.matrix();
  });
  const AdvantageMoments m = detail::reduced_moments(comm, a, nullptr, 1, failure, where)[0];
  if (m.count < 2)
    detail::fail<value_error>(where, ": advantage normalisation needs at least 2 steps over all ranks, got ", m.count);
  return m;
}

/// The moments of each task's advantages over every rank (entry k: task k;
/// count 0 for a task no rank has), as ppo_loss(comm, ...) normalises them
/// with PpoOptions::num_tasks = num_tasks: one all-reduce for all tasks' sums
/// and counts, one for all their squared deviations. advantages and task_ids
/// are read in t * E + e order.
template <class DA, class DT>
std::vector<AdvantageMoments> task_advantage_moments(Communicator& comm, const Eigen::MatrixBase<DA>& advantages,
                                                     const Eigen::MatrixBase<DT>& task_ids, std::int32_t num_tasks) {
  static constexpr const char* where = "gea::task_advantage_moments()";
  // Every rank must reduce buffers of one size: a bad num_tasks is refused
  // before any collective (and it is the same on every rank, or the
  // communicator's call check names the mismatch).
  if (num_tasks < 1) detail::fail<value_error>(where, ": num_tasks must be >= 1, got ", num_tasks);
  Vector<double> a;
  Vector<std::int32_t> ids;
  const std::exception_ptr failure =
      capture_error([&] { detail::task_lists(advantages, task_ids, num_tasks, a, ids, where, "advantages"); });
  return detail::reduced_moments(comm, a, ids.data(), num_tasks, failure, where);
}

/// PopArt::update() with the statistics of every rank's returns (one
/// all-reduce of their count, sum and sum of squares), so that every rank's
/// PopArt and rescaled output layer (weight [K x in], bias [K]) stay equal.
/// A T x E matrix of returns counts every entry. On one process it computes
/// exactly what PopArt::update() does.
template <class Derived>
void popart_update(Communicator& comm, PopArt& popart, const Eigen::MatrixBase<Derived>& returns,
                   Eigen::Ref<RowMatrix<float>> weight, VectorRef<float> bias) {
  detail::popart_update<float>(comm, popart, returns, weight, bias);
}
template <class Derived>
void popart_update(Communicator& comm, PopArtD& popart, const Eigen::MatrixBase<Derived>& returns,
                   Eigen::Ref<RowMatrix<double>> weight, VectorRef<double> bias) {
  detail::popart_update<double>(comm, popart, returns, weight, bias);
}
/// The same on an MLP value head's last layer.
template <class Scalar, class Derived>
void popart_update(Communicator& comm, PopArtT<Scalar>& popart, const Eigen::MatrixBase<Derived>& returns,
                   MlpT<Scalar>& value_head) {
  const Index last = value_head.num_layers() - 1;
  detail::popart_update<Scalar>(comm, popart, returns, value_head.weight(last), value_head.bias(last));
}

/// MultiTaskPopArt::update() with every rank's returns of each task (one
/// all-reduce of count, sum and sum of squares for all the tasks at once): a
/// task that no rank has in this batch keeps its statistics and its output.
/// The output layer has one row per task (weight [K x in], bias [K]).
template <class DR, class DT>
void popart_update(Communicator& comm, MultiTaskPopArt& popart, const Eigen::MatrixBase<DR>& returns,
                   const Eigen::MatrixBase<DT>& task_ids, Eigen::Ref<RowMatrix<float>> weight,
                   VectorRef<float> bias) {
  detail::popart_update<float>(comm, popart, returns, task_ids, weight, bias);
}
template <class DR, class DT>
void popart_update(Communicator& comm, MultiTaskPopArtD& popart, const Eigen::MatrixBase<DR>& returns,
                   const Eigen::MatrixBase<DT>& task_ids, Eigen::Ref<RowMatrix<double>> weight,
                   VectorRef<double> bias) {
  detail::popart_update<double>(comm, popart, returns, task_ids, weight, bias);
}
template <class Scalar, class DR, class DT>
void popart_update(Communicator& comm, MultiTaskPopArtT<Scalar>& popart, const Eigen::MatrixBase<DR>& returns,
                   const Eigen::MatrixBase<DT>& task_ids, MlpT<Scalar>& value_head) {
  const Index last = value_head.num_layers() - 1;
  detail::popart_update<Scalar>(comm, popart, returns, task_ids, value_head.weight(last), value_head.bias(last));
}

}  // namespace gea
