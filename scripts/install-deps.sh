#!/usr/bin/env bash
# Installs everything psmnet-cl needs to build and test, from Debian 12's archive.
# clang-14 + libclang-rt-14-dev: the libFuzzer targets (scripts/fuzz.sh); g++ builds everything else.
# clang-14 also: tests/stock_clang, every kernel variant built by a stock OpenCL C compiler.
# libbenchmark-dev: the kernel microbenchmarks (benchmarks/, skipped when absent); python3: the tests of
# benchmarks/report.py (python3-torch and python3-matplotlib are optional and not installed here).
# pybind11-dev, python3-dev, python3-venv: the psmnet_cl Python module (`pip install .`, scripts/test-python.sh).
# oclgrind: the OpenCL simulator the `oclgrind` CTest label runs every kernel under (scripts/sanitize.sh).
# Then a second OpenCL implementation for the per-device tests: Intel's CPU runtime from PyPI (pinned) in a
# venv under build-deps/ (gitignored), and build-deps/ocl-vendors/ holding an .icd naming its library by
# full path beside a copy of pocl.icd, and build-deps/ocl-libs/ with the venv's oneTBB alone:
#   OCL_ICD_VENDORS=$PWD/build-deps/ocl-vendors LD_LIBRARY_PATH=$PWD/build-deps/ocl-libs psmnet-cl devices
# shows both platforms. The runtime finds its other libraries through its RUNPATH, but OpenCV has loaded
# Debian's older libtbb.so.12 by then, and with that the Intel platform silently fails to load; the
# venv's lib/ itself would also put its own libOpenCL.so.1 in front of Debian's loader.
# PSMNET_NO_INTEL_OCL=1 skips all this.
set -euo pipefail
cd "$(dirname "$0")/.."
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -q
$SUDO apt-get install -y -q --no-install-recommends \
  ca-certificates g++ make cmake pkg-config \
  opencl-headers opencl-clhpp-headers ocl-icd-opencl-dev pocl-opencl-icd clinfo \
  libopencv-dev catch2 nlohmann-json3-dev libzip-dev libcli11-dev libbenchmark-dev \
  clang-14 libclang-rt-14-dev python3 python3-dev python3-venv pybind11-dev oclgrind

if [ "${PSMNET_NO_INTEL_OCL:-0}" != 1 ]; then
  VENV=build-deps/ocl-venv
  if [ ! -f "$VENV/lib/libintelocl.so" ]; then
    /usr/bin/python3 -m venv "$VENV"
    "$VENV/bin/pip" install -q --disable-pip-version-check \
      intel-opencl-rt==2026.2.0 intel-cmplr-lib-rt==2026.2.0 intel-cmplr-lic-rt==2026.2.0 tbb==2023.2.0 tcmlib==1.6.0
  fi
  mkdir -p build-deps/ocl-vendors
  echo "$PWD/$VENV/lib/libintelocl.so" > build-deps/ocl-vendors/intel-cpu.icd
  cp /etc/OpenCL/vendors/pocl.icd build-deps/ocl-vendors/
  mkdir -p build-deps/ocl-libs
  ln -sf "$PWD/$VENV/lib/libtbb.so.12" "$PWD/$VENV/lib/libtbbmalloc.so.2" build-deps/ocl-libs/
fi
