#!/bin/sh
# CTest stock_clang.kernels: every kernel program variant that the network, selftest and tune build, in
# the CPU class and (PSMNET_DEVICE_CLASS=gpu) the GPU class, recorded by PSMNET_PROGRAM_LOG while they
# run on the default device, then compiled again by Debian's clang (check_kernels.py): every variant for
# spir64, the CPU class's for x86_64 haswell / skylake-avx512, the GPU class's for nvptx64 and amdgcn; no
# warning, no undefined non-builtin function; the nvptx private memory per work-item of each GPU-class
# variant is printed. Skipped (77) without clang-14.
#   run.sh PSMNET_CLI KERNEL_DIR TEST_DATA
set -eu
cli=$1 kernels=$2 data=$3
here=$(dirname "$0")
if ! command -v clang-14 >/dev/null; then
  echo "SKIPPED: clang-14 not found (scripts/install-deps.sh installs it)"
  exit 77
fi
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
record() {  # class log: selftest, both models in both precisions on the sample pair, every tune candidate
  for model in stackhourglass basic; do
    for precision in fp32 fp16-storage; do
      PSMNET_DEVICE_CLASS=$1 PSMNET_PROGRAM_LOG=$2 "$cli" infer --weights "$data/psmnet_${model}_seed1.tar" \
        --left "$data/crop_left.png" --right "$data/crop_right.png" --max-disparity 64 --precision "$precision" \
        --out "$tmp/d.pfm" 2>/dev/null
    done
  done
  PSMNET_DEVICE_CLASS=$1 PSMNET_PROGRAM_LOG=$2 "$cli" selftest >/dev/null
  PSMNET_DEVICE_CLASS=$1 PSMNET_PROGRAM_LOG=$2 "$cli" tune --build-only --height 256 --width 256 --max-disparity 32 >/dev/null
}
record cpu "$tmp/cpu.txt"
record gpu "$tmp/gpu.txt"
exec python3 "$here/check_kernels.py" --kernels "$kernels" --variants "$tmp/cpu.txt" --gpu-variants "$tmp/gpu.txt" \
  --private-budget 2048
