#include <catch2/catch.hpp>

#include <gea/distributed/communicator.hpp>

#include <cmath>
#include <cstring>
#include <limits>
#include <string>
#include <utility>

TEST_CASE("SingleProcess is rank 0 of 1 and leaves every buffer as it was", "[distributed]") {
  gea::SingleProcess one;
  gea::Communicator& comm = one;
  REQUIRE(comm.rank() == 0);
  REQUIRE(comm.size() == 1);
  REQUIRE(comm.is_root());

  gea::Vector<float> f = gea::Vector<float>::LinSpaced(7, -1.1f, 2.3f);
  const gea::Vector<float> f0 = f;
  comm.all_reduce_sum(f);
  REQUIRE(f == f0);
  comm.all_reduce_mean(f);
  REQUIRE(f == f0);
  comm.broadcast(f, 0);
  REQUIRE(f == f0);

  gea::RowMatrix<double> d = gea::RowMatrix<double>::Random(3, 4);
  const gea::RowMatrix<double> d0 = d;
  comm.all_reduce_sum(d);
  comm.all_reduce_mean(d.data(), std::size_t(d.size()));
  comm.broadcast(d);
  REQUIRE(d == d0);

  std::string bytes = "codebooks";
  comm.broadcast_bytes(bytes.data(), bytes.size(), 0);
  REQUIRE(bytes == "codebooks");
  comm.barrier();
}

TEST_CASE("Communicator checks roots and buffers before any backend sees them", "[distributed]") {
  gea::SingleProcess comm;
  float x[2] = {1, 2};
  REQUIRE_THROWS_AS(comm.broadcast(x, 2, 1), gea::value_error);
  REQUIRE_THROWS_AS(comm.broadcast(x, 2, -1), gea::value_error);
  REQUIRE_THROWS_WITH(comm.broadcast_bytes(x, 8, 3),
                      Catch::Contains("gea::Communicator::broadcast_bytes(): root must be in [0, 1), got 3"));
  REQUIRE_THROWS_WITH(comm.all_reduce_sum(static_cast<float*>(nullptr), 4),
                      Catch::Contains("gea::Communicator::all_reduce_sum(): null buffer for 4 elements"));
  REQUIRE_THROWS_AS(comm.all_reduce_mean(static_cast<double*>(nullptr), 1), gea::value_error);
  // An empty buffer is a valid, empty collective.
  comm.all_reduce_sum(static_cast<float*>(nullptr), 0);
  comm.broadcast(static_cast<double*>(nullptr), 0, 0);
}

TEST_CASE("replica_checksum changes with any single value and with order", "[distributed]") {
  gea::Vector<float> a = gea::Vector<float>::LinSpaced(1000, -3.0f, 5.0f);
  gea::Vector<float> b = gea::Vector<float>::Constant(10, 0.25f);
  const gea::ReplicaChecksum base = gea::replica_checksum<float>({&a, &b});
  REQUIRE(base == gea::replica_checksum<float>({&a, &b}));

  SECTION("one ulp in one value") {
    a(517) = std::nextafter(a(517), std::numeric_limits<float>::infinity());
    const auto c = gea::replica_checksum<float>({&a, &b});
    REQUIRE(c != base);
    REQUIRE(c.bits != base.bits);
  }
  SECTION("a sign") {
    b(3) = -b(3);
    REQUIRE(gea::replica_checksum<float>({&a, &b}).bits != base.bits);
  }
  SECTION("two values swapped: the sum stays, the bits do not") {
    std::swap(a(1), a(900));
    const auto c = gea::replica_checksum<float>({&a, &b});
    REQUIRE(c.bits != base.bits);
  }
  SECTION("the buffers' order is part of the sequence") {
    REQUIRE(gea::replica_checksum<float>({&b, &a}).bits != base.bits);
  }
  SECTION("-0 and +0 differ in bits") {
    gea::Vector<float> z = gea::Vector<float>::Zero(4), nz = z;
    nz(2) = -0.0f;
    REQUIRE(gea::replica_checksum<float>({&z}).bits != gea::replica_checksum<float>({&nz}).bits);
  }
  SECTION("double buffers, one ulp") {
    gea::Vector<double> x = gea::Vector<double>::LinSpaced(64, -1, 1), y = x;
    y(40) = std::nextafter(y(40), 2.0);
    REQUIRE(gea::replica_checksum<double>({&x}) != gea::replica_checksum<double>({&y}));
    REQUIRE(gea::replica_checksum<double>({&x}).bits != gea::replica_checksum<double>({&y}).bits);
  }
  REQUIRE_THROWS_AS(gea::replica_checksum<float>({&a, nullptr}), gea::value_error);
}

TEST_CASE("check_replicas and ReplicaCheck on one process", "[distributed]") {
  gea::SingleProcess comm;
  gea::Vector<float> p = gea::Vector<float>::LinSpaced(50, 0.0f, 1.0f);
  gea::check_replicas<float>(comm, {&p}, "encoder", 3);  // one rank always agrees with itself

  const gea::ReplicaCheck every10(10), never(0);
  REQUIRE(every10.due(0));
  REQUIRE_FALSE(every10.due(9));
  REQUIRE(every10.due(20));
  REQUIRE_FALSE(never.due(0));
  REQUIRE(every10(comm, 30, {&p}));
  REQUIRE_FALSE(every10(comm, 31, {&p}));
  REQUIRE_FALSE(never(comm, 0, {&p}));
  REQUIRE_THROWS_WITH(gea::ReplicaCheck(-1), Catch::Contains("interval must be >= 0, got -1"));

  gea::Vector<float> q = p;
  gea::broadcast_buffers<float>(comm, {&p, &q});
  REQUIRE(p == q);
  REQUIRE_THROWS_AS(gea::broadcast_buffers<float>(comm, {&p, nullptr}), gea::value_error);
}

TEST_CASE("Fnv1a is FNV-1a over 64 bits, fed in a fixed order", "[distributed]") {
  // The reference values of the FNV-1a specification.
  REQUIRE(gea::detail::fnv1a64("") == 0xcbf29ce484222325ull);
  REQUIRE(gea::detail::fnv1a64("a") == 0xaf63dc4c8601ec8cull);
  REQUIRE(gea::detail::fnv1a64("foobar") == 0x85944171f73967e8ull);
  REQUIRE(gea::detail::Fnv1a().f64(0.0).value() == gea::detail::Fnv1a().f64(-0.0).value());
  REQUIRE(gea::detail::Fnv1a().u64(1).value() == gea::detail::Fnv1a().bytes("\x01\0\0\0\0\0\0\0", 8).value());
  REQUIRE(gea::detail::Fnv1a().text("ab").text("c").value() != gea::detail::Fnv1a().text("a").text("bc").value());
}

TEST_CASE("One process: average_gradients, broadcast_buffers and ranks_differing_from_root", "[distributed]") {
  gea::SingleProcess one;
  gea::Vector<float> g = gea::Vector<float>::Constant(3, 2.0f);
  REQUIRE(gea::average_gradients<float>(one, {&g}, 4, "policy.gradients") == 4);
  REQUIRE_THROWS_WITH(gea::average_gradients<float>(one, {&g, nullptr}, 4), Catch::Contains("a gradient buffer is null"));
  REQUIRE_THROWS_WITH(gea::average_gradients<float>(one, {&g}, std::nan("")), Catch::Contains("got nan"));
  const auto differ = gea::ranks_differing_from_root(one, {1, 2, 3});
  REQUIRE(differ.size() == 3);
  REQUIRE(differ[0].empty());
  double v[2] = {1, 2};
  REQUIRE_THROWS_WITH(gea::agree_across_ranks(one, nullptr, 2, nullptr, "test"), Catch::Contains("null buffer for 2 values"));
  gea::agree_across_ranks(one, v, 2, nullptr, "test");
  REQUIRE(v[1] == 2);
}
