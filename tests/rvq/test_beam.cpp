// gea/detail/rvq_beam.hpp through ResidualVQ::encode(z, beam).
#include "rvq_test.hpp"

#include <gea/io/safetensors.hpp>

using gea::Index;
using gea::IndexMatrix;
using rvq_test::Mat;

namespace {

// Every tuple of Q codes in [0, K), row by row.
IndexMatrix all_tuples(Index Q, Index K) {
  Index count = 1;
  for (Index q = 0; q < Q; ++q) count *= K;
  IndexMatrix t(count, Q);
  for (Index i = 0; i < count; ++i) {
    Index rest = i;
    for (Index q = Q - 1; q >= 0; --q) {
      t(i, q) = std::int32_t(rest % K);
      rest /= K;
    }
  }
  return t;
}

}  // namespace

TEST_CASE("beam search never loses to greedy and is exhaustive at K^(Q-1)", "[rvq][beam]") {
  const Index Q = 3, K = 4, D = 5, N = 60;
  auto rvq = rvq_test::random_rvq<double>(rvq_test::options(Q, K, D), 21);
  gea::Rng rng(22);
  const Mat<double> z = rvq_test::normal<double>(N, D, rng, 1.2);
  const IndexMatrix greedy = rvq.encode(z);
  REQUIRE(rvq.encode(z, 1) == greedy);
  const Eigen::VectorXd greedy_err = rvq_test::total_error(rvq, z, greedy);

  // Exhaustive search over all K^Q tuples.
  const IndexMatrix tuples = all_tuples(Q, K);
  const Mat<double> recon = rvq.decode(tuples);
  IndexMatrix best(N, Q);
  Eigen::VectorXd best_err(N);
  Index greedy_suboptimal = 0;
  for (Index n = 0; n < N; ++n) {
    const Eigen::VectorXd err = (recon.rowwise() - z.row(n)).rowwise().squaredNorm();
    Index i = 0;
    best_err(n) = err.minCoeff(&i);
    best.row(n) = tuples.row(i);
    Eigen::VectorXd others = err;
    others(i) = INFINITY;
    REQUIRE(others.minCoeff() - best_err(n) > 1e-9);  // a unique optimum
    if (best_err(n) < greedy_err(n) - 1e-9) ++greedy_suboptimal;
  }
  REQUIRE(greedy_suboptimal > 0);  // greedy is not already optimal here

  for (Index beam : {2, 3, 5, 15, 16, 17, 64, 1000}) {
    INFO("beam " << beam);
    const IndexMatrix codes = rvq.encode(z, beam);
    const Eigen::VectorXd err = rvq_test::total_error(rvq, z, codes);
    for (Index n = 0; n < N; ++n) REQUIRE(err(n) <= greedy_err(n) + 1e-12);
    if (beam >= K * K) {
      REQUIRE(codes == best);
      REQUIRE(gea_test::rel_err(err, best_err) < 1e-12);
    }
  }
}

TEST_CASE("beam search finds PyTorch's exhaustive optimum", "[rvq][beam][golden]") {
  for (const char* name : {"rvq_small", "rvq_three_levels"}) {
    INFO(name);
    const auto f = gea::SafetensorsFile::load(gea_test::data(std::string(name) + ".safetensors"));
    const Index Q = std::stol(f.metadata().at("levels")), K = std::stol(f.metadata().at("codebook_size"));
    const Index D = std::stol(f.metadata().at("dim"));
    Index beam = 1;
    for (Index q = 1; q < Q; ++q) beam *= K;
    const IndexMatrix expected = f.matrix<std::int32_t>("codes_exhaustive");
    const std::vector<float> books = f.tensor<float>("codebooks");
    gea::ResidualVQ rvq(rvq_test::options(Q, K, D));
    rvq.codebooks() = Eigen::Map<const gea::Vector<float>>(books.data(), Index(books.size()));
    rvq.set_initialized(true);
    const Mat<float> z = f.matrix<float>("z");
    const IndexMatrix codes = rvq.encode(z, beam);
    REQUIRE(codes == expected);
    const Eigen::VectorXd err = rvq_test::total_error(rvq, z, codes);
    REQUIRE(gea_test::rel_err(err, f.vector<double>("error_exhaustive")) < 1e-5);
    REQUIRE(rvq.encode(z) == f.matrix<std::int32_t>("codes"));  // and greedy, PyTorch's greedy
  }
}
