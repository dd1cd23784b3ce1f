#!/usr/bin/env bash
# Installs everything psmnet-cl needs to build and test, from Debian 12's archive.
# clang-14 + libclang-rt-14-dev: the libFuzzer targets (scripts/fuzz.sh); g++ builds everything else.
# libbenchmark-dev: the kernel microbenchmarks (benchmarks/, skipped when absent); python3: the tests of
# benchmarks/report.py (python3-torch and python3-matplotlib are optional and not installed here);
# pybind11-dev, python3-dev, python3-venv: the psmnet_cl Python module (`pip install .`, scripts/test-python.sh).
set -euo pipefail
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -q
$SUDO apt-get install -y -q --no-install-recommends \
  ca-certificates g++ make cmake pkg-config \
  opencl-headers opencl-clhpp-headers ocl-icd-opencl-dev pocl-opencl-icd clinfo \
  libopencv-dev catch2 nlohmann-json3-dev libzip-dev libcli11-dev libbenchmark-dev \
  clang-14 libclang-rt-14-dev python3 python3-dev python3-venv pybind11-dev
