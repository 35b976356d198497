// gea/rl/types.hpp: the id columns, the flag matrix and the t * E + e flattening
// the RL headers share.
#pragma once

#include <Eigen/Core>
#include <cstdint>

#include "gea/error.hpp"
#include "gea/matrix.hpp"

namespace gea {

/// Per-step flags (terminated, truncated), T x E.
using StepFlagMatrix = RowMatrix<bool>;
/// A column of token ids (or of set indices, one per row).
using TokenIdVector = Eigen::Matrix<std::int32_t, Eigen::Dynamic, 1>;
/// The task (benchmark) of each step, in [0, number of tasks): multi-task
/// PopArt and per-task advantage statistics read it.
using TaskIdVector = Eigen::Matrix<std::int32_t, Eigen::Dynamic, 1>;

namespace detail {
// Every entry of `m` in double into `out`, in row-major order (t * E + e for a
// T x E matrix); a vector in its own order.
template <class Derived>
void flat_row_major_into(const Eigen::MatrixBase<Derived>& m, Eigen::ArrayXd& out) {
  if (m.rows() == 1 || m.cols() == 1)
    out = m.derived().reshaped().template cast<double>().array();
  else
    out = m.derived().template reshaped<Eigen::RowMajor>().template cast<double>().array();
}

// Values and their task ids as two lists in t * E + e order (a T x E matrix
// read row by row), checked: one size, finite values, ids in [0, num_tasks).
template <class DV, class DT>
void task_lists(const Eigen::MatrixBase<DV>& values, const Eigen::MatrixBase<DT>& task_ids, std::int32_t num_tasks,
                Vector<double>& flat_values, Vector<std::int32_t>& flat_ids, const char* where, const char* what) {
  if (num_tasks < 1) fail<value_error>(where, ": num_tasks must be >= 1, got ", num_tasks);
  if (values.size() != task_ids.size())
    fail<shape_error>(where, ": ", what, " has ", values.size(), " entries (", values.rows(), " x ", values.cols(),
                      ") and task_ids ", task_ids.size(), " (", task_ids.rows(), " x ", task_ids.cols(),
                      "), expected one size");
  require_finite(values.derived(), where, what);
  Eigen::ArrayXd v;
  flat_row_major_into(values, v);
  flat_values = v.matrix();
  flat_ids.resize(task_ids.size());
  const auto& t = task_ids.derived();
  for (Index r = 0, k = 0; r < t.rows(); ++r)
    for (Index c = 0; c < t.cols(); ++c, ++k) {
      flat_ids(k) = std::int32_t(t(r, c));
      if (flat_ids(k) < 0 || flat_ids(k) >= num_tasks)
        fail<value_error>(where, ": task id ", flat_ids(k), " at flat index ", k, " is outside [0, ", num_tasks, ")");
    }
}
}  // namespace detail

}  // namespace gea
