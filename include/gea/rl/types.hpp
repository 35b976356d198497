// gea/rl/types.hpp: the id column and flag matrix the RL headers share.
#pragma once

#include <Eigen/Core>
#include <cstdint>

#include "gea/matrix.hpp"

namespace gea {

/// Per-step flags (terminated, truncated), T x E.
using StepFlagMatrix = RowMatrix<bool>;
/// A column of token ids (or of set indices, one per row).
using TokenIdVector = Eigen::Matrix<std::int32_t, Eigen::Dynamic, 1>;

}  // namespace gea
