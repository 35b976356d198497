// gea/matrix.hpp: the matrix types gea speaks in, and the input checks every
// entry point shares.
//
// Layout follows PyTorch: a batch is N x features, one sample per row, stored
// row-major, so a safetensors buffer or a torch tensor maps onto an Eigen::Map
// with no transpose.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <cstdint>

#include "gea/error.hpp"

namespace gea {

using Index = Eigen::Index;

template <class Scalar>
using RowMatrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
template <class Scalar>
using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;

/// Integer matrices: codes (N x Q) and LLM token ids (N x Q), one sample per row.
using IndexMatrix = RowMatrix<std::int32_t>;

namespace detail {

/// Throws value_error naming `where` and the first non-finite entry of `m`.
template <class Derived>
void require_finite(const Eigen::DenseBase<Derived>& m, const char* where, const char* what) {
  for (Index r = 0; r < m.rows(); ++r)
    for (Index c = 0; c < m.cols(); ++c)
      if (!std::isfinite(static_cast<double>(m(r, c))))
        fail<value_error>(where, ": ", what, " has a non-finite value (", m(r, c), ") at row ", r,
                          ", column ", c);
}

/// Throws shape_error unless `m` has `cols` columns.
template <class Derived>
void require_cols(const Eigen::DenseBase<Derived>& m, Index cols, const char* where,
                  const char* what) {
  if (m.cols() != cols)
    fail<shape_error>(where, ": ", what, " must have ", cols, " columns, got ", m.rows(), " x ",
                      m.cols());
}

/// Throws shape_error unless `m` is rows x cols.
template <class Derived>
void require_shape(const Eigen::DenseBase<Derived>& m, Index rows, Index cols, const char* where,
                   const char* what) {
  if (m.rows() != rows || m.cols() != cols)
    fail<shape_error>(where, ": ", what, " must be ", rows, " x ", cols, ", got ", m.rows(), " x ",
                      m.cols());
}

/// Throws shape_error unless `m` is a vector (one row, one column, or empty):
/// for a parameter that means a list of values, where a matrix bound to an
/// Eigen::Ref of a vector would silently become its first column or its
/// column-major flattening.
template <class Derived>
void require_vector(const Eigen::DenseBase<Derived>& m, const char* where, const char* what) {
  if (m.rows() != 1 && m.cols() != 1 && m.size() != 0)
    fail<shape_error>(where, ": ", what, " must be a vector (one row or one column), got ", m.rows(), " x ",
                      m.cols());
}

}  // namespace detail
}  // namespace gea
