// Included first by every file of tests/noalloc, so that the whole
// test_noalloc executable sees one Eigen configuration: Eigen's runtime malloc
// check, with an eigen_assert that throws (in Release too), so any heap
// allocation by Eigen while it is disallowed fails the test.
#pragma once

#include <stdexcept>
#define EIGEN_RUNTIME_NO_MALLOC
#define eigen_assert(x)                                                        \
  do {                                                                         \
    if (!(x)) throw std::runtime_error("Eigen assertion failed: " #x);         \
  } while (0)

#include <Eigen/Core>

namespace gea_test {

/// Runs f with Eigen's heap allocation forbidden.
template <class F>
void without_malloc(F&& f) {
  Eigen::internal::set_is_malloc_allowed(false);
  try {
    f();
  } catch (...) {
    Eigen::internal::set_is_malloc_allowed(true);
    throw;
  }
  Eigen::internal::set_is_malloc_allowed(true);
}

}  // namespace gea_test
