// gea/rl/sft_loss.hpp: the SFT term kept during RL: token cross-entropy as
// Hugging Face's causal-LM loss computes it.
//
// GEA keeps the SFT loss with weight 0.1 in its RL stage (docs/paper.md, "RL stage").
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <utility>
#include <vector>

#include "gea/detail/softmax.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/rl/types.hpp"

namespace gea {

/// Token cross-entropy as Hugging Face's causal-LM loss computes it: the mean
/// over rows whose label is not ignore_index (-100) of -log softmax(logits)[label],
/// over all columns given. Row i is the position that predicts labels(i): the
/// one-position shift Hugging Face applies inside the model is the caller's.
/// GEA keeps this term on the action tokens during RL with weight 0.1
/// (gea_weight): form PPO + 0.1 * SFT by adding add_gradient(d_logits, 0.1).
template <class Scalar>
class SftLossT {
 public:
  using Matrix = RowMatrix<Scalar>;
  static constexpr double gea_weight = 0.1;

  explicit SftLossT(std::int32_t first_id = 0, std::int32_t ignore_index = -100)
      : first_id_(first_id), ignore_(ignore_index) {}

  /// The mean cross-entropy; keeps what add_gradient() needs.
  /// `labels` is a vector of one id per row (a matrix is a shape_error).
  template <class DL>
  double forward(const Eigen::Ref<const Matrix>& logits, const Eigen::MatrixBase<DL>& labels) {
    static constexpr const char* where = "gea::SftLoss::forward()";
    detail::require_vector(labels, where, "labels");
    const Index n = logits.rows(), v = logits.cols();
    if (labels.size() != n)
      detail::fail<shape_error>(where, ": ", labels.size(), " labels for ", n, " rows of logits");
    rows_.clear();  // a failed call leaves nothing to differentiate
    std::vector<Index>& rows = pending_rows_;  // kept, so repeated calls allocate nothing
    rows.clear();
    for (Index i = 0; i < n; ++i) {
      const std::int32_t y = std::int32_t(labels.derived()(i));
      if (y == ignore_) continue;
      if (y < first_id_ || std::int64_t(y) >= std::int64_t(first_id_) + v)
        detail::fail<value_error>(where, ": label ", y, " at row ", i, " is outside the logits' ids [",
                                  first_id_, ", ", std::int64_t(first_id_) + v, ") and is not ", ignore_, "");
      rows.push_back(i);
    }
    if (rows.empty())
      detail::fail<value_error>(where, ": every label is ", ignore_, ": no token to train");
    const Index m = Index(rows.size());
    probs_.resize(m, v);
    cols_.resize(m);
    double total = 0;
    for (Index k = 0; k < m; ++k) {
      const Index i = rows[std::size_t(k)];
      const detail::ShiftedExp<Scalar> s = detail::softmax(logits.row(i).array(), probs_.row(k).array());
      const double lse = double(s.max) + std::log(double(s.sum));
      if (!std::isfinite(lse) || !std::isfinite(double(s.max)))
        detail::fail<value_error>(where, ": logits row ", i, " has a NaN or infinite value");
      cols_(k) = std::int32_t(labels.derived()(i)) - first_id_;
      total += lse - double(logits(i, cols_(k)));
    }
    loss_ = total / double(m);
    rows_.swap(rows);
    return loss_;
  }

  double loss() const { return loss_; }
  /// How many rows were trained (labels not ignored).
  Index count() const { return Index(rows_.size()); }

  /// d_logits += scale * d loss / d logits: (softmax - onehot) / count on trained rows.
  void add_gradient(Eigen::Ref<Matrix> d_logits, double scale = 1.0) const {
    static constexpr const char* where = "gea::SftLoss::add_gradient()";
    if (rows_.empty()) detail::fail<logic_error>(where, ": call forward() first");
    if (d_logits.cols() != probs_.cols() || d_logits.rows() <= rows_.back())
      detail::fail<shape_error>(where, ": d_logits is ", d_logits.rows(), " x ", d_logits.cols(),
                                ", not the shape of the logits given to forward()");
    const auto w = Scalar(scale / double(rows_.size()));
    for (Index k = 0; k < Index(rows_.size()); ++k) {
      const Index i = rows_[std::size_t(k)];
      d_logits.row(i) += w * probs_.row(k);
      d_logits(i, cols_(k)) -= w;
    }
  }

 private:
  std::int32_t first_id_, ignore_;
  std::vector<Index> rows_, pending_rows_;
  Matrix probs_;
  TokenIdVector cols_;
  double loss_ = 0;
};

using SftLoss = SftLossT<float>;
using SftLossD = SftLossT<double>;

}  // namespace gea
