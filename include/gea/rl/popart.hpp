// gea/rl/popart.hpp: PopArt return normalisation for the value head.
//
// GEA normalises returns with PopArt in its RL stage (docs/paper.md, "RL stage").
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>

#include "gea/error.hpp"
#include "gea/matrix.hpp"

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
              Eigen::Ref<Vector<Scalar>> bias) {
    static constexpr const char* where = "gea::PopArt::update()";
    if (bias.size() != weight.rows())
      detail::fail<shape_error>(where, ": bias has ", bias.size(), " entries for a weight of ", weight.rows(),
                                " rows");
    fold(flat(returns, where, "returns"), where);
    rescale(weight, bias);
  }

  /// The same from a batch's moments (see update_statistics()).
  void update(double mean, double mean_square, std::int64_t count, Eigen::Ref<RowMatrix<Scalar>> weight,
              Eigen::Ref<Vector<Scalar>> bias) {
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

  void rescale(Eigen::Ref<RowMatrix<Scalar>> weight, Eigen::Ref<Vector<Scalar>> bias) const {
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

}  // namespace gea
