// gea/rl/distributed.hpp: PPO data-parallel over a Communicator.
//
// GEA ran its RL stage on 64 GPUs (docs/paper.md, "RL stage"). Here each rank
// steps its own environments and computes the PPO loss on its share of every
// minibatch; what one process with all the environments would compute over
// the whole minibatch comes from three reductions: the advantages normalised
// with the global mean and standard deviation (normalize_advantages(), then
// ppo_loss() with normalize_advantages = false), the gradients averaged
// (gea::average_gradients() in gea/distributed/communicator.hpp), and PopArt's statistics
// from every rank's returns (popart_update()).
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <cstdint>

#include "gea/distributed/communicator.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/nn/mlp.hpp"
#include "gea/rl/popart.hpp"
#include "gea/rl/ppo_loss.hpp"

namespace gea {

/// The advantages' mean and unbiased standard deviation over every rank.
struct AdvantageMoments {
  double mean = 0;
  double std = 0;
  double count = 0;
};

namespace detail {

template <class Scalar>
AdvantageMoments advantage_moments(Communicator& comm, const Eigen::Ref<const Vector<Scalar>>& advantages) {
  static constexpr const char* where = "gea::advantage_moments()";
  detail::require_finite(advantages, where, "advantages");
  const Eigen::ArrayXd a = advantages.template cast<double>().array();
  double first[2] = {a.sum(), double(a.size())};
  comm.all_reduce_sum(first, 2);
  if (first[1] < 2)
    detail::fail<value_error>(where, ": advantage normalisation needs at least 2 steps over all ranks, got ", first[1]);
  const double mean = first[0] / first[1];
  double squares = (a - mean).square().sum();
  comm.all_reduce_sum(&squares, 1);
  return {mean, std::sqrt(squares / (first[1] - 1)), first[1]};
}

template <class Scalar>
AdvantageMoments normalize_advantages(Communicator& comm, Eigen::Ref<Vector<Scalar>> advantages) {
  const AdvantageMoments m = detail::advantage_moments<Scalar>(comm, advantages);
  const double scale = 1.0 / (m.std + advantage_norm_eps);
  for (Index i = 0; i < advantages.size(); ++i) advantages(i) = Scalar((double(advantages(i)) - m.mean) * scale);
  return m;
}

template <class Scalar>
void popart_update(Communicator& comm, PopArtT<Scalar>& popart, const Eigen::Ref<const Vector<Scalar>>& returns,
                   Eigen::Ref<RowMatrix<Scalar>> weight, Eigen::Ref<Vector<Scalar>> bias) {
  static constexpr const char* where = "gea::popart_update()";
  detail::require_finite(returns, where, "returns");
  const Eigen::ArrayXd g = returns.template cast<double>().array();
  double moments[3] = {double(g.size()), g.sum(), g.square().sum()};
  comm.all_reduce_sum(moments, 3);
  if (moments[0] < 1) detail::fail<shape_error>(where, ": no returns on any rank");
  popart.update(moments[1] / moments[0], moments[2] / moments[0], std::int64_t(moments[0]), weight, bias);
}

}  // namespace detail

/// The mean and unbiased standard deviation of every rank's advantages, in
/// two passes as ppo_loss() computes them on one batch: one all-reduce for
/// the sum and count, one for the squared deviations.
inline AdvantageMoments advantage_moments(Communicator& comm, const Eigen::Ref<const Vector<float>>& advantages) {
  return detail::advantage_moments<float>(comm, advantages);
}
inline AdvantageMoments advantage_moments(Communicator& comm, const Eigen::Ref<const Vector<double>>& advantages) {
  return detail::advantage_moments<double>(comm, advantages);
}

/// advantages <- (advantages - mean) / (std + advantage_norm_eps) with the
/// moments of every rank's advantages: each rank passes its share of one
/// minibatch (ppo_loss() normalises per minibatch), then calls ppo_loss()
/// with normalize_advantages = false. Returns the moments.
inline AdvantageMoments normalize_advantages(Communicator& comm, Eigen::Ref<Vector<float>> advantages) {
  return detail::normalize_advantages<float>(comm, advantages);
}
inline AdvantageMoments normalize_advantages(Communicator& comm, Eigen::Ref<Vector<double>> advantages) {
  return detail::normalize_advantages<double>(comm, advantages);
}

/// PopArt::update() with the statistics of every rank's returns (one
/// all-reduce of their count, sum and sum of squares), so that every rank's
/// PopArt and rescaled output layer (weight [K x in], bias [K]) stay equal.
/// On one process it computes exactly what PopArt::update() does.
inline void popart_update(Communicator& comm, PopArt& popart, const Eigen::Ref<const Vector<float>>& returns,
                          Eigen::Ref<RowMatrix<float>> weight, Eigen::Ref<Vector<float>> bias) {
  detail::popart_update<float>(comm, popart, returns, weight, bias);
}
inline void popart_update(Communicator& comm, PopArtT<double>& popart, const Eigen::Ref<const Vector<double>>& returns,
                          Eigen::Ref<RowMatrix<double>> weight, Eigen::Ref<Vector<double>> bias) {
  detail::popart_update<double>(comm, popart, returns, weight, bias);
}
/// The same on an MLP value head's last layer.
inline void popart_update(Communicator& comm, PopArt& popart, const Eigen::Ref<const Vector<float>>& returns,
                          Mlp& value_head) {
  const Index last = value_head.num_layers() - 1;
  popart_update(comm, popart, returns, value_head.weight(last), value_head.bias(last));
}
inline void popart_update(Communicator& comm, PopArtT<double>& popart, const Eigen::Ref<const Vector<double>>& returns,
                          MlpT<double>& value_head) {
  const Index last = value_head.num_layers() - 1;
  popart_update(comm, popart, returns, value_head.weight(last), value_head.bias(last));
}

}  // namespace gea
