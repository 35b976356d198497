#include <catch2/catch.hpp>

#include <cmath>
#include <limits>

#include <gea/nn/optim.hpp>
#include <gea/io/safetensors.hpp>

#include "gea_test.hpp"

TEST_CASE("AdamW with cosine warmup follows torch.optim.AdamW", "[optim][golden]") {
  const auto f = gea::SafetensorsFile::load(gea_test::data("adamw_trajectory.safetensors"));
  const double peak = std::stod(f.metadata().at("peak_lr"));
  const double wd = std::stod(f.metadata().at("weight_decay"));
  const gea::Index n_decay = std::stol(f.metadata().at("decay_count"));
  const auto grads = f.matrix<float>("grads");
  const auto expected = f.matrix<float>("params");
  const auto lrs = f.vector<double>("lr");
  gea::Vector<float> p = f.vector<float>("init");
  gea::AdamW opt(p.size(), {peak, 0.9, 0.999, 1e-8, wd});
  opt.set_weight_decay(n_decay, p.size() - n_decay, 0.0);
  const gea::CosineWarmupSchedule sched{peak, 2, 10};
  for (gea::Index s = 0; s < grads.rows(); ++s) {
    INFO("step " << s);
    REQUIRE(sched.lr(s) == Approx(lrs(s)).epsilon(1e-12));
    opt.step(p, grads.row(s).transpose(), sched.lr(s));
    REQUIRE(gea_test::rel_err(p.transpose(), expected.row(s)) < 1e-6);
  }
  REQUIRE(opt.steps() == 10);
}

TEST_CASE("AdamW state restores to the same trajectory", "[optim]") {
  gea::Vector<double> p = gea::Vector<double>::LinSpaced(6, -1, 1);
  gea::Vector<double> q = p;
  gea::AdamWT<double> a(6), b(6);
  gea::Vector<double> g = gea::Vector<double>::Constant(6, 0.3);
  for (int i = 0; i < 3; ++i) a.step(p, g);
  b.restore(a.first_moment(), a.second_moment(), a.steps());
  q = p;
  a.step(p, g * 2);
  b.step(q, g * 2);
  REQUIRE(p == q);
  REQUIRE_THROWS_AS(b.restore(gea::Vector<double>::Zero(5), gea::Vector<double>::Zero(6), 1), gea::shape_error);
  REQUIRE_THROWS_AS(b.restore(gea::Vector<double>::Zero(6), gea::Vector<double>::Constant(6, -1), 1),
                    gea::value_error);
}

TEST_CASE("AdamW weight decay is decoupled", "[optim]") {
  // With zero gradients Adam's step is 0, so only p *= 1 - lr*wd remains.
  gea::Vector<double> p = gea::Vector<double>::Constant(4, 2.0);
  gea::AdamWT<double> opt(4, {0.1, 0.9, 0.999, 1e-8, 0.5});
  opt.set_weight_decay(2, 2, 0.0);
  opt.step(p, gea::Vector<double>::Zero(4));
  REQUIRE(p(0) == Approx(2.0 * (1 - 0.1 * 0.5)));
  REQUIRE(p(3) == 2.0);
}

TEST_CASE("AdamW rejects bad options and inputs", "[optim][errors]") {
  REQUIRE_THROWS_AS(gea::AdamW(3, {-1.0}), gea::value_error);
  REQUIRE_THROWS_AS(gea::AdamW(3, {1e-3, 1.0}), gea::value_error);
  REQUIRE_THROWS_AS(gea::AdamW(3, {1e-3, 0.9, 0.999, 1e-8, std::nan("")}), gea::value_error);
  GEA_REQUIRE_THROWS(gea::AdamW(3, {1e-3, 1.0}), gea::value_error,
                     Catch::Equals("gea::AdamWOptions::validate(): beta1 must be in [0, 1), got 1"));
  gea::AdamW opt(3);
  gea::Vector<float> p = gea::Vector<float>::Zero(3);
  REQUIRE_THROWS_AS(opt.step(p, gea::Vector<float>::Zero(4)), gea::shape_error);
  REQUIRE_THROWS_AS(opt.step(p, gea::Vector<float>::Zero(3), -1.0), gea::value_error);
  REQUIRE_THROWS_AS(opt.set_weight_decay(2, 2, 0.0), gea::value_error);
}

TEST_CASE("Schedules follow Hugging Face's definitions", "[optim]") {
  const auto c = gea::CosineWarmupSchedule::gea(1.0, 100);
  REQUIRE(c.warmup_steps == 10);
  REQUIRE(c.lr(0) == 0.0);
  REQUIRE(c.lr(5) == Approx(0.5));
  REQUIRE(c.lr(10) == Approx(1.0));
  REQUIRE(c.lr(55) == Approx(0.5));
  REQUIRE(c.lr(100) == Approx(0.0).margin(1e-15));
  REQUIRE(c.lr(150) == 0.0);
  const gea::LinearSchedule l{2.0, 4, 12};
  REQUIRE(l.lr(2) == Approx(1.0));
  REQUIRE(l.lr(8) == Approx(1.0));
  REQUIRE(l.lr(12) == 0.0);
  const gea::ConstantSchedule k{0.3, 3};
  REQUIRE(k.lr(1) == Approx(0.1));
  REQUIRE(k.lr(1000) == 0.3);
}

TEST_CASE("clip_grad_norm follows torch.nn.utils.clip_grad_norm_", "[optim]") {
  gea::Vector<float> g(2);
  g << 3.0f, 4.0f;
  REQUIRE(gea::clip_grad_norm<float>(g, 1.0) == Approx(5.0));
  REQUIRE(g(0) == Approx(3.0 / (5.0 + 1e-6)));
  gea::Vector<float> small(2);
  small << 0.3f, 0.4f;
  gea::clip_grad_norm<float>(small, 1.0);
  REQUIRE(small(1) == 0.4f);
  gea::Vector<float> bad(2);
  bad << 1.0f, std::numeric_limits<float>::infinity();
  REQUIRE_THROWS_AS(gea::clip_grad_norm<float>(bad, 1.0, true), gea::value_error);
  REQUIRE_THROWS_AS(gea::clip_grad_norm<float>(g, -1.0), gea::value_error);
}

TEST_CASE("clip_grad_norm over several buffers clips by their joint norm", "[optim]") {
  // torch.nn.utils.clip_grad_norm_([a, b], 1.0): the norm of (3, 4) and (12) is 13.
  gea::Vector<float> a(2), b(1);
  a << 3.0f, 4.0f;
  b << 12.0f;
  REQUIRE(gea::clip_grad_norm<float>({&a, &b}, 1.0) == Approx(13.0));
  const double coef = 1.0 / (13.0 + 1e-6);
  REQUIRE(a(0) == Approx(3.0 * coef));
  REQUIRE(a(1) == Approx(4.0 * coef));
  REQUIRE(b(0) == Approx(12.0 * coef));
  // Within the bound nothing changes; each buffer alone would be within it too.
  gea::Vector<float> c(1), d(1);
  c << 0.6f;
  d << 0.8f;
  REQUIRE(gea::clip_grad_norm<float>({&c, &d}, 1.5) == Approx(1.0));
  REQUIRE(c(0) == 0.6f);
  REQUIRE(d(0) == 0.8f);
  // An infinite bound only measures.
  REQUIRE(gea::clip_grad_norm<float>({&a, &b}, std::numeric_limits<double>::infinity()) == Approx(1.0).epsilon(1e-5));
  REQUIRE_THROWS_AS(gea::clip_grad_norm<float>({&a, nullptr}, 1.0), gea::value_error);
  d << std::numeric_limits<float>::quiet_NaN();
  REQUIRE_THROWS_AS(gea::clip_grad_norm<float>({&c, &d}, 1.0, true), gea::value_error);
}

TEST_CASE("AdamW weight-decay groups can overlap and split", "[optim]") {
  gea::AdamW opt(10, {1e-3, 0.9, 0.999, 1e-8, 0.1});
  opt.set_weight_decay(2, 4, 0.0);  // [2, 6)
  opt.set_weight_decay(4, 4, 0.3);  // [4, 8)
  opt.set_weight_decay(9, 1, 0.5);
  const double expected[10] = {0.1, 0.1, 0.0, 0.0, 0.3, 0.3, 0.3, 0.3, 0.1, 0.5};
  for (int i = 0; i < 10; ++i) REQUIRE(opt.weight_decay(i) == expected[i]);
  REQUIRE_THROWS_AS(opt.weight_decay(10), gea::value_error);
}

TEST_CASE("AdamW's dry run predicts the step exactly and changes nothing", "[optim]") {
  gea::AdamW opt(5, {});
  gea::Vector<float> p = gea::Vector<float>::Random(5), g = gea::Vector<float>::Random(5);
  for (int i = 0; i < 3; ++i) {
    const gea::Vector<float> m = opt.first_moment();
    const double predicted = opt.max_abs_after_step(p, g, 0.1);
    REQUIRE(opt.first_moment() == m);
    opt.step(p, g, 0.1);
    REQUIRE(predicted == double(p.cwiseAbs().maxCoeff()));
    g = gea::Vector<float>::Random(5);
  }
  g(2) = std::numeric_limits<float>::infinity();
  REQUIRE(std::isinf(opt.max_abs_after_step(p, g, 0.1)));
}

using Catch::Contains;

TEST_CASE("AdamW and clip_grad_norm take lists: a matrix is a shape_error, a one-row matrix a list", "[optim][errors]") {
  // 2 x 3, row-major: bound to an Eigen::Ref of a vector it would be read
  // column by column (or as its first column).
  gea::RowMatrix<float> m(2, 3);
  m << 1, 2, 3, 4, 5, 6;
  gea::AdamW opt(6);
  gea::Vector<float> p = gea::Vector<float>::Ones(6), g = gea::Vector<float>::Constant(6, 0.5f);
  GEA_REQUIRE_THROWS(opt.step(m, g), gea::shape_error,
                     Catch::Equals("gea::AdamW::step(): params must be a vector (one row or one column), got 2 x 3"));
  GEA_REQUIRE_THROWS(opt.step(p, m, 0.1), gea::shape_error, Contains("gea::AdamW::step(): grads must be a vector"));
  GEA_REQUIRE_THROWS(opt.max_abs_after_step(m, g, 0.1), gea::shape_error,
                     Contains("gea::AdamW::max_abs_after_step(): params must be a vector"));
  GEA_REQUIRE_THROWS(opt.restore(m, g, 1), gea::shape_error,
                     Contains("gea::AdamW::restore(): the first moment must be a vector (one row or one column), "
                              "got 2 x 3"));
  GEA_REQUIRE_THROWS(gea::clip_grad_norm<float>(m, 1.0), gea::shape_error,
                     Contains("gea::clip_grad_norm(): grads must be a vector"));
  REQUIRE(opt.steps() == 0);
  REQUIRE(m(1, 2) == 6.0f);

  // A one-row matrix is a list in its own order.
  gea::RowMatrix<float> row = p.transpose();
  gea::AdamW a(6), b(6);
  a.step(p, g, 0.1);
  b.step(row, g.transpose(), 0.1);
  REQUIRE(row.transpose() == p);
  gea::RowMatrix<float> grow(1, 2);
  grow << 3.0f, 4.0f;
  REQUIRE(gea::clip_grad_norm<float>(grow, 1.0) == Approx(5.0));
}
