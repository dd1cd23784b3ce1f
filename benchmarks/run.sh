#!/usr/bin/env bash
# The measurements issue 3's targets are judged by, in one run on one machine: the FMA peak; 256x512 with
# PyTorch timed in the same run (speedup printed); 384x1248 with the cold/warm second-process start.
# Results (Markdown, charts, JSON) under benchmarks/results/. Usage: benchmarks/run.sh [CKPT] [REPEAT]
set -euo pipefail
cd "$(dirname "$0")/.."
CKPT="${1:-tests/data/psmnet_stackhourglass_seed1.tar}"
REPEAT="${2:-3}"
BIN=build/psmnet-cl
PY=/usr/bin/python3
[ -x "$PY" ] || PY=python3
OUT=benchmarks/results
mkdir -p "$OUT/256x512" "$OUT/384x1248"
date
"$BIN" devices --peak
"$PY" benchmarks/report.py --run --weights "$CKPT" --height 256 --width 512 --max-disparity 192 \
  --repeat "$REPEAT" --out-dir "$OUT/256x512"
"$BIN" bench --weights "$CKPT" --height 384 --width 1248 --max-disparity 192 --repeat "$REPEAT" --startup \
  --json "$OUT/384x1248/bench.json"
"$PY" benchmarks/report.py --json "$OUT/384x1248/bench.json" --no-torch --out-dir "$OUT/384x1248"
