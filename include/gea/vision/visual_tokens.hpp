// gea/vision/visual_tokens.hpp: pooling visual tokens, with Eigen only (no OpenCV).
//
// GEA turns each image into 196 visual tokens as LLaVA-OneVision's "video"
// encoding does: SigLIP (384 px, patch 14) gives a 27 x 27 grid of tokens,
// resized bilinearly to 14 x 14 with align_corners false after the projector.
// GEA's LangR RL keeps 32 tokens per observation (the paper gives only the
// count); since no integer stride of 27 x 27 gives 32 the target grid must be
// an explicit h x w, and 4 x 8 is gea's choice (docs/paper.md, "Observations"). The RL
// value head takes the mean of an observation's visual tokens ("RL stage").
//
// Tokens are a (H*W) x C row-major matrix, one token per row in raster order
// (row by row of the grid), as a (H*W, C) torch tensor. Several frames stack
// as (F*H*W) x C.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cmath>
#include <vector>

#include "gea/detail/mean_pool.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"

namespace gea {

/// Bilinear resize of an H x W token grid to h x w, equal to
/// torch.nn.functional.interpolate(x, size=(h, w), mode='bilinear',
/// align_corners=False) on the (F, C, H, W) view of the tokens. The map is
/// fixed by the four sizes, so its taps are computed once here; each output
/// token is then four weighted rows of C contiguous values. Applying it does
/// not change the pool, so one pool can serve several threads.
template <class Scalar>
class BilinearTokenPoolT {
 public:
  using Matrix = RowMatrix<Scalar>;

  BilinearTokenPoolT(Index in_rows, Index in_cols, Index out_rows, Index out_cols)
      : in_rows_(in_rows), in_cols_(in_cols), out_rows_(out_rows), out_cols_(out_cols) {
    if (in_rows <= 0 || in_cols <= 0 || out_rows <= 0 || out_cols <= 0)
      detail::fail<value_error>("gea::BilinearTokenPool: grid sizes must be positive, got ",
                                in_rows, " x ", in_cols, " -> ", out_rows, " x ", out_cols);
    const std::vector<AxisTap> ty = axis_taps(in_rows, out_rows);
    const std::vector<AxisTap> tx = axis_taps(in_cols, out_cols);
    taps_.reserve(std::size_t(out_rows * out_cols));
    for (const AxisTap& y : ty)
      for (const AxisTap& x : tx)
        taps_.push_back({{y.i0 * in_cols + x.i0, y.i0 * in_cols + x.i1, y.i1 * in_cols + x.i0,
                          y.i1 * in_cols + x.i1},
                         {y.w0 * x.w0, y.w0 * x.w1, y.w1 * x.w0, y.w1 * x.w1}});
  }

  Index in_rows() const { return in_rows_; }
  Index in_cols() const { return in_cols_; }
  Index out_rows() const { return out_rows_; }
  Index out_cols() const { return out_cols_; }
  Index in_tokens() const { return in_rows_ * in_cols_; }
  Index out_tokens() const { return out_rows_ * out_cols_; }

  /// (F*H*W) x C tokens -> (F*h*w) x C.
  Matrix operator()(const Eigen::Ref<const Matrix>& tokens) const {
    Matrix out(frames(tokens, "gea::BilinearTokenPool::operator()") * out_tokens(), tokens.cols());
    run(tokens, out);
    return out;
  }

  /// The same into `out`, which must be (F*h*w) x C (no allocation).
  void pool_into(const Eigen::Ref<const Matrix>& tokens, Eigen::Ref<Matrix> out) const {
    static constexpr const char* where = "gea::BilinearTokenPool::pool_into()";
    detail::require_shape(out, frames(tokens, where) * out_tokens(), tokens.cols(), where, "out");
    run(tokens, out);
  }

 private:
  struct AxisTap {
    Index i0, i1;
    Scalar w0, w1;
  };
  struct Tap {
    std::array<Index, 4> src;
    std::array<Scalar, 4> w;
  };

  // PyTorch's upsample_bilinear2d taps with align_corners=False: src =
  // (dst + 0.5) * in / out - 0.5, clamped at 0, the right neighbour clamped at
  // the last index; equal sizes are the identity. As in torch, the ratio in /
  // out is rounded to the tokens' precision (27/14 in float is off by 3e-8,
  // which moves a float result by up to about 2e-6 from the exact map), the
  // position is then taken in double and the weights rounded back, so float
  // results agree with torch's float results and double with double.
  static std::vector<AxisTap> axis_taps(Index in, Index out) {
    std::vector<AxisTap> taps(static_cast<std::size_t>(out));
    const Scalar ratio = static_cast<Scalar>(in) / static_cast<Scalar>(out);
    for (Index d = 0; d < out; ++d) {
      if (in == out) {
        taps[std::size_t(d)] = {d, d, Scalar(1), Scalar(0)};
        continue;
      }
      double src = static_cast<double>(ratio) * (double(d) + 0.5) - 0.5;
      if (src < 0) src = 0;
      Index i0 = static_cast<Index>(src);
      if (i0 > in - 1) i0 = in - 1;
      const Index i1 = i0 < in - 1 ? i0 + 1 : i0;
      const auto l1 = static_cast<Scalar>(src - double(i0));
      taps[std::size_t(d)] = {i0, i1, Scalar(1) - l1, l1};
    }
    return taps;
  }

  Index frames(const Eigen::Ref<const Matrix>& tokens, const char* where) const {
    if (tokens.rows() % in_tokens() != 0 || tokens.cols() == 0)
      detail::fail<shape_error>(where, ": tokens must be (F*", in_rows_, "*", in_cols_,
                                ") x C with C > 0, got ", tokens.rows(), " x ", tokens.cols());
    return tokens.rows() / in_tokens();
  }

  template <class Out>
  void run(const Eigen::Ref<const Matrix>& tokens, Out& out) const {
    const Index f_count = tokens.rows() / in_tokens();
    for (Index f = 0; f < f_count; ++f) {
      const Index in0 = f * in_tokens(), out0 = f * out_tokens();
      for (Index t = 0; t < out_tokens(); ++t) {
        const Tap& tap = taps_[std::size_t(t)];
        out.row(out0 + t) = tap.w[0] * tokens.row(in0 + tap.src[0]) +
                            tap.w[1] * tokens.row(in0 + tap.src[1]) +
                            tap.w[2] * tokens.row(in0 + tap.src[2]) +
                            tap.w[3] * tokens.row(in0 + tap.src[3]);
      }
    }
  }

  Index in_rows_, in_cols_, out_rows_, out_cols_;
  std::vector<Tap> taps_;
};

using BilinearTokenPool = BilinearTokenPoolT<float>;
using BilinearTokenPoolD = BilinearTokenPoolT<double>;

/// One-off bilinear resize of (F*H*W) x C tokens to h x w per frame; keep a
/// BilinearTokenPoolT to resize many batches with the same sizes.
template <class Derived>
RowMatrix<typename Derived::Scalar> resize_token_grid(const Eigen::MatrixBase<Derived>& tokens,
                                                      Index in_rows, Index in_cols,
                                                      Index out_rows, Index out_cols) {
  using S = typename Derived::Scalar;
  return BilinearTokenPoolT<S>(in_rows, in_cols, out_rows, out_cols)(tokens.derived());
}

namespace detail {
/// N for (N*T) x C tokens; shape_error unless N and T are positive.
inline Index pooled_items(Index rows, Index cols, Index tokens_per_item, const char* where) {
  if (tokens_per_item <= 0 || rows == 0 || rows % tokens_per_item != 0)
    fail<shape_error>(where, ": tokens must be (N*T) x C with T = ", tokens_per_item,
                      " > 0 and N > 0, got ", rows, " x ", cols);
  return rows / tokens_per_item;
}
}  // namespace detail

/// The mean of each item's tokens: (N*T) x C, T tokens per item -> N x C.
template <class Derived>
RowMatrix<typename Derived::Scalar> mean_pool_tokens(const Eigen::MatrixBase<Derived>& tokens,
                                                     Index tokens_per_item) {
  static constexpr const char* where = "gea::mean_pool_tokens()";
  using S = typename Derived::Scalar;
  const Index n = detail::pooled_items(tokens.rows(), tokens.cols(), tokens_per_item, where);
  RowMatrix<S> out(n, tokens.cols());
  detail::mean_pool_rows(tokens, tokens_per_item, out);
  return out;
}

/// The mean of each item's kept tokens: `mask` is N x T with 1 for a token
/// that counts and 0 for one that does not (bool or any number); an item with
/// no kept token, or a mask entry other than 0 and 1, is a value_error.
template <class Derived, class MaskDerived>
RowMatrix<typename Derived::Scalar> mean_pool_tokens(const Eigen::MatrixBase<Derived>& tokens,
                                                     Index tokens_per_item,
                                                     const Eigen::MatrixBase<MaskDerived>& mask) {
  static constexpr const char* where = "gea::mean_pool_tokens()";
  using S = typename Derived::Scalar;
  const Index n = detail::pooled_items(tokens.rows(), tokens.cols(), tokens_per_item, where);
  detail::require_shape(mask, n, tokens_per_item, where, "mask");
  RowMatrix<S> out = RowMatrix<S>::Zero(n, tokens.cols());
  for (Index i = 0; i < n; ++i) {
    Index kept = 0;
    for (Index t = 0; t < tokens_per_item; ++t) {
      const double m = static_cast<double>(mask(i, t));
      if (m != 0.0 && m != 1.0)
        detail::fail<value_error>(where, ": mask must hold 0 or 1, got ", m, " at item ", i,
                                  ", token ", t);
      if (m == 1.0) {
        out.row(i) += tokens.row(i * tokens_per_item + t);
        ++kept;
      }
    }
    if (kept == 0) detail::fail<value_error>(where, ": item ", i, " has no unmasked token");
    out.row(i) /= S(kept);
  }
  return out;
}

}  // namespace gea
