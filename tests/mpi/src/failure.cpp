// A 2-rank job in which rank 1 fails in the way `mode` names, at the 6th of
// 200 training-like steps (one all-reduce each). The job must end with a
// non-zero status and a message instead of rank 0 waiting forever; a job
// that completes exits 0, which the test counts as a failure.
//   mpi_failure throw|caught|left|left_unchecked|left_while_computing|kill|stuck|count|order|tags
//
// left: main's usual pattern, the communicator outside the try and a catch
// that reports and returns 1, so that rank 1 destroys its communicator
// normally while rank 0 waits in the next step's all-reduce.
// left_unchecked: the same without the call check, where only the
// destructor's finalize timeout (2 s here) ends the wait.
// left_while_computing: rank 1 leaves while rank 0 computes for a minute
// before its next collective: the finalize timeout (2 s) ends the job.
#include <gea/distributed/communicator.hpp>
#include <gea/distributed/mpi.hpp>

#include <chrono>
#include <csignal>
#include <cstdio>
#include <string>
#include <thread>

namespace {

constexpr int kSteps = 200, kFailAt = 5;

void step(gea::Communicator& comm, gea::Vector<float>& grads, int s) {
  grads.setConstant(float(comm.rank() + s));
  comm.all_reduce_mean(grads, "failure.step");
}

[[noreturn]] void fail_on_purpose() {
  throw gea::value_error("gea::test_failure(): rank 1 fails on purpose");
}

// The communicator lives here, so an exception leaves its scope.
int run_scoped(const std::string& mode) {
  gea::MpiCommunicator comm;
  gea::Vector<float> grads(1000);
  for (int s = 0; s < kSteps; ++s) {
    if (comm.rank() == 1 && s == kFailAt && mode == "throw") fail_on_purpose();
    step(comm, grads, s);
  }
  return 0;
}

// The caught pattern: rank 1 reports its error and returns 1 from main.
int run_and_leave(int argc, char** argv, const std::string& mode) {
  gea::MpiOptions options;
  if (mode == "left_unchecked") options.check_calls = false;
  if (mode != "left") options.finalize_timeout_seconds = 2.0;
  gea::MpiCommunicator comm(&argc, &argv, options);
  try {
    gea::Vector<float> grads(1000);
    for (int s = 0; s < kSteps; ++s) {
      if (comm.rank() == 1 && s == kFailAt) fail_on_purpose();
      if (comm.rank() == 0 && s == kFailAt && mode == "left_while_computing")
        std::this_thread::sleep_for(std::chrono::seconds(60));
      step(comm, grads, s);
    }
  } catch (const gea::error& e) {
    std::fprintf(stderr, "rank %d: error: %s\n", comm.rank(), e.what());
    return 1;
  }
  std::printf("rank %d completed %d steps\n", comm.rank(), kSteps);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  const std::string mode = argc > 1 ? argv[1] : "";
  if (mode == "throw") {
    try {
      return run_scoped(mode);
    } catch (const gea::error& e) {
      std::fprintf(stderr, "caught after the communicator's scope: %s\n", e.what());
      return 1;
    }
  }
  if (mode == "left" || mode == "left_unchecked" || mode == "left_while_computing")
    return run_and_leave(argc, argv, mode);
  gea::MpiOptions options;
  if (mode == "stuck") options.timeout_seconds = 2.0;
  gea::MpiCommunicator comm(&argc, &argv, options);
  gea::Vector<float> grads(1000);
  try {
    for (int s = 0; s < kSteps; ++s) {
      if (comm.rank() == 1 && s == kFailAt) {
        if (mode == "caught") fail_on_purpose();
        if (mode == "kill") std::raise(SIGKILL);
        if (mode == "stuck") std::this_thread::sleep_for(std::chrono::seconds(120));
      }
      if (s == kFailAt && mode == "count") {
        gea::Vector<float> wrong(3 + comm.rank());
        comm.all_reduce_sum(wrong, "failure.wrong_count");
      }
      if (s == kFailAt && mode == "order") {
        if (comm.rank() == 0)
          comm.broadcast(grads, 0, "failure.order");
        else
          comm.all_reduce_sum(grads, "failure.order");
      }
      if (s == kFailAt && mode == "tags") {
        // Same kind, same size: only the tags tell the two reductions apart.
        gea::Vector<float> g = gea::Vector<float>::Ones(64);
        comm.all_reduce_sum(g, comm.rank() == 0 ? "policy.gradients" : "value.gradients");
      }
      step(comm, grads, s);
    }
  } catch (const gea::error& e) {
    comm.abort(3, e.what());
  }
  std::printf("rank %d completed %d steps\n", comm.rank(), kSteps);
  return 0;
}
