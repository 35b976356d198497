// gea/tokenizer/action.hpp: continuous actions of any embodiment, padded to one width,
// and the per-embodiment normalisers.
//
// GEA zero-pads every continuous action to 21 dims before its tokenizer and
// truncates the 21-d output from the right to the embodiment's own dim on the
// way back (docs/paper.md, "Action tokenizer" and "Native action dims"). The
// paper does not say how actions are normalised first; gea offers none,
// min-max to [-1, 1] from given bounds or from percentiles of data (OpenVLA
// uses the 1st/99th), and mean/std, chosen per embodiment.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <map>
#include <string>
#include <string_view>
#include <vector>

#include "gea/detail/enum_names.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"

namespace gea {

/// GEA's padded action width.
inline constexpr Index gea_padded_dim = 21;

/// N x d -> N x padded_dim, zeros on the right. d > padded_dim is a shape_error.
template <class Derived>
RowMatrix<typename Derived::Scalar> pad_actions(const Eigen::MatrixBase<Derived>& actions,
                                                Index padded_dim = gea_padded_dim) {
  if (actions.cols() > padded_dim)
    detail::fail<shape_error>("gea::pad_actions(): actions have ", actions.cols(),
                              " dims, more than the padded width ", padded_dim);
  RowMatrix<typename Derived::Scalar> out = RowMatrix<typename Derived::Scalar>::Zero(actions.rows(), padded_dim);
  out.leftCols(actions.cols()) = actions;
  return out;
}

/// N x padded -> N x d: the first d columns.
template <class Derived>
RowMatrix<typename Derived::Scalar> truncate_actions(const Eigen::MatrixBase<Derived>& padded, Index d) {
  if (d < 0 || d > padded.cols())
    detail::fail<shape_error>("gea::truncate_actions(): cannot keep ", d, " of ", padded.cols(), " dims");
  return padded.leftCols(d);
}

enum class NormKind { none, min_max, mean_std };

template <>
struct enum_names<NormKind> {
  static constexpr const char* type = "gea::NormKind";
  static constexpr detail::EnumName<NormKind> table[] = {
      {NormKind::none, "none"}, {NormKind::min_max, "min_max"}, {NormKind::mean_std, "mean_std"}
  };
};

/// What min_max normalisation does with values outside [low, high].
enum class OutOfRange {
  clip,        ///< clip to [-1, 1] (OpenVLA's choice; the default)
  extrapolate  ///< keep the linear map beyond [-1, 1]
};

template <>
struct enum_names<OutOfRange> {
  static constexpr const char* type = "gea::OutOfRange";
  static constexpr detail::EnumName<OutOfRange> table[] = {
      {OutOfRange::clip, "clip"}, {OutOfRange::extrapolate, "extrapolate"}
  };
};

/// Per-dimension affine normalisation of one embodiment's actions.
///
/// min_max: y = 2 (x - low) / (high - low) - 1, so [low, high] -> [-1, 1];
///   outside it, clipped to [-1, 1] or extrapolated (OutOfRange). A dim whose
///   bounds coincide (a constant dim) maps to 0 and back to low.
/// mean_std: y = (x - mean) / std; a dim of std 0 maps to 0 and back to mean.
/// Dims with `passthrough` set are left as they are (e.g. a +-1 gripper).
/// denormalize() inverts normalize() wherever no clipping happened.
class Normalizer {
 public:
  Normalizer() = default;

  /// No normalisation for a d-dim action.
  static Normalizer none(Index dim) {
    Normalizer n;
    n.kind_ = NormKind::none;
    n.a_ = Vector<double>::Zero(dim);
    n.b_ = Vector<double>::Ones(dim);
    n.passthrough_.assign(std::size_t(dim), false);
    return n;
  }

  /// [low, high] -> [-1, 1] per dim.
  static Normalizer min_max(const Vector<double>& low, const Vector<double>& high,
                            OutOfRange policy = OutOfRange::clip) {
    static constexpr const char* where = "gea::Normalizer::min_max()";
    if (low.size() != high.size())
      detail::fail<shape_error>(where, ": ", low.size(), " lower bounds but ", high.size(), " upper bounds");
    detail::require_finite(low.transpose(), where, "low");
    detail::require_finite(high.transpose(), where, "high");
    for (Index j = 0; j < low.size(); ++j)
      if (high(j) < low(j))
        detail::fail<value_error>(where, ": dim ", j, " has high ", high(j), " below low ", low(j));
    Normalizer n;
    n.kind_ = NormKind::min_max;
    n.policy_ = policy;
    n.a_ = low;
    n.b_ = high;
    n.passthrough_.assign(std::size_t(low.size()), false);
    return n;
  }

  /// Bounds from the lo_pct-th and hi_pct-th percentiles of `data` (N x d),
  /// linear interpolation between order statistics (numpy's default).
  ///
  /// A binary dim (exactly two distinct values in `data`, e.g. a +-1 gripper)
  /// takes its two values as bounds instead, so that they map to -1 and +1
  /// and decode back exactly: with percentiles, a value held by fewer than
  /// lo_pct% (or 100 - hi_pct%) of the rows would fall outside the bounds, and
  /// a minority under 1% would make the dim constant, decoding always to the
  /// majority side. keep_binary = false takes percentiles for every dim. (gea's
  /// choice; OpenVLA's statistics have no such rule.)
  template <class Derived>
  static Normalizer fit_min_max(const Eigen::MatrixBase<Derived>& data, double lo_pct = 1.0,
                                double hi_pct = 99.0, OutOfRange policy = OutOfRange::clip,
                                bool keep_binary = true) {
    static constexpr const char* where = "gea::Normalizer::fit_min_max()";
    if (!(lo_pct >= 0.0 && lo_pct < hi_pct && hi_pct <= 100.0))
      detail::fail<value_error>(where, ": need 0 <= lo_pct < hi_pct <= 100, got ", lo_pct, " and ", hi_pct);
    check_fit_data(data, where);
    Vector<double> low(data.cols()), high(data.cols());
    std::vector<double> col(std::size_t(data.rows()));
    for (Index j = 0; j < data.cols(); ++j) {
      for (Index i = 0; i < data.rows(); ++i) col[std::size_t(i)] = double(data(i, j));
      std::sort(col.begin(), col.end());
      const auto second = std::upper_bound(col.begin(), col.end(), col.front());
      const bool binary = second != col.end() && *second == col.back();
      low(j) = keep_binary && binary ? col.front() : percentile(col, lo_pct);
      high(j) = keep_binary && binary ? col.back() : percentile(col, hi_pct);
    }
    return min_max(low, high, policy);
  }

  /// y = (x - mean) / std with given statistics.
  static Normalizer mean_std(const Vector<double>& mean, const Vector<double>& stddev) {
    static constexpr const char* where = "gea::Normalizer::mean_std()";
    if (mean.size() != stddev.size())
      detail::fail<shape_error>(where, ": ", mean.size(), " means but ", stddev.size(), " deviations");
    detail::require_finite(mean.transpose(), where, "mean");
    detail::require_finite(stddev.transpose(), where, "std");
    if ((stddev.array() < 0).any()) detail::fail<value_error>(where, ": a std is negative");
    Normalizer n;
    n.kind_ = NormKind::mean_std;
    n.a_ = mean;
    n.b_ = stddev;
    n.passthrough_.assign(std::size_t(mean.size()), false);
    return n;
  }

  /// Mean and (population) std of `data`, per dim.
  template <class Derived>
  static Normalizer fit_mean_std(const Eigen::MatrixBase<Derived>& data) {
    check_fit_data(data, "gea::Normalizer::fit_mean_std()");
    const Eigen::MatrixXd x = data.template cast<double>();
    const Vector<double> mean = x.colwise().mean().transpose();
    const Vector<double> var = (x.rowwise() - mean.transpose()).array().square().colwise().mean().transpose();
    return mean_std(mean, var.cwiseSqrt());
  }

  /// Leaves dim j untouched (true) or normalises it (false).
  Normalizer& set_passthrough(Index j, bool on = true) {
    if (j < 0 || j >= dim())
      detail::fail<value_error>("gea::Normalizer::set_passthrough(): dim ", j, " is outside [0, ", dim(), ")");
    passthrough_[std::size_t(j)] = on;
    return *this;
  }
  bool passthrough(Index j) const { return passthrough_[std::size_t(j)]; }

  NormKind kind() const { return kind_; }
  OutOfRange policy() const { return policy_; }
  Index dim() const { return a_.size(); }
  /// min_max: the bounds (low, high); mean_std: (mean, std); none: (0, 1).
  const Vector<double>& first() const { return a_; }
  const Vector<double>& second() const { return b_; }

  template <class Derived>
  RowMatrix<typename Derived::Scalar> normalize(const Eigen::MatrixBase<Derived>& x) const {
    RowMatrix<typename Derived::Scalar> y(x.rows(), x.cols());
    normalize_into(x, y);
    return y;
  }

  /// normalize() into y (same size as x, e.g. a block of a padded buffer).
  template <class DerivedX, class DerivedY>
  void normalize_into(const Eigen::MatrixBase<DerivedX>& x, const Eigen::MatrixBase<DerivedY>& y) const {
    map_into(x, y, false, "gea::Normalizer::normalize()", "actions");
  }

  template <class Derived>
  RowMatrix<typename Derived::Scalar> denormalize(const Eigen::MatrixBase<Derived>& y) const {
    RowMatrix<typename Derived::Scalar> x(y.rows(), y.cols());
    denormalize_into(y, x);
    return x;
  }

  /// denormalize() into x (same size as y).
  template <class DerivedY, class DerivedX>
  void denormalize_into(const Eigen::MatrixBase<DerivedY>& y, const Eigen::MatrixBase<DerivedX>& x) const {
    map_into(y, x, true, "gea::Normalizer::denormalize()", "normalised actions");
  }

 private:
  // out = forward (or inverse) of `in`, element by element; `out` is written
  // through a const reference as Eigen's docs show for expression outputs.
  template <class DerivedIn, class DerivedOut>
  void map_into(const Eigen::MatrixBase<DerivedIn>& in, const Eigen::MatrixBase<DerivedOut>& out_expr,
                bool inverse_map, const char* where, const char* what) const {
    using S = typename DerivedOut::Scalar;
    detail::require_cols(in, dim(), where, what);
    auto& out = const_cast<Eigen::MatrixBase<DerivedOut>&>(out_expr);
    if (out.rows() != in.rows() || out.cols() != in.cols())
      detail::fail<shape_error>(where, ": the output must be ", in.rows(), " x ", in.cols(), ", got ",
                                out.rows(), " x ", out.cols());
    for (Index i = 0; i < in.rows(); ++i)
      for (Index j = 0; j < in.cols(); ++j) {
        const double v = double(in(i, j));
        out(i, j) = S(inverse_map ? inverse(j, v) : forward(j, v));
      }
  }

  template <class Derived>
  static void check_fit_data(const Eigen::MatrixBase<Derived>& data, const char* where) {
    if (data.rows() == 0 || data.cols() == 0)
      detail::fail<shape_error>(where, ": no data (", data.rows(), " x ", data.cols(), ")");
    detail::require_finite(data, where, "data");
  }

  static double percentile(const std::vector<double>& sorted, double pct) {
    const double pos = pct / 100.0 * double(sorted.size() - 1);
    const auto lo = std::size_t(std::floor(pos));
    const std::size_t hi = std::min(lo + 1, sorted.size() - 1);
    return sorted[lo] + (pos - double(lo)) * (sorted[hi] - sorted[lo]);
  }

  double forward(Index j, double x) const {
    if (passthrough_[std::size_t(j)]) return x;
    switch (kind_) {
      case NormKind::none: return x;
      case NormKind::min_max: {
        const double span = b_(j) - a_(j);
        if (span <= 0) return 0.0;
        const double y = 2.0 * (x - a_(j)) / span - 1.0;
        return policy_ == OutOfRange::clip ? std::clamp(y, -1.0, 1.0) : y;
      }
      case NormKind::mean_std: return b_(j) > 0 ? (x - a_(j)) / b_(j) : 0.0;
    }
    return x;
  }

  double inverse(Index j, double y) const {
    if (passthrough_[std::size_t(j)]) return y;
    switch (kind_) {
      case NormKind::none: return y;
      case NormKind::min_max: {
        const double span = b_(j) - a_(j);
        if (span <= 0) return a_(j);
        const double v = policy_ == OutOfRange::clip ? std::clamp(y, -1.0, 1.0) : y;
        return a_(j) + (v + 1.0) * 0.5 * span;
      }
      case NormKind::mean_std: return a_(j) + y * b_(j);
    }
    return y;
  }

  NormKind kind_ = NormKind::none;
  OutOfRange policy_ = OutOfRange::clip;
  Vector<double> a_, b_;
  std::vector<bool> passthrough_;
};

/// One continuous embodiment: its name, native action dim and normaliser.
struct Embodiment {
  std::string name;
  Index dim = 0;
  Normalizer normalizer;

  Embodiment() = default;
  Embodiment(std::string n, Index d) : name(std::move(n)), dim(d), normalizer(Normalizer::none(d)) {}
  Embodiment(std::string n, Index d, Normalizer norm) : name(std::move(n)), dim(d), normalizer(std::move(norm)) {}
};

/// Embodiments by name; carried inside the tokenizer checkpoint.
class EmbodimentRegistry {
 public:
  /// Adds or replaces `e`; its dim must be in [1, padded_dim] and match its normaliser.
  void add(Embodiment e, Index padded_dim = gea_padded_dim) {
    static constexpr const char* where = "gea::EmbodimentRegistry::add()";
    if (e.name.empty()) detail::fail<value_error>(where, ": an embodiment needs a name");
    if (e.dim < 1 || e.dim > padded_dim)
      detail::fail<value_error>(where, ": '", e.name, "' has dim ", e.dim, ", outside [1, ", padded_dim, "]");
    if (e.normalizer.dim() != e.dim)
      detail::fail<shape_error>(where, ": '", e.name, "' has dim ", e.dim, " but its normaliser has ",
                                e.normalizer.dim());
    by_name_[e.name] = std::move(e);
  }

  bool contains(const std::string& name) const { return by_name_.count(name) != 0; }

  const Embodiment& get(const std::string& name) const {
    auto it = by_name_.find(name);
    if (it == by_name_.end()) {
      std::string known;
      for (const auto& kv : by_name_) known += (known.empty() ? "" : ", ") + kv.first;
      detail::fail<value_error>("gea::EmbodimentRegistry::get(): unknown embodiment '", name, "' (known: ",
                                known.empty() ? "none" : known, ")");
    }
    return it->second;
  }
  Embodiment& get(const std::string& name) {
    return const_cast<Embodiment&>(static_cast<const EmbodimentRegistry&>(*this).get(name));
  }

  std::vector<std::string> names() const {
    std::vector<std::string> out;
    for (const auto& kv : by_name_) out.push_back(kv.first);
    return out;
  }
  std::size_t size() const { return by_name_.size(); }

 private:
  std::map<std::string, Embodiment> by_name_;
};

}  // namespace gea
