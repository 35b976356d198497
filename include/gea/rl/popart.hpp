// gea/rl/popart.hpp: PopArt return normalisation for the value head.
//
// GEA normalises returns with PopArt in its RL stage (gea_facts.md, "RL stage").
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>

#include "gea/error.hpp"
#include "gea/matrix.hpp"

namespace gea {

// Only the MlpT overload of PopArtT::update() touches an MLP; its body is
// compiled where it is called, with <gea/mlp.hpp> included by the caller.
template <class Scalar>
class MlpT;

struct PopArtOptions {
  /// Step size of the running statistics: 0 averages every return seen so far
  /// (exact running mean and variance); beta > 0 is the paper's exponential
  /// moving average, mu <- (1 - beta) mu + beta mean(G).
  double beta = 0.0;
  double min_std = 1e-4;  // van Hasselt et al. 2016 bound sigma to [1e-4, 1e6]
  double max_std = 1e6;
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
  explicit PopArtT(PopArtOptions options = {}) : options_(options) {
    static constexpr const char* where = "gea::PopArt::PopArt()";
    if (!(options.beta >= 0.0 && options.beta <= 1.0))
      detail::fail<value_error>(where, ": beta must be in [0, 1], got ", options.beta);
    if (!(options.min_std > 0.0) || !(options.max_std >= options.min_std) || !std::isfinite(options.max_std))
      detail::fail<value_error>(where, ": need 0 < min_std <= max_std < inf, got ", options.min_std, " and ",
                                options.max_std);
  }

  double mean() const { return mu_; }
  double stddev() const { return sigma_; }
  std::int64_t count() const { return count_; }

  template <class Derived>
  Vector<Scalar> normalize(const Eigen::MatrixBase<Derived>& g) const {
    return ((g.derived().reshaped().template cast<double>().array() - mu_) / sigma_).matrix().template cast<Scalar>();
  }
  template <class Derived>
  Vector<Scalar> denormalize(const Eigen::MatrixBase<Derived>& v) const {
    return (v.derived().reshaped().template cast<double>().array() * sigma_ + mu_).matrix().template cast<Scalar>();
  }

  /// Folds a batch of (unnormalised) returns into the statistics, without
  /// touching any layer (ART alone).
  void update_statistics(const Eigen::Ref<const Vector<Scalar>>& returns) {
    static constexpr const char* where = "gea::PopArt::update()";
    if (returns.size() == 0) detail::fail<shape_error>(where, ": no returns");
    detail::require_finite(returns, where, "returns");
    const Eigen::ArrayXd g = returns.template cast<double>().array();
    fold(g.mean(), g.square().mean(), g.size());
  }

  /// The same from a batch's moments: the mean and the mean square of its
  /// `count` returns (data-parallel training reduces them over the ranks:
  /// gea/rl/distributed.hpp).
  void update_statistics(double mean, double mean_square, std::int64_t count) {
    static constexpr const char* where = "gea::PopArt::update()";
    if (count < 1) detail::fail<shape_error>(where, ": no returns");
    if (!std::isfinite(mean) || !std::isfinite(mean_square) || !(mean_square >= 0.0))
      detail::fail<value_error>(where, ": the returns' moments must be finite (mean square >= 0), got ", mean,
                                " and ", mean_square);
    fold(mean, mean_square, count);
  }

  /// Updates the statistics and rescales the output layer (weight [K x in], bias [K]).
  void update(const Eigen::Ref<const Vector<Scalar>>& returns, Eigen::Ref<RowMatrix<Scalar>> weight,
              Eigen::Ref<Vector<Scalar>> bias) {
    if (bias.size() != weight.rows())
      detail::fail<shape_error>("gea::PopArt::update(): bias has ", bias.size(), " entries for a weight of ",
                                weight.rows(), " rows");
    const double mu_old = mu_, sigma_old = sigma_;
    update_statistics(returns);
    rescale(mu_old, sigma_old, weight, bias);
  }

  /// The same from a batch's moments (see update_statistics()).
  void update(double mean, double mean_square, std::int64_t count, Eigen::Ref<RowMatrix<Scalar>> weight,
              Eigen::Ref<Vector<Scalar>> bias) {
    if (bias.size() != weight.rows())
      detail::fail<shape_error>("gea::PopArt::update(): bias has ", bias.size(), " entries for a weight of ",
                                weight.rows(), " rows");
    const double mu_old = mu_, sigma_old = sigma_;
    update_statistics(mean, mean_square, count);
    rescale(mu_old, sigma_old, weight, bias);
  }

  /// The same on an MLP's last layer.
  void update(const Eigen::Ref<const Vector<Scalar>>& returns, MlpT<Scalar>& value_head) {
    const Index last = value_head.num_layers() - 1;
    update(returns, value_head.weight(last), value_head.bias(last));
  }

 private:
  void fold(double m1, double m2, std::int64_t n) {
    const double w = options_.beta > 0.0 ? options_.beta : double(n) / double(count_ + n);
    mu_ += w * (m1 - mu_);
    nu_ += w * (m2 - nu_);
    count_ += n;
    sigma_ = std::clamp(std::sqrt(std::max(nu_ - mu_ * mu_, 0.0)), options_.min_std, options_.max_std);
  }

  void rescale(double mu_old, double sigma_old, Eigen::Ref<RowMatrix<Scalar>> weight, Eigen::Ref<Vector<Scalar>> bias) {
    weight *= Scalar(sigma_old / sigma_);
    for (Index k = 0; k < bias.size(); ++k)
      bias(k) = Scalar((sigma_old * double(bias(k)) + mu_old - mu_) / sigma_);
  }

  PopArtOptions options_;
  double mu_ = 0.0, nu_ = 1.0, sigma_ = 1.0;
  std::int64_t count_ = 0;
};

using PopArt = PopArtT<float>;

}  // namespace gea
