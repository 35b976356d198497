// gea/rl/minibatch.hpp: epochs x minibatches over a T x E rollout.
//
// GEA's RL stage (docs/paper.md, "RL stage"): 2 epochs of 6 minibatches.
#pragma once

#include <cstddef>
#include <cstdint>
#include <numeric>
#include <string_view>
#include <utility>
#include <vector>

#include "gea/detail/enum_names.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/random.hpp"

namespace gea {

/// Shuffle whole environments (each minibatch holds every step of its
/// environments, in time order: what a recurrent or in-context policy needs)
/// or single samples.
enum class MinibatchOver { samples, environments };

template <>
struct enum_names<MinibatchOver> {
  static constexpr const char* type = "gea::MinibatchOver";
  static constexpr detail::EnumName<MinibatchOver> table[] = {
      {MinibatchOver::samples, "samples"}, {MinibatchOver::environments, "environments"}
  };
};

struct MinibatchOptions {
  Index epochs = 2;       // GEA
  Index minibatches = 6;  // GEA, per epoch
  MinibatchOver over = MinibatchOver::samples;

  void validate() const {
    static constexpr const char* where = "gea::MinibatchOptions::validate()";
    if (epochs <= 0) detail::fail<value_error>(where, ": epochs must be > 0, got ", epochs);
    if (minibatches <= 0) detail::fail<value_error>(where, ": minibatches must be > 0, got ", minibatches);
    if (over != MinibatchOver::samples && over != MinibatchOver::environments)
      detail::fail<value_error>(where, ": over must be samples or environments, got ", int(over));
  }
};

/// Epochs x minibatches over a T x E rollout, reshuffled each epoch with the
/// caller's generator (the draws are on the caller's behalf: gea's randomness
/// rule). Indices are flat, t * E + e. When the units (samples or
/// environments) do not divide evenly, minibatch sizes differ by at most one
/// unit. The sampler holds no generator and no reference: it is its options
/// and the rollout's shape.
class MinibatchSampler {
 public:
  MinibatchSampler(Index steps, Index envs, MinibatchOptions options = {})
      : steps_(steps), envs_(envs), options_(options) {
    static constexpr const char* where = "gea::MinibatchSampler::MinibatchSampler()";
    options.validate();
    if (steps <= 0 || envs <= 0)
      detail::fail<shape_error>(where, ": the rollout is empty (", steps, " x ", envs, ")");
    const Index units = options.over == MinibatchOver::samples ? steps * envs : envs;
    if (options.minibatches > units)
      detail::fail<value_error>(where, ": ", options.minibatches, " minibatches over ", units,
                                options.over == MinibatchOver::samples ? " samples" : " environments",
                                " would leave some empty");
  }

  Index epochs() const { return options_.epochs; }
  Index minibatches() const { return options_.minibatches; }

  /// The next epoch's minibatches, shuffled with `rng`.
  std::vector<std::vector<Index>> next_epoch(Rng& rng) const {
    const bool by_env = options_.over == MinibatchOver::environments;
    std::vector<Index> units(std::size_t(by_env ? envs_ : steps_ * envs_));
    std::iota(units.begin(), units.end(), Index(0));
    rng.shuffle(units.begin(), units.end());
    const Index m = options_.minibatches, u = Index(units.size());
    std::vector<std::vector<Index>> out(static_cast<std::size_t>(m));
    for (Index k = 0; k < m; ++k) {
      auto& mb = out[std::size_t(k)];
      for (Index j = k * u / m; j < (k + 1) * u / m; ++j) {
        const Index unit = units[std::size_t(j)];
        if (!by_env) {
          mb.push_back(unit);
          continue;
        }
        for (Index t = 0; t < steps_; ++t) mb.push_back(t * envs_ + unit);
      }
    }
    return out;
  }

  /// All epochs, in order: epochs() * minibatches() index lists.
  std::vector<std::vector<Index>> schedule(Rng& rng) const {
    std::vector<std::vector<Index>> all;
    for (Index e = 0; e < options_.epochs; ++e)
      for (auto& mb : next_epoch(rng)) all.push_back(std::move(mb));
    return all;
  }

  const MinibatchOptions& options() const { return options_; }

 private:
  Index steps_, envs_;
  MinibatchOptions options_;
};

}  // namespace gea
