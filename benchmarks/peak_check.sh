#!/usr/bin/env bash
# `devices --peak` against the physical FMA peak: benchmarks/fma_peak.c (12 independent AVX2 or AVX-512
# FMA chains per core, compiled here with -O3 -march=native), per OpenCL runtime (PoCL, and Intel's CPU
# runtime when scripts/install-deps.sh put it in build-deps/), each with only its own ICD loaded.
# ROUNDS rounds, the order alternating (loop first, then probe first); each round's ratio and the median.
# The probe should be within 10% of the loop. Usage: benchmarks/peak_check.sh [ROUNDS] [BUILD]
set -euo pipefail
cd "$(dirname "$0")/.."
ROUNDS="${1:-5}"
BUILD="${2:-build}"
VENDORS="$PWD/build-deps/ocl-vendors"
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
lscpu | grep 'Model name' || true
cc -O3 -march=native -pthread benchmarks/fma_peak.c -o "$WORK/fma_peak"
median() { sort -g | awk '{a[NR] = $1} END {print (NR % 2) ? a[(NR + 1) / 2] : (a[NR / 2] + a[NR / 2 + 1]) / 2}'; }

check() {  # name, icd file, device selector
  local name="$1" icd="$2" sel="$3"
  if [ ! -f "$icd" ]; then echo "$name: $icd not there, skipped"; return; fi
  mkdir -p "$WORK/$name" && cp "$icd" "$WORK/$name/"
  local env=(env OCL_ICD_VENDORS="$WORK/$name" LD_LIBRARY_PATH="$PWD/build-deps/ocl-libs${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}")
  : > "$WORK/$name.ratio"
  for r in $(seq 1 "$ROUNDS"); do
    local probe loop
    probe_once() { "${env[@]}" "$BUILD/psmnet-cl" devices --peak --device "$sel" | sed -n 's/.*FMA peak \([0-9.]*\) GFLOP\/s.*/\1/p'; }
    loop_once() { "$WORK/fma_peak" | sed -n 's/.*: \([0-9.]*\) GFLOP\/s.*/\1/p'; }
    if [ $((r % 2)) -eq 1 ]; then loop=$(loop_once); probe=$(probe_once); else probe=$(probe_once); loop=$(loop_once); fi
    awk -v p="$probe" -v l="$loop" 'BEGIN {print p / l}' >> "$WORK/$name.ratio"
    printf '%s round %d: devices --peak %s GFLOP/s, plain C FMA loop %s GFLOP/s\n' "$name" "$r" "$probe" "$loop"
  done
  printf '%s: median devices --peak / plain C FMA loop %.3f (%d rounds)\n' "$name" "$(median < "$WORK/$name.ratio")" "$ROUNDS"
}

"$WORK/fma_peak"
check pocl "$VENDORS/pocl.icd" "Portable"
check intel "$VENDORS/intel-cpu.icd" "Intel(R) OpenCL"
