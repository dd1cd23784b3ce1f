#!/usr/bin/env bash
# Builds the library and the Catch2 tests with AddressSanitizer + UndefinedBehaviorSanitizer
# (PSMNET_SANITIZE=ON: -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all) in
# build-asan/, and runs the test cases that need no OpenCL JIT: the checkpoint reader, the planner, the
# weight mapping, the fuzz regressions and the tile cache file parser. Leak checking is on; any sanitizer report fails the run.
# Then the CTest label "oclgrind" of the same build: each op's kernel test at small sizes with Oclgrind as
# the only OpenCL device (tests/oclgrind/run.sh: API, memory and data-race checks), the OpenCL host code
# under ASan+UBSan (no JIT to native code in the process). Skipped where oclgrind is not installed.
#   scripts/sanitize.sh          CXX=clang++-14 scripts/sanitize.sh to use clang instead of g++
set -euo pipefail
cd "$(dirname "$0")/.."
B=build-asan
TAGS="[checkpoint],[planner],[weights],[fuzz_regressions],[tile_cache_file]"

# -O1: a sanitized -O0 build of the checkpoint tests (20 MB checkpoints, element by element) is slow, and
# -O1 keeps the reports' stack traces readable.
# -g1 (line tables): the reports' frames keep their function, file and line; full -g cost ~30% more per sanitized file
# (tests/test_eval.cpp: 81 s against 58 s). Only the test files holding TAGS or [oclgrind] are built (PSMNET_TEST_TAGS).
cmake -S . -B "$B" -DCMAKE_BUILD_TYPE=Debug -DCMAKE_CXX_FLAGS_DEBUG="-O1 -g1" -DPSMNET_SANITIZE=ON \
  -DPSMNET_TEST_TAGS="$(echo "$TAGS,[oclgrind]" | tr -d '[]' | tr ',' ';')" >/dev/null
cmake --build "$B" -j2 --target psmnet_tests

export ASAN_OPTIONS="detect_leaks=1:abort_on_error=0:strict_string_checks=1:detect_stack_use_after_return=1:check_initialization_order=1${ASAN_OPTIONS:+:$ASAN_OPTIONS}"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1${UBSAN_OPTIONS:+:$UBSAN_OPTIONS}"
start=$(date +%s)
"$B/tests/psmnet_tests" "$TAGS" --durations no
echo "sanitize: $TAGS clean under ASan+UBSan+LSan in $(( $(date +%s) - start )) s"
start=$(date +%s)
# The two Oclgrind runs (CPU and GPU class) at once: each is one single-threaded process.
ctest --test-dir "$B" -L oclgrind --output-on-failure -j2
echo "sanitize: the oclgrind label in $(( $(date +%s) - start )) s"
