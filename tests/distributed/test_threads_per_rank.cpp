// gea's pool defaults to the CPUs the process may run on, so a rank that
// mpirun binds to one core does not start a worker per core of the machine.
#include <catch2/catch.hpp>

#include <gea/threads.hpp>

#include <thread>

#if defined(__linux__)
#include <sched.h>

TEST_CASE("available_cpus() is the size of the affinity mask", "[distributed][threads]") {
  cpu_set_t original;
  CPU_ZERO(&original);
  REQUIRE(sched_getaffinity(0, sizeof original, &original) == 0);
  REQUIRE(gea::detail::available_cpus() == CPU_COUNT(&original));

  // One CPU of the mask, as mpirun --bind-to core or taskset -c leaves a rank.
  int first = 0;
  while (!CPU_ISSET(first, &original)) ++first;
  cpu_set_t one;
  CPU_ZERO(&one);
  CPU_SET(first, &one);
  REQUIRE(sched_setaffinity(0, sizeof one, &one) == 0);
  const int bound = gea::detail::available_cpus();
  REQUIRE(sched_setaffinity(0, sizeof original, &original) == 0);
  REQUIRE(bound == 1);
  REQUIRE(gea::detail::available_cpus() <= int(std::max(1u, std::thread::hardware_concurrency())));
}
#endif

TEST_CASE("available_cpus() is at least 1", "[distributed][threads]") {
  REQUIRE(gea::detail::available_cpus() >= 1);
}
