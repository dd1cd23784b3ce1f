#!/usr/bin/env bash
# Installs what benchmarks/peers.py needs (not CI: the peers are for measurements only):
# - build-deps/peers-venv (gitignored; $PEERS_VENV elsewhere): openvino, onnxruntime, onnx, numpy from PyPI, pinned in
#   benchmarks/peers-requirements.txt. Its own numpy 2.x: a venv without the system site packages, so
#   Debian's torch (built against numpy 1.24) never sees it.
# - Debian's python3-torch (1.13), for the ONNX export (benchmarks/export_onnx.py) and the PyTorch timing,
#   both run with the system python; nothing is installed into the system python by pip.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! /usr/bin/python3 -c "import torch" 2>/dev/null; then
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
  $SUDO apt-get install -y -q --no-install-recommends python3-torch
fi
VENV="${PEERS_VENV:-build-deps/peers-venv}"
REQ=benchmarks/peers-requirements.txt
if [ ! -f "$VENV/.installed" ] || ! cmp -s "$REQ" "$VENV/.installed"; then
  /usr/bin/python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q --disable-pip-version-check -r "$REQ"
  cp "$REQ" "$VENV/.installed"
fi
"$VENV/bin/python" -c "import openvino, onnxruntime, onnx, numpy; print('peers venv:', 'openvino', openvino.__version__, \
'onnxruntime', onnxruntime.__version__, 'onnx', onnx.__version__, 'numpy', numpy.__version__)"
