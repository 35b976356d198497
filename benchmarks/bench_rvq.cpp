// Residual VQ at GEA's size (2 levels x 512 codes x 1024 dims): greedy and
// beam-8 encode and decode over a batch sweep, against FAISS's
// ResidualQuantizer on the same codebooks and data when GEA_BENCH_HAVE_FAISS
// is defined. Each encode case first compares gea's codes with FAISS's on
// the rows it encodes and stops with the count of differing rows if any
// differ.
//
// FAISS's peer is ResidualQuantizer::compute_codes without its codebook
// lookup tables (use_beam_LUT = 0), its default encoder: the one that, like
// gea, computes the distances of each residual to the codes by GEMM.
#include <benchmark/benchmark.h>

#include <gea/rvq.hpp>

#include <algorithm>
#include <string>

#include "bench_support.hpp"

#ifdef GEA_BENCH_HAVE_FAISS
#include <faiss/impl/ResidualQuantizer.h>
#include <faiss/utils/hamming.h>
#endif

namespace {

using gea::Index;
using Matrix = gea::RowMatrix<float>;

constexpr Index kLevels = 2, kCodes = 512, kDim = 1024, kPool = 4096, kBeam = 8;

// Codebooks from k-means on structured data (sums of two random "codes" plus
// noise, like a trained encoder's output), and a held-out pool to encode.
struct Fixture {
  gea::ResidualVQ rvq;
  Matrix pool;

  Fixture() : rvq(options(), 0) {
    const Matrix a = gea_bench::normal(256, kDim, 1), b = 0.3f * gea_bench::normal(256, kDim, 2);
    gea::Rng rng(3);
    auto sample = [&](Index n, std::uint64_t seed) {
      Matrix z = 0.1f * gea_bench::normal(n, kDim, seed);
      for (Index i = 0; i < n; ++i) z.row(i) += a.row(Index(rng.below(256))) + b.row(Index(rng.below(256)));
      return z;
    };
    gea::Rng init_rng(5);
    rvq.init_kmeans(sample(2048, 4), init_rng);
    pool = sample(kPool, 6);
  }

  static gea::RvqOptions options() {
    gea::RvqOptions o;  // GEA: 2 x 512 x 1024
    o.kmeans_iters = 4;
    return o;
  }
  static const Fixture& get() {
    static const Fixture f;
    return f;
  }
};

// One N x K x D product per level: 2 K D flops per sample and level (greedy).
constexpr double kEncodeFlops = 2.0 * kLevels * kCodes * kDim;

// Decode reads each sample's codes, the codebook rows they name (at most the
// whole codebooks) and writes the N x D sum.
double decode_bytes(Index n) {
  const double codebook_rows = double(std::min<Index>(n * kLevels, kLevels * kCodes));
  return double(sizeof(float)) * (double(n) * kDim + codebook_rows * kDim) + double(n) * kLevels * 4.0;
}

#ifdef GEA_BENCH_HAVE_FAISS

faiss::ResidualQuantizer faiss_rq(const gea::ResidualVQ& rvq, int beam) {
  faiss::ResidualQuantizer rq(kDim, kLevels, 9);  // 2^9 = 512 codes per level
  rq.codebooks.assign(rvq.codebooks().data(), rvq.codebooks().data() + rvq.codebooks().size());
  rq.is_trained = true;
  rq.max_beam_size = beam;
  rq.use_beam_LUT = 0;
  return rq;
}

gea::IndexMatrix unpack(const faiss::ResidualQuantizer& rq, const std::vector<std::uint8_t>& bytes, Index n) {
  gea::IndexMatrix codes(n, kLevels);
  for (Index i = 0; i < n; ++i) {
    faiss::BitstringReader reader(bytes.data() + i * rq.code_size, rq.code_size);
    for (Index q = 0; q < kLevels; ++q) codes(i, q) = std::int32_t(reader.read(int(rq.nbits[q])));
  }
  return codes;
}

// Rows of the first n samples where FAISS's codes differ from gea's.
Index differing_rows(Index beam, Index n) {
  const Fixture& f = Fixture::get();
  const faiss::ResidualQuantizer rq = faiss_rq(f.rvq, int(beam));
  std::vector<std::uint8_t> bytes(std::size_t(n) * rq.code_size);
  rq.compute_codes(f.pool.data(), bytes.data(), std::size_t(n));
  const gea::IndexMatrix theirs = unpack(rq, bytes, n), ours = f.rvq.encode(f.pool.topRows(n), beam);
  return ((ours.array() != theirs.array()).rowwise().any()).count();
}

#endif  // GEA_BENCH_HAVE_FAISS

// Stops the case when gea and FAISS disagree on any of the n rows.
bool codes_agree(benchmark::State& state, Index beam, Index n) {
#ifdef GEA_BENCH_HAVE_FAISS
  if (const Index bad = differing_rows(beam, n); bad != 0) {
    state.SkipWithError(("gea and FAISS codes differ on " + std::to_string(bad) + " of " + std::to_string(n) +
                         " rows")
                            .c_str());
    return false;
  }
#else
  (void)state, (void)beam, (void)n;
#endif
  return true;
}

void encode_gea(benchmark::State& state, Index n, Index beam) {
  if (!codes_agree(state, beam, n)) return;
  const Fixture& f = Fixture::get();
  gea::ResidualVQ::Workspace ws;
  gea::IndexMatrix codes(n, kLevels);
  for (auto _ : state) {
    f.rvq.encode_into(f.pool.topRows(n), beam, codes, ws);
    benchmark::DoNotOptimize(codes.data());
    benchmark::ClobberMemory();
  }
  if (beam == 1)
    gea_bench::set_counters(state, n, kEncodeFlops);
  else
    state.SetItemsProcessed(state.iterations() * n);
}

void decode_gea(benchmark::State& state, Index n) {
  const Fixture& f = Fixture::get();
  const gea::IndexMatrix codes = f.rvq.encode(f.pool.topRows(n));
  Matrix out(n, kDim);
  for (auto _ : state) {
    f.rvq.decode_into(codes, out);
    benchmark::DoNotOptimize(out.data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * n);
  gea_bench::set_bandwidth(state, decode_bytes(n));
}

// One training step of the quantiser alone: forward, backward, EMA update.
void train_step_gea(benchmark::State& state, Index n) {
  const Fixture& f = Fixture::get();
  gea::ResidualVQ rvq = f.rvq;
  const Matrix dq = Matrix::Ones(n, kDim);
  gea::Rng restart_rng(0);
  for (auto _ : state) {
    rvq.forward_train(f.pool.topRows(n));
    benchmark::DoNotOptimize(rvq.backward(dq).data());
    rvq.update_codebooks(restart_rng);
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * n);
}

#ifdef GEA_BENCH_HAVE_FAISS

void encode_faiss(benchmark::State& state, Index n, Index beam) {
  if (!codes_agree(state, beam, n)) return;
  const Fixture& f = Fixture::get();
  const faiss::ResidualQuantizer rq = faiss_rq(f.rvq, int(beam));
  std::vector<std::uint8_t> bytes(std::size_t(n) * rq.code_size);
  for (auto _ : state) {
    rq.compute_codes(f.pool.data(), bytes.data(), std::size_t(n));
    benchmark::DoNotOptimize(bytes.data());
    benchmark::ClobberMemory();
  }
  if (beam == 1)
    gea_bench::set_counters(state, n, kEncodeFlops);
  else
    state.SetItemsProcessed(state.iterations() * n);
}

void decode_faiss(benchmark::State& state, Index n) {
  const Fixture& f = Fixture::get();
  const faiss::ResidualQuantizer rq = faiss_rq(f.rvq, 1);
  std::vector<std::uint8_t> bytes(std::size_t(n) * rq.code_size);
  rq.compute_codes(f.pool.data(), bytes.data(), std::size_t(n));
  Matrix out(n, kDim);
  for (auto _ : state) {
    rq.decode(bytes.data(), out.data(), std::size_t(n));
    benchmark::DoNotOptimize(out.data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * n);
  gea_bench::set_bandwidth(state, decode_bytes(n));
}

#endif  // GEA_BENCH_HAVE_FAISS

const bool registered = [] {
  using benchmark::kMicrosecond;
  const auto batches = {std::int64_t(1), std::int64_t(256), std::int64_t(1024), std::int64_t(kPool)};
  gea_bench::add("rvq_encode", "gea", batches, [](benchmark::State& s, Index n) { encode_gea(s, n, 1); },
                 kMicrosecond);
  gea_bench::add("rvq_encode_beam8", "gea", {kPool},
                 [](benchmark::State& s, Index n) { encode_gea(s, n, kBeam); });
  gea_bench::add("rvq_decode", "gea", batches, decode_gea, kMicrosecond);
  gea_bench::add("rvq_train_step", "gea", {256}, train_step_gea);
#ifdef GEA_BENCH_HAVE_FAISS
  gea_bench::add("rvq_encode", "faiss", batches, [](benchmark::State& s, Index n) { encode_faiss(s, n, 1); },
                 kMicrosecond);
  gea_bench::add("rvq_encode_beam8", "faiss", {kPool},
                 [](benchmark::State& s, Index n) { encode_faiss(s, n, kBeam); });
  gea_bench::add("rvq_decode", "faiss", batches, decode_faiss, kMicrosecond);
#endif
  return true;
}();

}  // namespace
