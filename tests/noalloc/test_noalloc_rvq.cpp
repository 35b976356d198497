#include "noalloc.hpp"

#include <catch2/catch.hpp>

#include <gea/rvq.hpp>

using gea::Index;
using gea_test::without_malloc;
using Matrix = gea::RowMatrix<float>;

namespace {

gea::RvqOptions small_options(gea::CodebookUpdate update = gea::CodebookUpdate::ema) {
  gea::RvqOptions o;
  o.levels = 2;
  o.codebook_size = 32;
  o.dim = 16;
  o.update = update;
  o.dead_code_threshold = 0.5;  // exercise the restart path too
  return o;
}

Matrix normal(Index rows, Index cols, gea::Rng& rng) {
  Matrix m(rows, cols);
  for (Index i = 0; i < m.size(); ++i) m.data()[i] = float(rng.normal());
  return m;
}

}  // namespace

// Batches on both sides of small_batch_rows take the two distance paths.
TEST_CASE("ResidualVQ encode_into and decode_into allocate nothing after the first call", "[noalloc][rvq]") {
  gea::ResidualVQ rvq(small_options(), 9);
  gea::Rng rng(10);
  rvq.init_kmeans(normal(200, 16, rng), rng);
  gea::ResidualVQ::Workspace ws;
  for (Index n : {3, 40}) {
    for (Index beam : {1, 4}) {
      INFO("batch " << n << ", beam " << beam);
      const Matrix z = normal(n, 16, rng);
      gea::IndexMatrix codes(n, 2), again(n, 2);
      Matrix out(n, 16);
      rvq.encode_into(z, beam, codes, ws);
      REQUIRE_NOTHROW(without_malloc([&] {
        rvq.encode_into(z, beam, again, ws);
        rvq.decode_into(again, out);
      }));
      REQUIRE(again == codes);
    }
  }
}

TEST_CASE("ResidualVQ's const encode_into with a workspace allocates nothing after the first call",
          "[noalloc][rvq]") {
  gea::ResidualVQ rvq(small_options(), 9);
  gea::Rng rng(11);
  rvq.init_kmeans(normal(200, 16, rng), rng);
  const gea::ResidualVQ& shared = rvq;
  gea::ResidualVQ::Workspace ws;
  for (Index n : {3, 40}) {
    for (Index beam : {1, 4}) {
      INFO("batch " << n << ", beam " << beam);
      const Matrix z = normal(n, 16, rng);
      gea::IndexMatrix codes(n, 2);
      shared.encode_into(z, beam, codes, ws);
      REQUIRE_NOTHROW(without_malloc([&] { shared.encode_into(z, beam, codes, ws); }));
      REQUIRE(codes == shared.encode(z, beam));
    }
  }
}

TEST_CASE("ResidualVQ training calls allocate nothing after the first batch", "[noalloc][rvq]") {
  for (auto update : {gea::CodebookUpdate::ema, gea::CodebookUpdate::gradient}) {
    for (Index n : {4, 40}) {
      INFO(gea::to_string(update) << ", batch " << n);
      gea::ResidualVQ rvq(small_options(update), 3);
      gea::Rng rng(4);
      const Matrix z = normal(n, 16, rng), dq = normal(n, 16, rng);
      rvq.forward_train(z);
      rvq.backward(dq);
      rvq.update_codebooks(rng);
      REQUIRE_NOTHROW(without_malloc([&] {
        for (int i = 0; i < 3; ++i) {
          rvq.zero_grad();
          rvq.forward_train(z);
          rvq.backward(dq);
          rvq.update_codebooks(rng);
        }
      }));
    }
  }
}
