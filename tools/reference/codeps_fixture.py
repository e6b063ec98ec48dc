#!/usr/bin/env python3
"""A fabricated CoDEPS checkpoint and reference outputs for tests/convert_codeps.rs.

The checkpoint follows the layout CoDEPS's ``save_checkpoint`` writes
(robot-learning-freiburg/CoDEPS @ 555c306 ``io_utils/io_utils.py``, ``scripts/train_codeps.py``): a
dict with ``config`` (YAML text), ``state_dict`` = {``backbone_po_depth``, ``backbone_pose_sflow``,
``depth_head``, ``pose_head``, ``flow_head`` (None), ``semantic_head``, ``instance_head`` (with the
pretraining thing-mask head): per-module state dicts with ``num_batches_tracked``, plus training
extras (``optimizer``, ``scheduler``, ``torch_rng``, ``numpy_rng``, meters)} and ``training_meta``.
Tensors are random; the modules are the PyTorch references of tools/reference/heads.py and
torchvision ResNets, BN statistics calibrated as in tools/reference/resnet.py so that activations
stay O(1).

    python tools/reference/codeps_fixture.py --out DIR [--seed 0]

Writes
  codeps_checkpoint.pth   the checkpoint (torch.save; needs weights_only=False: numpy RNG state)
  codeps_bad.pth          a broken one: depth_head with one mis-shaped and one missing key
  codeps_io.safetensors   frames [1, 2, 3, 64, 96] in [0, 1]; CoDEPS on the last frame (eval):
                          net_disp{0..3}, net_semantic (logits, before CoDEPS's softmax),
                          net_center, net_offset; the decoders alone on random R101 features
                          f0..f4: dec_disp{0..3}, dec_semantic, dec_center, dec_offset
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np
import torch
import torch.nn as nn
import torchvision
from safetensors.torch import save_file

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from heads import (R101, CodepsDepthHead, CodepsInstanceHead, CodepsSemanticHead,  # noqa: E402
                   PoseDecoder, feats, randomise)
from resnet import features, randomise_bn  # noqa: E402

NUM_CLASSES = 14
H, W = 64, 96
IMAGENET_MEAN = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
IMAGENET_STD = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)


class ResnetEncoder(nn.Module):
    """CoDEPS ``ResnetEncoder``: the torchvision network at attribute ``encoder`` (fc kept)."""

    def __init__(self, layers: int, num_input_images: int = 1):
        super().__init__()
        self.encoder = getattr(torchvision.models, f"resnet{layers}")(weights=None)
        if num_input_images > 1:
            self.encoder.conv1 = nn.Conv2d(3 * num_input_images, 64, 7, stride=2, padding=3, bias=False)


def state(module):
    return None if module is None else {k: v.detach().clone() for k, v in module.state_dict().items()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    torch.set_num_threads(2)
    torch.manual_seed(a.seed)
    g = torch.Generator().manual_seed(a.seed + 1)

    backbone = ResnetEncoder(101)
    pose_backbone = ResnetEncoder(18, num_input_images=2)
    depth_head = CodepsDepthHead(R101)
    semantic_head = CodepsSemanticHead(R101, NUM_CLASSES)
    instance_head = CodepsInstanceHead(R101, thing_mask=True)
    pose_head = PoseDecoder(512)
    frames = torch.rand(1, 2, 3, H, W, generator=g)
    calib = (torch.rand(4, 3, H, W, generator=g) - IMAGENET_MEAN) / IMAGENET_STD
    with torch.no_grad():
        randomise_bn(backbone.encoder, g, calib)
        randomise_bn(pose_backbone.encoder, g, torch.randn(2, 6, H, W, generator=g))
        randomise(instance_head, g)
    for m in (backbone, pose_backbone, depth_head, semantic_head, instance_head, pose_head):
        m.eval()

    io = {"frames": frames}
    with torch.no_grad():
        x = (frames[:, -1] - IMAGENET_MEAN) / IMAGENET_STD
        for prefix, f in (("net", features(backbone.encoder, x)), ("dec", feats(R101, g, b=1, h=H, w=W))):
            if prefix == "dec":
                io.update({f"f{i}": t for i, t in enumerate(f)})
            for s, d in enumerate(depth_head(f)):
                io[f"{prefix}_disp{s}"] = d
            io[f"{prefix}_semantic"] = semantic_head(f)
            io[f"{prefix}_center"], io[f"{prefix}_offset"], _ = instance_head(f)

    modules = {
        "backbone_po_depth": backbone, "backbone_pose_sflow": pose_backbone, "depth_head": depth_head,
        "pose_head": pose_head, "flow_head": None, "semantic_head": semantic_head,
        "instance_head": instance_head,
    }
    sd = {name: state(m) for name, m in modules.items()}
    params = [p for m in modules.values() if m is not None for p in m.parameters()]
    opt = torch.optim.Adam(params[:2], lr=1e-4)
    sd.update({
        "optimizer": opt.state_dict(),
        "scheduler": {"last_epoch": 3, "base_lrs": [1e-4]},
        "torch_rng": torch.get_rng_state(),
        "numpy_rng": np.random.RandomState(a.seed).get_state(),
        "losses_depth_meter": {"sum": 1.5, "count": 3},
    })
    config = ("model:\n  make_depth: true\n  make_sflow: false\nsemantic_head:\n  use_guda_fusion: true\n"
              f"instance_head:\n  use_thing_mask: true\ndataset:\n  num_classes: {NUM_CLASSES}\n")
    ckpt = {"config": config, "state_dict": sd, "training_meta": {"epoch": 3, "global_step": 1200}}
    torch.save(ckpt, os.path.join(a.out, "codeps_checkpoint.pth"))

    bad = dict(state(depth_head))
    bad["upconvs_0.4.0.weight"] = bad["upconvs_0.4.0.weight"][:, :1024].clone()
    del bad["dispconvs.2.1.bias"]
    torch.save({"config": config, "state_dict": {"depth_head": bad}}, os.path.join(a.out, "codeps_bad.pth"))

    save_file({k: v.contiguous() for k, v in io.items()}, os.path.join(a.out, "codeps_io.safetensors"),
              {"torch": torch.__version__, "seed": str(a.seed)})
    print("wrote", ", ".join(sorted(os.listdir(a.out))))


if __name__ == "__main__":
    main()
