#!/usr/bin/env bash
# `devices --peak` against a plain float16 FMA loop (8 chains, 1024 work-items per compute unit, the
# runtime's work-group size: the hidden test [.peak_reference]), per runtime, each in a process of its own
# with only that runtime's ICD loaded. ROUNDS rounds, each: the CLI probe (`devices --peak --device SEL`,
# its own process), then one test process timing the loop and the probe back to back (order alternates).
# Prints both ratios per round and their medians. Usage: benchmarks/peak_check.sh [ROUNDS] [BUILD]
set -euo pipefail
cd "$(dirname "$0")/.."
ROUNDS="${1:-7}"
BUILD="${2:-build}"
VENDORS="$PWD/build-deps/ocl-vendors"
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
lscpu | grep 'Model name' || true
median() { sort -g | awk '{a[NR] = $1} END {print (NR % 2) ? a[(NR + 1) / 2] : (a[NR / 2] + a[NR / 2 + 1]) / 2}'; }

check() {  # name, icd file, device selector
  local name="$1" icd="$2" sel="$3"
  if [ ! -f "$icd" ]; then echo "$name: $icd not there, skipped"; return; fi
  mkdir -p "$WORK/$name" && cp "$icd" "$WORK/$name/"
  local env=(env OCL_ICD_VENDORS="$WORK/$name" LD_LIBRARY_PATH="$PWD/build-deps/ocl-libs${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}")
  : > "$WORK/$name.cli" && : > "$WORK/$name.inproc"
  for r in $(seq 1 "$ROUNDS"); do
    local cli loop probe
    cli=$("${env[@]}" "$BUILD/psmnet-cl" devices --peak --device "$sel" | sed -n 's/.*FMA peak \([0-9.]*\) GFLOP\/s.*/\1/p')
    read -r probe loop < <("${env[@]}" PSMNET_TEST_DEVICE="$sel" PSMNET_PEAK_ROUNDS=1 PSMNET_PEAK_OTHERS=0 \
      "$BUILD/tests/psmnet_tests" "[.peak_reference]" |
      sed -n 's/.*probe ([^)]*) \([0-9.]*\) GFLOP\/s, plain FMA loop ([^)]*) \([0-9.]*\) GFLOP\/s.*/\1 \2/p')
    awk -v c="$cli" -v l="$loop" 'BEGIN {print c / l}' >> "$WORK/$name.cli"
    awk -v p="$probe" -v l="$loop" 'BEGIN {print p / l}' >> "$WORK/$name.inproc"
    printf '%s round %d: devices --peak %s, plain loop %s, probe in the loop'"'"'s process %s GFLOP/s\n' \
      "$name" "$r" "$cli" "$loop" "$probe"
  done
  printf '%s: median devices --peak / plain loop %.3f; probe / loop in one process %.3f (%d rounds)\n' "$name" \
    "$(median < "$WORK/$name.cli")" "$(median < "$WORK/$name.inproc")" "$ROUNDS"
}

check pocl "$VENDORS/pocl.icd" "Portable"
check intel "$VENDORS/intel-cpu.icd" "Intel(R) OpenCL"
