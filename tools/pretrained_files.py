#!/usr/bin/env python3
"""Stage 0 of `make benchmark`: pdcast checkpoints of single-frame models -> the pretrained files
that configs/*_kitti360.yaml load, written by tools/convert_weights.py itself.

The paper initialises PDCast from Swin-T ImageNet weights and CoDEPS's decoders and PoseNet
(§IV-A); none can be downloaded here. The benchmark trains stand-ins on its own pretraining tree
(configs/bench/pretrain_swin.yaml, pretrain_codeps.yaml) and exports them in the published
formats, so that the benchmark takes the import path a real user takes:

- the Swin model's `encoder.*`, saved as a plain Swin state dict (official layout, pdcast's
  names without the prefix), then `convert_weights.py swin` -> swin_tiny.safetensors;
- the CoDEPS model, saved as a flat CoDEPS checkpoint (`backbone_po_depth.encoder.*`,
  `backbone_pose_sflow.encoder.*`, `pose_head.*`, `depth_head.*`, `semantic_head.*`,
  `instance_head.*`: CoDEPS's module names), then `convert_weights.py codeps` with the `--only`
  of each config -> codeps.safetensors (all), codeps_decoders, codeps_pose, codeps_depth_head,
  codeps_panoptic.

`--decoders-from swin` is the other reading of the issue (a Swin single-frame model for the
decoders too): codeps_decoders, codeps_pose, codeps_depth_head and codeps_panoptic then hold the
Swin model's own decoders and PoseNet *and its adapter* (`adapter.*`, which CoDEPS has not, so
no converter writes it: these four are written directly, in pdcast's names); codeps.safetensors
still comes from the CoDEPS model. A diagnostic, not the benchmark's reading (docs/results.md).

Usage: python tools/pretrained_files.py --swin CKPT --codeps CKPT --out DIR [--decoders-from codeps|swin]
"""
import argparse
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))
import convert_weights  # noqa: E402
CONVERT = ROOT / "tools" / "convert_weights.py"
# file -> `convert_weights.py codeps --only` (the commands in the headers of configs/*_kitti360.yaml)
CODEPS_FILES = {
    "codeps.safetensors": "all",
    "codeps_decoders.safetensors": "decoders",
    "codeps_pose.safetensors": "pose",
    "codeps_depth_head.safetensors": "depth_head",
    "codeps_panoptic.safetensors": "semantic_head,instance_head",
}
FILES = ["swin_tiny.safetensors", *CODEPS_FILES]
READING_FILE = "decoders_from.txt"  # which model the decoder files came from, written last
# pdcast name prefix -> CoDEPS module prefix (the reverse of convert_weights.CODEPS_MODULES)
TO_CODEPS = [
    ("model.pose.encoder.", "backbone_pose_sflow.encoder."),
    ("model.pose.decoder.", "pose_head."),
    ("model.encoder.", "backbone_po_depth.encoder."),
    ("model.depth_head.", "depth_head."),
    ("model.semantic_head.", "semantic_head."),
    ("model.instance_head.", "instance_head."),
]


class Bad(Exception):
    pass


def model_tensors(path):
    from safetensors import safe_open

    if not Path(path).is_file():
        raise Bad(f"{path}: no such checkpoint")
    with safe_open(str(path), "pt") as f:
        return {k: f.get_tensor(k) for k in f.keys() if k.startswith("model.")}


def save(tensors, path):
    """Atomic write, the converter's own."""
    try:
        convert_weights.write_safetensors({k: v.contiguous() for k, v in tensors.items()}, str(path), {})
    except convert_weights.ConvertError as e:
        raise Bad(str(e)) from e


def convert(args, log):
    cmd = [sys.executable, str(CONVERT), *(str(a) for a in args)]
    with open(log, "a") as f:
        f.write("$ " + " ".join(cmd) + "\n")
        f.flush()
        r = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT)
    if r.returncode != 0:
        raise Bad(f"{' '.join(cmd)} failed (exit {r.returncode}); see {log}")


def swin_source(ckpt):
    """The Swin model's encoder as a plain Swin state dict (pdcast's encoder names)."""
    sd = {k[len("model.encoder."):]: v for k, v in model_tensors(ckpt).items()
          if k.startswith("model.encoder.")}
    if "patch_embed.proj.weight" not in sd:
        raise Bad(f"{ckpt}: no model.encoder.patch_embed.proj.weight (not a Swin model)")
    return sd


def codeps_source(ckpt):
    """The CoDEPS model as a flat CoDEPS checkpoint (CoDEPS's module names)."""
    out = {}
    for k, v in model_tensors(ckpt).items():
        for ours, theirs in TO_CODEPS:
            if k.startswith(ours):
                out[theirs + k[len(ours):]] = v
                break
    if not any(k.startswith("backbone_po_depth.") for k in out):
        raise Bad(f"{ckpt}: no model.encoder.* (not a CoDEPS model)")
    return out


# --decoders-from swin: file -> the pdcast prefixes it holds
SWIN_DECODER_FILES = {
    "codeps_decoders.safetensors": ("adapter.", "depth_head.", "semantic_head.", "instance_head."),
    "codeps_pose.safetensors": ("pose.",),
    "codeps_depth_head.safetensors": ("adapter.", "depth_head."),
    "codeps_panoptic.safetensors": ("adapter.", "semantic_head.", "instance_head."),
}


def write_all(swin_ckpt, codeps_ckpt, out_dir, decoders_from="codeps"):
    """Writes every pretrained file into out_dir (atomically, each through the converter)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    src = out_dir / "sources"
    src.mkdir(exist_ok=True)
    log = out_dir / "convert.log"
    log.write_text("")
    save(swin_source(swin_ckpt), src / "swin_state_dict.safetensors")
    convert(["swin", "--input", src / "swin_state_dict.safetensors",
             "--output", out_dir / "swin_tiny.safetensors"], log)
    save(codeps_source(codeps_ckpt), src / "codeps_checkpoint.safetensors")
    for name, only in CODEPS_FILES.items():
        if decoders_from == "swin" and name in SWIN_DECODER_FILES:
            continue
        convert(["codeps", "--input", src / "codeps_checkpoint.safetensors", "--only", only,
                 "--output", out_dir / name], log)
    if decoders_from == "swin":
        own = {k[len("model."):]: v for k, v in model_tensors(swin_ckpt).items()}
        for name, prefixes in SWIN_DECODER_FILES.items():
            save({k: v for k, v in own.items() if k.startswith(prefixes)}, out_dir / name)
    for f in src.iterdir():  # the intermediate state dicts (as large as the files themselves)
        f.unlink()
    src.rmdir()
    (out_dir / READING_FILE).write_text(decoders_from + "\n")
    return FILES


def decoders_from(out_dir):
    """The --decoders-from that last wrote out_dir's files (None if unrecorded)."""
    path = Path(out_dir) / READING_FILE
    return path.read_text().strip() if path.is_file() else None


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--swin", required=True, help="pdcast checkpoint of the Swin single-frame model")
    p.add_argument("--codeps", required=True, help="pdcast checkpoint of the CoDEPS single-frame model")
    p.add_argument("--out", required=True, help="directory for the pretrained files")
    p.add_argument("--decoders-from", choices=["codeps", "swin"], default="codeps",
                   help="the model the decoder and PoseNet files come from (default: codeps, the paper's)")
    a = p.parse_args()
    try:
        for f in write_all(a.swin, a.codeps, a.out, a.decoders_from):
            print(Path(a.out) / f)
    except Bad as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
