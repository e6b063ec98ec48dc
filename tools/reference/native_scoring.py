#!/usr/bin/env python3
"""Independent reference of `eval --score-resolution native`, for tests/native_scoring.rs.

    native_scoring.py --raw DIR --out FILE.json

DIR holds `meta.json` and `<item>.safetensors` per scored item: one sample's raw head outputs at
the feed size (`semantic` [C,h,w] logits, `center` [1,h,w], `offset` [2,h,w] (dy, dx) pixels,
`disp` [1,h,w] sigmoid disparity) and, in the meta, the target frame's name, the dataset kind and
root. The GT is read here from the dataset tree at its own size, not from pdcast:

- cityscapes: `gtFine/<split>/<city>/<stem>_gtFine_{labelIds,instanceIds}.png` (label ids → the
  19 trainIds; instance ids ≥ 1000 of a thing class are instances) and
  `disparity/.../<stem>_disparity.png` → depth = baseline·fx / ((p − 1)/256) for p > 1, fx of
  `camera/.../<stem>_camera.json` scaled from 2048 px to the image width, 0 beyond max_depth;
- kitti-raw: Monodepth2's `generate_depth_map` (velodyne x ≥ 0, P_rect_0c·R_rect_00·T_velo→cam,
  round − 1, inside the image, the closest point per pixel, depth = velodyne x), at the size
  S_rect_0c of calib_cam_to_cam.txt.

Then, as written in the pdcast docs and the papers (not from pdcast's code): logits, centre and
disparity upsampled with torch's bilinear `F.interpolate` (align_corners False), offsets upsampled
and multiplied by H/h and W/w, the CoDEPS fusion of metrics.py at that size with stuff_area × the
area ratio and the NMS kernel 2·round((k−1)/2·√ratio)+1, depth = 1/(1/max + (1/min − 1/max)·disp),
and metrics.py's PQ / PDC-Q / Monodepth2 errors (median scaling, Garg crop when asked).
Writes {"horizons": {"t+Δ": {pq, sq, rq, *_things, *_stuff, pdcq, depth, frames}}}.
"""
import argparse
import json
import os
import sys

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image
from safetensors.torch import load_file

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from metrics import (LABELS, THRESHOLDS, VOID, DIV, compute_errors, fusion_reference,  # noqa: E402
                     median_ratio, mean_or_none, pq_average, pq_image)

# cityscapesScripts labels.py: label id → trainId (19 classes; everything else 255)
CS_TRAIN = {7: 0, 8: 1, 11: 2, 12: 3, 13: 4, 17: 5, 19: 6, 20: 7, 21: 8, 22: 9, 23: 10, 24: 11,
            25: 12, 26: 13, 27: 14, 28: 15, 31: 16, 32: 17, 33: 18}


def cityscapes_gt(root, split, stem, max_depth, things):
    city = stem.split("_")[0]
    gt = os.path.join(root, "gtFine", split, city, stem + "_gtFine_")
    ids = np.array(Image.open(gt + "labelIds.png")).astype(np.int64)
    inst = np.array(Image.open(gt + "instanceIds.png")).astype(np.int64)
    train = np.full(ids.shape, 255, np.int64)
    for i, t in CS_TRAIN.items():
        train[ids == i] = t
    pan = np.where(train == 255, VOID, train * DIV)
    is_inst = np.isin(train, sorted(things)) & (inst >= 1000)
    pan = np.where(is_inst, train * DIV + inst % 1000 + 1, pan)  # any unique id per segment
    h, w = ids.shape
    disp_png = os.path.join(root, "disparity", split, city, stem + "_disparity.png")
    cam = json.load(open(os.path.join(root, "camera", split, city, stem + "_camera.json")))
    fx = cam["intrinsic"]["fx"] * w / 2048.0
    p = np.array(Image.open(disp_png)).astype(np.float64)
    with np.errstate(divide="ignore"):
        z = np.where(p > 1, cam["extrinsic"]["baseline"] * fx / ((p - 1) / 256.0), 0.0)
    depth = np.where((z > 0) & (z < max_depth), z, 0.0).astype(np.float32)
    return pan, depth


def read_calib(path):
    out = {}
    for line in open(path):
        k, _, v = line.partition(":")
        try:
            out[k] = np.array([float(x) for x in v.split()])
        except ValueError:
            pass
    return out


def kitti_gt(root, drive, cam, frame):
    date = drive[:10]
    c2c = read_calib(os.path.join(root, date, "calib_cam_to_cam.txt"))
    v2c = read_calib(os.path.join(root, date, "calib_velo_to_cam.txt"))
    velo2cam = np.vstack([np.hstack([v2c["R"].reshape(3, 3), v2c["T"][:, None]]), [0, 0, 0, 1.0]])
    w, h = c2c[f"S_rect_0{cam}"].astype(int)
    rect = np.eye(4)
    rect[:3, :3] = c2c["R_rect_00"].reshape(3, 3)
    p = c2c[f"P_rect_0{cam}"].reshape(3, 4) @ rect @ velo2cam
    velo = np.fromfile(os.path.join(root, date, drive, "velodyne_points", "data",
                                    f"{frame:010d}.bin"), dtype=np.float32).reshape(-1, 4)
    velo[:, 3] = 1.0
    velo = velo[velo[:, 0] >= 0]
    im = (p @ velo.T).T
    im[:, :2] = im[:, :2] / im[:, 2:3]
    im[:, 2] = velo[:, 0]
    x = np.round(im[:, 0]) - 1
    y = np.round(im[:, 1]) - 1
    ok = (x >= 0) & (y >= 0) & (x < w) & (y < h)
    depth = np.full((h, w), np.inf)
    np.minimum.at(depth, (y[ok].astype(int), x[ok].astype(int)), im[ok, 2])
    depth[~np.isfinite(depth)] = 0
    depth[depth < 0] = 0
    return None, depth.astype(np.float32)


def garg(h, w):
    return (int(0.40810811 * h), int(0.99189189 * h), int(0.03594771 * w), int(0.96405229 * w))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--raw", required=True)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    meta = json.load(open(os.path.join(a.raw, "meta.json")))
    ncls, things = LABELS[meta["labels"]]
    lo, hi = meta["min_depth"], meta["max_depth"]
    dmin, dmax = meta["model_depth_range"]
    post = meta["postprocess"]
    per_h = {}
    for item in meta["items"]:
        t = load_file(os.path.join(a.raw, item["file"]))
        if meta["kind"] == "cityscapes":
            stem = item["target"].split("/", 1)[1]
            gt_pan, gt_d = cityscapes_gt(meta["root"], meta["split"], stem, meta["data_max_depth"],
                                         things)
        else:
            parts = item["target"].split("/")  # kitti-raw/<date>/<drive>/image_0c/<frame>
            gt_pan, gt_d = kitti_gt(meta["root"], parts[-3], int(parts[-2][-1]), int(parts[-1]))
        H, W = gt_d.shape
        h, w = t["semantic"].shape[-2:]
        up = lambda x: F.interpolate(x[None], size=(H, W), mode="bilinear", align_corners=False)[0]
        disp = up(t["disp"])[0].numpy()
        scaled = 1.0 / dmax + (1.0 / dmin - 1.0 / dmax) * disp
        pred_d = (1.0 / scaled).astype(np.float64)
        g = gt_d.astype(np.float64)
        acc = per_h.setdefault(item["horizon"], {
            "plain": [[0.0, 0, 0, 0] for _ in range(ncls)],
            "masked": [[[0.0, 0, 0, 0] for _ in range(ncls)] for _ in THRESHOLDS],
            "dsum": np.zeros(7), "dn": 0, "frames": 0, "pan": False})
        acc["frames"] += 1
        m = (g >= lo) & (g <= hi)
        if meta["garg_crop"]:
            r0, r1, c0, c1 = garg(H, W)
            crop = np.zeros_like(m)
            crop[r0:r1, c0:c1] = True
            m &= crop
        if meta["median_scaling"] and m.any():
            mp = np.median(pred_d[m])
            pred_d = pred_d * (np.median(g[m]) / mp if mp > 0 else 1.0)
        if m.any():
            acc["dsum"] += np.array(compute_errors(g[m], np.clip(pred_d[m], lo, hi)))
            acc["dn"] += 1
        if gt_pan is not None:
            ratio = (H * W) / (h * w)
            half = int(round((post["nms_kernel"] - 1) / 2 * np.sqrt(ratio)))
            off = up(t["offset"]) * torch.tensor([H / h, W / w], dtype=torch.float32).view(2, 1, 1)
            pred = fusion_reference(up(t["semantic"]).numpy(), up(t["center"])[0].numpy(),
                                    off.numpy(), things, threshold=post["center_threshold"],
                                    nms=2 * half + 1, top_k=post["top_k"],
                                    stuff_area=int(round(post["stuff_area"] * ratio)))
            acc["pan"] = True
            pq_image(gt_pan, pred, ncls, things, acc["plain"])
            valid = g > 0
            err = np.zeros_like(g)
            err[valid] = np.abs(pred_d[valid] - g[valid]) / g[valid]
            for j, u in enumerate(THRESHOLDS):
                pq_image(gt_pan, np.where(valid & (err > u), VOID, pred), ncls, things,
                         acc["masked"][j])
    out = {"horizons": {}}
    names = ["abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"]
    for hz, acc in sorted(per_h.items()):
        res = {"frames": acc["frames"]}
        if acc["pan"]:
            res.update(pq_average(acc["plain"], things))
            per_u = [pq_average(s, things)["pq"] for s in acc["masked"]]
            res["pdcq"] = mean_or_none(per_u)
        res["depth"] = ({k: float(v) for k, v in zip(names, acc["dsum"] / acc["dn"])}
                        if acc["dn"] else None)
        out["horizons"][f"t+{hz}"] = res
    json.dump(out, open(a.out, "w"), indent=1)
    print(json.dumps({k: v.get("pq") for k, v in out["horizons"].items()}))


if __name__ == "__main__":
    main()
