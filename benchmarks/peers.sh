#!/usr/bin/env bash
# psmnet-cl against OpenVINO (f32 and default precision), ONNX Runtime and Debian's PyTorch at 256x512, D=192,
# each engine in its own process, interleaved rounds (benchmarks/peers.py; results in benchmarks/results/peers/).
# The venv: build-deps/peers-venv, or $PEERS_VENV (peers-setup.sh).
# Usage: benchmarks/peers.sh [CKPT] [ROUNDS] [more peers.py options, e.g. --engines psmnet-cl,ov-f32]
set -euo pipefail
cd "$(dirname "$0")/.."
CKPT="${1:-tests/data/psmnet_stackhourglass_seed1.tar}"
ROUNDS="${2:-5}"
shift $(( $# < 2 ? $# : 2 ))
benchmarks/peers-setup.sh
lscpu | grep 'Model name' || true
/usr/bin/python3 benchmarks/peers.py --weights "$CKPT" --height 256 --width 512 --max-disparity 192 \
  --rounds "$ROUNDS" --repeat 3 --warmup 1 "$@"
