#!/usr/bin/env python3
"""Reference values for tests/parity_losses.rs: the training losses written here in PyTorch from
the formulas of Monodepth2 (nianticlabs/monodepth2 @ b676244 ``layers.py``, ``trainer.py``) and
Panoptic-DeepLab (bowenc0221/panoptic-deeplab @ cf8e20b ``DeepLabCE`` and centre/offset losses;
CoDEPS @ 555c306 ``algos/semantic_seg.py``, ``algos/instance_seg.py``),
independently of the Rust code and not copied from upstream.

    python tools/reference/losses.py --out DIR [--seed 0]

Writes DIR/losses.safetensors: inputs (images, disparities, intrinsics, poses, labels, ...) and
outputs (SSIM / reprojection maps, back-projection, sampling grid, warped image, multi-scale
photometric and smoothness terms with auto-masking noise drawn after ``torch.manual_seed(NOISE_SEED)``
exactly as Monodepth2 draws it, and with the noise given; bootstrapped CE, centre / offset, supervised
depth). Choices match pdcast: grid_sample bilinear, padding "border", align_corners=True.
"""
from __future__ import annotations

import argparse
import math
import os

import torch
import torch.nn.functional as F
from safetensors.torch import save_file

NOISE_SEED = 123
B, H, W = 2, 24, 40
SCALES = 4


# --- photometric ------------------------------------------------------------------------------

def ssim(x, y):
    """clamp((1 - SSIM) / 2, 0, 1), 3x3 mean filter after reflection padding, C1=1e-4, C2=9e-4."""
    x, y = F.pad(x, (1, 1, 1, 1), mode="reflect"), F.pad(y, (1, 1, 1, 1), mode="reflect")
    # 3x3 mean, stride 1, no padding (Monodepth2 nn.AvgPool2d(3, 1)). A conv with a 1/9 kernel
    # is the same formula but sums in another order, and E[x²] − μ² over a small denominator
    # turns that rounding into ~3e-4 differences of the SSIM map.
    mean = lambda t: F.avg_pool2d(t, 3, 1)  # noqa: E731
    mx, my = mean(x), mean(y)
    vx, vy, cxy = mean(x * x) - mx ** 2, mean(y * y) - my ** 2, mean(x * y) - mx * my
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    s = (2 * mx * my + c1) * (2 * cxy + c2) / ((mx ** 2 + my ** 2 + c1) * (vx + vy + c2))
    return ((1 - s) / 2).clamp(0, 1)


def reprojection(pred, target, alpha=0.85):
    return alpha * ssim(pred, target).mean(1, keepdim=True) + (1 - alpha) * (target - pred).abs().mean(1, keepdim=True)


def backproject(depth, inv_k):
    b, _, h, w = depth.shape
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    pix = torch.stack([xs.reshape(-1), ys.reshape(-1), torch.ones(h * w)], 0)  # [3, HW]
    cam = depth.reshape(b, 1, -1) * (inv_k[:, :3, :3] @ pix)
    return torch.cat([cam, torch.ones(b, 1, h * w)], 1)


def project(points, k, t, h, w):
    p = (k @ t)[:, :3, :] @ points  # [B, 3, HW]
    uv = p[:, :2] / (p[:, 2:3] + 1e-7)
    uv = uv.reshape(-1, 2, h, w).permute(0, 2, 3, 1)
    u = uv[..., 0] / (w - 1)
    v = uv[..., 1] / (h - 1)
    return torch.stack([(u - 0.5) * 2, (v - 0.5) * 2], -1)


def warp(src, grid):
    return F.grid_sample(src, grid, mode="bilinear", padding_mode="border", align_corners=True)


def smoothness(disp, img):
    d = disp / (disp.mean((2, 3), keepdim=True) + 1e-7)
    gx = (d[..., :, :-1] - d[..., :, 1:]).abs() * torch.exp(-(img[..., :, :-1] - img[..., :, 1:]).abs().mean(1, keepdim=True))
    gy = (d[..., :-1, :] - d[..., 1:, :]).abs() * torch.exp(-(img[..., :-1, :] - img[..., 1:, :]).abs().mean(1, keepdim=True))
    return gx.mean() + gy.mean()


def multiscale(disps, target, scaled, sources, poses, k, inv_k, automask, noise=None,
               min_depth=0.1, max_depth=100.0):
    """Per scale: upsample disp (bilinear, align_corners=False), depth, warp, min over
    [identity + noise, reprojection], mean; smoothness / 2^s; both averaged over scales."""
    photo, smooth, sel = [], [], []
    for s, disp in enumerate(disps):
        up = F.interpolate(disp, size=(H, W), mode="bilinear", align_corners=False)
        depth = 1 / (1 / max_depth + (1 / min_depth - 1 / max_depth) * up)
        cam = backproject(depth, inv_k)
        rep = torch.cat([reprojection(warp(src, project(cam, k, t, H, W)), target)
                         for src, t in zip(sources, poses)], 1)
        if automask:
            ident = torch.cat([reprojection(src, target) for src in sources], 1)
            ident = ident + (noise[s] if noise is not None else torch.randn(ident.shape) * 1e-5)
            comb = torch.cat([ident, rep], 1)
        else:
            comb = rep
        val, idx = comb.min(1)
        photo.append(val.mean())
        sel.append((idx >= len(sources)).float().sum() if automask else torch.tensor(float(val.numel())))
        smooth.append(smoothness(disp, scaled[s]) / 2 ** s)
    return torch.stack(photo).mean(), torch.stack(smooth).mean(), torch.stack(sel)


def rodrigues(v):
    """4x4 rotation of axis-angle vectors v [B, 3] via the matrix exponential of [v]x."""
    z = torch.zeros(v.shape[0])
    sk = torch.stack([z, -v[:, 2], v[:, 1], v[:, 2], z, -v[:, 0], -v[:, 1], v[:, 0], z], 1).reshape(-1, 3, 3)
    m = torch.eye(4).repeat(v.shape[0], 1, 1)
    m[:, :3, :3] = torch.linalg.matrix_exp(sk)
    return m


def smooth_image(g, c=3):
    """A random image with structure (bilinearly upsampled coarse noise) in [0, 1]."""
    coarse = torch.rand(B, c, H // 4, W // 4, generator=g)
    return F.interpolate(coarse, size=(H, W), mode="bilinear", align_corners=False)


# --- panoptic and supervised depth --------------------------------------------------------------

def bootstrapped_ce(logits, target, weights, ratio, min_pixels=0, ignore=255):
    valid = target != ignore
    t = torch.where(valid, target, torch.zeros_like(target))
    logp = logits - torch.logsumexp(logits, 1, keepdim=True)
    ce = -logp.gather(1, t[:, None]).squeeze(1) * valid.float()
    if weights is not None:
        ce = ce * weights
    flat = ce.reshape(-1)
    if ratio >= 1:
        return flat.mean()
    k = min(max(int(math.floor(ratio * flat.numel())), min_pixels, 1), flat.numel())
    return torch.sort(flat, descending=True).values[:k].mean()


def weighted_mean(loss, w):
    if w is None:
        return loss.mean()
    w = w.reshape(loss.shape[0], 1, *loss.shape[2:]).expand_as(loss)
    return (loss * w).sum() / w.sum() if w.sum() > 0 else loss.sum() * 0


def supervised(pred, gt, kind, lam=0.85):
    m = gt > 0
    if kind == "l1":
        return (pred - gt).abs()[m].mean()
    g = torch.log(pred[m]) - torch.log(gt[m])
    return torch.sqrt((g ** 2).mean() - lam * g.mean() ** 2)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    torch.set_num_threads(2)
    g = torch.Generator().manual_seed(a.seed)
    o = {}

    target, src0, src1 = smooth_image(g), smooth_image(g), smooth_image(g)
    o.update(target=target, source0=src0, source1=src1)
    disps = [torch.sigmoid(torch.randn(B, 1, H // 2 ** s, W // 2 ** s, generator=g)) for s in range(SCALES)]
    scaled = [F.interpolate(target, size=(H // 2 ** s, W // 2 ** s), mode="area") for s in range(SCALES)]
    for s in range(SCALES):
        o[f"disp{s}"], o[f"target_scaled{s}"] = disps[s], scaled[s]
    k = torch.tensor([[0.58 * W, 0, 0.5 * W, 0], [0, 1.92 * H, 0.5 * H, 0], [0, 0, 1, 0], [0, 0, 0, 1]]).repeat(B, 1, 1)
    inv_k = torch.linalg.inv(k)
    poses = []
    for _ in range(2):
        t = rodrigues(torch.randn(B, 3, generator=g) * 0.05)
        t[:, :3, 3] = torch.randn(B, 3, generator=g) * 0.2
        poses.append(t)
    o.update(k=k, inv_k=inv_k, pose0=poses[0], pose1=poses[1])

    o["ssim"] = ssim(src0, target)
    o["reprojection"] = reprojection(src0, target)
    depth0 = 1 / (0.01 + 9.99 * F.interpolate(disps[0], size=(H, W), mode="bilinear", align_corners=False))
    o["depth0"] = depth0
    o["cam_points"] = backproject(depth0, inv_k)
    o["grid"] = project(o["cam_points"], k, poses[0], H, W)
    o["warped"] = warp(src0, o["grid"])
    o["smooth_scale1"] = smoothness(disps[1], scaled[1])

    srcs = [src0, src1]
    torch.manual_seed(NOISE_SEED)
    o["photo"], o["smooth"], o["selected"] = multiscale(disps, target, scaled, srcs, poses, k, inv_k, True)
    noise = [torch.randn(B, 2, H, W, generator=g) * 1e-5 for _ in range(SCALES)]
    for s in range(SCALES):
        o[f"noise{s}"] = noise[s]
    o["photo_given_noise"], _, _ = multiscale(disps, target, scaled, srcs, poses, k, inv_k, True, noise)
    o["photo_no_automask"], _, _ = multiscale(disps, target, scaled, srcs, poses, k, inv_k, False)

    logits = torch.randn(B, 5, 8, 10, generator=g) * 2
    labels = torch.randint(0, 5, (B, 8, 10), generator=g)
    labels[torch.rand(B, 8, 10, generator=g) < 0.15] = 255
    sw = torch.ones(B, 8, 10)
    sw[:, 2:5, 3:7] = 3.0
    sw[labels == 255] = 0.0
    o.update(logits=logits, labels=labels, semantic_weights=sw)
    o["bce_top20"] = bootstrapped_ce(logits, labels, sw, 0.2)
    o["bce_all"] = bootstrapped_ce(logits, labels, None, 1.0)
    o["bce_min50"] = bootstrapped_ce(logits, labels, sw, 0.2, min_pixels=50)
    o["bce_probs"] = bootstrapped_ce(torch.softmax(logits, 1), labels, sw, 0.2)  # CoDEPS double softmax

    c_pred, c_gt = torch.randn(B, 1, 8, 10, generator=g), torch.rand(B, 1, 8, 10, generator=g)
    o_pred, o_gt = torch.randn(B, 2, 8, 10, generator=g) * 5, torch.randn(B, 2, 8, 10, generator=g) * 5
    cw = (torch.rand(B, 8, 10, generator=g) < 0.7).float()
    ow = (torch.rand(B, 8, 10, generator=g) < 0.4).float()
    o.update(center_pred=c_pred, center_gt=c_gt, offset_pred=o_pred, offset_gt=o_gt,
             center_weights=cw, offset_weights=ow)
    o["center_plain"] = weighted_mean((c_pred - c_gt) ** 2, None)
    o["center_weighted"] = weighted_mean((c_pred - c_gt) ** 2, cw)
    o["offset_plain"] = weighted_mean((o_pred - o_gt).abs(), None)
    o["offset_weighted"] = weighted_mean((o_pred - o_gt).abs(), ow)

    pred_d = torch.rand(B, 1, H, W, generator=g) * 50 + 1
    gt_d = torch.rand(B, 1, H, W, generator=g) * 60 + 1
    gt_d[torch.rand(B, 1, H, W, generator=g) < 0.8] = 0  # sparse LiDAR
    o.update(pred_depth=pred_d, gt_depth=gt_d)
    o["depth_l1"] = supervised(pred_d, gt_d, "l1")
    o["depth_silog"] = supervised(pred_d, gt_d, "silog")

    meta = {"torch": torch.__version__, "seed": str(a.seed), "noise_seed": str(NOISE_SEED)}
    save_file({n: v.contiguous() for n, v in o.items()}, os.path.join(a.out, "losses.safetensors"), meta)
    print({n: float(v) for n, v in o.items() if v.dim() == 0})


if __name__ == "__main__":
    main()
