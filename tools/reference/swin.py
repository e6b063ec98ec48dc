#!/usr/bin/env python3
"""Reference tensors for tests/parity_swin.rs (and a CPU timing of timm's Swin-T).

    python tools/reference/swin.py fixtures --out DIR [--seed 0]
    python tools/reference/swin.py bench --height 192 --width 704 [--threads N] [--repeat 10]

fixtures: a randomly initialised timm ``swin_tiny_patch4_window7_224`` (timm pinned in the
Makefile, TIMM_VERSION; huggingface/pytorch-image-models ``timm/models/swin_transformer.py``) with
every bias, LayerNorm affine and relative-position table randomised (so that a mistake in any of
them shows), saved as
  swin_official.pth  {"model": state dict in the microsoft/Swin-Transformer @ f82860bf layout,
                      downsample at the end of stage i, head.*, relative_position_index and
                      attn_mask buffers}, as the released checkpoint
  swin_timm.pth      timm's own state dict (downsample at the start of stage i+1, head.fc.*)
and reference outputs:
  official: timm ``forward_intermediates`` at 224x224 (raw NCHW stage outputs), N=2
  dense:    a pad-then-roll implementation of the Swin-Transformer-Semantic-Segmentation
            @ 87e6f905 backbone (``mmseg/models/backbones/swin_transformer.py``) written below
            (functional, independent of the Rust code), at 192x704 (N=2) and 102x150 (N=1:
            image padding, odd patch merging, a stage smaller than the window); outputs after
            norm0..3 with weight 1 / bias 0 (``stage*``) and with random norms (``normed_stage*``,
            the norms in stage_norms.safetensors).
The functional reference is checked against timm first: in official mode against
``forward_intermediates`` and in dense mode (pre-norm) against timm with
``strict_img_size=False, always_partition=True``, both at 224 where SEG == that timm model
(bit for bit); the diffs go to meta.json.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import time

import torch
import torch.nn.functional as F

MODEL = "swin_tiny_patch4_window7_224"
HEADS = [3, 6, 12, 24]
DEPTHS = [2, 2, 6, 2]
WINDOW = 7
EPS = 1e-5


# ---------------------------------------------------------------------------------------------
# the timm model and its two checkpoint layouts
# ---------------------------------------------------------------------------------------------

def build_timm(seed: int, **kwargs):
    import timm

    torch.manual_seed(seed)
    m = timm.create_model(MODEL, pretrained=False, **kwargs)
    g = torch.Generator().manual_seed(seed + 1)
    with torch.no_grad():
        for name, p in m.named_parameters():
            if name.endswith("relative_position_bias_table"):
                p.copy_(torch.randn(p.shape, generator=g))  # N(0,1): bias mistakes show up
            elif name.endswith(".bias"):
                p.copy_(0.1 * torch.randn(p.shape, generator=g))
            elif "norm" in name and p.dim() == 1:
                p.copy_(1.0 + 0.1 * torch.randn(p.shape, generator=g))
    m.eval()
    return m


def official_state_dict(model) -> dict:
    """timm names -> OFF names, plus OFF's persistent buffers (timm ``checkpoint_filter_fn`` in reverse)."""
    out = {}
    for k, v in model.state_dict().items():
        m = re.match(r"layers\.(\d+)\.downsample\.(.*)$", k)
        if m:
            k = f"layers.{int(m.group(1)) - 1}.downsample.{m.group(2)}"
        elif k.startswith("head.fc."):
            k = "head." + k[len("head.fc."):]
        out[k] = v.clone()
    for i, d in enumerate(DEPTHS):
        for j in range(d):
            out[f"layers.{i}.blocks.{j}.attn.relative_position_index"] = rel_index(WINDOW)
            res = 56 >> i
            if j % 2 == 1 and res > WINDOW:  # OFF keeps a mask only where the shift stays on
                out[f"layers.{i}.blocks.{j}.attn_mask"] = region_mask(res, res, WINDOW, WINDOW // 2)
    return out


# ---------------------------------------------------------------------------------------------
# functional Swin (dense = SEG, official = OFF) on an OFF-layout state dict
# ---------------------------------------------------------------------------------------------

def rel_index(ws: int) -> torch.Tensor:
    """(N, N) int64: (dr + ws-1) * (2ws-1) + (dc + ws-1), d = query - key, row-major tokens."""
    r, c = torch.meshgrid(torch.arange(ws), torch.arange(ws), indexing="ij")
    r, c = r.flatten(), c.flatten()
    dr = r[:, None] - r[None, :]
    dc = c[:, None] - c[None, :]
    return (dr + ws - 1) * (2 * ws - 1) + (dc + ws - 1)


def region_mask(hp: int, wp: int, ws: int, shift: int) -> torch.Tensor:
    """(nW, N, N): 0 inside a region, -100 across, regions cut at -ws and -shift."""
    img = torch.zeros(hp, wp)
    cnt = 0
    for hs in (slice(0, -ws), slice(-ws, -shift), slice(-shift, None)):
        for wsl in (slice(0, -ws), slice(-ws, -shift), slice(-shift, None)):
            img[hs, wsl] = cnt
            cnt += 1
    win = img.view(hp // ws, ws, wp // ws, ws).permute(0, 2, 1, 3).reshape(-1, ws * ws)
    m = win[:, None, :] - win[:, :, None]
    return torch.where(m != 0, torch.tensor(-100.0), torch.tensor(0.0))


def ln(x, sd, p):
    return F.layer_norm(x, (x.shape[-1],), sd[p + ".weight"], sd[p + ".bias"], EPS)


def block(x, h, w, sd, p, heads, shifted, dense):
    b, l, c = x.shape
    ws = WINDOW
    shift = WINDOW // 2 if shifted else 0
    if not dense and min(h, w) <= ws:  # OFF: no shift, window = min(res) (= 7 here)
        shift, ws = 0, min(h, w)
    y = ln(x, sd, p + "norm1").view(b, h, w, c)
    hp, wp = h, w
    if dense:  # SEG: pad after norm1, before the roll
        hp, wp = math.ceil(h / ws) * ws, math.ceil(w / ws) * ws
        y = F.pad(y, (0, 0, 0, wp - w, 0, hp - h))
    if shift:
        y = torch.roll(y, shifts=(-shift, -shift), dims=(1, 2))
    nh, nw = hp // ws, wp // ws
    win = y.view(b, nh, ws, nw, ws, c).permute(0, 1, 3, 2, 4, 5).reshape(b * nh * nw, ws * ws, c)
    n = ws * ws
    hd = c // heads
    qkv = F.linear(win, sd[p + "attn.qkv.weight"], sd[p + "attn.qkv.bias"])
    qkv = qkv.reshape(-1, n, 3, heads, hd).permute(2, 0, 3, 1, 4)
    q, k, v = qkv[0] * hd ** -0.5, qkv[1], qkv[2]
    a = q @ k.transpose(-2, -1)
    table = sd[p + "attn.relative_position_bias_table"]
    a = a + table[rel_index(ws).flatten()].view(n, n, heads).permute(2, 0, 1)[None]
    if shift:
        mask = region_mask(hp, wp, ws, shift)
        a = (a.view(b, nh * nw, heads, n, n) + mask[None, :, None]).view(-1, heads, n, n)
    a = a.softmax(-1)
    o = (a @ v).transpose(1, 2).reshape(-1, n, c)
    o = F.linear(o, sd[p + "attn.proj.weight"], sd[p + "attn.proj.bias"])
    o = o.view(b, nh, nw, ws, ws, c).permute(0, 1, 3, 2, 4, 5).reshape(b, hp, wp, c)
    if shift:
        o = torch.roll(o, shifts=(shift, shift), dims=(1, 2))
    o = o[:, :h, :w, :].reshape(b, h * w, c)
    x = x + o
    m = F.linear(ln(x, sd, p + "norm2"), sd[p + "mlp.fc1.weight"], sd[p + "mlp.fc1.bias"])
    m = F.linear(F.gelu(m), sd[p + "mlp.fc2.weight"], sd[p + "mlp.fc2.bias"])
    return x + m


def merge(x, h, w, sd, p):
    b, _, c = x.shape
    x = x.view(b, h, w, c)
    if h % 2 or w % 2:
        x = F.pad(x, (0, 0, 0, w % 2, 0, h % 2))
    x0 = x[:, 0::2, 0::2]
    x1 = x[:, 1::2, 0::2]
    x2 = x[:, 0::2, 1::2]
    x3 = x[:, 1::2, 1::2]
    x = torch.cat([x0, x1, x2, x3], -1)
    h2, w2 = x.shape[1], x.shape[2]
    x = x.reshape(b, h2 * w2, 4 * c)
    return F.linear(ln(x, sd, p + "norm"), sd[p + "reduction.weight"]), h2, w2


def functional_swin(img, sd, dense: bool):
    """Raw stage outputs, NHWC-flattened tokens with their sizes: [(x (B, H*W, C), H, W)]."""
    if dense:
        H, W = img.shape[-2:]
        img = F.pad(img, (0, (-W) % 4, 0, (-H) % 4))
    x = F.conv2d(img, sd["patch_embed.proj.weight"], sd["patch_embed.proj.bias"], stride=4)
    b, c, h, w = x.shape
    x = ln(x.flatten(2).transpose(1, 2), sd, "patch_embed.norm")
    outs = []
    for i, d in enumerate(DEPTHS):
        for j in range(d):
            x = block(x, h, w, sd, f"layers.{i}.blocks.{j}.", HEADS[i], j % 2 == 1, dense)
        outs.append((x, h, w))
        if i + 1 < len(DEPTHS):
            x, h, w = merge(x, h, w, sd, f"layers.{i}.downsample.")
    return outs


def pad_first_timm(model):
    """Patch every block of a timm Swin (strict_img_size=False, always_partition=True) to pad the
    token map to window multiples before the cyclic shift, as Swin-Transformer-Semantic-
    Segmentation does (timm pads after it); the region mask is built for the padded map."""
    import types

    from timm.models.swin_transformer import window_partition, window_reverse

    def _attn(self, x):
        _, H, W, C = x.shape
        wh, ww = self.window_size
        x = F.pad(x, (0, 0, 0, (ww - W % ww) % ww, 0, (wh - H % wh) % wh))
        _, hp, wp, _ = x.shape
        shift = any(self.shift_size)
        if shift:
            x = torch.roll(x, shifts=(-self.shift_size[0], -self.shift_size[1]), dims=(1, 2))
        win = window_partition(x, self.window_size).view(-1, self.window_area, C)
        o = self.attn(win, mask=self.get_attn_mask(x) if shift else None)
        o = window_reverse(o.view(-1, wh, ww, C), self.window_size, hp, wp)
        if shift:
            o = torch.roll(o, shifts=self.shift_size, dims=(1, 2))
        return o[:, :H, :W, :].contiguous()

    for layer in model.layers:
        for blk in layer.blocks:
            blk._attn = types.MethodType(_attn, blk)
    return model


def to_nchw(x, h, w):
    b, _, c = x.shape
    return x.view(b, h, w, c).permute(0, 3, 1, 2).contiguous()


def max_diff(a, b) -> float:
    return max(float((x - y).abs().max()) for x, y in zip(a, b))


# ---------------------------------------------------------------------------------------------
# commands
# ---------------------------------------------------------------------------------------------

def save(path, tensors, meta=None):
    from safetensors.torch import save_file

    save_file({k: v.contiguous() for k, v in tensors.items()}, path, metadata=meta)


def fixtures(args) -> int:
    import timm

    torch.set_grad_enabled(False)
    os.makedirs(args.out, exist_ok=True)
    model = build_timm(args.seed)
    sd_off = official_state_dict(model)
    torch.save({"model": sd_off, "epoch": 300}, os.path.join(args.out, "swin_official.pth"))
    torch.save(model.state_dict(), os.path.join(args.out, "swin_timm.pth"))
    sd = {k: v for k, v in sd_off.items()}

    g = torch.Generator().manual_seed(args.seed + 2)
    meta = {"torch": torch.__version__, "timm": timm.__version__, "model": MODEL, "seed": args.seed}

    # official mode at 224 against timm
    x224 = torch.randn(2, 3, 224, 224, generator=g)
    ref = model.forward_intermediates(x224, norm=False, intermediates_only=True)
    func = [to_nchw(*o) for o in functional_swin(x224, sd, dense=False)]
    meta["selfcheck_official_vs_timm_224"] = max_diff(ref, func)
    save(os.path.join(args.out, "input_224.safetensors"), {"image": x224})
    save(os.path.join(args.out, "ref_official_224.safetensors"),
         {f"stage{i + 1}": t for i, t in enumerate(ref)})

    # dense (pre-norm) at 224 against timm always_partition (== SEG at multiples of 224)
    tap = build_timm(args.seed, strict_img_size=False, always_partition=True)
    tap.load_state_dict(model.state_dict())
    ref_ap = tap.forward_intermediates(x224, norm=False, intermediates_only=True)
    func_d = [to_nchw(*o) for o in functional_swin(x224, sd, dense=True)]
    meta["selfcheck_dense_vs_timm_always_partition_224"] = max_diff(ref_ap, func_d)

    # dense mode at non-multiple sizes, outputs after norm0..3
    norms = {}
    for i in range(4):
        c = 96 << i
        norms[f"norm{i}.weight"] = 1.0 + 0.1 * torch.randn(c, generator=g)
        norms[f"norm{i}.bias"] = 0.1 * torch.randn(c, generator=g)
    save(os.path.join(args.out, "stage_norms.safetensors"), norms)
    for (b, h, w) in ((2, 192, 704), (1, 102, 150)):
        img = torch.randn(b, 3, h, w, generator=g)
        outs = functional_swin(img, sd, dense=True)
        if h % 4 == 0 and w % 4 == 0:
            # timm with its blocks patched to pad *before* the roll is the SEG
            # behaviour; checks the padding path of this reference against independent code
            ref_v5 = pad_first_timm(tap).forward_intermediates(img, norm=False, intermediates_only=True)
            meta[f"selfcheck_dense_vs_timm_pad_first_{h}x{w}"] = max_diff(
                ref_v5, [to_nchw(*o) for o in outs])
        t = {}
        for i, (x, hh, ww) in enumerate(outs):
            t[f"stage{i + 1}"] = to_nchw(F.layer_norm(x, (x.shape[-1],), eps=EPS), hh, ww)
            t[f"normed_stage{i + 1}"] = to_nchw(ln(x, norms, f"norm{i}"), hh, ww)
        save(os.path.join(args.out, f"input_{h}x{w}.safetensors"), {"image": img})
        save(os.path.join(args.out, f"ref_dense_{h}x{w}.safetensors"), t)
        meta[f"dense_{h}x{w}_shapes"] = [list(t[f"stage{i + 1}"].shape) for i in range(4)]

    with open(os.path.join(args.out, "meta.json"), "w") as f:
        json.dump(meta, f, indent=1)
    print(json.dumps(meta))
    for k in [k for k in meta if k.startswith("selfcheck_")]:
        if meta[k] > 1e-4:
            print(f"error: functional reference disagrees with timm: {k} = {meta[k]}", file=sys.stderr)
            return 2
    return 0


def bench(args) -> int:
    torch.set_grad_enabled(False)
    if args.threads:
        torch.set_num_threads(args.threads)
    model = build_timm(0, strict_img_size=False)
    x = torch.randn(args.batch, 3, args.height, args.width)
    model.forward_intermediates(x, norm=False, intermediates_only=True)  # warm-up
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        model.forward_intermediates(x, norm=False, intermediates_only=True)
        times.append(time.perf_counter() - t0)
    print(f"timm {MODEL} forward_intermediates {args.batch}x3x{args.height}x{args.width} cpu "
          f"threads {torch.get_num_threads()}: mean {1e3 * sum(times) / len(times):.1f} ms, "
          f"min {1e3 * min(times):.1f} ms over {len(times)} runs (torch {torch.__version__})")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser("fixtures", help="write checkpoints, inputs and reference outputs")
    f.add_argument("--out", required=True)
    f.add_argument("--seed", type=int, default=0)
    b = sub.add_parser("bench", help="time timm's forward on CPU")
    b.add_argument("--height", type=int, default=192)
    b.add_argument("--width", type=int, default=704)
    b.add_argument("--batch", type=int, default=1)
    b.add_argument("--threads", type=int, default=0, help="0 = torch default")
    b.add_argument("--repeat", type=int, default=10)
    args = ap.parse_args()
    return fixtures(args) if args.cmd == "fixtures" else bench(args)


if __name__ == "__main__":
    sys.exit(main())
