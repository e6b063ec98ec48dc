#!/usr/bin/env bash
# `make gpu-check`: pdcast on a GPU in one pass (docs/benchmarks.md, "gpu-check"). Needs a built
# pdcast (PDCAST_BIN, default target/release/pdcast) and a Python with PyTorch 2.11 (PDCAST_PYTHON,
# default python3); no cargo, no venv. The binary's libtorch is that Python's torch/lib, found
# here and put on LD_LIBRARY_PATH (ahead of the RUNPATH of the machine that built it).
#   bash tools/gpu_check.sh [--out DIR]            on a machine with a GPU
#   GPU_CHECK_DEVICE=cpu bash tools/gpu_check.sh   the dry run (make test)
#   GPU_CHECK_DEVICE=cpu bash tools/gpu_check.sh --write-reference   tools/gpu_check_reference.json
set -euo pipefail
cd "$(dirname "$0")/.."
export PDCAST_BIN="${PDCAST_BIN:-target/release/pdcast}"
export PDCAST_PYTHON="${PDCAST_PYTHON:-python3}"
if [[ -z "${GPU_CHECK_DEVICE:-}" ]]; then
  if ! nvidia-smi -L >/dev/null 2>&1; then
    echo "gpu-check: no GPU on this machine (nvidia-smi finds none): nothing to check. GPU_CHECK_DEVICE=cpu runs the dry run."
    exit 0
  fi
  export GPU_CHECK_DEVICE=cuda
fi
if [[ ! -x "$PDCAST_BIN" ]]; then
  echo "error: PDCAST_BIN=$PDCAST_BIN: no pdcast binary there (build it with make build, or carry target/release/pdcast)" >&2
  exit 2
fi
torch_lib=$("$PDCAST_PYTHON" -c 'import os, torch; print(os.path.join(os.path.dirname(torch.__file__), "lib"))' 2>/dev/null) || {
  echo "error: PDCAST_PYTHON=$PDCAST_PYTHON: no Python with torch (set PDCAST_PYTHON)" >&2
  exit 2
}
export LD_LIBRARY_PATH="$torch_lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
missing=$(ldd "$PDCAST_BIN" | grep 'not found' || true)
if [[ -n "$missing" ]]; then
  echo "error: $PDCAST_BIN with LD_LIBRARY_PATH=$torch_lib: libraries not found: $(echo $missing | tr '\n' ' ')" >&2
  exit 2
fi
echo "gpu-check: $PDCAST_BIN, libtorch of $torch_lib, device $GPU_CHECK_DEVICE" >&2
exec "$PDCAST_PYTHON" tools/gpu_check.py "$@"
