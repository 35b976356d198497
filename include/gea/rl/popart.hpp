// gea/rl/popart.hpp: PopArt return normalisation for the value head.
//
// GEA normalises returns with PopArt in its RL stage (docs/paper.md, "RL stage").
// MultiTaskPopArtT is the multi-task form of Hessel et al. (2019), one mean and
// scale per task, for finetuning on several benchmarks at once.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/rl/types.hpp"

namespace gea {

// Only the MlpT overload of PopArtT::update() touches an MLP; its body is
// compiled where it is called, with <gea/nn/mlp.hpp> included by the caller.
template <class Scalar>
class MlpT;

struct PopArtOptions {
  /// Step size of the running statistics: 0 averages every return seen so far
  /// (exact running mean and variance); beta > 0 is the paper's exponential
  /// moving average, mu <- (1 - beta) mu + beta mean(G).
  double beta = 0.0;
  double min_std = 1e-4;  // van Hasselt et al. 2016 bound sigma to [1e-4, 1e6]
  double max_std = 1e6;

  void validate() const {
    static constexpr const char* where = "gea::PopArtOptions::validate()";
    if (!(beta >= 0.0 && beta <= 1.0)) detail::fail<value_error>(where, ": beta must be in [0, 1], got ", beta);
    if (!(min_std > 0.0) || !std::isfinite(min_std))
      detail::fail<value_error>(where, ": min_std must be finite and > 0, got ", min_std);
    if (!(max_std >= min_std) || !std::isfinite(max_std))
      detail::fail<value_error>(where, ": max_std must be finite and >= min_std (", min_std, "), got ", max_std);
  }
};

/// The units PopArt normalises in at one moment: values normalised then are
/// (G - mean) / stddev. Record them with a rollout's value predictions and
/// hand them back to PopArtT::renormalize().
struct PopArtStats {
  double mean = 0.0;
  double stddev = 1.0;
};

/// PopArt (van Hasselt et al. 2016): the value head predicts normalised
/// returns (G - mu) / sigma; when mu and sigma move, the head's last Linear
/// layer is rescaled (W' = W sigma / sigma', b' = (sigma b + mu - mu') / sigma')
/// so that the unnormalised predictions sigma V + mu stay the same. Train the
/// value loss on normalize(returns) against the head's raw output, and read
/// denormalize(output) as the value for GAE. With Adam, the optimiser's moments
/// for the rescaled layer are left as they are (the paper's derivation is for SGD).
template <class Scalar>
class PopArtT {
 public:
  explicit PopArtT(PopArtOptions options = {}) : options_(options) { options_.validate(); }

  double mean() const { return mu_; }
  double stddev() const { return sigma_; }
  std::int64_t count() const { return count_; }
  /// The current units, to record next to values normalised now.
  PopArtStats stats() const { return {mu_, sigma_}; }

  /// The statistics before the last update (equal to the current ones before any).
  double previous_mean() const { return mu_prev_; }
  double previous_stddev() const { return sigma_prev_; }

  /// (G - mu) / sigma of every entry. A matrix (e.g. T x E returns) is read
  /// row by row, so entry t * E + e of the result is (t, e), the flat order of
  /// every RL header.
  template <class Derived>
  Vector<Scalar> normalize(const Eigen::MatrixBase<Derived>& g) const {
    const Eigen::ArrayXd x = flat(g, "gea::PopArt::normalize()", "returns");
    return ((x - mu_) / sigma_).matrix().template cast<Scalar>();
  }
  /// sigma v + mu of every entry, in the same row-by-row order.
  template <class Derived>
  Vector<Scalar> denormalize(const Eigen::MatrixBase<Derived>& v) const {
    const Eigen::ArrayXd x = flat(v, "gea::PopArt::denormalize()", "values");
    return (x * sigma_ + mu_).matrix().template cast<Scalar>();
  }
  /// Values normalised in the units `recorded` (stats() when they were
  /// predicted), expressed in the current ones: (sigma_r v + mu_r - mu) / sigma.
  /// A rollout's old value predictions need this before they enter a clipped
  /// value loss next to predictions of the rescaled head; the rescaled head
  /// gives these numbers for the rollout's inputs however many updates came in
  /// between (only the statistics that normalised the values matter, which is
  /// why they are passed back rather than assumed to be the last update's).
  /// Read row by row like normalize().
  template <class Derived>
  Vector<Scalar> renormalize(const Eigen::MatrixBase<Derived>& old_values, const PopArtStats& recorded) const {
    static constexpr const char* where = "gea::PopArt::renormalize()";
    if (!std::isfinite(recorded.mean) || !(recorded.stddev > 0.0) || !std::isfinite(recorded.stddev))
      detail::fail<value_error>(where, ": the recorded statistics need a finite mean and a finite stddev > 0, got ",
                                recorded.mean, " and ", recorded.stddev);
    const Eigen::ArrayXd x = flat(old_values, where, "old_values");
    return ((x * recorded.stddev + recorded.mean - mu_) / sigma_).matrix().template cast<Scalar>();
  }

  /// Folds a batch of (unnormalised) returns into the statistics, without
  /// touching any layer (ART alone). A matrix (T x E) counts every entry.
  template <class Derived>
  void update_statistics(const Eigen::MatrixBase<Derived>& returns) {
    static constexpr const char* where = "gea::PopArt::update_statistics()";
    fold(flat(returns, where, "returns"), where);
  }

  /// The same from a batch's moments: the mean and the mean square of its
  /// `count` returns (data-parallel training reduces them over the ranks:
  /// gea/rl/distributed.hpp).
  void update_statistics(double mean, double mean_square, std::int64_t count) {
    fold_moments(mean, mean_square, count, "gea::PopArt::update_statistics()");
  }

  /// Updates the statistics and rescales the output layer (weight [K x in], bias [K]).
  template <class Derived>
  void update(const Eigen::MatrixBase<Derived>& returns, Eigen::Ref<RowMatrix<Scalar>> weight,
              VectorRef<Scalar> bias) {
    static constexpr const char* where = "gea::PopArt::update()";
    if (bias.size() != weight.rows())
      detail::fail<shape_error>(where, ": bias has ", bias.size(), " entries for a weight of ", weight.rows(),
                                " rows");
    fold(flat(returns, where, "returns"), where);
    rescale(weight, bias);
  }

  /// The same from a batch's moments (see update_statistics()).
  void update(double mean, double mean_square, std::int64_t count, Eigen::Ref<RowMatrix<Scalar>> weight,
              VectorRef<Scalar> bias) {
    static constexpr const char* where = "gea::PopArt::update()";
    if (bias.size() != weight.rows())
      detail::fail<shape_error>(where, ": bias has ", bias.size(), " entries for a weight of ", weight.rows(),
                                " rows");
    fold_moments(mean, mean_square, count, where);
    rescale(weight, bias);
  }

  /// The same on an MLP's last layer.
  template <class Derived>
  void update(const Eigen::MatrixBase<Derived>& returns, MlpT<Scalar>& value_head) {
    const Index last = value_head.num_layers() - 1;
    update(returns, value_head.weight(last), value_head.bias(last));
  }

 private:
  // Every entry in row-major order (Eigen's reshaped() would go column by
  // column), in double, each checked finite.
  template <class Derived>
  static Eigen::ArrayXd flat(const Eigen::MatrixBase<Derived>& m, const char* where, const char* what) {
    const auto& d = m.derived();
    Eigen::ArrayXd x(d.size());
    for (Index r = 0, k = 0; r < d.rows(); ++r)
      for (Index c = 0; c < d.cols(); ++c, ++k) {
        x(k) = double(d(r, c));
        if (!std::isfinite(x(k)))
          detail::fail<value_error>(where, ": ", what, " has a non-finite value (", x(k), ") at flat index ", k,
                                    " (row ", r, ", column ", c, ")");
      }
    return x;
  }

  void fold(const Eigen::ArrayXd& g, const char* where) {
    if (g.size() == 0) detail::fail<shape_error>(where, ": no returns");
    fold_moments(g.mean(), g.square().mean(), g.size(), where);
  }

  void fold_moments(double m1, double m2, std::int64_t n, const char* where) {
    if (n < 1) detail::fail<shape_error>(where, ": no returns");
    if (!std::isfinite(m1) || !std::isfinite(m2) || !(m2 >= 0.0))
      detail::fail<value_error>(where, ": the returns' moments must be finite (mean square >= 0), got ", m1, " and ",
                                m2);
    mu_prev_ = mu_;
    sigma_prev_ = sigma_;
    const double w = options_.beta > 0.0 ? options_.beta : double(n) / double(count_ + n);
    mu_ += w * (m1 - mu_);
    nu_ += w * (m2 - nu_);
    count_ += n;
    sigma_ = std::clamp(std::sqrt(std::max(nu_ - mu_ * mu_, 0.0)), options_.min_std, options_.max_std);
  }

  void rescale(Eigen::Ref<RowMatrix<Scalar>> weight, VectorRef<Scalar> bias) const {
    weight *= Scalar(sigma_prev_ / sigma_);
    for (Index k = 0; k < bias.size(); ++k)
      bias(k) = Scalar((sigma_prev_ * double(bias(k)) + mu_prev_ - mu_) / sigma_);
  }

  PopArtOptions options_;
  double mu_ = 0.0, nu_ = 1.0, sigma_ = 1.0;
  double mu_prev_ = 0.0, sigma_prev_ = 1.0;
  std::int64_t count_ = 0;
};

using PopArt = PopArtT<float>;
using PopArtD = PopArtT<double>;

/// A batch's returns of one task: their mean, mean square and count (0: the
/// task has no return in the batch).
struct ReturnMoments {
  double mean = 0.0;
  double mean_square = 0.0;
  std::int64_t count = 0;
};

namespace detail {

// Per task k: sums[3k] the count of its returns, sums[3k + 1] their sum,
// sums[3k + 2] their sum of squares (sums holds 3 entries per task, zeroed here).
inline void task_return_sums(const ConstVectorRef<double>& g, const ConstVectorRef<std::int32_t>& ids, double* sums,
                             Index tasks) {
  std::fill(sums, sums + 3 * tasks, 0.0);
  for (Index i = 0; i < g.size(); ++i) {
    double* m = sums + 3 * ids(i);
    m[0] += 1.0;
    m[1] += g(i);
    m[2] += g(i) * g(i);
  }
}

inline std::vector<ReturnMoments> task_return_moments(const double* sums, Index tasks) {
  std::vector<ReturnMoments> m(static_cast<std::size_t>(tasks));
  for (Index k = 0; k < tasks; ++k) {
    const double* s = sums + 3 * k;
    if (s[0] > 0) m[std::size_t(k)] = {s[1] / s[0], s[2] / s[0], std::int64_t(s[0])};
  }
  return m;
}

}  // namespace detail

/// Multi-task PopArt (Hessel et al. 2019, "Multi-task Deep Reinforcement
/// Learning with PopArt"): each of K tasks keeps its own mu, nu and sigma, the
/// value head has one output per task (last layer weight [K x in], bias [K]),
/// and an update rescales each task's row with that task's statistics alone,
/// so every task's unnormalised predictions sigma_k V_k + mu_k stay the same.
/// A task absent from a batch keeps its statistics and its row. One pooled
/// scale instead would shrink the normalised values (and so the value loss and
/// its gradient) of a task with small returns next to one with large returns.
/// Steps carry their task id (TaskIdVector, or a T x E matrix of ids read row
/// by row like the returns); each step reads its task's output
/// (task_outputs()) and its value gradient goes back to that output alone
/// (task_outputs_gradient()).
template <class Scalar>
class MultiTaskPopArtT {
 public:
  explicit MultiTaskPopArtT(Index num_tasks, PopArtOptions options = {}) {
    options.validate();
    if (num_tasks < 1)
      detail::fail<value_error>("gea::MultiTaskPopArt::MultiTaskPopArt(): num_tasks must be >= 1, got ", num_tasks);
    tasks_.assign(std::size_t(num_tasks), PopArtT<Scalar>(options));
  }

  Index num_tasks() const { return Index(tasks_.size()); }
  /// Task k's PopArt statistics (mean(), stddev(), count(), previous_*()).
  const PopArtT<Scalar>& task(Index k) const { return tasks_[std::size_t(check_task(k, "task"))]; }
  double mean(Index k) const { return task(k).mean(); }
  double stddev(Index k) const { return task(k).stddev(); }
  std::int64_t count(Index k) const { return task(k).count(); }
  /// Every task's current units, to record next to values normalised now.
  std::vector<PopArtStats> stats() const {
    std::vector<PopArtStats> s;
    for (const auto& t : tasks_) s.push_back(t.stats());
    return s;
  }

  /// (G - mu_k) / sigma_k of every entry, k its task; flat t * E + e.
  template <class DR, class DT>
  Vector<Scalar> normalize(const Eigen::MatrixBase<DR>& returns, const Eigen::MatrixBase<DT>& task_ids) const {
    return map(returns, task_ids, "gea::MultiTaskPopArt::normalize()", "returns",
               [](const PopArtT<Scalar>& t, double g) { return (g - t.mean()) / t.stddev(); });
  }
  /// sigma_k v + mu_k of every entry.
  template <class DV, class DT>
  Vector<Scalar> denormalize(const Eigen::MatrixBase<DV>& values, const Eigen::MatrixBase<DT>& task_ids) const {
    return map(values, task_ids, "gea::MultiTaskPopArt::denormalize()", "values",
               [](const PopArtT<Scalar>& t, double v) { return v * t.stddev() + t.mean(); });
  }
  /// Values normalised in the units `recorded` (stats() when they were
  /// predicted) in the current ones, per task (PopArt::renormalize()).
  template <class DV, class DT>
  Vector<Scalar> renormalize(const Eigen::MatrixBase<DV>& old_values, const Eigen::MatrixBase<DT>& task_ids,
                             const std::vector<PopArtStats>& recorded) const {
    static constexpr const char* where = "gea::MultiTaskPopArt::renormalize()";
    if (Index(recorded.size()) != num_tasks())
      detail::fail<shape_error>(where, ": recorded has the statistics of ", recorded.size(), " tasks, expected ",
                                num_tasks());
    for (std::size_t k = 0; k < recorded.size(); ++k)
      if (!std::isfinite(recorded[k].mean) || !(recorded[k].stddev > 0.0) || !std::isfinite(recorded[k].stddev))
        detail::fail<value_error>(where, ": the recorded statistics of task ", k,
                                  " need a finite mean and a finite stddev > 0, got ", recorded[k].mean, " and ",
                                  recorded[k].stddev);
    Vector<double> v;
    Vector<std::int32_t> ids;
    detail::task_lists(old_values, task_ids, std::int32_t(num_tasks()), v, ids, where, "old_values");
    Vector<Scalar> out(v.size());
    for (Index i = 0; i < v.size(); ++i) {
      const PopArtStats& r = recorded[std::size_t(ids(i))];
      const PopArtT<Scalar>& t = tasks_[std::size_t(ids(i))];
      out(i) = Scalar((v(i) * r.stddev + r.mean - t.mean()) / t.stddev());
    }
    return out;
  }

  /// Each step's own task's output: entry i is outputs(i, task_ids(i)) of the
  /// value head's N x K outputs.
  template <class DO, class DT>
  Vector<Scalar> task_outputs(const Eigen::MatrixBase<DO>& outputs, const Eigen::MatrixBase<DT>& task_ids) const {
    static constexpr const char* where = "gea::MultiTaskPopArt::task_outputs()";
    const Vector<std::int32_t> ids = step_tasks(outputs.rows(), task_ids, where);
    if (outputs.cols() != num_tasks())
      detail::fail<shape_error>(where, ": outputs must have one column per task (", num_tasks(), "), got ",
                                outputs.rows(), " x ", outputs.cols());
    Vector<Scalar> out(outputs.rows());
    for (Index i = 0; i < out.size(); ++i) out(i) = Scalar(outputs(i, ids(i)));
    return out;
  }
  /// The gradient of the value head's N x K outputs from that of each step's
  /// own output (d_values, as PpoResult::d_values): column task_ids(i) of row
  /// i, zero elsewhere.
  template <class DD, class DT>
  RowMatrix<Scalar> task_outputs_gradient(const Eigen::MatrixBase<DD>& d_values,
                                          const Eigen::MatrixBase<DT>& task_ids) const {
    static constexpr const char* where = "gea::MultiTaskPopArt::task_outputs_gradient()";
    if (d_values.rows() != 1 && d_values.cols() != 1)
      detail::fail<shape_error>(where, ": d_values must be a vector (one entry per step), got ", d_values.rows(),
                                " x ", d_values.cols());
    const Vector<std::int32_t> ids = step_tasks(d_values.size(), task_ids, where);
    RowMatrix<Scalar> d = RowMatrix<Scalar>::Zero(d_values.size(), num_tasks());
    for (Index i = 0; i < d_values.size(); ++i) d(i, ids(i)) = Scalar(d_values.derived()(i));
    return d;
  }

  /// Folds each task's returns into its own statistics, touching no layer.
  template <class DR, class DT>
  void update_statistics(const Eigen::MatrixBase<DR>& returns, const Eigen::MatrixBase<DT>& task_ids) {
    const std::vector<ReturnMoments> m = moments(returns, task_ids, "gea::MultiTaskPopArt::update_statistics()");
    for (std::size_t k = 0; k < m.size(); ++k)
      if (m[k].count > 0) tasks_[k].update_statistics(m[k].mean, m[k].mean_square, m[k].count);
  }

  /// Updates each task present in the batch and rescales its row of the
  /// output layer (weight [K x in], bias [K]).
  template <class DR, class DT>
  void update(const Eigen::MatrixBase<DR>& returns, const Eigen::MatrixBase<DT>& task_ids,
              Eigen::Ref<RowMatrix<Scalar>> weight, VectorRef<Scalar> bias) {
    static constexpr const char* where = "gea::MultiTaskPopArt::update()";
    check_layer(weight, bias, where);
    update(moments(returns, task_ids, where), weight, bias);
  }
  /// The same from each task's moments (data-parallel training reduces them
  /// over the ranks: gea/rl/distributed.hpp); count 0 leaves a task alone.
  void update(const std::vector<ReturnMoments>& per_task, Eigen::Ref<RowMatrix<Scalar>> weight,
              VectorRef<Scalar> bias) {
    static constexpr const char* where = "gea::MultiTaskPopArt::update()";
    check_layer(weight, bias, where);
    if (Index(per_task.size()) != num_tasks())
      detail::fail<shape_error>(where, ": moments of ", per_task.size(), " tasks, expected ", num_tasks());
    for (std::size_t k = 0; k < per_task.size(); ++k)
      if (per_task[k].count < 0)
        detail::fail<value_error>(where, ": task ", k, " has a count of ", per_task[k].count);
    for (std::size_t k = 0; k < per_task.size(); ++k) {
      const ReturnMoments& m = per_task[k];
      if (m.count == 0) continue;
      PopArtT<Scalar>& t = tasks_[k];
      t.update_statistics(m.mean, m.mean_square, m.count);
      const Index row = Index(k);
      weight.row(row) *= Scalar(t.previous_stddev() / t.stddev());
      bias(row) = Scalar((t.previous_stddev() * double(bias(row)) + t.previous_mean() - t.mean()) / t.stddev());
    }
  }
  /// The same on an MLP's last layer (K outputs).
  template <class DR, class DT>
  void update(const Eigen::MatrixBase<DR>& returns, const Eigen::MatrixBase<DT>& task_ids,
              MlpT<Scalar>& value_head) {
    const Index last = value_head.num_layers() - 1;
    update(returns, task_ids, value_head.weight(last), value_head.bias(last));
  }

 private:
  Index check_task(Index k, const char* what) const {
    if (k < 0 || k >= num_tasks())
      detail::fail<value_error>("gea::MultiTaskPopArt::", what, "(): task ", k, " is outside [0, ", num_tasks(), ")");
    return k;
  }

  void check_layer(const Eigen::Ref<RowMatrix<Scalar>>& weight, const VectorRef<Scalar>& bias,
                   const char* where) const {
    if (weight.rows() != num_tasks() || bias.size() != num_tasks())
      detail::fail<shape_error>(where, ": the output layer must have one output per task (", num_tasks(),
                                "), got a weight of ", weight.rows(), " rows and a bias of ", bias.size());
  }

  // The ids of `steps` steps (a vector or a T x E matrix read row by row).
  template <class DT>
  Vector<std::int32_t> step_tasks(Index steps, const Eigen::MatrixBase<DT>& task_ids, const char* where) const {
    Vector<double> unused = Vector<double>::Zero(task_ids.size());
    Vector<double> flat;
    Vector<std::int32_t> ids;
    detail::task_lists(unused, task_ids, std::int32_t(num_tasks()), flat, ids, where, "the steps");
    if (ids.size() != steps)
      detail::fail<shape_error>(where, ": task_ids has ", ids.size(), " entries for ", steps, " steps");
    return ids;
  }

  template <class DV, class DT, class F>
  Vector<Scalar> map(const Eigen::MatrixBase<DV>& values, const Eigen::MatrixBase<DT>& task_ids, const char* where,
                     const char* what, F f) const {
    Vector<double> v;
    Vector<std::int32_t> ids;
    detail::task_lists(values, task_ids, std::int32_t(num_tasks()), v, ids, where, what);
    Vector<Scalar> out(v.size());
    for (Index i = 0; i < v.size(); ++i) out(i) = Scalar(f(tasks_[std::size_t(ids(i))], v(i)));
    return out;
  }

  template <class DR, class DT>
  std::vector<ReturnMoments> moments(const Eigen::MatrixBase<DR>& returns, const Eigen::MatrixBase<DT>& task_ids,
                                     const char* where) const {
    Vector<double> g;
    Vector<std::int32_t> ids;
    detail::task_lists(returns, task_ids, std::int32_t(num_tasks()), g, ids, where, "returns");
    if (g.size() == 0) detail::fail<shape_error>(where, ": no returns");
    std::vector<double> sums(3 * tasks_.size());
    detail::task_return_sums(g, ids, sums.data(), num_tasks());
    return detail::task_return_moments(sums.data(), num_tasks());
  }

  std::vector<PopArtT<Scalar>> tasks_;
};

using MultiTaskPopArt = MultiTaskPopArtT<float>;
using MultiTaskPopArtD = MultiTaskPopArtT<double>;

}  // namespace gea
