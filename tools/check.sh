#!/usr/bin/env bash
# Builds and runs every test: the Release suite (examples included), the same
# suite under AddressSanitizer + UndefinedBehaviorSanitizer, the shared-model
# test under ThreadSanitizer, the fuzz targets, and the consumer project each
# supported way (find_package after install and from the build tree,
# add_subdirectory, FetchContent).
set -euo pipefail
cd "$(dirname "$0")/.."
tools/deps.sh --peers
jobs=$(nproc)

echo "== Release build and tests"
cmake -S . -B build/release -DCMAKE_BUILD_TYPE=Release
cmake --build build/release -j "$jobs"
ctest --test-dir build/release --output-on-failure

echo "== Debug build with ASan + UBSan (tests tagged [large] skipped)"
san="-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer -O1"
cmake -S . -B build/sanitize -DCMAKE_BUILD_TYPE=Debug -DCMAKE_CXX_FLAGS="$san" \
      -DGEA_BUILD_BENCHMARKS=OFF -DGEA_TEST_SKIP_LARGE=ON
cmake --build build/sanitize -j "$jobs"
ASAN_OPTIONS=detect_leaks=1 UBSAN_OPTIONS=print_stacktrace=1 \
  ctest --test-dir build/sanitize --output-on-failure

echo "== ThreadSanitizer: one const tokenizer shared by several threads"
cmake -S . -B build/tsan -DCMAKE_BUILD_TYPE=Debug -DCMAKE_CXX_FLAGS="-fsanitize=thread -O1 -g" \
      -DGEA_BUILD_EXAMPLES=OFF -DGEA_BUILD_BENCHMARKS=OFF
cmake --build build/tsan -j "$jobs" --target test_concurrency
TSAN_OPTIONS=halt_on_error=1 build/tsan/tests/test_concurrency

echo "== Fuzzing (libFuzzer, clang 14): every target for a few seconds on its seed corpus"
tests/fuzz/run "${GEA_FUZZ_SECONDS:-8}"

echo "== Consumers"
rm -rf build/prefix build/consumer-*
cmake --install build/release --prefix build/prefix >/dev/null
cmake -S tests/consumer -B build/consumer-installed -DCMAKE_PREFIX_PATH="$PWD/build/prefix"
cmake --build build/consumer-installed -j "$jobs"
build/consumer-installed/consumer
cmake -S tests/consumer -B build/consumer-buildtree -Dgea_DIR="$PWD/build/release"
cmake --build build/consumer-buildtree -j "$jobs"
build/consumer-buildtree/consumer
cmake -S tests/consumer -B build/consumer-subdir -DGEA_CONSUMER_SUBDIR="$PWD"
cmake --build build/consumer-subdir -j "$jobs"
build/consumer-subdir/consumer
# FetchContent from this repository at its checked-out commit (committed files only).
cmake -S tests/consumer -B build/consumer-fetch -DGEA_CONSUMER_GIT="$PWD" -DGEA_CONSUMER_TAG="$(git rev-parse HEAD)"
cmake --build build/consumer-fetch -j "$jobs"
build/consumer-fetch/consumer
echo "== All checks passed"
