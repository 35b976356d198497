// Helpers shared by the tests of tests/rvq.
#pragma once

#include <catch2/catch.hpp>

#include <gea/rvq.hpp>
#include <vector>

#include "gea_test.hpp"

namespace rvq_test {

// The draws a call made from `seed` before the quantiser took an Rng&: one
// fresh generator per call, so that the tests' expected codes stay as they were.
struct Seeded {
  gea::Rng rng;
  explicit Seeded(std::uint64_t seed) : rng(seed) {}
  operator gea::Rng&() { return rng; }
};

template <class S>
using Mat = gea::RowMatrix<S>;

template <class S>
Mat<S> normal(gea::Index rows, gea::Index cols, gea::Rng& rng, double scale = 1.0) {
  Mat<S> m(rows, cols);
  for (gea::Index i = 0; i < m.size(); ++i) m.data()[i] = S(scale * rng.normal());
  return m;
}

inline gea::RvqOptions options(gea::Index q, gea::Index k, gea::Index d) {
  gea::RvqOptions o;
  o.levels = q;
  o.codebook_size = k;
  o.dim = d;
  return o;
}

/// An initialised quantiser with Gaussian codebooks, level q scaled by 0.5^q.
template <class S>
gea::ResidualVQT<S> random_rvq(const gea::RvqOptions& o, std::uint64_t seed) {
  gea::ResidualVQT<S> rvq(o);
  gea::Rng rng(seed);
  for (gea::Index q = 0; q < o.levels; ++q)
    rvq.codebook(q) = normal<S>(o.codebook_size, o.dim, rng, std::pow(0.5, double(q)));
  rvq.set_initialized(true);
  return rvq;
}

/// ||z - decode(codes)||^2 of each row, in double.
template <class S>
Eigen::VectorXd total_error(const gea::ResidualVQT<S>& rvq, const Mat<S>& z, const gea::IndexMatrix& codes) {
  const Mat<double> diff = z.template cast<double>() - rvq.decode(codes).template cast<double>();
  return diff.rowwise().squaredNorm();
}

struct GreedyCheck {
  gea::Index decisions = 0;  // level choices checked
  gea::Index clear = 0;      // of which the runner-up was beyond rounding: code must be the argmin
};

/// Checks `codes` against a brute-force greedy search in double. At every
/// level, along the residual the codes themselves leave, the exact distance
/// of the chosen code must be the minimum up to `tol` * (||r||^2 + max ||c||^2)
/// (what the ||r||^2 - 2 r.c + ||c||^2 form can lose to rounding), and where
/// the runner-up is farther than that, the code must be the (lowest) argmin.
template <class S>
GreedyCheck check_greedy(const gea::ResidualVQT<S>& rvq, const Mat<S>& z, const gea::IndexMatrix& codes,
                         double tol) {
  GreedyCheck out;
  const gea::Index K = rvq.codebook_size();
  for (gea::Index n = 0; n < z.rows(); ++n) {
    Eigen::RowVectorXd r = z.row(n).template cast<double>();
    for (gea::Index q = 0; q < rvq.levels(); ++q) {
      const Mat<double> c = rvq.codebook(q).template cast<double>();
      const Eigen::VectorXd d = (c.rowwise() - r).rowwise().squaredNorm();
      gea::Index best = 0;
      for (gea::Index k = 1; k < K; ++k)
        if (d(k) < d(best)) best = k;
      double second = INFINITY;
      for (gea::Index k = 0; k < K; ++k)
        if (k != best) second = std::min(second, d(k));
      const double bound = tol * (r.squaredNorm() + c.rowwise().squaredNorm().maxCoeff());
      const gea::Index chosen = codes(n, q);
      INFO("row " << n << ", level " << q << ": chose " << chosen << " (" << d(chosen) << "), best " << best
                  << " (" << d(best) << "), runner-up " << second);
      REQUIRE(chosen >= 0);
      REQUIRE(chosen < K);
      REQUIRE(d(chosen) <= d(best) + bound);
      ++out.decisions;
      if (second - d(best) > bound) {
        ++out.clear;
        REQUIRE(chosen == best);
      }
      r -= c.row(chosen);
    }
  }
  return out;
}

}  // namespace rvq_test
