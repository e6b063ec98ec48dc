#!/usr/bin/env python3
"""Where the depth error of the self-supervised runs lies, and whether the photometric loss can see
it: the two far-field analyses of `make depth-study` (docs/results.md).

    depth_far.py bins FRAMES_DIR      per GT-depth bin of `eval --save-predictions` frames (t+0):
                                      share of pixels, share of the squared error, RMSE, mean
                                      log(pred/GT), after per-image median scaling as eval does
    depth_far.py signal TREE [--out F] model-free, on a kitti360 tree with exact depth sidecars:
                                      at pixels whose exact depth is > 30 m, Monodepth2's error
                                      (0.85·SSIM + 0.15·L1, per-pixel minimum over the sources) of
                                      the exact depth and of that depth ×0.5 / ×0.33 / ×0.2, and
                                      the share of those pixels the auto-mask keeps (warped error
                                      below the identity error) and the loss left after it (the
                                      minimum of both), for sources t±1 and t±2

Both print a markdown table (and write it to --out when given). The photometric functions are the
independent PyTorch ones of tools/reference/losses.py.
"""
import argparse
import glob
import os
import sys

import numpy as np
import torch
from PIL import Image

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "reference"))
from losses import backproject, project, reprojection, warp  # noqa: E402

BINS = [0, 5, 10, 20, 30, 40, 60, 80]


def accumulate(frames, edges):
    """Per bin of GT depth: squared error, pixels and sum of log(pred/GT), after per-image median
    scaling and the clamp to [1e-3, 80] m, as `eval` scores self-supervised depth."""
    k = len(edges) - 1
    se, n, lr = np.zeros(k), np.zeros(k), np.zeros(k)
    for f in sorted(glob.glob(os.path.join(frames, "gt", "t+0", "*_depth.png"))):
        g = np.array(Image.open(f)).astype(np.float64) / 256
        p = np.array(Image.open(f.replace(os.sep + "gt" + os.sep, os.sep + "pred" + os.sep)))
        p = p.astype(np.float64) / 256
        m = (g >= 1e-3) & (g <= 80)
        if not m.any():
            continue
        p = np.clip(p * np.median(g[m]) / np.median(p[m]), 1e-3, 80)
        for i in range(k):
            b = m & (g >= edges[i]) & ((g < edges[i + 1]) | (i == k - 1) & (g <= edges[i + 1]))
            se[i] += ((p[b] - g[b]) ** 2).sum()
            n[i] += b.sum()
            lr[i] += np.log(p[b] / g[b]).sum()
    return se, n, lr


def far_share(frames, far_m=30.0):
    """{far_se: share of the squared error from GT > far_m, far_log: mean log(pred/GT) there}."""
    se, n, lr = accumulate(frames, [0, far_m, 80])
    return {"far_se": float(se[1] / max(se.sum(), 1e-12)), "far_log": float(lr[1] / max(n[1], 1))}


def bound_share(frames, min_depth, max_depth):
    """{at_min, at_max: share of the predicted (unscaled) pixels within 2 % of the decoder's depth
    bounds, where its sigmoid saturates and the gradient vanishes}."""
    lo = hi = n = 0
    for f in sorted(glob.glob(os.path.join(frames, "pred", "t+0", "*_depth.png"))):
        p = np.array(Image.open(f)).astype(np.float64) / 256
        lo += (p <= 1.02 * min_depth).sum()
        hi += (p >= 0.98 * max_depth).sum()
        n += p.size
    return {"at_min": lo / max(n, 1), "at_max": hi / max(n, 1)}


def bins(frames):
    se, n, lr = accumulate(frames, BINS)
    lines = ["| GT depth (m) | pixels | squared error | RMSE (m) | mean log(pred/GT) |",
             "|---|---:|---:|---:|---:|"]
    for i in range(len(BINS) - 1):
        c = max(n[i], 1)
        lines.append(f"| {BINS[i]}–{BINS[i + 1]} | {n[i] / n.sum():.3f} | {se[i] / se.sum():.3f} | "
                     f"{np.sqrt(se[i] / c):.2f} | {lr[i] / c:+.3f} |")
    lines.append(f"\npixel-pooled RMSE {np.sqrt(se.sum() / n.sum()):.2f} m over {int(n.sum())} px")
    return "\n".join(lines)


def read_png(path, rgb):
    im = Image.open(path)
    a = np.array(im.convert("RGB")).astype(np.float32) / 255 if rgb else np.array(im).astype(
        np.float32) / 256
    t = torch.tensor(a)
    return t.permute(2, 0, 1)[None] if rgb else t[None, None]


def signal(tree, far_m=30.0):
    p = next(np.array([float(x) for x in line.split()[1:]]) for line in
             open(os.path.join(tree, "calibration", "perspective.txt")) if line.startswith("P_rect_00:"))
    k = torch.eye(4)[None]
    k[0, :3, :3] = torch.tensor(p.reshape(3, 4)[:, :3], dtype=torch.float32)
    inv_k = torch.inverse(k)
    acc = {}
    seqs = sorted(os.listdir(os.path.join(tree, "synthetic_exact_depth")))[:3]
    for seq in seqs:
        poses = {}
        for line in open(os.path.join(tree, "data_poses", seq, "cam0_to_world.txt")):
            v = line.split()
            poses[int(v[0])] = np.array([float(x) for x in v[1:]]).reshape(4, 4)
        img = lambda f: read_png(os.path.join(tree, "data_2d_raw", seq, "image_00", "data_rect",  # noqa: E731
                                              f"{f:010d}.png"), True)
        frames = sorted(poses)
        for t in frames[5:-5:6]:
            d = read_png(os.path.join(tree, "synthetic_exact_depth", seq, "image_00", f"{t:010d}.png"), False)
            h, w = d.shape[-2:]
            valid = d > 0
            d = torch.where(valid, d, torch.full_like(d, 100.0))  # sky at the far bound
            far = (d > far_m) & valid
            target = img(t)
            for offs in ((-1, 1), (-2, 2)):
                ident = torch.cat([reprojection(img(t + o), target) for o in offs], 1).min(1, keepdim=True)[0]
                for s in (1.0, 0.5, 0.33, 0.2):
                    ds = torch.where(far, d * s, d)
                    errs = []
                    for o in offs:
                        rel = torch.tensor(np.linalg.inv(poses[t + o]) @ poses[t], dtype=torch.float32)[None]
                        grid = project(backproject(ds, inv_k), k, rel, h, w)
                        errs.append(reprojection(warp(img(t + o), grid), target))
                    e = torch.cat(errs, 1).min(1, keepdim=True)[0]
                    a = acc.setdefault((offs, s), [0.0, 0, 0, 0.0])
                    a[0] += e[far].sum().item()
                    a[1] += int(far.sum())
                    a[2] += int((e < ident)[far].sum())
                    a[3] += torch.minimum(e, ident)[far].sum().item()
    lines = [f"| sources | depth at pixels > {far_m:.0f} m | error there | × exact | auto-mask keeps | "
             "loss after auto-mask | × exact |", "|---|---|---:|---:|---:|---:|---:|"]
    for offs in ((-1, 1), (-2, 2)):
        exact = acc[(offs, 1.0)][0] / acc[(offs, 1.0)][1]
        masked = acc[(offs, 1.0)][3] / acc[(offs, 1.0)][1]
        for s in (1.0, 0.5, 0.33, 0.2):
            e, n, kept, m = acc[(offs, s)]
            lines.append(f"| t{offs[0]:+d}, t{offs[1]:+d} | exact ×{s} | {e / n:.4f} | "
                         f"{e / n / exact:.2f} | {kept / n:.2f} | {m / n:.4f} | {m / n / masked:.2f} |")
    lines.append(f"\n{acc[((-1, 1), 1.0)][1]} far pixels of {len(seqs)} sequences")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("what", choices=["bins", "signal"])
    ap.add_argument("path")
    ap.add_argument("--out")
    a = ap.parse_args()
    table = bins(a.path) if a.what == "bins" else signal(a.path)
    print(table)
    if a.out:
        with open(a.out, "w") as f:
            f.write(table + "\n")


if __name__ == "__main__":
    main()
