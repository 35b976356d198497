// gea/tokenizer/action.hpp: continuous actions of any embodiment, padded to one width,
// and the per-embodiment normalisers.
//
// GEA zero-pads every continuous action to 21 dims before its tokenizer and
// truncates the 21-d output from the right to the embodiment's own dim on the
// way back (docs/paper.md, "Action tokenizer" and "Native action dims"). The
// paper does not say how actions are normalised first; gea offers none,
// min-max to [-1, 1] from given bounds or from percentiles of data (OpenVLA
// uses the 1st/99th), and mean/std, chosen per embodiment, each with gea's
// formula or OpenVLA's (NormFormula).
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

/// Which formula a min_max or mean_std Normalizer evaluates.
enum class NormFormula {
  /// gea's choice: y = 2 (x - low) / (high - low) - 1 (clipped or not, per
  /// OutOfRange), a dim with low == high maps to 0; y = (x - mean) / std, a
  /// dim of std 0 maps to 0; denormalize() clips y to [-1, 1] first under
  /// OutOfRange::clip.
  gea,
  /// OpenVLA's normalize_action_and_proprio (prismatic/vla/datasets/rlds/utils/
  /// data_utils.py) and predict_action, exactly: y = 2 (x - low) / (high - low
  /// + 1e-8) - 1 (clipped per OutOfRange; OpenVLA clips), so a dim with
  /// low == high maps to -1 at low and +1 above it; y = (x - mean) /
  /// (std + 1e-8); denormalize() evaluates 0.5 (y + 1) (high - low) + low
  /// without clipping, and mean + y (std + 1e-8).
  openvla
};

template <>
struct enum_names<NormFormula> {
  static constexpr const char* type = "gea::NormFormula";
  static constexpr detail::EnumName<NormFormula> table[] = {
      {NormFormula::gea, "gea"}, {NormFormula::openvla, "openvla"}
  };
};

/// How Normalizer::fit_min_max() takes its bounds from data.
struct MinMaxFitOptions {
  /// The bounds are these percentiles of each dim (OpenVLA's q01 / q99).
  double lo_pct = 1.0;
  double hi_pct = 99.0;
  OutOfRange out_of_range = OutOfRange::clip;
  /// A binary dim (a gripper) takes its two values as bounds instead of the
  /// percentiles; false takes percentiles for every dim.
  bool keep_binary = true;
  /// A dim is binary when its two most frequent values hold at least this
  /// fraction of the rows and the second of them is strictly more frequent
  /// than any third value. gea's choice: 0.99, so that a glitch or two in a
  /// thousand rows keeps a gripper binary while a dim whose other values hold
  /// more than 1% of the rows (a gripper that also moves) takes percentiles.
  double binary_mass = 0.99;

  void validate() const {
    static constexpr const char* where = "gea::MinMaxFitOptions::validate(): ";
    if (!(lo_pct >= 0.0 && lo_pct < 100.0))
      detail::fail<value_error>(where, "lo_pct must be in [0, 100), got ", lo_pct);
    if (!(hi_pct > lo_pct && hi_pct <= 100.0))
      detail::fail<value_error>(where, "hi_pct must be in (lo_pct = ", lo_pct, ", 100], got ", hi_pct);
    if (!(binary_mass > 0.0 && binary_mass <= 1.0))
      detail::fail<value_error>(where, "binary_mass must be in (0, 1], got ", binary_mass);
  }
};

/// Per-dimension affine normalisation of one embodiment's actions.
///
/// min_max: [low, high] -> [-1, 1]; outside it, clipped to [-1, 1] or
///   extrapolated (OutOfRange). mean_std: (x - mean) / std. NormFormula says
///   what a degenerate dim (low == high, std 0) gives: gea's formula maps it
///   to 0 and back to low (mean); OpenVLA's adds 1e-8 to the denominator.
/// Dims with `passthrough` set are left as they are (e.g. a +-1 gripper);
/// dims with `zero` set normalise to 0 whatever the input, passthrough or not
/// (OpenVLA's rule for dims whose min == max), and denormalize() ignores it.
/// denormalize() inverts normalize() wherever no clipping happened.
class Normalizer {
 public:
  Normalizer() = default;

  /// No normalisation for a d-dim action.
  static Normalizer none(Index dim) {
    Normalizer n = with_dim(NormKind::none, dim, NormFormula::gea);
    n.a_ = Vector<double>::Zero(dim);
    n.b_ = Vector<double>::Ones(dim);
    return n;
  }

  /// The 1e-8 OpenVLA adds to a denominator (NormFormula::openvla).
  static constexpr double openvla_epsilon = 1e-8;

  /// [low, high] -> [-1, 1] per dim; low and high are vectors (one row or
  /// one column), a matrix is a shape_error.
  template <class DLow, class DHigh>
  static Normalizer min_max(const Eigen::MatrixBase<DLow>& low_in, const Eigen::MatrixBase<DHigh>& high_in,
                            OutOfRange policy = OutOfRange::clip, NormFormula formula = NormFormula::gea) {
    static constexpr const char* where = "gea::Normalizer::min_max()";
    const Vector<double> low = as_list(low_in, where, "low"), high = as_list(high_in, where, "high");
    if (low.size() != high.size())
      detail::fail<shape_error>(where, ": ", low.size(), " lower bounds but ", high.size(), " upper bounds");
    detail::require_finite(low.transpose(), where, "low");
    detail::require_finite(high.transpose(), where, "high");
    for (Index j = 0; j < low.size(); ++j)
      if (high(j) < low(j))
        detail::fail<value_error>(where, ": dim ", j, " has high ", high(j), " below low ", low(j));
    Normalizer n = with_dim(NormKind::min_max, low.size(), formula);
    n.policy_ = policy;
    n.a_ = low;
    n.b_ = high;
    return n;
  }

  /// Bounds from the lo_pct-th and hi_pct-th percentiles of `data` (N x d),
  /// linear interpolation between order statistics (numpy's default).
  ///
  /// A binary dim (MinMaxFitOptions::binary_mass: its two most frequent
  /// values hold at least that fraction of the rows, e.g. a +-1 gripper with
  /// a stray 0) takes those two values as bounds instead, so that they map to
  /// -1 and +1 and decode back exactly; any other value of the dim maps inside
  /// (or is clipped to) them. With percentiles, a value held by fewer than
  /// lo_pct% (or 100 - hi_pct%) of the rows would fall outside the bounds, and
  /// a minority under 1% would make the dim constant, decoding always to the
  /// majority side. (gea's choice; OpenVLA's statistics have no such rule.)
  template <class Derived>
  static Normalizer fit_min_max(const Eigen::MatrixBase<Derived>& data, const MinMaxFitOptions& options = {}) {
    static constexpr const char* where = "gea::Normalizer::fit_min_max()";
    options.validate();
    check_fit_data(data, where);
    Vector<double> low(data.cols()), high(data.cols());
    std::vector<double> col(std::size_t(data.rows()));
    for (Index j = 0; j < data.cols(); ++j) {
      for (Index i = 0; i < data.rows(); ++i) col[std::size_t(i)] = double(data(i, j));
      std::sort(col.begin(), col.end());
      const BinaryPair pair = options.keep_binary ? binary_pair(col, options.binary_mass) : BinaryPair{};
      low(j) = pair.binary ? pair.low : percentile(col, options.lo_pct);
      high(j) = pair.binary ? pair.high : percentile(col, options.hi_pct);
    }
    return min_max(low, high, options.out_of_range);
  }

  /// y = (x - mean) / std with given statistics (vectors, as in min_max()).
  template <class DMean, class DStd>
  static Normalizer mean_std(const Eigen::MatrixBase<DMean>& mean_in, const Eigen::MatrixBase<DStd>& stddev_in,
                             NormFormula formula = NormFormula::gea) {
    static constexpr const char* where = "gea::Normalizer::mean_std()";
    const Vector<double> mean = as_list(mean_in, where, "mean"), stddev = as_list(stddev_in, where, "std");
    if (mean.size() != stddev.size())
      detail::fail<shape_error>(where, ": ", mean.size(), " means but ", stddev.size(), " deviations");
    detail::require_finite(mean.transpose(), where, "mean");
    detail::require_finite(stddev.transpose(), where, "std");
    if ((stddev.array() < 0).any()) detail::fail<value_error>(where, ": a std is negative");
    Normalizer n = with_dim(NormKind::mean_std, mean.size(), formula);
    n.a_ = mean;
    n.b_ = stddev;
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
    check_dim(j, "gea::Normalizer::set_passthrough()");
    passthrough_[std::size_t(j)] = on;
    return *this;
  }
  bool passthrough(Index j) const { return passthrough_[std::size_t(j)]; }

  /// Normalises dim j to 0 whatever the input (true), as OpenVLA does with a
  /// dim whose min == max; denormalize() is unaffected.
  Normalizer& set_zero(Index j, bool on = true) {
    check_dim(j, "gea::Normalizer::set_zero()");
    zero_[std::size_t(j)] = on;
    return *this;
  }
  bool zero(Index j) const { return zero_[std::size_t(j)]; }

  NormKind kind() const { return kind_; }
  OutOfRange policy() const { return policy_; }
  NormFormula formula() const { return formula_; }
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

  static Normalizer with_dim(NormKind kind, Index dim, NormFormula formula) {
    Normalizer n;
    n.kind_ = kind;
    n.formula_ = formula;
    n.passthrough_.assign(std::size_t(dim), false);
    n.zero_.assign(std::size_t(dim), false);
    return n;
  }

  // A list of values as a column of doubles; a matrix is a shape_error, not its first column.
  template <class Derived>
  static Vector<double> as_list(const Eigen::MatrixBase<Derived>& v, const char* where, const char* what) {
    detail::require_vector(v, where, what);
    Vector<double> out(v.size());
    for (Index i = 0; i < v.size(); ++i) out(i) = double(v.rows() == 1 ? v(0, i) : v(i, 0));
    return out;
  }

  void check_dim(Index j, const char* where) const {
    if (j < 0 || j >= dim()) detail::fail<value_error>(where, ": dim ", j, " is outside [0, ", dim(), ")");
  }

  struct BinaryPair {
    bool binary = false;
    double low = 0, high = 0;
  };

  // The binary rule of MinMaxFitOptions::binary_mass on one sorted column.
  static BinaryPair binary_pair(const std::vector<double>& sorted, double mass) {
    double v1 = 0, v2 = 0;
    std::size_t c1 = 0, c2 = 0, c3 = 0;  // the three largest run lengths, v1 and v2 the values of the first two
    for (auto run = sorted.begin(); run != sorted.end();) {
      const auto end = std::upper_bound(run, sorted.end(), *run);
      const auto c = std::size_t(end - run);
      if (c > c1) {
        c3 = c2;
        c2 = c1, v2 = v1;
        c1 = c, v1 = *run;
      } else if (c > c2) {
        c3 = c2;
        c2 = c, v2 = *run;
      } else if (c > c3) {
        c3 = c;
      }
      run = end;
    }
    // A tie for second place leaves no pair to keep (a mostly constant dim with scattered other values).
    if (c2 == 0 || c2 == c3 || double(c1 + c2) / double(sorted.size()) < mass) return {};
    return {true, std::min(v1, v2), std::max(v1, v2)};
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
    if (zero_[std::size_t(j)]) return 0.0;
    if (passthrough_[std::size_t(j)]) return x;
    const double eps = formula_ == NormFormula::openvla ? openvla_epsilon : 0.0;
    switch (kind_) {
      case NormKind::none: return x;
      case NormKind::min_max: {
        const double span = b_(j) - a_(j) + eps;
        if (span <= 0) return 0.0;
        const double y = 2.0 * (x - a_(j)) / span - 1.0;
        return policy_ == OutOfRange::clip ? std::clamp(y, -1.0, 1.0) : y;
      }
      case NormKind::mean_std: {
        const double scale = b_(j) + eps;
        return scale > 0 ? (x - a_(j)) / scale : 0.0;
      }
    }
    return x;
  }

  double inverse(Index j, double y) const {
    if (passthrough_[std::size_t(j)]) return y;
    const bool openvla = formula_ == NormFormula::openvla;
    switch (kind_) {
      case NormKind::none: return y;
      case NormKind::min_max: {
        // OpenVLA's predict_action does not clip; its 0.5 * (y + 1) is (y + 1) * 0.5 exactly.
        const double span = b_(j) - a_(j);
        if (span <= 0) return a_(j);
        const double v = policy_ == OutOfRange::clip && !openvla ? std::clamp(y, -1.0, 1.0) : y;
        return a_(j) + (v + 1.0) * 0.5 * span;
      }
      case NormKind::mean_std: return a_(j) + y * (b_(j) + (openvla ? openvla_epsilon : 0.0));
    }
    return y;
  }

  NormKind kind_ = NormKind::none;
  OutOfRange policy_ = OutOfRange::clip;
  NormFormula formula_ = NormFormula::gea;
  Vector<double> a_, b_;
  std::vector<bool> passthrough_, zero_;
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
