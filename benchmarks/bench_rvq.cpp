// Residual VQ at GEA's size (2 levels x 512 codes x 1024 dims): greedy encode
// and decode over a batch sweep, against FAISS on the same codebooks and data
// when GEA_BENCH_HAVE_FAISS is defined. FAISS runs single-threaded here (its
// OpenMP and its BLAS), as gea's products are. The counter `mismatch` is the
// fraction of the N x Q codes where FAISS chose differently from gea.
#include <benchmark/benchmark.h>

#include <gea/rvq.hpp>

#include "bench_support.hpp"

#ifdef GEA_BENCH_HAVE_FAISS
#include <faiss/IndexFlat.h>
#include <faiss/impl/ResidualQuantizer.h>
#include <faiss/utils/hamming.h>
#include <omp.h>
#endif

namespace {

using gea::Index;
using Matrix = gea::RowMatrix<float>;

constexpr Index kLevels = 2, kCodes = 512, kDim = 1024, kPool = 1024;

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
    rvq.init_kmeans(sample(2048, 4), 5);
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

// One N x K x D product per level: 2 K D flops per sample and level.
constexpr double kEncodeFlops = 2.0 * kLevels * kCodes * kDim;

// Greedy (beam 1, with the GFLOPS of its one GEMM per level) or beam search.
void gea_encode(benchmark::State& state, Index beam) {
  const Fixture& f = Fixture::get();
  const Index n = state.range(0);
  const gea::ResidualVQ& rvq = f.rvq;  // shared and const: the scratch is the caller's
  gea::ResidualVQ::Workspace ws;
  gea::IndexMatrix codes(n, kLevels);
  for (auto _ : state) {
    rvq.encode_into(f.pool.topRows(n), codes, ws, beam);
    benchmark::DoNotOptimize(codes.data());
    benchmark::ClobberMemory();
  }
  if (beam == 1)
    gea_bench::set_counters(state, n, kEncodeFlops);
  else
    state.SetItemsProcessed(state.iterations() * n);
}

void BM_rvq_encode_gea(benchmark::State& state) { gea_encode(state, 1); }
void BM_rvq_encode_beam4_gea(benchmark::State& state) { gea_encode(state, 4); }

void BM_rvq_decode_gea(benchmark::State& state) {
  const Fixture& f = Fixture::get();
  const Index n = state.range(0);
  gea::ResidualVQ rvq = f.rvq;
  const gea::IndexMatrix codes = rvq.encode(f.pool.topRows(n));
  Matrix out(n, kDim);
  for (auto _ : state) {
    rvq.decode_into(codes, out);
    benchmark::DoNotOptimize(out.data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * n);
}

// One training step of the quantiser alone: forward, backward, EMA update.
void BM_rvq_train_step_gea(benchmark::State& state) {
  const Fixture& f = Fixture::get();
  const Index n = state.range(0);
  gea::ResidualVQ rvq = f.rvq;
  const Matrix dq = Matrix::Ones(n, kDim);
  std::uint64_t step = 0;
  for (auto _ : state) {
    rvq.forward_train(f.pool.topRows(n));
    benchmark::DoNotOptimize(rvq.backward(dq).data());
    rvq.update_codebooks(step++);
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * n);
}

#ifdef GEA_BENCH_HAVE_FAISS

}  // namespace

// OpenBLAS's thread control, when the BLAS FAISS links is OpenBLAS.
extern "C" void openblas_set_num_threads(int) __attribute__((weak));
extern "C" int openblas_get_num_threads() __attribute__((weak));

namespace {

// FAISS single-threaded for the benchmark's lifetime, restored afterwards.
struct SingleThreaded {
  int omp = omp_get_max_threads();
  int blas = openblas_get_num_threads ? openblas_get_num_threads() : 0;
  SingleThreaded() {
    omp_set_num_threads(1);
    if (openblas_set_num_threads) openblas_set_num_threads(1);
  }
  ~SingleThreaded() {
    omp_set_num_threads(omp);
    if (openblas_set_num_threads && blas > 0) openblas_set_num_threads(blas);
  }
};

// FAISS's residual quantiser with gea's codebooks, greedy (beam 1).
faiss::ResidualQuantizer faiss_rq(const gea::ResidualVQ& rvq, int use_lut) {
  faiss::ResidualQuantizer rq(kDim, kLevels, 9);  // 2^9 = 512 codes per level
  rq.codebooks.assign(rvq.codebooks().data(), rvq.codebooks().data() + rvq.codebooks().size());
  rq.is_trained = true;
  rq.max_beam_size = 1;
  rq.use_beam_LUT = use_lut;
  rq.compute_codebook_tables();
  return rq;
}

double mismatch(const gea::IndexMatrix& ours, const gea::IndexMatrix& theirs) {
  return double((ours.array() != theirs.array()).count()) / double(ours.size());
}

gea::IndexMatrix unpack(const faiss::ResidualQuantizer& rq, const std::vector<std::uint8_t>& bytes, Index n) {
  gea::IndexMatrix codes(n, kLevels);
  for (Index i = 0; i < n; ++i) {
    faiss::BitstringReader reader(bytes.data() + i * rq.code_size, rq.code_size);
    for (Index q = 0; q < kLevels; ++q) codes(i, q) = std::int32_t(reader.read(int(rq.nbits[q])));
  }
  return codes;
}

void faiss_rq_encode(benchmark::State& state, int use_lut) {
  const Fixture& f = Fixture::get();
  const Index n = state.range(0);
  SingleThreaded single;
  const faiss::ResidualQuantizer rq = faiss_rq(f.rvq, use_lut);
  std::vector<std::uint8_t> bytes(std::size_t(n) * rq.code_size);
  const float* x = f.pool.data();
  for (auto _ : state) {
    rq.compute_codes(x, bytes.data(), std::size_t(n));
    benchmark::DoNotOptimize(bytes.data());
    benchmark::ClobberMemory();
  }
  gea_bench::set_counters(state, n, kEncodeFlops);
  gea::ResidualVQ rvq = f.rvq;
  state.counters["mismatch"] = mismatch(rvq.encode(f.pool.topRows(n)), unpack(rq, bytes, n));
}

void BM_rvq_encode_faiss_rq(benchmark::State& state) { faiss_rq_encode(state, 0); }
void BM_rvq_encode_faiss_rq_lut(benchmark::State& state) { faiss_rq_encode(state, 1); }

// The same greedy search spelled out: an exact IndexFlatL2 search per level on
// the residual the previous level leaves.
void BM_rvq_encode_faiss_flat(benchmark::State& state) {
  const Fixture& f = Fixture::get();
  const Index n = state.range(0);
  SingleThreaded single;
  std::vector<faiss::IndexFlatL2> levels;
  for (Index q = 0; q < kLevels; ++q) {
    levels.emplace_back(kDim);
    levels.back().add(kCodes, f.rvq.codebook(q).data());
  }
  Matrix residual(n, kDim);
  std::vector<float> dist(static_cast<std::size_t>(n));
  std::vector<faiss::Index::idx_t> label(static_cast<std::size_t>(n));
  gea::IndexMatrix codes(n, kLevels);
  for (auto _ : state) {
    residual = f.pool.topRows(n);
    for (Index q = 0; q < kLevels; ++q) {
      levels[std::size_t(q)].search(n, residual.data(), 1, dist.data(), label.data());
      for (Index i = 0; i < n; ++i) {
        codes(i, q) = std::int32_t(label[std::size_t(i)]);
        if (q + 1 < kLevels) residual.row(i) -= f.rvq.codebook(q).row(codes(i, q));
      }
    }
    benchmark::DoNotOptimize(codes.data());
    benchmark::ClobberMemory();
  }
  gea_bench::set_counters(state, n, kEncodeFlops);
  gea::ResidualVQ rvq = f.rvq;
  state.counters["mismatch"] = mismatch(rvq.encode(f.pool.topRows(n)), codes);
}

void BM_rvq_decode_faiss(benchmark::State& state) {
  const Fixture& f = Fixture::get();
  const Index n = state.range(0);
  SingleThreaded single;
  const faiss::ResidualQuantizer rq = faiss_rq(f.rvq, 0);
  std::vector<std::uint8_t> bytes(std::size_t(n) * rq.code_size);
  rq.compute_codes(f.pool.data(), bytes.data(), std::size_t(n));
  Matrix out(n, kDim);
  for (auto _ : state) {
    rq.decode(bytes.data(), out.data(), std::size_t(n));
    benchmark::DoNotOptimize(out.data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * n);
}

#endif  // GEA_BENCH_HAVE_FAISS

void batches(benchmark::internal::Benchmark* b) {
  for (int n : {1, 32, 256, 1024}) b->Arg(n);
  b->Unit(benchmark::kMicrosecond);
}

}  // namespace

BENCHMARK(BM_rvq_encode_gea)->Apply(batches);
BENCHMARK(BM_rvq_decode_gea)->Apply(batches);
BENCHMARK(BM_rvq_encode_beam4_gea)->Arg(256)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_rvq_train_step_gea)->Arg(256)->Unit(benchmark::kMicrosecond);
#ifdef GEA_BENCH_HAVE_FAISS
BENCHMARK(BM_rvq_encode_faiss_rq)->Apply(batches);
BENCHMARK(BM_rvq_encode_faiss_rq_lut)->Apply(batches);
BENCHMARK(BM_rvq_encode_faiss_flat)->Apply(batches);
BENCHMARK(BM_rvq_decode_faiss)->Apply(batches);
#endif
