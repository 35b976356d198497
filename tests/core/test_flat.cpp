// The pool-wide passes over flat buffers (gea/detail/flat.hpp) that
// clip_grad_norm(), Mlp::zero_grad() and the tokenizer's update check use:
// the same result at any thread count, and the plain single-pass value up to
// float summation order.
#include <catch2/catch.hpp>

#include <gea/detail/flat.hpp>
#include <gea/nn/mlp.hpp>
#include <gea/nn/optim.hpp>
#include <gea/random.hpp>
#include <gea/threads.hpp>

#include <cmath>
#include <limits>

#include "gea_test.hpp"

namespace {

struct ThreadCount {
  int saved = gea::num_threads();
  ~ThreadCount() { gea::set_num_threads(saved); }
};

// More values than one part takes, and not a whole number of blocks.
gea::Vector<float> values(gea::Index n, std::uint64_t seed) {
  gea::Rng rng(seed);
  gea::Vector<float> v(n);
  for (gea::Index i = 0; i < n; ++i) v(i) = float(rng.uniform(-1, 1));
  return v;
}

}  // namespace

TEST_CASE("flat passes give one result at every thread count", "[flat]") {
  ThreadCount restore;
  const gea::Index n = (gea::Index(1) << 20) + 12345;
  const gea::Vector<float> v = values(n, 1);
  double norm[2], top[2];
  for (int threads : {1, 2}) {
    gea::set_num_threads(threads);
    norm[threads - 1] = gea::detail::squared_norm(v.data(), n);
    top[threads - 1] = gea::detail::max_abs(v.data(), n);
  }
  CHECK(norm[0] == norm[1]);
  CHECK(top[0] == top[1]);
  CHECK(top[0] == double(v.cwiseAbs().maxCoeff()));
  CHECK(norm[0] == Approx(v.cast<double>().squaredNorm()).epsilon(1e-6));
}

TEST_CASE("flat passes: NaN, empty and small buffers", "[flat]") {
  gea::Vector<float> v = values(1000, 2);
  CHECK(gea::detail::max_abs(v.data(), 0) == 0.0);
  CHECK(gea::detail::squared_norm(v.data(), 0) == 0.0);
  CHECK(gea::detail::squared_norm(v.data(), v.size()) == double(v.squaredNorm()));
  v(500) = std::numeric_limits<float>::quiet_NaN();
  CHECK(std::isnan(gea::detail::max_abs(v.data(), v.size())));
  gea::detail::set_zero(v.data(), v.size());
  CHECK(v.isZero(0));
}

TEST_CASE("clip_grad_norm and zero_grad over the pool agree with one thread", "[flat][optim]") {
  ThreadCount restore;
  const gea::Index n = (gea::Index(1) << 20) + 7;
  gea::Vector<float> clipped[2];
  double norms[2];
  for (int threads : {1, 2}) {
    gea::set_num_threads(threads);
    clipped[threads - 1] = values(n, 3);
    norms[threads - 1] = gea::clip_grad_norm<float>({&clipped[threads - 1]}, 1.0);
  }
  CHECK(norms[0] == norms[1]);
  CHECK(clipped[0] == clipped[1]);
  CHECK(double(clipped[0].cast<double>().norm()) == Approx(1.0).epsilon(1e-5));

  gea::set_num_threads(2);
  gea::Mlp mlp({64, 4096, 64}, gea::Activation::relu, 0);
  mlp.gradients().setOnes();
  mlp.zero_grad();
  CHECK(mlp.gradients().isZero(0));
}
