// gea/detail/softmax.hpp: the max-shifted exponentials behind every softmax
// and log-softmax in gea (the token policy head, the SFT loss).
//
// Subtracting the row's maximum keeps every exponential in (0, 1], so the sum
// neither overflows nor, for a finite maximum, vanishes.
#pragma once

#include <Eigen/Core>
#include <cmath>

namespace gea::detail {

template <class Scalar>
struct ShiftedExp {
  Scalar max;  // max(x)
  Scalar sum;  // sum(exp(x - max(x)))
};

/// e = exp(x - max(x)), returning max(x) and sum(e). `e` may be any writable
/// array expression of x's size (a Map, a row of a matrix).
template <class X, class E>
ShiftedExp<typename X::Scalar> shifted_exp(const Eigen::ArrayBase<X>& x, const Eigen::ArrayBase<E>& e_out) {
  auto& e = const_cast<Eigen::ArrayBase<E>&>(e_out);  // Eigen's idiom for writable expression arguments
  const typename X::Scalar m = x.maxCoeff();
  e = (x - m).exp();
  return {m, e.sum()};
}

/// p = softmax(x), returning max(x) and the sum of the shifted exponentials
/// (log-sum-exp = max + log(sum)).
template <class X, class P>
ShiftedExp<typename X::Scalar> softmax(const Eigen::ArrayBase<X>& x, const Eigen::ArrayBase<P>& p_out) {
  auto& p = const_cast<Eigen::ArrayBase<P>&>(p_out);
  const ShiftedExp<typename X::Scalar> s = shifted_exp(x, p);
  p /= s.sum;
  return s;
}

/// out = log_softmax(x) = (x - max) - log(sum), with `e` receiving the shifted
/// exponentials; returns max, sum and log(sum). The caller checks max and
/// log(sum) for NaN or infinity (a NaN logit, a row of -inf) before trusting `out`.
template <class Scalar>
struct LogSoftmaxParts {
  Scalar max, sum, log_sum;
};

template <class X, class E, class Out>
LogSoftmaxParts<typename X::Scalar> log_softmax(const Eigen::ArrayBase<X>& x, const Eigen::ArrayBase<E>& e,
                                                const Eigen::ArrayBase<Out>& out_) {
  using std::log;
  auto& out = const_cast<Eigen::ArrayBase<Out>&>(out_);
  const ShiftedExp<typename X::Scalar> s = shifted_exp(x, e);
  const typename X::Scalar log_sum = log(s.sum);
  out = (x - s.max) - log_sum;
  return {s.max, s.sum, log_sum};
}

}  // namespace gea::detail
