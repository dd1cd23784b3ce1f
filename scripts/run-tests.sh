#!/usr/bin/env bash
# THE test command of psmnet-cl (README.md, .ci/run): the Release build and its CTest suite (with the label
# "intel": the kernel and golden tests on Intel's CPU runtime when install-deps put it in build-deps/),
# the Python module's pytest in a fresh venv (scripts/test-python.sh), then the ASan+UBSan run of the
# tests that need no OpenCL JIT and the "oclgrind" label (scripts/sanitize.sh), then every libFuzzer target
# for PSMNET_FUZZ_SECONDS seconds each (scripts/fuzz.sh, default 20: CI must stay under 30 minutes). Stops at the first failure.
set -euo pipefail
cd "$(dirname "$0")/.."
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release
cmake --build build -j2
ctest --test-dir build --output-on-failure -j2
./scripts/test-python.sh
./scripts/sanitize.sh
./scripts/fuzz.sh "${PSMNET_FUZZ_SECONDS:-20}"
