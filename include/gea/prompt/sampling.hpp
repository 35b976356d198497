// gea/prompt/sampling.hpp: which steps go into a training sequence: a dataset, a
// trajectory in it, then a span of the context length in that trajectory.
//
// docs/paper.md, "Training sequences": a batch samples a dataset, a random
// trajectory, then a random span of the context length (c = 3 in SFT).
// Datasets are weighted equally except OpenX x2, Procgen x2 and VQA x3. Every
// draw comes from gea::Rng, so a seed gives the same draws on every platform.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "gea/detail/enum_names.hpp"
#include "gea/detail/inverse_cdf.hpp"
#include "gea/error.hpp"
#include "gea/random.hpp"

namespace gea {

/// Steps [begin, begin + length) of trajectory `trajectory`.
struct StepSpan {
  std::size_t trajectory = 0;
  std::size_t begin = 0;
  std::size_t length = 0;
  bool operator==(const StepSpan& o) const {
    return trajectory == o.trajectory && begin == o.begin && length == o.length;
  }
  bool operator!=(const StepSpan& o) const { return !(*this == o); }
};

/// How a span is placed in its trajectory.
///  - windows: a full window of `context` steps, its start uniform among the
///    L - context + 1 valid starts (GEA's "random span of the context length").
///    Every step is inside some window, but a step before c - 1 is never the
///    last step of one.
///  - end_steps: the span's last step uniform among all L steps, the window
///    clipped at the trajectory's start (begin = max(0, end + 1 - context)).
///    Every step is the last one with probability 1 / L: what a loss on the
///    last step only (LossOn::last_step) needs to train every step. gea's
///    choice, the paper does not say how it samples for such a loss.
enum class SpanDraw { windows, end_steps };

template <>
struct enum_names<SpanDraw> {
  static constexpr const char* type = "gea::SpanDraw";
  static constexpr detail::EnumName<SpanDraw> table[] = {
      {SpanDraw::windows, "windows"}, {SpanDraw::end_steps, "end_steps"}
  };
};

/// A trajectory uniformly at random, then a span in it (SpanDraw). With
/// windows, a trajectory shorter than the context gives its whole length
/// (begin 0, length L), so a sequence is never padded with steps that do not
/// exist.
class SpanSampler {
 public:
  /// `lengths[i]` is the number of steps of trajectory i. No trajectories, a
  /// trajectory of length 0 or a context of 0 is a value_error.
  SpanSampler(std::vector<std::size_t> lengths, std::size_t context, SpanDraw draw = SpanDraw::windows)
      : lengths_(std::move(lengths)), context_(context), draw_(draw) {
    static constexpr const char* where = "gea::SpanSampler";
    if (context_ == 0) detail::fail<value_error>(where, ": the context length must be positive, got 0");
    if (lengths_.empty()) detail::fail<value_error>(where, ": the dataset has no trajectories");
    for (std::size_t i = 0; i < lengths_.size(); ++i)
      if (lengths_[i] == 0) detail::fail<value_error>(where, ": trajectory ", i, " has no steps");
  }

  StepSpan sample(Rng& rng) const {
    StepSpan s;
    s.trajectory = std::size_t(rng.below(lengths_.size()));
    const std::size_t len = lengths_[s.trajectory];
    if (draw_ == SpanDraw::end_steps) {
      const std::size_t end = std::size_t(rng.below(len));  // the span's last step
      s.begin = end + 1 > context_ ? end + 1 - context_ : 0;
      s.length = end + 1 - s.begin;
      return s;
    }
    if (len <= context_) {
      s.length = len;
      return s;
    }
    s.begin = std::size_t(rng.below(len - context_ + 1));
    s.length = context_;
    return s;
  }

  std::size_t context() const { return context_; }
  SpanDraw draw() const { return draw_; }
  std::size_t trajectories() const { return lengths_.size(); }
  const std::vector<std::size_t>& lengths() const { return lengths_; }

 private:
  std::vector<std::size_t> lengths_;
  std::size_t context_;
  SpanDraw draw_;
};

/// One dataset of a mixture: its name, weight and trajectory lengths.
struct MixtureDataset {
  std::string name;
  double weight = 1.0;
  std::vector<std::size_t> trajectory_lengths;
};

/// GEA's weight of a dataset: 2 for OpenX and Procgen, 3 for VQA, 1 for any
/// other. gea's rule for names (the paper names no datasets by string): a name
/// belongs to a family when it is the family's name exactly or starts with the
/// family's name and '/', so "vqa" and "vqa/textvqa" get 3, "openx/fractal" 2,
/// while "vqa_like", "VQA" or "openxx" get 1. The match is case-sensitive.
/// The weights are per dataset: pool OpenX's subsets (and Procgen's games) into
/// one dataset rather than weighting each of them.
inline double gea_mixture_weight(std::string_view dataset) {
  auto in_family = [&](std::string_view family) {
    return dataset.substr(0, family.size()) == family &&
           (dataset.size() == family.size() || dataset[family.size()] == '/');
  };
  if (in_family("openx") || in_family("procgen")) return 2.0;
  if (in_family("vqa")) return 3.0;
  return 1.0;
}

struct MixtureDraw {
  std::size_t dataset = 0;
  StepSpan span;
  bool operator==(const MixtureDraw& o) const { return dataset == o.dataset && span == o.span; }
  bool operator!=(const MixtureDraw& o) const { return !(*this == o); }
};

/// A dataset with probability weight / (sum of weights), then a span in it.
///
/// The dataset is the first whose cumulative weight exceeds u * total for one
/// uniform01() draw u: sums and one product of doubles, no fused multiply-add
/// to differ between compilers, and no modulo. Probabilities are realised to
/// 2^-53, far below what any run can measure; trajectories and starts are
/// exact (Rng::below).
class MixtureSampler {
 public:
  /// No datasets, a weight that is not a positive finite number, or a dataset
  /// with no trajectories is a value_error naming the dataset.
  MixtureSampler(std::vector<MixtureDataset> datasets, std::size_t context, SpanDraw draw = SpanDraw::windows) {
    static constexpr const char* where = "gea::MixtureSampler";
    if (datasets.empty()) detail::fail<value_error>(where, ": no datasets");
    if (context == 0) detail::fail<value_error>(where, ": the context length must be positive, got 0");
    double total = 0.0;
    for (std::size_t i = 0; i < datasets.size(); ++i) {
      MixtureDataset& d = datasets[i];
      if (!(d.weight > 0.0) || !std::isfinite(d.weight))
        detail::fail<value_error>(where, ": dataset ", i, " ('", d.name,
                                  "') has weight ", d.weight, ", expected a positive finite number");
      if (d.trajectory_lengths.empty())
        detail::fail<value_error>(where, ": dataset ", i, " ('", d.name, "') is empty");
      try {
        spans_.emplace_back(std::move(d.trajectory_lengths), context, draw);
      } catch (const value_error& e) {
        detail::fail<value_error>(where, ": dataset ", i, " ('", d.name, "'): ", e.what());
      }
      total += d.weight;
      names_.push_back(std::move(d.name));
      weights_.push_back(d.weight);
    }
    total_ = total;
    if (!std::isfinite(total))
      detail::fail<value_error>(where, ": the weights sum to ", total);
  }

  std::size_t size() const { return spans_.size(); }
  const std::string& name(std::size_t i) const { return names_[checked(i, "gea::MixtureSampler::name()")]; }
  double weight(std::size_t i) const { return weights_[checked(i, "gea::MixtureSampler::weight()")]; }
  const SpanSampler& spans(std::size_t i) const { return spans_[checked(i, "gea::MixtureSampler::spans()")]; }

  /// weight / total per dataset.
  std::vector<double> probabilities() const {
    std::vector<double> p(weights_.size());
    for (std::size_t i = 0; i < p.size(); ++i) p[i] = weights_[i] / total_;
    return p;
  }

  std::size_t pick_dataset(Rng& rng) const {
    detail::InverseCdf draw(rng.uniform01() * total_);
    for (std::size_t i = 0; i < weights_.size() && draw.offer(std::ptrdiff_t(i), weights_[i]); ++i) {
    }
    return std::size_t(draw.result());
  }

  MixtureDraw sample(Rng& rng) const {
    MixtureDraw d;
    d.dataset = pick_dataset(rng);
    d.span = spans_[d.dataset].sample(rng);
    return d;
  }

  /// The share of `draws` datasets picks (from `rng`) that fell on each
  /// dataset, to set against probabilities().
  std::vector<double> realised_proportions(Rng& rng, std::size_t draws) const {
    if (draws == 0)
      detail::fail<value_error>("gea::MixtureSampler::realised_proportions(): draws must be positive");
    std::vector<std::size_t> counts(size(), 0);
    for (std::size_t i = 0; i < draws; ++i) ++counts[pick_dataset(rng)];
    std::vector<double> p(size());
    for (std::size_t i = 0; i < p.size(); ++i) p[i] = double(counts[i]) / double(draws);
    return p;
  }

 private:
  std::size_t checked(std::size_t i, const char* where) const {
    if (i >= size()) detail::fail<value_error>(where, ": dataset ", i, " is outside [0, ", size(), ")");
    return i;
  }

  std::vector<SpanSampler> spans_;
  double total_ = 0.0;  // the sum of the weights, in dataset order
  std::vector<double> weights_;
  std::vector<std::string> names_;
};

}  // namespace gea
