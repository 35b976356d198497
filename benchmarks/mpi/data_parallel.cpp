// gea_bench_mpi: what data-parallel training costs, under mpirun. Every rank
// runs the same fixed repetitions (a collective cannot follow Google
// Benchmark's per-process iteration counts), rank 0 prints.
//
//   mpirun -np 2 gea_bench_mpi [--reps 5] [--steps 3] [--batch 256] [--no-step]
//
// 1. all-reduce (mean) of the GEA-size tokenizer's gradient buffer (encoder
//    and decoder, TokenizerConfig{}), blocking and with a timeout (polled);
// 2. the latency of a small all-reduce with and without the call check;
// 3. the replica checksum of the same buffer;
// 4. one train_step() of the GEA-size tokenizer at --batch actions per rank.
#include <gea/distributed/communicator.hpp>
#include <gea/distributed/mpi.hpp>
#include <gea/tokenizer/training.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

// The median over `reps` runs of f, each run timed as its slowest rank.
template <class F>
double median_seconds(gea::Communicator& comm, int reps, F f) {
  std::vector<double> times;
  for (int r = 0; r < reps; ++r) {
    comm.barrier();
    const auto t = Clock::now();
    f();
    const double dt = seconds_since(t);
    std::vector<double> all(std::size_t(comm.size()), 0.0);
    all[std::size_t(comm.rank())] = dt;
    comm.all_reduce_sum(all.data(), all.size());
    times.push_back(*std::max_element(all.begin(), all.end()));
  }
  std::sort(times.begin(), times.end());
  return times[times.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  int reps = 5, steps = 3;
  long batch = 256;
  bool step = true;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--reps" && i + 1 < argc) reps = std::atoi(argv[++i]);
    else if (a == "--steps" && i + 1 < argc) steps = std::atoi(argv[++i]);
    else if (a == "--batch" && i + 1 < argc) batch = std::atol(argv[++i]);
    else if (a == "--no-step") step = false;
    else {
      std::fprintf(stderr, "usage: gea_bench_mpi [--reps N] [--steps N] [--batch N] [--no-step]\n");
      return 2;
    }
  }
  gea::MpiCommunicator comm(&argc, &argv);
  gea::MpiOptions polled;
  polled.timeout_seconds = 600;
  gea::MpiCommunicator with_timeout(MPI_COMM_WORLD, polled);
  gea::MpiOptions unchecked;
  unchecked.check_calls = false;
  gea::MpiCommunicator without_check(MPI_COMM_WORLD, unchecked);
  const bool root = comm.is_root();
  const int p = comm.size();

  const gea::TokenizerConfig config;  // GEA's sizes
  gea::Index n = 0;
  {
    const std::vector<gea::Index> enc = config.encoder_widths(), dec = config.decoder_widths();
    for (std::size_t l = 0; l + 1 < enc.size(); ++l) n += enc[l] * enc[l + 1] + enc[l + 1];
    for (std::size_t l = 0; l + 1 < dec.size(); ++l) n += dec[l] * dec[l + 1] + dec[l + 1];
  }
  const double bytes = double(n) * 4.0;
  if (root)
    std::printf("%d processes; GEA-size tokenizer gradient buffer: %ld floats (%.1f MB)\n", p, long(n), bytes / 1e6);

  gea::Vector<float> grads = gea::Vector<float>::Constant(n, float(comm.rank() + 1));
  comm.all_reduce_mean(grads);  // warm-up: buffers and connections
  const double blocking = median_seconds(comm, reps, [&] { comm.all_reduce_mean(grads); });
  const double timed = median_seconds(comm, reps, [&] { with_timeout.all_reduce_mean(grads); });
  const double ring = 2.0 * double(p - 1) / double(p) * bytes;  // bytes each rank sends in a ring all-reduce
  if (root) {
    std::printf("all_reduce_mean, %.1f MB: %.1f ms blocking (%.2f GB/s of ring traffic per rank), %.1f ms polled with a timeout\n",
                bytes / 1e6, 1e3 * blocking, ring / blocking / 1e9, 1e3 * timed);
  }

  double small[5] = {1, 2, 3, 4, 5};
  const int calls = 2000;
  const double checked_small = median_seconds(comm, 3, [&] {
    for (int i = 0; i < calls; ++i) comm.all_reduce_sum(small, 5);
  }) / calls;
  const double unchecked_small = median_seconds(comm, 3, [&] {
    for (int i = 0; i < calls; ++i) without_check.all_reduce_sum(small, 5);
  }) / calls;
  if (root)
    std::printf("all_reduce_sum of 5 doubles: %.1f us with the call check, %.1f us without\n", 1e6 * checked_small,
                1e6 * unchecked_small);

  gea::ReplicaChecksum sum;
  const double checksum = median_seconds(comm, reps, [&] { sum = gea::replica_checksum<float>({&grads}); });
  if (root) std::printf("replica_checksum of %.1f MB: %.1f ms (bits %u)\n", bytes / 1e6, 1e3 * checksum, sum.bits);
  grads.resize(0);

  if (!step) return 0;
  gea::TokenizerConfig c;
  c.rvq.init = gea::CodebookInit::random;  // skip k-means: the step is what is timed
  c.embodiments.add({"calvin", 7});
  gea::ActionTokenizer tok(c, 0);
  tok.set_communicator(&comm, 0);
  gea::Rng rng(100 + std::uint64_t(comm.rank()));
  gea::ActionBatch b;
  gea::RowMatrix<float> a(batch, 7);
  for (gea::Index i = 0; i < a.size(); ++i) a.data()[i] = float(rng.uniform(-1, 1));
  b.add("calvin", a);
  tok.train_step(b);  // warm-up: optimiser state, workspaces
  const double step_time = median_seconds(comm, steps, [&] { tok.train_step(b); });
  if (root)
    std::printf("train_step, GEA-size tokenizer, %ld actions per process (%ld in all): %.2f s per step\n", batch,
                batch * p, step_time);
  return 0;
}
