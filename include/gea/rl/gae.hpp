// gea/rl/gae.hpp: generalised advantage estimation over a T x E rollout.
//
// GEA's RL stage (docs/paper.md, "RL stage"): GAE with gamma 0.999 and
// lambda (the paper's tau) 0.95. A rollout is T x E (time x environments),
// row-major, so the flat index of (t, e) is t * E + e.
#pragma once

#include <Eigen/Core>

#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/rl/types.hpp"

namespace gea {

struct GaeOptions {
  double gamma = 0.999;  // GEA
  double lambda = 0.95;  // GEA's tau

  void validate() const {
    static constexpr const char* where = "gea::GaeOptions::validate()";
    if (!(gamma >= 0.0 && gamma <= 1.0))
      detail::fail<value_error>(where, ": gamma must be in [0, 1], got ", gamma);
    if (!(lambda >= 0.0 && lambda <= 1.0))
      detail::fail<value_error>(where, ": lambda must be in [0, 1], got ", lambda);
  }
};

template <class Scalar>
struct GaeResultT {
  RowMatrix<Scalar> advantages;  // T x E
  RowMatrix<Scalar> returns;     // advantages + values, the value targets
};
using GaeResult = GaeResultT<float>;
using GaeResultD = GaeResultT<double>;

namespace detail {

template <class Scalar>
GaeResultT<Scalar> gae(const Eigen::Ref<const RowMatrix<Scalar>>& rewards,
                       const Eigen::Ref<const RowMatrix<Scalar>>& values,
                       const Eigen::Ref<const RowMatrix<Scalar>>& next_values,
                       const Eigen::Ref<const StepFlagMatrix>& terminated,
                       const Eigen::Ref<const StepFlagMatrix>& truncated, const GaeOptions& options) {
  static constexpr const char* where = "gea::gae()";
  options.validate();
  const Index t_len = rewards.rows(), envs = rewards.cols();
  if (t_len == 0 || envs == 0)
    fail<shape_error>(where, ": the rollout is empty (", t_len, " x ", envs, ")");
  require_shape(values, t_len, envs, where, "values");
  require_shape(next_values, t_len, envs, where, "next_values");
  require_shape(terminated, t_len, envs, where, "terminated");
  require_shape(truncated, t_len, envs, where, "truncated");
  require_finite(rewards, where, "rewards");
  require_finite(values, where, "values");
  require_finite(next_values, where, "next_values");
  GaeResultT<Scalar> out{RowMatrix<Scalar>(t_len, envs), RowMatrix<Scalar>(t_len, envs)};
  const double gamma = options.gamma, gl = options.gamma * options.lambda;
  // Time outside, environments inside: each step reads and writes whole
  // contiguous rows (the other order strides by a row per access and was 28x
  // slower at 1024 x 1024). next_adv(e) is A_{t+1}; the last row has none and
  // bootstraps through delta.
  Eigen::Matrix<double, 1, Eigen::Dynamic> next_adv = Eigen::Matrix<double, 1, Eigen::Dynamic>::Zero(envs);
  for (Index t = t_len - 1; t >= 0; --t) {
    const bool last = t + 1 == t_len;
    for (Index e = 0; e < envs; ++e) {
      const bool done = terminated(t, e) || truncated(t, e);
      const double bootstrap = terminated(t, e) ? 0.0 : gamma * double(next_values(t, e));
      const double delta = double(rewards(t, e)) + bootstrap - double(values(t, e));
      const double carry = (last || done) ? 0.0 : gl * next_adv(e);
      next_adv(e) = delta + carry;
      out.advantages(t, e) = Scalar(next_adv(e));
      out.returns(t, e) = Scalar(next_adv(e) + double(values(t, e)));
    }
  }
  return out;
}

}  // namespace detail

/// Generalised advantage estimation over a T x E rollout.
///   delta_t = r_t + gamma * (1 - terminated_t) * V(s_{t+1}) - V(s_t)
///   A_t     = delta_t + gamma * lambda * (1 - done_t) * A_{t+1},  done = terminated | truncated
/// next_values(t, e) is the value of the observation that followed step t: for
/// a terminated or truncated step, the final observation before the reset. So
/// a time-limit truncation bootstraps from that value instead of counting as
/// death (Stable-Baselines3's and TorchRL's choice). The last row bootstraps
/// from next_values alone. returns = A + V.
inline GaeResultT<float> gae(const Eigen::Ref<const RowMatrix<float>>& rewards,
                             const Eigen::Ref<const RowMatrix<float>>& values,
                             const Eigen::Ref<const RowMatrix<float>>& next_values,
                             const Eigen::Ref<const StepFlagMatrix>& terminated,
                             const Eigen::Ref<const StepFlagMatrix>& truncated,
                             const GaeOptions& options = {}) {
  return detail::gae<float>(rewards, values, next_values, terminated, truncated, options);
}
inline GaeResultT<double> gae(const Eigen::Ref<const RowMatrix<double>>& rewards,
                              const Eigen::Ref<const RowMatrix<double>>& values,
                              const Eigen::Ref<const RowMatrix<double>>& next_values,
                              const Eigen::Ref<const StepFlagMatrix>& terminated,
                              const Eigen::Ref<const StepFlagMatrix>& truncated,
                              const GaeOptions& options = {}) {
  return detail::gae<double>(rewards, values, next_values, terminated, truncated, options);
}

}  // namespace gea
