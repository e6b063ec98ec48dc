"""Check pdcast exports from Python: the TorchScript modules load with torch.jit.load and
reproduce the Rust forward on a fixture at batch 1 and 3 (`frames_b{1,3}` -> `outputs_b{1,3}`):
the whole module MODEL.pt, and the streaming split MODEL.encoder.pt (each frame alone ->
[N, D]) followed by MODEL.forecaster.pt ([B, T, D] -> outputs); the safetensors export carries the
metadata and, tensor for tensor, the weights of the checkpoint it was exported from
(`model.<name>` there; PoseNet left out).

Usage: check_export.py MODEL.pt MODEL.safetensors FIXTURE.safetensors CHECKPOINT.safetensors
  -> JSON on stdout
"""
import json
import sys

import torch
from safetensors import safe_open
from safetensors.torch import load_file


def main() -> None:
    ts_path, st_path, fixture_path, ckpt_path = sys.argv[1:5]
    fx = load_file(fixture_path)
    whole = torch.jit.load(ts_path)
    stem = ts_path[:-3] if ts_path.endswith(".pt") else ts_path
    encoder = torch.jit.load(stem + ".encoder.pt")
    forecaster = torch.jit.load(stem + ".forecaster.pt")
    diff, shape = {}, {}
    with torch.no_grad():
        for b in (1, 3):
            frames, want = fx[f"frames_b{b}"], fx[f"outputs_b{b}"]
            got = whole(frames)
            diff[f"whole_b{b}"] = (got - want).abs().max().item()
            shape[f"whole_b{b}"] = list(got.shape)
            n, t = frames.shape[:2]
            feats = encoder(frames.flatten(0, 1))  # [N*T, D], one row per frame
            got = forecaster(feats.view(n, t, -1))
            diff[f"split_b{b}"] = (got - want).abs().max().item()
            shape[f"split_b{b}"] = list(got.shape)
    with safe_open(st_path, framework="pt") as f:
        meta = f.metadata()
        names = list(f.keys())
    exported = load_file(st_path)
    ckpt = {k[len("model."):]: v for k, v in load_file(ckpt_path).items() if k.startswith("model.")}
    expected = {k for k in ckpt if not k.startswith("pose.")}
    differing = [n for n, t in exported.items()
                 if n not in ckpt or ckpt[n].shape != t.shape or not torch.equal(ckpt[n], t)]
    print(json.dumps({
        "max_abs_diff": diff,
        "shape": shape,
        "model": meta.get("model"),
        "label_set": meta.get("label_set"),
        "tensors": len(names),
        "has_pose": any(n.startswith("pose.") for n in names),
        "differing": differing[:10],
        "missing": sorted(expected - set(exported))[:10],
    }))


if __name__ == "__main__":
    main()
