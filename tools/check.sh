#!/usr/bin/env bash
# Builds and runs every test: the Release suite (examples included), the same
# suite under AddressSanitizer + UndefinedBehaviorSanitizer, the shared-model
# test under ThreadSanitizer, the fuzz targets, a configure without every
# package gea can do without, and the consumer project each supported way
# (find_package after install and from the build tree, add_subdirectory,
# FetchContent), without the optional packages, asking for a missing
# component, and from a moved install prefix.
set -euo pipefail
cd "$(dirname "$0")/.."
# Each stage's heading says how long the run has taken so far.
stage() { echo "== $* ($(date -u +%H:%M:%S), ${SECONDS} s in)"; }
tools/deps.sh --peers
jobs=$(nproc)
# gea's build leaves out what it cannot find (an optional target, the tests
# of one, Catch2's tests, gea_bench, a peer, an example); here, where
# tools/deps.sh has installed everything, a package that goes missing fails
# the configure instead.
require=()
for package in Catch2 OpenCV geaHDF5 ZLIB MPI mujoco; do
  require+=("-DCMAKE_REQUIRE_FIND_PACKAGE_$package=ON")
done
require_bench=("${require[@]}")
for package in benchmark Torch faiss; do
  require_bench+=("-DCMAKE_REQUIRE_FIND_PACKAGE_$package=ON")
done

stage "Release build and tests"
cmake -S . -B build/release -DCMAKE_BUILD_TYPE=Release "${require_bench[@]}"
cmake --build build/release -j "$jobs"
stage "Release tests"
ctest --test-dir build/release --output-on-failure -j "$jobs"

stage "Debug build with ASan + UBSan (tests tagged [large] skipped)"
san="-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer -O1"
cmake -S . -B build/sanitize -DCMAKE_BUILD_TYPE=Debug -DCMAKE_CXX_FLAGS="$san" \
      -DGEA_BUILD_BENCHMARKS=OFF -DGEA_TEST_SKIP_LARGE=ON -DGEA_TEST_HEADERS_ALONE=OFF "${require[@]}"
cmake --build build/sanitize -j "$jobs"
stage "ASan + UBSan tests"
ASAN_OPTIONS=detect_leaks=1 UBSAN_OPTIONS=print_stacktrace=1 \
  ctest --test-dir build/sanitize --output-on-failure -j "$jobs"

stage "ThreadSanitizer: one const tokenizer shared by several threads"
cmake -S . -B build/tsan -DCMAKE_BUILD_TYPE=Debug -DCMAKE_CXX_FLAGS="-fsanitize=thread -O1 -g" \
      -DGEA_BUILD_EXAMPLES=OFF -DGEA_BUILD_BENCHMARKS=OFF
cmake --build build/tsan -j "$jobs" --target test_concurrency
TSAN_OPTIONS=halt_on_error=1 build/tsan/tests/test_concurrency

stage "Fuzzing (libFuzzer, clang 14): every target for a few seconds on its seed corpus"
tests/fuzz/run "${GEA_FUZZ_SECONDS:-8}"

stage "Configure without the packages gea can do without"
# The optional targets' packages turned off, as on a machine that lacks them.
without=(-DCMAKE_DISABLE_FIND_PACKAGE_OpenCV=ON -DCMAKE_DISABLE_FIND_PACKAGE_geaHDF5=ON
         -DCMAKE_DISABLE_FIND_PACKAGE_ZLIB=ON -DCMAKE_DISABLE_FIND_PACKAGE_MPI=ON)
rm -rf build/without build/without-peers
cmake -S . -B build/without "${without[@]}" -DCMAKE_DISABLE_FIND_PACKAGE_Catch2=ON \
      -DCMAKE_DISABLE_FIND_PACKAGE_benchmark=ON -DCMAKE_DISABLE_FIND_PACKAGE_mujoco=ON
cmake -S . -B build/without-peers -DGEA_BUILD_TESTS=OFF -DGEA_BUILD_EXAMPLES=OFF \
      -DCMAKE_DISABLE_FIND_PACKAGE_Torch=ON -DCMAKE_DISABLE_FIND_PACKAGE_faiss=ON

stage "Consumers"
rm -rf build/prefix build/prefix-moved build/consumer-* build/package-*
cmake --install build/release --prefix build/prefix >/dev/null
# The package names no path of this machine: its optional targets link
# imported targets, which the consumer's own find_package defines.
if grep -n -e /usr/ -e "$PWD" build/prefix/share/cmake/gea/*.cmake; then
  echo "tools/check.sh: the installed package files name paths of this machine (above)" >&2
  exit 1
fi
all="vision;hdf5;tfrecord;mpi"
consumer() {  # consumer <name> <cmake arguments>...: configure, build and run tests/consumer
  local dir="build/consumer-$1"
  shift
  cmake -S tests/consumer -B "$dir" "$@"
  cmake --build "$dir" -j "$jobs"
  "$dir/consumer"
}
consumer installed -DCMAKE_PREFIX_PATH="$PWD/build/prefix" -DGEA_CONSUMER_COMPONENTS="$all" -DGEA_CONSUMER_LINK="$all"
# Not asked for, the components are loaded where their dependencies are found.
consumer buildtree -Dgea_DIR="$PWD/build/release" -DGEA_CONSUMER_LINK="$all"
consumer subdir -DGEA_CONSUMER_SUBDIR="$PWD" -DGEA_CONSUMER_LINK="$all"
# FetchContent from this repository at its checked-out commit (committed files only).
consumer fetch -DGEA_CONSUMER_GIT="$PWD" -DGEA_CONSUMER_TAG="$(git rev-parse HEAD)"
# Without the optional packages gea::gea is found and works, and no optional target is defined.
consumer without -DCMAKE_PREFIX_PATH="$PWD/build/prefix" "${without[@]}" -DGEA_CONSUMER_ABSENT="$all"
# A required component whose dependency is missing stops the configure, naming
# the Debian package (CMake wraps the message, so its spaces are normalised).
if cmake -S tests/consumer -B build/consumer-missing -DCMAKE_PREFIX_PATH="$PWD/build/prefix" "${without[@]}" \
         -DGEA_CONSUMER_COMPONENTS="vision" >build/consumer-missing.log 2>&1; then
  echo "tools/check.sh: find_package(gea REQUIRED COMPONENTS vision) succeeded without OpenCV" >&2
  exit 1
fi
expected="gea::vision needs OpenCV 4 with core, imgproc and imgcodecs (Debian package libopencv-dev), but CMAKE_DISABLE_FIND_PACKAGE_OpenCV is set"
if ! tr -s ' \n' '  ' <build/consumer-missing.log | grep -qF "$expected"; then
  cat build/consumer-missing.log
  echo "tools/check.sh: the failed configure above does not say: $expected" >&2
  exit 1
fi
# find_package(gea)'s answers to optional, required and unknown components,
# from this package and from build/without, built with no optional target.
cmake -S tests/consumer/package -B build/package-installed -DCMAKE_PREFIX_PATH="$PWD/build/prefix" "${without[@]}"
cmake -S tests/consumer/package -B build/package-built-without -Dgea_DIR="$PWD/build/without" \
      -DGEA_PACKAGE_BUILT_WITHOUT=ON "${without[@]}"
# The installed tree still works once moved: nothing in it names its prefix.
mv build/prefix build/prefix-moved
consumer moved -DCMAKE_PREFIX_PATH="$PWD/build/prefix-moved" -DGEA_CONSUMER_COMPONENTS="$all" -DGEA_CONSUMER_LINK="$all"
stage "All checks passed"
