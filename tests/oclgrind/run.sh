#!/bin/sh
# Runs the test binary's Catch spec with Oclgrind (the OpenCL simulator) as the only OpenCL device, its API,
# memory and data-race checks on, and fails on a wrong result or on any report Oclgrind prints to stderr.
# Skipped (exit 77) when Oclgrind is not installed.
#   run.sh TEST_BINARY SPEC
lib=/usr/lib/oclgrind/liboclgrind-rt-icd.so
if [ ! -f "$lib" ]; then
  echo "SKIPPED: $lib not found (apt-get install oclgrind)"
  exit 77
fi
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
mkdir "$tmp/vendors"
echo "$lib" > "$tmp/vendors/oclgrind.icd"
# Oclgrind's checks by env; OpenCV must not load an OpenCL of its own. Not OCLGRIND_UNINITIALIZED: that
# plugin crashes inside Oclgrind 21.10 on the avg pool test.
OCL_ICD_VENDORS="$tmp/vendors" OPENCV_OPENCL_RUNTIME=disabled OCLGRIND_CHECK_API=1 OCLGRIND_DATA_RACES=1 \
  PSMNET_PROGRAM_CACHE=off "$1" "$2" --durations yes 2> "$tmp/stderr"
rc=$?
cat "$tmp/stderr" >&2
# Every Oclgrind diagnostic names the kernel (or, for API errors, the function) on a tab-indented line.
if grep -qE '^	(Kernel|Function): |Oclgrind - OpenCL runtime error|^(Invalid|Uninitiali[sz]ed|Work-(item|group) divergence)|data race' "$tmp/stderr"; then
  echo "oclgrind: Oclgrind reported errors (above)"
  exit 1
fi
exit $rc
