#!/usr/bin/env python3
"""PDCast in plain eager PyTorch: an independent peer of the Rust network (tests/parity_pdcast.rs)
and a CPU timing reference for the training step.

    python tools/reference/pdcast.py parity --dir D [--out D/python.json] [--noise grouped|per-target|zero]
                                            [--dump FLOOR.safetensors | --floor FLOOR.safetensors]
    python tools/reference/pdcast.py bench  --dir D --threads T --steps N [--warmup 1] [--device cuda] [--bf16]
    python tools/reference/pdcast.py load   --checkpoint step-XXXXXXXX.safetensors

The network is rebuilt from the resolved config stored in a pdcast checkpoint (safetensors
metadata ``config``, YAML; tensors ``model.<name>``, optimiser moments ``optim.*`` are skipped)
with module attribute paths equal to the Rust variable names, so the model tensors load with
``load_state_dict(strict=True)`` (BatchNorm's ``num_batches_tracked``, which tch does not keep,
is filled in by PyTorch's own legacy-checkpoint path). Only ``model.name: pdcast`` is built.

What it is (Hurtado, Mohan, Valada, "Panoptic-Depth Forecasting", arXiv 2409.12008, §III-IV):
  frames [B, k, 3, H, W] -> ImageNet normalisation -> Swin encoder per frame (dense mode: pad
  before the cyclic shift, microsoft/Swin-Transformer-Semantic-Segmentation; stage outputs after
  norm0..3), functional blocks of tools/reference/swin.py
  -> per scale: DPC over the k-1 earlier frames (DeepSceneSeg/EfficientPS DPC graph and dilations,
  conv + BN + leaky ReLU 0.01, widths round(C*mult)), concatenated with F_t, Swin blocks at 2C
  (W-MSA / SW-MSA, 2x the encoder heads), temporal "patch merging" LayerNorm(2C) + Linear(2C->C)
  -> recursive forecasting per scale: F_{t+i} = proj_out(cat[blocks(proj_in(F_{t+i-1})), F_t])
  -> adapter: 1x1 convs to the CoDEPS widths; the stride-2 input is the stride-4 map upsampled x2
  -> CoDEPS depth / semantic / instance heads (robot-learning-freiburg/CoDEPS), classes of
  tools/reference/heads.py, run ONCE on all horizons stacked on the batch dimension
  (horizon-major, ascending Δ), so that train-mode BatchNorm sees every horizon.
Training objective per horizon Δ (weights loss.horizon_weights): Monodepth2 multi-scale
photometric loss with auto-masking (nianticlabs/monodepth2) against the frames t+Δ±1 with
PoseNet poses, edge-aware smoothness, bootstrapped CE (Panoptic-DeepLab), centre MSE and offset
L1 (weighted means). PoseNet (ResNet-18 with a 6-channel stem + Monodepth2 pose decoder) runs
ONCE on every distinct (earlier, later) frame pair of the batch; a source before its target uses
the inverted transform (Monodepth2 ``predict_poses``). The primitives (SSIM, reprojection,
back-projection, projection, smoothness, bootstrapped CE, weighted means) are those of
tools/reference/losses.py.

Directory D (written by tests/parity_pdcast.rs):
  checkpoint.safetensors  a pdcast checkpoint of the model (train::checkpoint::save: weights +
                          resolved config; else the newest step-*.safetensors of D is used)
  batch.safetensors       one collated batch: frames, clean_frames (optional), images, k, inv_k,
                          target{j}.{depth,semantic,semantic_weights,center,center_weights,
                          offset,offset_weights}; metadata ``batch`` (JSON): frame_offsets,
                          input_frames, targets [{horizon, frame, sources, panoptic}]
  rust.safetensors        (parity only) the Rust results: eval.{h}.{disp0..3,semantic,center,
                          offset}; loss.{total,loss_*}; grad.{name}; after.{name} (every
                          variable after the train-mode forward and one optimiser step)
parity writes the measured differences as JSON (stdout and --out); the Rust test judges them.
The test runs parity twice: first at another thread count and with the instruction sets capped
(ATEN_CPU_CAPABILITY, ONEDNN_MAX_CPU_ISA, MKL_ENABLE_INSTRUCTIONS) with --dump, then normally
with --floor pointing at that dump: every difference is reported beside its floor, the same
peer's difference from its own capped run.
bench prints one JSON line with per-step times (forward / pose+losses / backward / optimiser),
after --warmup untimed steps; Swin drop-path (model.encoder.drop_path_rate > 0) is not applied
by the reference blocks (a per-sample mask multiply, negligible in time), which the line says.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import heads as ref_heads  # noqa: E402  CoDEPS / Monodepth2 decoders, PoseNet, pose transforms
import losses as ref_losses  # noqa: E402  photometric and panoptic loss primitives
import swin as ref_swin  # noqa: E402  functional dense / official Swin block and patch merging

LEAKY_SLOPE = 0.01
AUTOMASK_NOISE_STD = 1e-5
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
# EfficientPS DPC: (vertical, horizontal) dilation of unit i and the unit it reads (None = input)
DPC_DILATIONS = ((1, 6), (1, 1), (6, 21), (18, 15), (6, 3))
DPC_INPUTS = (None, 0, 0, 0, 3)


# ---------------------------------------------------------------------------------------------
# checkpoint and batch files
# ---------------------------------------------------------------------------------------------

SAFETENSORS_DTYPES = {"F64": torch.float64, "F32": torch.float32, "F16": torch.float16,
                      "BF16": torch.bfloat16, "I64": torch.int64, "I32": torch.int32,
                      "I16": torch.int16, "I8": torch.int8, "U8": torch.uint8, "BOOL": torch.bool}


def read_safetensors_plain(path):
    """(tensors, metadata) of a safetensors file without the `safetensors` package (a Python
    with torch alone, as on a borrowed GPU machine): u64 header length, JSON header, raw data."""
    with open(path, "rb") as f:
        data = f.read()
    n = int.from_bytes(data[:8], "little")
    header = json.loads(data[8:8 + n])
    meta = header.pop("__metadata__", None) or {}
    tensors = {}
    for k, v in header.items():
        a, b = v["data_offsets"]
        dt = SAFETENSORS_DTYPES[v["dtype"]]
        raw = bytearray(data[8 + n + a:8 + n + b])
        t = torch.frombuffer(raw, dtype=dt) if raw else torch.empty(0, dtype=dt)
        tensors[k] = t.reshape(v["shape"])
    return tensors, meta


def read_safetensors(path):
    """(tensors, metadata) of a safetensors file."""
    try:
        from safetensors import safe_open
    except ImportError:
        return read_safetensors_plain(path)

    with safe_open(path, framework="pt") as f:
        meta = dict(f.metadata() or {})
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    return tensors, meta


def load_checkpoint(path):
    """(resolved config dict, model state dict) of a pdcast checkpoint; optimiser moments skipped."""
    import yaml

    tensors, meta = read_safetensors(path)
    if "config" not in meta:
        raise SystemExit(f"error: {path}: no `config` metadata (not a pdcast checkpoint)")
    cfg = yaml.safe_load(meta["config"])
    sd = {}
    for k, v in tensors.items():
        if k.startswith("model."):
            sd[k[len("model."):]] = v
        elif not k.startswith("optim."):
            raise SystemExit(f"error: {path}: unexpected tensor `{k}`")
    return cfg, sd


def to_device(x, device):
    """A loaded batch (dicts, lists, tensors) with every tensor on ``device``."""
    if isinstance(x, torch.Tensor):
        return x.to(device)
    if isinstance(x, dict):
        return {k: to_device(v, device) for k, v in x.items()}
    if isinstance(x, list):
        return [to_device(v, device) for v in x]
    return x


def find_checkpoint(d):
    p = os.path.join(d, "checkpoint.safetensors")
    if os.path.isfile(p):
        return p
    steps = sorted(f for f in os.listdir(d) if f.startswith("step-") and f.endswith(".safetensors"))
    if not steps:
        raise SystemExit(f"error: {d}: no checkpoint.safetensors or step-*.safetensors")
    return os.path.join(d, steps[-1])


def load_batch(path):
    tensors, meta = read_safetensors(path)
    info = json.loads(meta["batch"])
    b = dict(tensors)
    b["frame_offsets"] = info["frame_offsets"]
    b["input_frames"] = info.get("input_frames", [])
    targets = []
    for j, t in enumerate(info["targets"]):
        t = dict(t)
        for key in ("depth", "semantic", "semantic_weights", "center", "center_weights",
                    "offset", "offset_weights"):
            name = f"target{j}.{key}"
            if name in tensors:
                t[key] = tensors[name]
        targets.append(t)
    b["targets"] = targets
    return b


# ---------------------------------------------------------------------------------------------
# Swin encoder (parameters here, arithmetic in tools/reference/swin.py)
# ---------------------------------------------------------------------------------------------

class WindowAttentionParams(nn.Module):
    def __init__(self, dim, heads, window, qkv_bias):
        super().__init__()
        self.qkv = nn.Linear(dim, 3 * dim, bias=qkv_bias)
        self.proj = nn.Linear(dim, dim)
        self.relative_position_bias_table = nn.Parameter(torch.zeros((2 * window - 1) ** 2, heads))


class MlpParams(nn.Module):
    def __init__(self, dim, hidden):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.fc2 = nn.Linear(hidden, dim)


class SwinBlock(nn.Module):
    """One Swin block: LN -> (shifted) window attention -> residual -> LN -> MLP -> residual.

    Tokens ``[B, H*W, C]`` in, tokens out. ``dense`` = pad the map to window multiples before the
    cyclic shift and keep the shift on small maps (the segmentation backbone); otherwise the
    official classification layout. The computation is ``swin.block`` of the Swin reference.
    """

    def __init__(self, dim, heads, window=7, mlp_ratio=4.0, qkv_bias=True, shifted=False, dense=True):
        super().__init__()
        if not qkv_bias:
            raise SystemExit("error: the Swin reference block needs qkv_bias: true")
        self.norm1 = nn.LayerNorm(dim, eps=ref_swin.EPS)
        self.attn = WindowAttentionParams(dim, heads, window, qkv_bias)
        self.norm2 = nn.LayerNorm(dim, eps=ref_swin.EPS)
        self.mlp = MlpParams(dim, int(dim * mlp_ratio))
        self.heads, self.window, self.shifted, self.dense = heads, window, shifted, dense

    def forward(self, x, h, w):
        ref_swin.WINDOW = self.window  # the reference reads its window size from a module global
        sd = dict(self.named_parameters())
        return ref_swin.block(x, h, w, sd, "", self.heads, self.shifted, self.dense)


class PatchMergingParams(nn.Module):
    def __init__(self, dim):
        super().__init__()
        self.norm = nn.LayerNorm(4 * dim, eps=ref_swin.EPS)
        self.reduction = nn.Linear(4 * dim, 2 * dim, bias=False)

    def forward(self, x, h, w):
        return ref_swin.merge(x, h, w, dict(self.named_parameters()), "")


class PatchEmbed(nn.Module):
    def __init__(self, cin, dim, patch, norm):
        super().__init__()
        self.proj = nn.Conv2d(cin, dim, patch, stride=patch)
        self.norm = nn.LayerNorm(dim, eps=ref_swin.EPS) if norm else None
        self.patch = patch

    def forward(self, x):
        h, w = x.shape[-2:]
        x = F.pad(x, (0, (-w) % self.patch, 0, (-h) % self.patch))
        x = self.proj(x)
        hh, ww = x.shape[-2:]
        x = x.flatten(2).transpose(1, 2)
        if self.norm is not None:
            x = self.norm(x)
        return x, hh, ww


class SwinStage(nn.Module):
    def __init__(self, dim, depth, heads, window, mlp_ratio, qkv_bias, dense, downsample):
        super().__init__()
        self.blocks = nn.ModuleList(
            SwinBlock(dim, heads, window, mlp_ratio, qkv_bias, shifted=j % 2 == 1, dense=dense)
            for j in range(depth))
        self.downsample = PatchMergingParams(dim) if downsample else None


def tokens_to_nchw(x, h, w):
    return x.view(x.shape[0], h, w, x.shape[2]).permute(0, 3, 1, 2).contiguous()


def nchw_to_tokens(x):
    return x.flatten(2).transpose(1, 2).contiguous(), x.shape[2], x.shape[3]


class SwinEncoder(nn.Module):
    """Swin backbone -> four NCHW maps at strides 4..32 (after norm0..3 in dense mode)."""

    def __init__(self, e):
        super().__init__()
        if e.get("drop_rate", 0) or e.get("attn_drop_rate", 0):
            raise SystemExit("error: model.encoder dropout is not supported by the reference")
        self.dense = e.get("mode", "dense") == "dense"
        self.patch_embed = PatchEmbed(e["in_chans"], e["embed_dim"], e["patch_size"], e["patch_norm"])
        n = len(e["depths"])
        self.layers = nn.ModuleList(
            SwinStage(e["embed_dim"] << i, e["depths"][i], e["num_heads"][i], e["window_size"],
                      e["mlp_ratio"], e["qkv_bias"], self.dense, downsample=i + 1 < n)
            for i in range(n))
        self.channels = [e["embed_dim"] << i for i in range(n)]
        if self.dense:
            for i, c in enumerate(self.channels):
                setattr(self, f"norm{i}", nn.LayerNorm(c, eps=ref_swin.EPS))

    def forward(self, img):
        x, h, w = self.patch_embed(img)
        outs = []
        for i, stage in enumerate(self.layers):
            for blk in stage.blocks:
                x = blk(x, h, w)
            y = getattr(self, f"norm{i}")(x) if self.dense else x
            outs.append(tokens_to_nchw(y, h, w))
            if stage.downsample is not None:
                x, h, w = stage.downsample(x, h, w)
        return outs


# ---------------------------------------------------------------------------------------------
# spatio-temporal module: DPC + Swin blocks + temporal merging
# ---------------------------------------------------------------------------------------------

class ConvNormAct(nn.Module):
    """Bias-free conv, BatchNorm, leaky ReLU(0.01) (EfficientPS ConvModule with InPlace-ABN's
    activation, plain BN scale). Zero padding = dilation keeps a 3x3 unit size-preserving."""

    def __init__(self, cin, cout, k, dilation=(1, 1), groups=1):
        super().__init__()
        pad = dilation if k == 3 else (0, 0)
        self.conv = nn.Conv2d(cin, cout, k, padding=pad, dilation=dilation, groups=groups, bias=False)
        self.bn = nn.BatchNorm2d(cout)

    def forward(self, x):
        return F.leaky_relu(self.bn(self.conv(x)), LEAKY_SLOPE)


class SeparableUnit(nn.Module):
    def __init__(self, cin, cout, dilation):
        super().__init__()
        self.depthwise_conv = ConvNormAct(cin, cin, 3, dilation, groups=cin)
        self.pointwise_conv = ConvNormAct(cin, cout, 1)

    def forward(self, x):
        return self.pointwise_conv(self.depthwise_conv(x))


class DPC(nn.Module):
    """Dense Prediction Cell, EfficientPS unit order: A(1,6) on the input; (1,1), (6,21), (18,15)
    on A; (6,3) on the (18,15) unit; concat of the five unit outputs; 1x1 projection."""

    def __init__(self, cin, branch, cout):
        super().__init__()
        self.convs = nn.ModuleList(
            SeparableUnit(cin if i == 0 else branch, branch, d) for i, d in enumerate(DPC_DILATIONS))
        self.conv = ConvNormAct(5 * branch, cout, 1)

    def forward(self, x):
        outs = []
        for unit, src in zip(self.convs, DPC_INPUTS):
            outs.append(unit(x if src is None else outs[src]))
        return self.conv(torch.cat(outs, 1))


class TemporalMerge(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.norm = nn.LayerNorm(2 * c, eps=1e-5)
        self.reduction = nn.Linear(2 * c, c, bias=False)

    def forward(self, x):
        return self.reduction(self.norm(x))


def round_half_away(x):
    return int(math.floor(x + 0.5)) if x >= 0 else -int(math.floor(-x + 0.5))


class TemporalScale(nn.Module):
    def __init__(self, c, heads, past, t):
        super().__init__()
        branch = max(round_half_away(c * t["dpc_branch_mult"]), 1)
        self.dpc = DPC((past - 1) * c, branch, c)
        self.blocks = nn.ModuleList(SwinBlock(2 * c, 2 * heads, shifted=j % 2 == 1)
                                    for j in range(t["depth"]))
        self.merge = TemporalMerge(c)

    def forward(self, f):
        """[B, k, C, H, W] (oldest first) -> F_t [B, C, H, W]."""
        b, k, c, h, w = f.shape
        context = self.dpc(f[:, : k - 1].reshape(b, (k - 1) * c, h, w))
        x, h, w = nchw_to_tokens(torch.cat([context, f[:, k - 1]], 1))
        for blk in self.blocks:
            x = blk(x, h, w)
        return tokens_to_nchw(self.merge(x), h, w)


# ---------------------------------------------------------------------------------------------
# recursive forecasting module and adapter
# ---------------------------------------------------------------------------------------------

class ForecastScale(nn.Module):
    def __init__(self, c, heads, fc):
        super().__init__()
        e = fc["embed_dim"]
        self.proj_in = nn.Linear(c, e)
        self.blocks = nn.ModuleList(SwinBlock(e, heads, shifted=j % 2 == 1) for j in range(fc["depth"]))
        self.proj_out = nn.Linear(e + c, c)

    def step(self, prev, skip, h, w):
        x = self.proj_in(prev)
        for blk in self.blocks:
            x = blk(x, h, w)
        return self.proj_out(torch.cat([x, skip], 2))


def forecast_all(scales, f_t, horizons):
    """Δ -> per-scale maps; Δ = 0 is F_t; one shared step applied recursively, F_t skipped in."""
    out = {}
    if 0 in horizons:
        out[0] = list(f_t)
    skips = [nchw_to_tokens(f) for f in f_t]
    prev = [s[0] for s in skips]
    for i in range(1, max(horizons) + 1):
        prev = [m.step(p, s, h, w) for m, p, (s, h, w) in zip(scales, prev, skips)]
        if i in horizons:
            out[i] = [tokens_to_nchw(p, h, w) for p, (_, h, w) in zip(prev, skips)]
    return out


class Adapter(nn.ModuleList):
    """Four Swin maps (strides 4..32) -> five decoder inputs (strides 2..32), 1x1 convs."""

    def __init__(self, enc, out):
        ins = [enc[0], enc[0], enc[1], enc[2], enc[3]]
        super().__init__(nn.Conv2d(ins[i], out[i], 1) for i in range(5))

    def forward(self, feats):
        h, w = feats[0].shape[-2:]
        up = F.interpolate(feats[0], size=(2 * h, 2 * w), mode="bilinear", align_corners=False)
        return [self[0](up)] + [self[i + 1](f) for i, f in enumerate(feats)]


# ---------------------------------------------------------------------------------------------
# the whole task: PDCast + PoseNet
# ---------------------------------------------------------------------------------------------

def normalize_imagenet(x):
    mean = torch.tensor(IMAGENET_MEAN, dtype=x.dtype, device=x.device).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, dtype=x.dtype, device=x.device).view(1, 3, 1, 1)
    return (x - mean) / std


class PDCastTask(nn.Module):
    """Attribute paths = pdcast variable names: encoder, temporal.{s}, forecast.{s}, adapter.{i},
    depth_head, semantic_head, instance_head, pose."""

    def __init__(self, cfg, num_classes):
        super().__init__()
        m = cfg["model"]
        if m.get("name") != "pdcast":
            raise SystemExit(f"error: model.name `{m.get('name')}`: this reference builds only `pdcast`")
        self.past = int(cfg["data"]["past_frames"])
        if self.past < 2:
            raise SystemExit("error: data.past_frames must be at least 2 for pdcast")
        e = m["encoder"]
        self.encoder = SwinEncoder(e)
        ch = self.encoder.channels
        self.temporal = nn.ModuleList(TemporalScale(c, hd, self.past, m["temporal"])
                                      for c, hd in zip(ch, e["num_heads"]))
        fc = m["forecast"]
        heads = fc["num_heads"]
        self.forecast = nn.ModuleList(ForecastScale(c, heads[min(s, len(heads) - 1)], fc)
                                      for s, c in enumerate(ch))
        dec = list(m["decoder_channels"])
        self.adapter = Adapter(ch, dec)
        dd = m["depth_decoder"]
        if dd.get("layout", "codeps") == "codeps":
            self.depth_head = ref_heads.CodepsDepthHead(dec)
        else:
            self.depth_head = ref_heads.MD2DepthDecoder(dec)
        self.min_depth, self.max_depth = float(dd["min_depth"]), float(dd["max_depth"])
        self.semantic_head = ref_heads.CodepsSemanticHead(dec, num_classes)
        self.instance_head = ref_heads.CodepsInstanceHead(dec, bool(m["panoptic_decoder"].get("use_thing_mask")))
        self.pose = ref_heads.PoseNet()
        self.pose_input = m.get("pose_input", "monodepth2")

    # --- the network -------------------------------------------------------------------------

    def forward(self, frames, horizons):
        """frames [B, k, 3, H, W] in [0, 1] -> {Δ: {disp: [4 x [B,1,H/2^s,W/2^s]], semantic,
        center, offset}} (Δ ascending)."""
        b, t, c, h, w = frames.shape
        per_scale = self.encoder(normalize_imagenet(frames.reshape(b * t, c, h, w)))
        per_scale = [f.reshape(b, t, *f.shape[1:]) for f in per_scale]
        f_t = [m(f) for m, f in zip(self.temporal, per_scale)]
        future = forecast_all(self.forecast, f_t, horizons)
        order = sorted(future)
        adapted = [self.adapter(future[d]) for d in order]
        # the decoders see every horizon at once: [K*B, C, H, W], horizon-major
        stacked = [torch.cat([a[i] for a in adapted], 0) for i in range(5)]
        disp = self.depth_head(stacked)
        semantic = self.semantic_head(stacked)
        inst = self.instance_head(stacked)
        out = {}
        for j, d in enumerate(order):
            sl = slice(j * b, (j + 1) * b)
            out[d] = {"disp": [x[sl] for x in disp], "semantic": semantic[sl],
                      "center": inst[0][sl], "offset": inst[1][sl]}
        return out

    def model_frames(self, batch):
        imgs = batch["images"]
        t = imgs.shape[1]
        if t < self.past:
            raise SystemExit(f"error: the model reads {self.past} past frames, the batch holds {t}")
        return imgs[:, t - self.past:]

    # --- poses ----------------------------------------------------------------------------------

    def _pose_norm(self, x):
        if self.pose_input == "imagenet":
            return normalize_imagenet(x)
        return (x - 0.45) / 0.225

    def poses(self, batch):
        """T_{target->source} for every (target, source) of the batch, from one PoseNet pass over
        the distinct (earlier, later) frame pairs stacked on the batch dimension."""
        frames, offs = batch["frames"], batch["frame_offsets"]
        pairs, index = [], {}
        for t in batch["targets"]:
            for s in t["sources"]:
                a, b2 = sorted((t["frame"], s), key=lambda i: offs[i])
                if (a, b2) not in index:
                    index[(a, b2)] = len(pairs)
                    pairs.append((a, b2))
        if not pairs:
            return []
        bsz = frames.shape[0]
        x = torch.cat([torch.cat([self._pose_norm(frames[:, a]), self._pose_norm(frames[:, b2])], 1)
                       for a, b2 in pairs], 0)  # [P*B, 6, H, W]
        aa, tr = self.pose.decoder([self.pose.last_feature(x)])
        aa, tr = aa[:, 0], tr[:, 0]  # [P*B, 1, 3]
        out = []
        for t in batch["targets"]:
            per = []
            for s in t["sources"]:
                past = offs[s] < offs[t["frame"]]
                a, b2 = (s, t["frame"]) if past else (t["frame"], s)
                p = index[(a, b2)]
                sl = slice(p * bsz, (p + 1) * bsz)
                per.append(ref_heads.transformation_from_parameters(aa[sl], tr[sl], past))
            out.append(per)
        return out

    # --- losses ---------------------------------------------------------------------------------

    def losses(self, batch, cfg, out, noise=None):
        """{loss_photo, loss_smooth, loss_sem, loss_center, loss_offset[, loss_depth]} and total,
        as Σ_Δ w_Δ·L (terms) and Σ_Δ w_Δ·Σ λ·L (total). ``noise(targets, B, H, W, scales)``
        draws the auto-masking tie-break noise, {(target j, scale s): [B, S, H, W]} (None =
        zeros)."""
        lc = cfg["loss"]
        w = lc["weights"]
        pc = lc["photometric"]
        hpm = lc["hard_pixel_mining"]
        hw = lc.get("horizon_weights") or []
        clean = lc.get("photometric_images", "clean") == "clean"
        weighted = lc.get("instance_reduction", "weighted") == "weighted"
        sup = float(w.get("supervised_depth", 0.0)) > 0
        frames = batch["frames"]
        images = batch.get("clean_frames", frames) if clean else frames
        names = ["loss_photo", "loss_smooth", "loss_sem", "loss_center", "loss_offset"]
        if sup:
            names.append("loss_depth")
        terms = {n: torch.zeros(()) for n in names}
        total = torch.zeros(())
        do_photo = float(w["photo"]) + float(w["smooth"]) > 0
        poses = self.poses(batch) if do_photo else None
        nz = {}
        if do_photo and noise is not None and lc["photometric"]["automask"]:
            b, _, _, h, wd = frames.shape
            nz = noise(batch["targets"], b, h, wd, len(next(iter(out.values()))["disp"]))
        for j, t in enumerate(batch["targets"]):
            o = out[t["horizon"]]
            wt = hw[j] if j < len(hw) else 1.0
            tot = torch.zeros(())
            if t["sources"] and do_photo:
                target = images[:, t["frame"]]
                sources = [images[:, s] for s in t["sources"]]
                scaled = [F.interpolate(target, size=d.shape[-2:], mode="bilinear",
                                        align_corners=False, antialias=True) for d in o["disp"]]
                ph, sm = self.photometric(o["disp"], target, scaled, sources, poses[j],
                                          batch["k"], batch["inv_k"], pc, j, nz)
                tot = tot + ph * w["photo"] + sm * w["smooth"]
                terms["loss_photo"] = terms["loss_photo"] + ph * wt
                terms["loss_smooth"] = terms["loss_smooth"] + sm * wt
            if t.get("panoptic"):
                ls = ref_losses.bootstrapped_ce(o["semantic"], t["semantic"], t["semantic_weights"],
                                                hpm["top_k_ratio"], hpm["min_pixels"], hpm["ignore_index"])
                c = ref_losses.weighted_mean((o["center"] - t["center"]) ** 2,
                                             t["center_weights"] if weighted else None)
                of = ref_losses.weighted_mean((o["offset"] - t["offset"]).abs(),
                                              t["offset_weights"] if weighted else None)
                tot = tot + ls * w["sem"] + c * w["center"] + of * w["offset"]
                terms["loss_sem"] = terms["loss_sem"] + ls * wt
                terms["loss_center"] = terms["loss_center"] + c * wt
                terms["loss_offset"] = terms["loss_offset"] + of * wt
            if sup:
                depth = 1.0 / (o["disp"][0] * (1 / self.min_depth - 1 / self.max_depth) + 1 / self.max_depth)
                ld = supervised_depth(depth, t["depth"], w.get("supervised_depth_kind", "l1"))
                tot = tot + ld * w["supervised_depth"]
                terms["loss_depth"] = terms["loss_depth"] + ld * wt
            total = total + tot * wt
        return terms, total

    def photometric(self, disps, target, scaled, sources, poses, k, inv_k, pc, j, noise):
        """Monodepth2 multi-scale loss of one horizon: per scale the disparity upsampled to the
        input size, depth, warp of each source, per-pixel min over [identity + noise,
        reprojection] (auto-masking), mean; smoothness / 2^s; both averaged over scales."""
        b, _, h, w = target.shape
        alpha = float(pc["ssim_weight"])
        min_disp, max_disp = 1 / self.max_depth, 1 / self.min_depth
        ident = None
        if pc["automask"]:
            ident = torch.cat([ref_losses.reprojection(s, target, alpha) for s in sources], 1)
        photo, smooth = [], []
        for s, disp in enumerate(disps):
            up = F.interpolate(disp, size=(h, w), mode="bilinear", align_corners=False)
            depth = 1.0 / (up * (max_disp - min_disp) + min_disp)
            cam = ref_losses.backproject(depth, inv_k)
            rep = []
            for src, tm in zip(sources, poses):
                grid = ref_losses.project(cam, k, tm, h, w)
                warped = F.grid_sample(src, grid, mode="bilinear", padding_mode="border",
                                       align_corners=bool(pc["align_corners"]))
                rep.append(ref_losses.reprojection(warped, target, alpha))
            rep = torch.cat(rep, 1)
            if ident is not None:
                nz = noise.get((j, s))
                comb = torch.cat([ident if nz is None else ident + nz, rep], 1)
            else:
                comb = rep
            photo.append(comb.min(1).values.mean())
            smooth.append(ref_losses.smoothness(disp, scaled[s]) / 2 ** s)
        return torch.stack(photo).mean(), torch.stack(smooth).mean()


def supervised_depth(pred, gt, kind):
    gt = gt.reshape(pred.shape)
    m = (gt > 0).to(pred.dtype)
    n = m.sum().clamp_min(1.0)
    if kind == "l1":
        return ((pred - gt).abs() * m).sum() / n
    g = (torch.log(torch.where(gt > 0, pred, torch.ones_like(pred)))
         - torch.log(torch.where(gt > 0, gt, torch.ones_like(gt)))) * m
    mean, mean_sq = g.sum() / n, (g * g).sum() / n
    return ((mean_sq - 0.85 * mean * mean).clamp_min(0) + 1e-12).sqrt()


def build(cfg, sd):
    """The task with the checkpoint's weights loaded strictly."""
    num_classes = sd["semantic_head.semconv_guda.weight"].shape[0]
    task = PDCastTask(cfg, num_classes)
    task.load_state_dict(sd, strict=True)
    return task


def make_optimizer(task, cfg):
    """torch.optim Adam / AdamW with the config's prefix groups (lr_mult, weight decay)."""
    o = cfg["optim"]
    lr, wd = float(o["lr"]), float(o["weight_decay"])
    groups_cfg = o.get("groups") or []
    buckets = [[] for _ in range(len(groups_cfg) + 1)]
    for name, p in task.named_parameters():
        if not p.requires_grad:
            continue
        gi = next((i for i, g in enumerate(groups_cfg) if name.startswith(g["prefix"])), None)
        buckets[len(groups_cfg) if gi is None else gi].append(p)
    groups = []
    for i, g in enumerate(groups_cfg):
        if buckets[i]:
            gwd = g.get("weight_decay")
            mult = float(g.get("lr_mult", 1.0))
            groups.append({"params": buckets[i], "lr": lr * mult, "lr_mult": mult,
                           "weight_decay": wd if gwd is None else float(gwd)})
    if buckets[-1]:
        groups.append({"params": buckets[-1], "lr_mult": 1.0})
    cls = {"adam": torch.optim.Adam, "adamw": torch.optim.AdamW}[o.get("kind", "adam")]
    return cls(groups, lr=lr, betas=tuple(o["betas"]), eps=float(o["eps"]), weight_decay=wd,
               foreach=False)


def lr_at(cfg, step):
    """The learning rate of optimiser step ``step`` (warm-up, then constant / poly / cosine)."""
    base = float(cfg["optim"]["lr"])
    s = cfg.get("schedule") or {}
    total = int(cfg["train"]["steps"])
    wu = int(s.get("warmup_steps", 0))
    if step < wu:
        f = float(s.get("warmup_factor", 0.001))
        return base * (f + (1 - f) * step / wu)
    progress = min(max((step - wu) / max(total - wu, 1), 0.0), 1.0)
    kind, mn = s.get("kind", "constant"), float(s.get("min_lr", 0.0))
    if kind == "poly":
        return mn + (base - mn) * (1 - progress) ** float(s.get("power", 0.9))
    if kind == "cosine":
        return mn + (base - mn) * 0.5 * (1 + math.cos(math.pi * progress))
    return base


def set_lr(opt, lr):
    """Learning rate ``lr`` times each group's multiplier (kept in the group as ``lr_mult``)."""
    for g in opt.param_groups:
        g["lr"] = lr * g["lr_mult"]


def _clock(device):
    """perf_counter after the device's queued work is done (CUDA runs asynchronously)."""
    if device is not None and device.type == "cuda":
        torch.cuda.synchronize(device)
    return time.perf_counter()


def train_step(task, cfg, batch, opt, noise=None, times=None, device=None, bf16=False):
    """One training step as pdcast's trainer does it: forward (train mode), pose + losses,
    backward, optional gradient clipping, optimiser step. Returns (terms, total). ``bf16``:
    forward and losses under bf16 autocast, as pdcast's ``precision: bf16``."""
    dev_type = device.type if device is not None else "cpu"
    t0 = _clock(device)
    task.train()
    opt.zero_grad(set_to_none=True)
    with torch.autocast(dev_type, dtype=torch.bfloat16, enabled=bf16):
        out = task(task.model_frames(batch), [t["horizon"] for t in batch["targets"]])
        t1 = _clock(device)
        terms, total = task.losses(batch, cfg, out, noise)
    t2 = _clock(device)
    total.backward()
    t3 = _clock(device)
    clip = float(cfg["train"].get("clip_grad_norm", 0.0))
    if clip > 0:
        torch.nn.utils.clip_grad_norm_([p for p in task.parameters() if p.grad is not None], clip)
    opt.step()
    t4 = _clock(device)
    if times is not None:
        times.append((t1 - t0, t2 - t1, t3 - t2, t4 - t3))
    return terms, total


# ---------------------------------------------------------------------------------------------
# commands
# ---------------------------------------------------------------------------------------------

def noise_grouped(targets, b, h, w, scales):
    """Auto-masking noise (randn · 1e-5 from torch's global generator) in the layout pdcast's
    batched loss draws it: targets grouped by their number of sources S (ascending), per group
    and scale one [K'·B, S, H, W] draw, rows horizon-major in target order."""
    out = {}
    for n in sorted({len(t["sources"]) for t in targets if t["sources"]}):
        ks = [j for j, t in enumerate(targets) if len(t["sources"]) == n]
        for s in range(scales):
            z = torch.randn(len(ks) * b, n, h, w) * AUTOMASK_NOISE_STD
            for i, j in enumerate(ks):
                out[(j, s)] = z[i * b:(i + 1) * b]
    return out


def noise_per_target(targets, b, h, w, scales):
    """The same noise drawn one target at a time: per target, per scale [B, S, H, W]."""
    return {(j, s): torch.randn(b, len(t["sources"]), h, w) * AUTOMASK_NOISE_STD
            for j, t in enumerate(targets) if t["sources"] for s in range(scales)}


NOISE = {"zero": None, "grouped": noise_grouped, "per-target": noise_per_target}


def rel_l2(a, b):
    na = float(b.norm())
    d = float((a - b).norm())
    if na == 0.0:
        return 0.0 if d == 0.0 else float("inf")
    return d / na


def capped_env() -> dict:
    """The instruction-set caps in force (ATen, oneDNN, MKL), for the report."""
    keys = ("ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA", "MKL_ENABLE_INSTRUCTIONS")
    return {k: os.environ[k] for k in keys if k in os.environ}


def peer_results(args, cfg, sd, batch):
    """Everything parity compares, from this process: eval.{d}.{name}, loss.{name}, grad.{n}
    (before clipping), after.{n} (state after one optimiser step), plus `before` and the
    optimiser's lr. The same computation is run twice by the Rust test: once as the peer and
    once under other threads and instruction sets (--dump), whose difference is the floor."""
    before = {k: v.clone() for k, v in sd.items()}
    task = build(cfg, sd)
    horizons = [t["horizon"] for t in batch["targets"]]
    mine = {}
    task.eval()
    with torch.no_grad():
        out = task(task.model_frames(batch), horizons)
    for d in horizons:
        o = out[d]
        items = [(f"disp{s}", x) for s, x in enumerate(o["disp"])]
        items += [("semantic", o["semantic"]), ("center", o["center"]), ("offset", o["offset"])]
        for name, x in items:
            mine[f"eval.{d}.{name}"] = x.detach().clone()
    opt = make_optimizer(task, cfg)
    lr = lr_at(cfg, 0)
    set_lr(opt, lr)
    task.train()
    opt.zero_grad(set_to_none=True)
    torch.manual_seed(args.seed)  # as the Rust side seeds torch right before its loss
    out = task(task.model_frames(batch), horizons)
    terms, total = task.losses(batch, cfg, out, NOISE[args.noise])
    total.backward()
    for name, v in list(terms.items()) + [("total", total)]:
        mine[f"loss.{name}"] = v.detach().clone().reshape(())
    for n, p_ in task.named_parameters():
        if p_.grad is not None:
            mine[f"grad.{n}"] = p_.grad.detach().clone()
    clip = float(cfg["train"].get("clip_grad_norm", 0.0))
    if clip > 0:
        torch.nn.utils.clip_grad_norm_([p_ for p_ in task.parameters() if p_.grad is not None], clip)
    opt.step()
    for k, v in task.state_dict().items():
        if not k.endswith("num_batches_tracked"):
            mine[f"after.{k}"] = v.detach().clone()
    return task, before, mine, horizons, lr, clip


def sub(d, prefix):
    return {k[len(prefix):]: v for k, v in d.items() if k.startswith(prefix)}


def max_abs(a, b):
    return float((a.double() - b.double()).abs().max()) if a.numel() else 0.0


def parity(args) -> int:
    if args.threads:
        torch.set_num_threads(args.threads)
    cfg, sd = load_checkpoint(find_checkpoint(args.dir))
    if float(cfg["model"]["encoder"].get("drop_path_rate", 0.0)) > 0:
        raise SystemExit("error: parity needs model.encoder.drop_path_rate=0 (drop-path is random)")
    batch = load_batch(os.path.join(args.dir, "batch.safetensors"))
    task, before, mine, horizons, lr, clip = peer_results(args, cfg, sd, batch)
    res = {"torch": torch.__version__, "noise": args.noise, "threads": torch.get_num_threads(),
           "cpu_capability": torch.backends.cpu.get_cpu_capability(), "caps": capped_env()}
    if args.dump:
        from safetensors.torch import save_file

        save_file({k: v.contiguous() for k, v in mine.items()}, args.dump)
    rust, _ = read_safetensors(os.path.join(args.dir, "rust.safetensors"))
    # the floor: the same peer under other threads / instruction sets (absent: floors are None)
    floor = read_safetensors(args.floor)[0] if args.floor else None
    res["floor_from"] = args.floor

    def fl(key, fn):
        return fn(mine[key], floor[key]) if floor is not None and key in floor else None

    # 1. eval-mode outputs per horizon
    ev = {}
    for d in horizons:
        row = {}
        for name in [f"disp{s}" for s in range(4)] + ["semantic", "center", "offset"]:
            key = f"eval.{d}.{name}"
            if key not in mine:
                continue
            x, r = mine[key], rust[key]
            if r.shape != x.shape:
                raise SystemExit(f"error: {key}: rust {list(r.shape)}, python {list(x.shape)}")
            row[name] = {"max_abs_diff": max_abs(x, r), "max_abs": float(r.abs().max()),
                         "floor": fl(key, max_abs)}
        ev[f"t+{d}"] = row
    res["eval"] = ev

    # 2. train-mode losses
    lo = {}
    for key, v in sub(mine, "loss.").items():
        name = key
        p = float(v)
        if f"loss.{key}" not in rust:
            lo[name] = {"python": p, "rust": None}
            continue
        r = float(rust[f"loss.{key}"])
        f_ = fl(f"loss.{key}", lambda a, b: abs(float(a) - float(b)) / max(abs(float(a)), 1e-12))
        lo[name] = {"python": p, "rust": r, "abs": abs(p - r),
                    "rel": abs(p - r) / max(abs(r), 1e-12), "floor_rel": f_}
    res["loss"] = lo

    # 3. gradients: per tensor relative L2 to the peer, and the peer's own floor beside it
    grads = sub(mine, "grad.")
    rg = sub(rust, "grad.")
    fg = sub(floor, "grad.") if floor is not None else {}
    gres = {"missing_in_python": sorted(set(rg) - set(grads)),
            "missing_in_rust": sorted(set(grads) - set(rg))}
    common = sorted(set(rg) & set(grads))
    per, per_floor, excess = {}, {}, {}
    for n in common:
        per[n] = rel_l2(grads[n], rg[n])
        if n in fg:
            per_floor[n] = rel_l2(fg[n], grads[n])
    worst_name = max(common, key=lambda n: per[n]) if common else None

    def glob(a, b):
        num = sum(float(((a[n] - b[n]).double() ** 2).sum()) for n in common if n in a and n in b)
        den = sum(float((b[n].double() ** 2).sum()) for n in common if n in b)
        return math.sqrt(num / den) if den > 0 else float("inf")

    gres.update({"global_rel_l2": glob(grads, rg), "max_rel_l2": per.get(worst_name, 0.0),
                 "worst": worst_name, "tensors": len(per),
                 "over_1e-4": sum(e > 1e-4 for e in per.values()),
                 "top": sorted(per.items(), key=lambda kv: -kv[1])[:8],
                 "global_floor": glob(fg, grads) if fg else None,
                 "top_floor": sorted(per_floor.items(), key=lambda kv: -kv[1])[:8],
                 "per_tensor": {n: [per[n], per_floor.get(n)] for n in common}})
    res["grad"] = gres

    # 4. Optimiser, end to end: the update Δ = after - before of each side with its own gradient.
    # The first Adam step is -lr·g/(|g|+eps) ≈ -lr·sign(g), blind to |g|: where the gradient's
    # true value is within its rounding noise of 0, the two sides may step ±lr apart (a flip).
    # The noise bound of tensor T is b_T = K·max|g_peer - g_floor| over T (the peer against its
    # own run under other threads / instruction sets; K = --floor-factor): a flip is allowed where
    # |g| < b_T on either side and is an error above it (there no rounding can change the sign).
    # The update is compared where |g| ≥ b_T and ≥ 1e3·eps (there a gradient error δ < |g| moves
    # it by ≤ eps·δ/|g|² ≤ 1e-3·lr), less the rounding of w + Δ (2 ulp of w).
    ra = sub(rust, "after.")
    after = sub(mine, "after.")
    params = dict(task.named_parameters())
    adam_eps = float(cfg["optim"]["eps"])
    checked = total_el = flips = flips_above = 0
    upd_max, buf_worst, buf_name, buf_floor, w_max = 0.0, 0.0, None, None, 0.0
    worst_flip = None
    for n, a in after.items():
        if n not in ra:
            continue
        r = ra[n]
        w_max = max(w_max, max_abs(a, r))
        if n in params:
            if n not in rg:
                continue
            g = rg[n]
            bound = args.floor_factor * max_abs(grads[n], fg[n]) if n in fg else 0.0
            du_p, du_r = a - before[n], r - before[n]
            small = torch.minimum(g.abs(), grads[n].abs()) < bound
            big = ~small & (g.abs() >= 1e3 * adam_eps)
            total_el += g.numel()
            checked += int(big.sum())
            diff = (du_p - du_r).abs()
            flip = diff > 0.5 * lr
            flips += int(flip.sum())
            above = flip & ~small
            if bool(above.any()):
                flips_above += int(above.sum())
                gmin = float(g.abs()[above].max())
                if worst_flip is None or gmin > worst_flip[1]:
                    worst_flip = (n, gmin, bound)
            if big.any():
                ex = diff[big] - 2.4e-7 * r.abs()[big]
                upd_max = max(upd_max, float(ex.max()) / lr)
        else:  # BatchNorm running statistics after the train-mode forward
            scale = max(float(r.abs().max()), 1e-6)
            e = max_abs(a, r) / scale
            if e > buf_worst or buf_name is None:
                buf_worst, buf_name = e, n
                key = f"after.{n}"
                buf_floor = fl(key, max_abs) / scale if fl(key, max_abs) is not None else None
    # Optimiser alone: torch.optim on the Rust gradients from the same start must give the Rust
    # weights to rounding, on every element: |Δw| ≤ 2 ulp(w) + excess, excess reported in lr.
    task.load_state_dict(before, strict=True)
    for n, p_ in task.named_parameters():
        p_.grad = rg[n].clone() if n in rg else None
    if clip > 0:
        torch.nn.utils.clip_grad_norm_([p_ for p_ in task.parameters() if p_.grad is not None], clip)
    opt2 = make_optimizer(task, cfg)
    set_lr(opt2, lr)
    opt2.step()
    excess = 0.0
    for n, p_ in task.named_parameters():
        if n in ra:
            r = ra[n]
            ex = (p_.detach() - r).abs() - 2.4e-7 * r.abs()
            excess = max(excess, float(ex.max()) / lr)
    res["adam"] = {"lr": lr, "floor_factor": args.floor_factor,
                   "masked_max_update_diff_over_lr": upd_max,
                   "checked_fraction": checked / max(total_el, 1),
                   "elements": total_el, "flipped_elements": flips,
                   "flipped_fraction": flips / max(total_el, 1),
                   "flipped_above_floor": flips_above, "worst_flip_above_floor": worst_flip,
                   "max_abs_weight_diff": w_max,
                   "same_grad_max_excess_over_lr": excess,
                   "missing_in_rust": sorted(set(after) - set(ra))}
    res["buffers"] = {"max_rel_diff": buf_worst, "worst": buf_name, "floor": buf_floor}
    text = json.dumps(res, indent=1)
    with open(args.out or os.path.join(args.dir, "python.json"), "w") as f:
        f.write(text)
    print(text)
    return 0


def bench(args) -> int:
    if args.threads:
        torch.set_num_threads(args.threads)
    cfg, sd = load_checkpoint(find_checkpoint(args.dir))
    batch = load_batch(os.path.join(args.dir, "batch.safetensors"))
    device = torch.device(args.device)
    if device.type != "cpu":
        # every tensor the peer creates without a device (grids, masks, noise) goes there too
        torch.set_default_device(device)
        sd = {k: v.to(device) for k, v in sd.items()}
        batch = to_device(batch, device)
        torch.cuda.reset_peak_memory_stats(device)
    task = build(cfg, sd).to(device)
    opt = make_optimizer(task, cfg)
    noise = noise_grouped  # drawn as in training
    times = []
    for i in range(args.warmup + args.steps):
        set_lr(opt, lr_at(cfg, i))
        train_step(task, cfg, batch, opt, noise, times, device, args.bf16)
    peak = torch.cuda.max_memory_allocated(device) if device.type == "cuda" else None
    # one more step under torch's FLOP counter: forward + PoseNet + losses + backward (matmuls and
    # convolutions, the arithmetic that dominates; elementwise ops are not counted)
    flops = None
    if not args.no_flops:
        from torch.utils.flop_counter import FlopCounterMode
        counter = FlopCounterMode(display=False)
        with counter:
            train_step(task, cfg, batch, opt, noise, [], device, args.bf16)
        flops = counter.get_total_flops()
    t = times[args.warmup:]
    n = max(len(t), 1)
    fwd, loss, bwd, step = (sum(x[i] for x in t) / n for i in range(4))
    per = fwd + loss + bwd + step
    bsz = batch["frames"].shape[0]
    line = {"impl": "pytorch-eager", "torch": torch.__version__, "threads": torch.get_num_threads(),
            "steps": len(t), "batch": bsz, "step_s": per, "forward_s": fwd, "pose_losses_s": loss,
            "backward_s": bwd, "optim_s": step, "samples_per_s": bsz / per if per > 0 else None,
            "flops_per_step": flops, "device": str(device), "bf16": args.bf16,
            "max_memory_allocated": peak,
            "drop_path": "not applied" if float(cfg["model"]["encoder"].get("drop_path_rate", 0)) > 0 else "off"}
    print(json.dumps(line))
    return 0


def load_cmd(args) -> int:
    cfg, sd = load_checkpoint(args.checkpoint)
    task = build(cfg, sd)
    n = sum(p.numel() for p in task.parameters())
    top = {}
    for name, p in task.named_parameters():
        top[name.split(".")[0]] = top.get(name.split(".")[0], 0) + p.numel()
    print(json.dumps({"parameters": n, "per_module": top, "tensors": len(sd)}))
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("parity", help="compare with the Rust results in DIR (JSON report)")
    p.add_argument("--dir", required=True)
    p.add_argument("--out", default=None)
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--noise", choices=sorted(NOISE), default="grouped",
                   help="auto-masking noise: zeros, or drawn after torch.manual_seed(--seed) in "
                        "pdcast's batched layout (grouped) or one target at a time (per-target)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--dump", default=None,
                   help="also write this run's own results (eval, loss, grad, after) here")
    p.add_argument("--floor", default=None,
                   help="a --dump of the same peer under other threads / instruction sets: the "
                        "floor of every comparison")
    p.add_argument("--floor-factor", type=float, default=4.0,
                   help="Adam check: a flip is allowed where |g| < this × the tensor's floor")
    b = sub.add_parser("bench", help="time N training steps on DIR's checkpoint and batch")
    b.add_argument("--dir", required=True)
    b.add_argument("--threads", type=int, default=0)
    b.add_argument("--steps", type=int, default=3)
    b.add_argument("--warmup", type=int, default=1)
    b.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N")
    b.add_argument("--bf16", action="store_true", help="forward and losses under bf16 autocast")
    b.add_argument("--no-flops", action="store_true", help="skip the FLOP-counting extra step")
    c = sub.add_parser("load", help="load a pdcast checkpoint strictly and count parameters")
    c.add_argument("--checkpoint", required=True)
    a = ap.parse_args()
    return {"parity": parity, "bench": bench, "load": load_cmd}[a.cmd](a)


if __name__ == "__main__":
    sys.exit(main())
