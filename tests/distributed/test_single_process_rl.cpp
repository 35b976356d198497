// PPO's data-parallel reductions on one process compute exactly what the
// one-process code computes.
#include <catch2/catch.hpp>

#include <gea/distributed/communicator.hpp>
#include <gea/nn/mlp.hpp>
#include <gea/random.hpp>
#include <gea/rl/distributed.hpp>
#include <gea/rl/popart.hpp>

#include <cmath>

TEST_CASE("PPO's reductions on one process are the one-process computations", "[distributed][rl]") {
  gea::SingleProcess one;
  gea::Rng rng(3);
  gea::Vector<float> g(50);
  for (gea::Index i = 0; i < g.size(); ++i) g(i) = float(rng.normal(10, 4));

  // PopArt from reduced moments: exactly PopArt::update().
  gea::Mlp head_a({4, 6, 1}, gea::Activation::tanh, 1), head_b = head_a;
  gea::PopArt pa, pb;
  pa.update(g, head_a);
  gea::popart_update(one, pb, g, head_b);
  REQUIRE(pa.mean() == pb.mean());
  REQUIRE(pa.stddev() == pb.stddev());
  REQUIRE(head_a.parameters() == head_b.parameters());
  REQUIRE_THROWS_AS(gea::popart_update(one, pb, gea::Vector<float>(), head_b), gea::shape_error);
  REQUIRE_THROWS_AS(pb.update_statistics(1.0, -1.0, 3), gea::value_error);

  // Advantages normalised as ppo_loss() normalises them.
  const gea::AdvantageMoments m = gea::advantage_moments(one, g);
  const Eigen::ArrayXd d = g.cast<double>().array();
  REQUIRE(m.mean == Approx(d.mean()).epsilon(1e-14));
  REQUIRE(m.std == Approx(std::sqrt((d - d.mean()).square().sum() / 49.0)).epsilon(1e-14));
  REQUIRE(m.count == 50);
  gea::Vector<float> n = g;
  gea::normalize_advantages(one, n);
  REQUIRE(std::abs(n.cast<double>().mean()) < 1e-6);
  gea::Vector<float> single(1);
  single(0) = 1.0f;
  REQUIRE_THROWS_WITH(gea::normalize_advantages(one, single), Catch::Contains("at least 2 steps over all ranks, got 1"));

  // Gradients of one process are left alone.
  gea::Vector<float> grad = g, before = g;
  REQUIRE(gea::average_gradients<float>(one, {&grad}, 50) == 50);
  REQUIRE(grad == before);
  REQUIRE_THROWS_AS(gea::average_gradients<float>(one, {&grad}, -1), gea::value_error);
}
