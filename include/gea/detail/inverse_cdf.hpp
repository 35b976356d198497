// gea/detail/inverse_cdf.hpp: the one inverse-CDF draw every sampler in gea
// uses (k-means++ seeding, token sampling, the dataset mixture).
//
// Offer the candidates in a fixed order with their non-negative weights; the
// pick is the first candidate whose running sum exceeds target = u * total,
// u uniform in [0, 1). Candidates of weight <= 0 are never picked. Rounding can
// leave the target at or past the last running sum (the caller's total and the
// running sum are summed in different orders): the pick is then the last
// candidate of positive weight, never one of zero weight.
#pragma once

#include <cstddef>

namespace gea::detail {

// Indices are std::ptrdiff_t, which is Eigen::Index (Eigen's default index type),
// named without <Eigen/Core> so that a sampler with no matrix (the dataset
// mixture) needs no Eigen.

class InverseCdf {
 public:
  explicit InverseCdf(double target) : target_(target) {}

  /// Offers candidate i of weight w; returns false once a pick is made, so a
  /// loop may stop early (offering more after that changes nothing).
  bool offer(std::ptrdiff_t i, double w) {
    if (pick_ >= 0) return false;
    if (!(w > 0.0)) return true;
    acc_ += w;
    last_ = i;
    if (acc_ > target_) pick_ = i;
    return pick_ < 0;
  }

  /// The pick, or -1 when no candidate had positive weight.
  std::ptrdiff_t result() const { return pick_ >= 0 ? pick_ : last_; }

 private:
  double target_;
  double acc_ = 0.0;
  std::ptrdiff_t pick_ = -1;
  std::ptrdiff_t last_ = -1;
};

}  // namespace gea::detail
