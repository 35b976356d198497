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

/// Throws shape_error unless `m` is a vector (one row or one column; an
/// empty vector is 0 x 1 or 1 x 0): for a parameter that means a list of
/// values, where a matrix bound to an Eigen::Ref of a vector would silently
/// become its first column (release) or an assertion (debug).
template <class Derived>
void require_vector(const Eigen::DenseBase<Derived>& m, const char* where, const char* what) {
  if (m.rows() != 1 && m.cols() != 1)
    fail<shape_error>(where, ": ", what, " must be a vector (one row or one column), got ", m.rows(), " x ",
                      m.cols());
}

template <class Derived>
const Derived& checked_vector(const Eigen::DenseBase<Derived>& m) {
  if (m.rows() != 1 && m.cols() != 1)
    fail<shape_error>("gea: an argument that is a list of values must be a vector (one row or one column), got a ",
                      m.rows(), " x ", m.cols(), " matrix; flatten per-step values in row-major order first "
                      "(m.reshaped<Eigen::RowMajor>())");
  return m.derived();
}

}  // namespace detail

/// A read-only vector parameter: binds what Eigen::Ref<const Vector<Scalar>>
/// binds (a vector, a row, a column, a segment, an expression), but refuses a
/// matrix with a shape_error. Eigen::Ref itself takes a column-major matrix's
/// first column in a release build, a silent wrong answer for a list of
/// values passed as a T x E matrix; every public gea parameter that means a
/// list of values is one of these.
template <class Scalar>
class ConstVectorRef : public Eigen::Ref<const Vector<Scalar>> {
  using Base = Eigen::Ref<const Vector<Scalar>>;

 public:
  template <class Derived>
  ConstVectorRef(const Eigen::DenseBase<Derived>& x) : Base(detail::checked_vector(x)) {}  // NOLINT: implicit as Ref
};

/// The writable form: binds what Eigen::Ref<Vector<Scalar>> binds.
template <class Scalar>
class VectorRef : public Eigen::Ref<Vector<Scalar>> {
  using Base = Eigen::Ref<Vector<Scalar>>;

 public:
  template <class Derived>
  VectorRef(Eigen::PlainObjectBase<Derived>& x)  // NOLINT: implicit as Ref
      : Base(const_cast<Derived&>(detail::checked_vector(x))) {}
  template <class Derived>
  VectorRef(const Eigen::DenseBase<Derived>& x)  // NOLINT: a writable block or map, as Ref takes it
      : Base(const_cast<Derived&>(detail::checked_vector(x))) {}
};

}  // namespace gea
