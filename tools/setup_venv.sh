#!/usr/bin/env bash
# Create the project venv with the pinned PyPI torch (libtorch for tch) and the Python references.
# Idempotent: an existing venv with the right torch is kept; a wrong torch fails fast.
set -euo pipefail
py="$1"; venv="$2"; torch_v="$3"; tv_v="$4"; timm_v="$5"
if [ -x "$venv/bin/python" ]; then
  have=$("$venv/bin/python" -c 'import torch; print(torch.__version__.split("+")[0])' 2>/dev/null || echo none)
  if [ "$have" != "none" ] && [ "$have" != "$torch_v" ]; then
    echo "error: $venv has torch $have but pdcast pins torch==$torch_v (tch 0.24.0); remove $venv or set PDCAST_VENV" >&2
    exit 2
  fi
else
  echo "setup: creating venv $venv"
  "$py" -m venv "$venv"
fi
echo "setup: installing torch==$torch_v and the reference packages into $venv"
"$venv/bin/pip" install -q --disable-pip-version-check \
  "torch==$torch_v" "torchvision==$tv_v" "timm==$timm_v" numpy safetensors tensorboard pyyaml matplotlib
"$venv/bin/python" -c 'import torch, timm, torchvision, safetensors, tensorboard, matplotlib; print("setup: torch", torch.__version__, "timm", timm.__version__)'
