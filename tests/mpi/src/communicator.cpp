// MpiCommunicator's collectives and the replica check, as a Catch2 session on
// every rank of an mpirun job (any number of ranks >= 2).
#define CATCH_CONFIG_RUNNER
#include <catch2/catch.hpp>

#include <gea/distributed/communicator.hpp>
#include <gea/distributed/mpi.hpp>

#include <cmath>
#include <limits>
#include <string>
#include <vector>

namespace {
gea::MpiCommunicator* world = nullptr;
}

TEST_CASE("MpiCommunicator sums, averages and broadcasts in place", "[mpi]") {
  gea::Communicator& comm = *world;
  const int p = comm.size(), r = comm.rank();
  REQUIRE(p >= 2);
  REQUIRE(r >= 0);
  REQUIRE(r < p);

  gea::Vector<float> f(1000);
  for (gea::Index i = 0; i < f.size(); ++i) f(i) = float((r + 1) * i);
  comm.all_reduce_sum(f);
  for (gea::Index i = 0; i < f.size(); ++i) REQUIRE(f(i) == float(p * (p + 1) / 2 * i));

  gea::RowMatrix<double> d = gea::RowMatrix<double>::Constant(3, 5, double(r));
  comm.all_reduce_mean(d);
  REQUIRE((d.array() == double(p - 1) / 2.0).all());

  gea::Vector<double> b = gea::Vector<double>::Constant(17, double(r) + 0.5);
  comm.broadcast(b, p - 1);
  REQUIRE((b.array() == double(p - 1) + 0.5).all());

  std::string text = r == 1 ? "from rank 1" : "-----------";
  comm.broadcast_bytes(text.data(), text.size(), 1);
  REQUIRE(text == "from rank 1");
  comm.barrier();
}

TEST_CASE("MpiCommunicator attaches to a communicator MPI already has", "[mpi]") {
  gea::MpiCommunicator second(MPI_COMM_WORLD);
  REQUIRE(second.rank() == world->rank());
  REQUIRE(second.size() == world->size());
  double x[2] = {1.0, double(second.rank())};
  second.all_reduce_sum(x, 2);
  REQUIRE(x[0] == double(second.size()));
}

TEST_CASE("broadcast_buffers starts every rank from rank 0's parameters", "[mpi]") {
  gea::Vector<float> a = gea::Vector<float>::Constant(40, float(world->rank()) + 1.0f);
  gea::Vector<float> b = gea::Vector<float>::LinSpaced(9, 0.0f, float(world->rank()));
  gea::broadcast_buffers<float>(*world, {&a, &b});
  REQUIRE((a.array() == 1.0f).all());
  REQUIRE((b.array() == 0.0f).all());
  gea::check_replicas<float>(*world, {&a, &b}, "parameters", 0);
}

TEST_CASE("check_replicas stops every rank when one drifted by one ulp", "[mpi]") {
  gea::Vector<float> params = gea::Vector<float>::LinSpaced(5000, -1.0f, 1.0f);
  const gea::ReplicaCheck check(10);
  REQUIRE(check(*world, 10, {&params}));  // equal: passes
  if (world->rank() == 1) params(1234) = std::nextafter(params(1234), 2.0f);
  REQUIRE_FALSE(check(*world, 11, {&params}));  // not due: no collective, no error
  const std::string expect = "1 of " + std::to_string(world->size()) + " ranks differ from rank 0";
  REQUIRE_THROWS_AS(check(*world, 20, {&params}), gea::logic_error);
  REQUIRE_THROWS_WITH(gea::check_replicas<float>(*world, {&params}, "encoder", 20),
                      Catch::Contains("gea::check_replicas(): encoder at step 20: " + expect));
  REQUIRE_FALSE(world->failed());  // a checked mismatch leaves the communicator usable
  world->barrier();
}

TEST_CASE("MpiCommunicator rejects a bad timeout", "[mpi]") {
  gea::MpiOptions bad;
  bad.timeout_seconds = -1;
  REQUIRE_THROWS_AS(gea::MpiCommunicator(MPI_COMM_WORLD, bad), gea::value_error);
  gea::MpiOptions bad_finalize;
  bad_finalize.finalize_timeout_seconds = std::numeric_limits<double>::quiet_NaN();
  REQUIRE_THROWS_WITH(gea::MpiCommunicator(MPI_COMM_WORLD, bad_finalize),
                      Catch::Contains("gea::MpiOptions::validate(): finalize_timeout_seconds must be finite and >= 0, got nan"));
}

TEST_CASE("Communicators attached and destroyed together agree to finalise, with or without the call check", "[mpi]") {
  gea::MpiOptions unchecked;
  unchecked.check_calls = false;
  for (int i = 0; i < 3; ++i) {
    gea::MpiCommunicator checked(MPI_COMM_WORLD), plain(MPI_COMM_WORLD, unchecked);
    double x[1] = {1.0};
    plain.all_reduce_sum(x, 1, "plain");
    checked.all_reduce_sum(x, 1, "checked");
    REQUIRE(x[0] == double(world->size() * world->size()));
  }  // each destructor's finalize agreement meets the other ranks'
  world->barrier("after the attached communicators");
}

TEST_CASE("A bad argument on one rank is every rank's error, before any reduction", "[mpi]") {
  const int r = world->rank();
  gea::Vector<float> g = gea::Vector<float>::Constant(10, 1.0f);
  const double samples = r == 1 ? std::numeric_limits<double>::quiet_NaN() : 8.0;
  if (r == 1)
    REQUIRE_THROWS_WITH(gea::average_gradients<float>(*world, {&g}, samples, "test.gradients"),
                        Catch::Contains("local_samples must be finite and >= 0, got nan"));
  else
    REQUIRE_THROWS_WITH(gea::average_gradients<float>(*world, {&g}, samples, "test.gradients"),
                        Catch::Contains("gea::average_gradients(): 1 other rank(s) failed"));
  REQUIRE((g.array() == 1.0f).all());  // nothing was reduced

  gea::Vector<float> a = gea::Vector<float>::Constant(4, float(r));
  gea::Vector<float>* second = r == 1 ? nullptr : &a;
  if (r == 1)
    REQUIRE_THROWS_WITH(gea::broadcast_buffers<float>(*world, {&a, second}), Catch::Contains("a buffer is null"));
  else
    REQUIRE_THROWS_WITH(gea::broadcast_buffers<float>(*world, {&a, second}), Catch::Contains("1 other rank(s) failed"));

  const gea::Vector<float>* checked = r == 1 ? nullptr : &a;
  if (r == 1)
    REQUIRE_THROWS_WITH(gea::check_replicas<float>(*world, {checked}, "encoder", 4), Catch::Contains("a buffer is null"));
  else
    REQUIRE_THROWS_WITH(gea::check_replicas<float>(*world, {checked}, "encoder", 4),
                        Catch::Contains("1 other rank(s) failed to check encoder at step 4"));

  if (r == 1)
    REQUIRE_THROWS_WITH(gea::agree_across_ranks(*world, nullptr, 2, nullptr, "test"), Catch::Contains("null buffer for 2 values"));
  else {
    double v[2] = {1, 2};
    REQUIRE_THROWS_WITH(gea::agree_across_ranks(*world, v, 2, nullptr, "test"), Catch::Contains("test: 1 other rank(s) failed"));
  }
  REQUIRE_FALSE(world->failed());  // the ranks left together: the communicator goes on
  world->barrier("after the bad arguments");
}

TEST_CASE("ranks_differing_from_root names the ranks whose digests are not rank 0's", "[mpi]") {
  const int r = world->rank(), p = world->size();
  const std::uint64_t big = 0xfedcba9876543210ull;
  const std::vector<std::uint64_t> digests = {big, r == p - 1 ? big ^ 1u : big, std::uint64_t(r) << 40};
  const auto differ = gea::ranks_differing_from_root(*world, digests, "test.digests");
  REQUIRE(differ.size() == 3);
  REQUIRE(differ[0].empty());
  REQUIRE(differ[1] == std::vector<int>{p - 1});
  REQUIRE(differ[2].size() == std::size_t(p - 1));
  REQUIRE(differ[2].front() == 1);
}

int main(int argc, char** argv) {
  gea::MpiCommunicator comm(&argc, &argv);
  world = &comm;
  const int result = Catch::Session().run(argc, argv);
  double failed = result != 0 ? 1.0 : 0.0;
  comm.all_reduce_sum(&failed, 1);  // the job passes only if every rank passed
  return failed > 0 ? 1 : 0;
}
