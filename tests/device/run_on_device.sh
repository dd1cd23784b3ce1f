#!/bin/sh
# Runs a test command on one more OpenCL implementation: the ICD loader reads VENDORS (a folder of .icd
# files; scripts/install-deps.sh makes build-deps/ocl-vendors), LIBS goes in front of LD_LIBRARY_PATH
# (build-deps/ocl-libs: that runtime's oneTBB) and the tests select the device SELECTOR
# (PSMNET_TEST_DEVICE, a --device selector). Exits 77 (CTest SKIP) when no listed device matches.
#   run_on_device.sh VENDORS LIBS SELECTOR PSMNET_CLI COMMAND...
vendors=$1 libs=$2 selector=$3 cli=$4
shift 4
export OCL_ICD_VENDORS="$vendors"
export LD_LIBRARY_PATH="$libs${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
if [ ! -d "$vendors" ] || ! "$cli" devices 2>/dev/null | grep -qiF -- "$selector"; then
  echo "SKIPPED: no OpenCL device matching '$selector' under $vendors (scripts/install-deps.sh installs it)"
  exit 77
fi
export PSMNET_TEST_DEVICE="$selector"
exec "$@"
