#!/usr/bin/env python3
"""Independent numpy reference of pdcast's evaluation metrics, for tests/parity_metrics.rs.

Written from docs/metrics.md and the upstream code (panopticapi
`panopticapi/evaluation.py` semantics for PQ; ViP-DeepLab `eval_dvpq.py`-style depth masking for
PDC-Q; Monodepth2 `evaluate_depth.py` `compute_errors`), not from the Rust code.

    metrics.py make --out DIR --seed S --labels codeps14|cityscapes19 [--median-scaling]
    metrics.py fusion --out FILE.safetensors --seed S [--stuff-area A] [--top-k K]

writes a seeded random case in the `pdcast score` layout (DIR/gt/t+D/<stem>_{panoptic,depth}.png
and DIR/pred/...) and DIR/expected.json with the numbers pdcast must reproduce (PQ family in
percent, depth errors in metres). `fusion` writes random Panoptic-DeepLab head outputs
(`semantic`, `center`, `offset`) and the panoptic map the CoDEPS / Panoptic-DeepLab fusion makes
of them (`expected`; CoDEPS `panoptic_fusion`, void 32000), computed here in numpy.
"""
import argparse
import json
import os

import numpy as np
from PIL import Image

VOID = 32000
DIV = 1000
THRESHOLDS = [0.1, 0.25, 0.5]
LABELS = {
    "codeps14": (14, set(range(9, 14))),
    "cityscapes19": (19, set(range(11, 19))),
}


# ----------------------------------------------------------------------------------------- PQ
def canon(pan, ncls):
    pan = pan.astype(np.int64)
    ok = (pan >= 0) & (pan < ncls * DIV)
    return np.where(ok, pan, VOID)


def pq_image(gt, pred, ncls, things, stats):
    """panopticapi pq_compute_single_core on class*1000+instance maps. stats[c] = [iou, tp, fp, fn]."""
    gt = canon(gt, ncls).ravel()
    pred = canon(pred, ncls).ravel()
    gt_ids, gt_area = np.unique(gt, return_counts=True)
    pr_ids, pr_area = np.unique(pred, return_counts=True)
    gt_area = dict(zip(gt_ids.tolist(), gt_area.tolist()))
    pr_area = dict(zip(pr_ids.tolist(), pr_area.tolist()))
    joint = gt * (1 << 20) + pred
    keys, cnt = np.unique(joint, return_counts=True)
    inter = {(int(k) >> 20, int(k) & ((1 << 20) - 1)): int(c) for k, c in zip(keys, cnt)}

    def crowd(g):
        return g % DIV == 0 and (g // DIV) in things

    gt_matched, pr_matched = set(), set()
    for (g, p), c in inter.items():
        if g == VOID or p == VOID:
            continue
        if g // DIV != p // DIV or crowd(g):
            continue
        union = pr_area[p] + gt_area[g] - c - inter.get((VOID, p), 0)
        iou = c / union
        if iou > 0.5:
            stats[g // DIV][0] += iou
            stats[g // DIV][1] += 1
            gt_matched.add(g)
            pr_matched.add(p)
    for g in gt_area:
        if g == VOID or crowd(g) or g in gt_matched:
            continue
        stats[g // DIV][3] += 1
    for p in pr_area:
        if p == VOID or p in pr_matched:
            continue
        ignored = inter.get((VOID, p), 0)
        cls = p // DIV
        if cls in things:
            ignored += inter.get((cls * DIV, p), 0)
        if ignored / pr_area[p] > 0.5:
            continue
        stats[cls][2] += 1


def pq_average(stats, things):
    rows = []
    for c, (iou, tp, fp, fn) in enumerate(stats):
        if tp + fp + fn == 0:
            continue
        den = tp + 0.5 * fp + 0.5 * fn
        rows.append((c in things, iou / den, iou / tp if tp else 0.0, tp / den))
    out = {}
    for name, sel in (("", lambda t: True), ("_things", lambda t: t), ("_stuff", lambda t: not t)):
        r = [x for x in rows if sel(x[0])]
        n = len(r)
        for k, i in (("pq", 1), ("sq", 2), ("rq", 3)):
            out[k + name] = 100.0 * sum(x[i] for x in r) / n if n else None  # no class: no value
        out["n_classes" if not name else "n" + name] = n
    return out


def per_class(stats):
    """TP/FP/FN and ΣIoU of every counted class (TP+FP+FN > 0), in class order."""
    return [{"class": c, "tp": tp, "fp": fp, "fn": fn, "iou_sum": iou}
            for c, (iou, tp, fp, fn) in enumerate(stats) if tp + fp + fn > 0]


def mean_or_none(values):
    return None if any(v is None for v in values) else float(np.mean(values))


# -------------------------------------------------------------------------------------- depth
def compute_errors(gt, pred):
    """Monodepth2 compute_errors (float64)."""
    thresh = np.maximum(gt / pred, pred / gt)
    a1 = (thresh < 1.25).mean()
    a2 = (thresh < 1.25 ** 2).mean()
    a3 = (thresh < 1.25 ** 3).mean()
    rmse = np.sqrt(((gt - pred) ** 2).mean())
    rmse_log = np.sqrt(((np.log(gt) - np.log(pred)) ** 2).mean())
    abs_rel = np.mean(np.abs(gt - pred) / gt)
    sq_rel = np.mean(((gt - pred) ** 2) / gt)
    return [abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3]


def median_ratio(gt, pred, lo, hi):
    m = (gt >= lo) & (gt <= hi)
    if not m.any():
        return 1.0
    mp = np.median(pred[m])
    return np.median(gt[m]) / mp if mp > 0 else 1.0


# ------------------------------------------------------------------------------- random cases
def random_case(rng, ncls, things, h, w):
    """Blocky GT with stuff, thing instances, crowd, void and out-of-set ids; a perturbed pred."""
    bh, bw = 4, 4
    pool = []
    for _ in range(rng.integers(3, 7)):
        c = int(rng.integers(0, ncls))
        if c in things:
            pool.append(c * DIV + int(rng.integers(1, 4)))
        else:
            pool.append(c * DIV)
    thing_list = sorted(things)
    pool.append(thing_list[0] * DIV)  # crowd
    pool += [VOID, (ncls + 1) * DIV + 5]  # void and a class outside the set
    pool = np.array(pool)
    cells = rng.choice(pool, size=(h // bh, w // bw), p=None)
    gt = np.kron(cells, np.ones((bh, bw), dtype=np.int64))
    pred = gt.copy()
    # perturbations: change random blocks, shift the map, relabel an id, carve single pixels
    flip = rng.random(cells.shape) < 0.25
    alt = rng.choice(np.concatenate([pool, [thing_list[-1] * DIV + 7]]), size=cells.shape)
    pred = np.where(np.kron(flip, np.ones((bh, bw), dtype=bool)), np.kron(alt, np.ones((bh, bw), dtype=np.int64)), pred)
    pred = np.roll(pred, int(rng.integers(-2, 3)), axis=1)
    px = rng.random((h, w)) < 0.05
    pred = np.where(px, rng.choice(pool, size=(h, w)), pred)
    pred = np.where(pred == VOID, 0, pred)  # predictions rarely contain raw void; some do:
    pred[0, : w // 3] = VOID
    gt_d = rng.uniform(0.5, 90.0, size=(h, w))
    gt_d[rng.random((h, w)) < 0.3] = 0.0
    pr_d = gt_d * np.exp(rng.normal(0.0, 0.3, size=(h, w))) + rng.uniform(0.5, 3.0)
    pr_d[rng.random((h, w)) < 0.02] = 0.0
    q = lambda d: np.clip(np.round(d * 256.0), 0, 65535).astype(np.uint16)
    return gt.astype(np.uint16), pred.astype(np.uint16), q(gt_d), q(pr_d)


def save16(path, a):
    im = Image.fromarray(np.ascontiguousarray(a, dtype=np.uint16))
    assert im.mode == "I;16", im.mode
    im.save(path)


def make(args):
    ncls, things = LABELS[args.labels]
    rng = np.random.default_rng(args.seed)
    lo, hi = 1e-3, 80.0
    expected = {"horizons": {}, "label_set": args.labels}
    pdcqs, total = [], 0
    for hz in (0, 1, 3):
        key = f"t+{hz}"
        for side in ("gt", "pred"):
            os.makedirs(os.path.join(args.out, side, key), exist_ok=True)
        plain = [[0.0, 0, 0, 0] for _ in range(ncls)]
        masked = [[[0.0, 0, 0, 0] for _ in range(ncls)] for _ in THRESHOLDS]
        dsum, dn = np.zeros(7), 0
        n = int(rng.integers(3, 6))
        for i in range(n):
            h, w = (32, 48) if i % 3 else (24, 40)  # two sizes within a horizon
            gt, pred, gd, pd_ = random_case(rng, ncls, things, h, w)
            stem = f"{hz:02d}_{i:04d}"
            save16(os.path.join(args.out, "gt", key, stem + "_panoptic.png"), gt)
            save16(os.path.join(args.out, "gt", key, stem + "_depth.png"), gd)
            save16(os.path.join(args.out, "pred", key, stem + "_panoptic.png"), pred)
            save16(os.path.join(args.out, "pred", key, stem + "_depth.png"), pd_)
            g = gd.astype(np.float64) / 256.0
            p = pd_.astype(np.float64) / 256.0
            if args.median_scaling:
                p = p * median_ratio(g, p, lo, hi)
            pq_image(gt, pred, ncls, things, plain)
            valid = g > 0
            err = np.zeros_like(g)
            err[valid] = np.abs(p[valid] - g[valid]) / g[valid]
            for j, u in enumerate(THRESHOLDS):
                bad = valid & (err > u)
                pq_image(gt, np.where(bad, VOID, pred), ncls, things, masked[j])
            m = (g >= lo) & (g <= hi)
            if m.any():
                dsum += np.array(compute_errors(g[m], np.clip(p[m], lo, hi)))
                dn += 1
            total += 1
        res = pq_average(plain, things)
        per_u = [pq_average(s, things)["pq"] for s in masked]
        res["pdcq"] = float(np.mean(per_u))
        for group in ("things", "stuff"):
            vals = [pq_average(s, things)["pq_" + group] for s in masked]
            res["pdcq_" + group] = mean_or_none(vals) if res["pq_" + group] is not None else None
        expected.setdefault("per_class", {})[key] = per_class(plain)
        res["pdcq_u"] = {str(u): v for u, v in zip(THRESHOLDS, per_u)}
        res["frames"] = n
        names = ["abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"]
        res["depth"] = {k: float(v) for k, v in zip(names, dsum / dn)} if dn else None
        expected["horizons"][key] = res
        pdcqs.append(res["pdcq"])
    expected["pdcq"] = float(np.mean(pdcqs))
    expected["frames"] = total
    with open(os.path.join(args.out, "expected.json"), "w") as f:
        json.dump(expected, f, indent=1)
    print(json.dumps({"pdcq": expected["pdcq"], "frames": total}))


# ----------------------------------------------------------------------------- post-processing
def fusion_reference(sem_logits, center, offset, things, threshold=0.1, nms=7, top_k=200, stuff_area=0):
    """CoDEPS panoptic_fusion for one image: sem [C,H,W], center [H,W], offset [2,H,W] (dy, dx)."""
    c, h, w = sem_logits.shape
    sem = np.argmax(sem_logits, axis=0)
    ctr = np.where(center > threshold, center, np.float32(-1)).astype(np.float32)
    r = nms // 2
    padded = np.full((h + 2 * r, w + 2 * r), -np.inf, dtype=np.float32)
    padded[r:r + h, r:r + w] = ctr
    pooled = np.full((h, w), -np.inf, dtype=np.float32)
    for dy in range(nms):
        for dx in range(nms):
            pooled = np.maximum(pooled, padded[dy:dy + h, dx:dx + w])
    ctr = np.where(ctr == pooled, ctr, np.float32(-1))
    flat = ctr.ravel()
    cand = np.nonzero(flat > 0)[0]  # raster order
    if len(cand) >= top_k:
        kth = np.sort(flat)[::-1][top_k - 1]
        cand = cand[flat[cand] > kth]
    thing = np.isin(sem, sorted(things))
    if len(cand) == 0:
        ins = np.zeros((h, w), dtype=np.int64)
    else:
        cy = (cand // w).astype(np.float32)
        cx = (cand % w).astype(np.float32)
        ys, xs = np.meshgrid(np.arange(h, dtype=np.float32), np.arange(w, dtype=np.float32), indexing="ij")
        py = (ys + offset[0]).reshape(-1, 1)
        px = (xs + offset[1]).reshape(-1, 1)
        dyy = py - cy[None, :]
        dxx = px - cx[None, :]
        d = dyy * dyy + dxx * dxx
        ins = (np.argmin(d, axis=1) + 1).reshape(h, w)
    ins = ins * thing
    pan = np.full((h, w), VOID, dtype=np.int64)
    counter = {}
    for i in np.unique(ins):
        if i == 0:
            continue
        mask = ins == i
        votes = np.bincount(sem[mask], minlength=c)
        cls = int(np.argmax(votes))
        counter[cls] = counter.get(cls, 0) + 1
        pan[mask] = cls * DIV + counter[cls]
    for cls in np.unique(sem):
        if cls in things:
            continue
        mask = sem == cls
        if mask.sum() >= stuff_area:
            pan[mask] = cls * DIV
    return pan


def fusion(args):
    import torch
    from safetensors.torch import save_file

    rng = np.random.default_rng(args.seed)
    ncls, things = LABELS["codeps14"]
    b, h, w = 2, 40, 56
    sem = np.kron(rng.normal(size=(b, ncls, h // 8, w // 8)), np.ones((1, 1, 8, 8))) + 0.3 * rng.normal(size=(b, ncls, h, w))
    sem[:, sorted(things)] += 0.8  # more thing pixels
    center = np.zeros((b, h, w))
    offset = np.zeros((b, 2, h, w))
    ys, xs = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    for i in range(b):
        n = int(rng.integers(4, 12))
        peaks = np.stack([rng.integers(0, h, n), rng.integers(0, w, n)], 1)
        hgt = rng.uniform(0.05, 1.0, n)
        d2 = (ys[None] - peaks[:, 0, None, None]) ** 2 + (xs[None] - peaks[:, 1, None, None]) ** 2
        center[i] = (hgt[:, None, None] * np.exp(-d2 / (2 * 3.0 ** 2))).max(0)
        near = np.argmin(d2, 0)
        offset[i, 0] = peaks[near, 0] - ys + rng.normal(0, 1.5, (h, w))
        offset[i, 1] = peaks[near, 1] - xs + rng.normal(0, 1.5, (h, w))
    center = (center + 0.02 * rng.normal(size=center.shape)).astype(np.float32)
    sem = sem.astype(np.float32)
    offset = offset.astype(np.float32)
    exp = np.stack([fusion_reference(sem[i], center[i], offset[i], things, top_k=args.top_k, stuff_area=args.stuff_area) for i in range(b)])
    save_file(
        {
            "semantic": torch.from_numpy(sem),
            "center": torch.from_numpy(center[:, None]),
            "offset": torch.from_numpy(offset),
            "expected": torch.from_numpy(exp),
        },
        args.out,
    )
    print(json.dumps({"instances": int(len(np.unique(exp[exp < VOID][exp[exp < VOID] % DIV > 0])))}))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("make")
    m.add_argument("--out", required=True)
    m.add_argument("--seed", type=int, required=True)
    m.add_argument("--labels", choices=sorted(LABELS), required=True)
    m.add_argument("--median-scaling", action="store_true")
    f = sub.add_parser("fusion")
    f.add_argument("--out", required=True)
    f.add_argument("--seed", type=int, required=True)
    f.add_argument("--stuff-area", type=int, default=0)
    f.add_argument("--top-k", type=int, default=200)
    args = ap.parse_args()
    make(args) if args.cmd == "make" else fusion(args)


if __name__ == "__main__":
    main()
