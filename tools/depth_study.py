#!/usr/bin/env python3
"""`make depth-study`: does self-supervised depth emerge on the benchmark's synthetic tree?

Monodepth2's setting: the single-frame model of configs/bench/oracle.yaml, from random weights
(its model.init blocks dropped), trained on depth and pose only (panoptic loss weights 0, target
frame t only, sources t±1, batch 4), in variants:

- posenet      the paper's path: PoseNet's poses (default disparity range 0.1..100 m);
- exact        the tree's exact poses (`loss.photometric.poses: exact`), same range;
- exact_min2   exact poses, `model.depth_decoder.min_depth: 2` (initial depth ≈ 3.9 m, not 0.2 m);
- posenet_min2 PoseNet's poses with that range;
- *_pm2, *_pm3 the same with photometric sources t±2 / t±3 instead of t±1 (2× / 3× the parallax);
- posenet_panoptic the paper's path with the panoptic terms back at the paper's weights (semantic 1,
               centre 10, offset 0.1): stage 0's loss, on this tree, to tell the panoptic terms'
               effect on depth from the tree's.
- posenet_mid  PoseNet, the untrained depth map at 3.16 m (`model.depth_decoder.init_depth`, the
               centre of 0.1..100 m in log depth) instead of Monodepth2's ~0.2 m;
- posenet_depth_first the same loss after 500 steps of depth and pose alone
               (`loss.depth_first_steps: 500`): its first 500 steps are posenet's.

Every `--every` steps a checkpoint is kept and scored on the validation split at t+0 (median-
scaled RMSE, Abs Rel, δ<1.25 on `--limit` samples), beside a step-0 model (a near-constant depth,
median-scaled: the constant predictor), with the share of the squared error that pixels with GT
beyond 30 m carry and their mean log(pred/GT) (tools/depth_far.py `bins`, from the scored frames).
Resumable: training continues from its newest checkpoint (`--resume auto`) and scored checkpoints
are not scored again. Writes WORK/table.md, WORK/table.json and, once, the model-free far-field
table WORK/far_field.md (tools/depth_far.py `signal`).

Usage: python tools/depth_study.py [--work DIR] [--steps N] [--every N] [--variants a,b]
       [--limit N] [--threads N] [--seed N] [--tiny]
"""
import argparse
import json
import subprocess
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))
import depth_far  # noqa: E402
# From random weights, as every measurement in docs/results.md: the bench config's model.init
# blocks name stage 0's files (`make benchmark`), which this study neither needs nor writes.
COMMON = [
    "model.init=[]",
    "data.horizons=[0]",
    "data.batch_size=4",
    "data.workers=1",
    "loss.weights.sem=0",
    "loss.weights.center=0",
    "loss.weights.offset=0",
    "train.log_every=25",
]
VARIANTS = {
    "posenet": ["loss.photometric.poses=posenet"],
    "exact": ["loss.photometric.poses=exact"],
    "exact_min2": ["loss.photometric.poses=exact", "model.depth_decoder.min_depth=2.0"],
    "posenet_min2": ["loss.photometric.poses=posenet", "model.depth_decoder.min_depth=2.0"],
    "exact_min2_pm2": ["loss.photometric.poses=exact", "model.depth_decoder.min_depth=2.0",
                       "data.photometric_offsets=[-2,2]"],
    "exact_min2_pm3": ["loss.photometric.poses=exact", "model.depth_decoder.min_depth=2.0",
                       "data.photometric_offsets=[-3,3]"],
    "posenet_pm2": ["loss.photometric.poses=posenet", "data.photometric_offsets=[-2,2]"],
    "posenet_panoptic": ["loss.photometric.poses=posenet", "loss.weights.sem=1",
                         "loss.weights.center=10", "loss.weights.offset=0.1"],
    "posenet_mid": ["loss.photometric.poses=posenet", "model.depth_decoder.init_depth=3.1623"],
    "posenet_depth_first": ["loss.photometric.poses=posenet", "loss.weights.sem=1",
                            "loss.weights.center=10", "loss.weights.offset=0.1",
                            "loss.depth_first_steps=500"],
    "posenet_pm3": ["loss.photometric.poses=posenet", "data.photometric_offsets=[-3,3]"],
    "posenet_min2_pm2": ["loss.photometric.poses=posenet", "model.depth_decoder.min_depth=2.0",
                         "data.photometric_offsets=[-2,2]"],
}


def run(cmd, log):
    print("depth-study:", " ".join(str(c) for c in cmd), flush=True)
    with open(log, "a") as f:
        r = subprocess.run([str(c) for c in cmd], stdout=f, stderr=subprocess.STDOUT)
    if r.returncode != 0:
        print(f"error: `{' '.join(str(c) for c in cmd)}` failed, see {log}", file=sys.stderr)
        sys.exit(2)


def depth_range(run_dir):
    """The decoder's (min_depth, max_depth) as the run resolved them (its config.yaml)."""
    d = yaml.safe_load((run_dir / "config.yaml").read_text())["model"]["depth_decoder"]
    return d["min_depth"], d["max_depth"]


def sets(pairs):
    return [x for kv in pairs for x in ("--set", kv)]


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--work", default="checkpoints/depth_study")
    p.add_argument("--bin", default=str(ROOT / "target/release/pdcast"))
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--every", type=int, default=250)
    p.add_argument("--variants", default="posenet,exact,exact_min2")
    p.add_argument("--limit", type=int, default=40)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=0,
                   help="training seed of the variants; runs of seed N > 0 are named VARIANT_sN")
    p.add_argument("--tiny", action="store_true", help="2 steps, 1 scored checkpoint (for tests)")
    a = p.parse_args()
    if a.tiny:
        a.steps, a.every, a.limit = 2, 1, 2
    work = Path(a.work).resolve()
    work.mkdir(parents=True, exist_ok=True)
    tree = work / "data" / "bench_kitti360"
    if not (tree / "synthetic_manifest.json").is_file():
        frames, seqs = ("12", "2") if a.tiny else ("40", "10")
        run([a.bin, "gen-data", "kitti360", "--out", tree, "--sequences", seqs, "--frames",
             frames, "--height", 64, "--width", 192, "--seed", 11], work / "gen-data.log")
    config = ROOT / "configs" / "bench" / "oracle.yaml"
    base = COMMON + [f"data.root={tree}", f"threads={a.threads}", f"train.steps={a.steps}",
                     f"train.checkpoint_every={a.every}", "train.keep_last=1000"]
    rows = {}
    tag = f"_s{a.seed}" if a.seed else ""
    runs = [("step0", [], 0)] + [(v + tag, VARIANTS[v] + [f"seed={a.seed}"], a.steps)
                                 for v in a.variants.split(",")]
    for name, extra, steps in runs:
        rdir = work / "runs" / name
        ck = lambda s: rdir / f"step-{s:08d}.safetensors"
        if not ck(steps).is_file():
            stop = ["--stop-at-step", "0"] if steps == 0 else []
            run([a.bin, "train", "--config", config, "--run-dir", rdir, "--resume", "auto",
                 *stop, *sets(base + extra + [f"name=depth_{name}"])], work / f"{name}.log")
        rows[name] = {}
        for s in range(0, steps + 1, a.every) if steps else [0]:
            if s == 0 and steps:
                continue
            out = work / "eval" / f"{name}-{s}"
            mj = out / "metrics.json"
            if not mj.is_file():
                run([a.bin, "eval", "--config", config, "--checkpoint", ck(s), "--out", out,
                     "--limit", a.limit, "--save-predictions",
                     *sets([f"data.root={tree}", "data.horizons=[0]", f"threads={a.threads}"])],
                    work / "eval.log")
            h = json.loads(mj.read_text())["horizons"]["t+0"]
            rows[name][s] = {k: h["depth"][k] for k in ("rmse", "abs_rel", "a1")} | {"pq": h["pq"]}
            if (out / "frames").is_dir():
                rows[name][s].update(depth_far.far_share(out / "frames"))
                rows[name][s].update(depth_far.bound_share(out / "frames", *depth_range(rdir)))
    const = rows["step0"][0]["rmse"]
    lines = ["| run | step | RMSE (m) | × constant | Abs Rel | δ<1.25 | GT > 30 m: share of SE | "
             "mean log(pred/GT) | at min / max depth | PQ |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    cell = lambda m, k, f: format(m[k], f) if k in m else "–"  # noqa: E731
    for name, by_step in rows.items():
        for s, m in by_step.items():
            lines.append(f"| {name} | {s} | {m['rmse']:.2f} | {m['rmse'] / const:.2f} | "
                         f"{m['abs_rel']:.3f} | {m['a1']:.3f} | {cell(m, 'far_se', '.2f')} | "
                         f"{cell(m, 'far_log', '+.2f')} | {cell(m, 'at_min', '.3f')} / "
                         f"{cell(m, 'at_max', '.3f')} | {cell(m, 'pq', '.2f')} |")
    far = work / "far_field.md"
    if not far.is_file():
        far.write_text(depth_far.signal(tree) + "\n")
    (work / "table.md").write_text("\n".join(lines) + "\n")
    (work / "table.json").write_text(json.dumps(rows, indent=1))
    print("\n".join(lines))
    print(f"depth-study: {work / 'table.md'}")


if __name__ == "__main__":
    main()
