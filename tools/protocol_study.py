#!/usr/bin/env python3
"""`make protocol-study`: the loss and fine-tuning choices under the benchmark's protocol.

Runs on a finished `make benchmark` work folder, with its trees, its stage-0 files and its
seed-0 Oracle (whose frame-t prediction is the Last-seen row). PDCast of configs/bench/pdcast.yaml
is fine-tuned again from the same files, the same number of steps, seed 0, with one change each:

- paper_ce          the paper's bootstrapped cross-entropy (hardest 20 %) at every horizon;
- paper_ce_current  the same, mined at Δ = 0 only (`hard_pixel_mining.horizons: current`);
- temporal_default  a random temporal module (`temporal.init: default`, not `copy`);
- forecast_default  a forecaster with tch's default init (`forecast.init: default`, not `copy`);
- pretrained_lr0.1  the learning rate × 0.1 for the parts stage 0 gave (encoder, adapter,
                    decoders, PoseNet); the temporal module and the forecaster at the full rate;
- forecast_lr0.1    the learning rate × 0.1 for the forecaster only (it starts as an exact copy of
                    F_t; a slower forecaster leaves that copy more slowly);
- paper_horizons    trained on the paper's Δ ∈ {0, 1, 3, 5}, not the benchmark's {0, 1} (the
                    benchmark config until 2026-12-24);
and on the paper's horizons, with their weights:
- t0_weight2        horizon weights 2, 1, 1, 1 (the reading of frame t counts twice);
- far_weight0.25    horizon weights 1, 1, 0.25, 0.25 (t+3 and t+5 still trained, at a quarter of
                    the weight);
- panoptic_01       the panoptic terms at Δ ∈ {0, 1} only (`loss.panoptic_horizon_weights`
                    1, 1, 0, 0), the depth terms at every horizon;
and on the benchmark's Δ ∈ {0, 1}, for its depth (docs/results.md, variants `cosine`, `constant_steps`):
- photo2            the photometric and smoothness weights × 2;
- p01_depth_t0w2    panoptic_01 with the depth terms of Δ = 0 at weight 2 (2, 1, 1, 1);
- depth_t0w2        horizon weights 2, 1 for the depth terms, 1, 1 for the panoptic ones;
- depth_lr2         the depth decoder's learning rate × 2;
- t0_weight2_01     horizon weights 2, 1 (every term of Δ = 0 counts twice);
- panoptic_t0w2     the panoptic terms of Δ = 0 at weight 2, the depth terms at 1, 1;
- forecast_lr3      the forecaster's learning rate × 3 (a new module, started as a copy of F_t);
- new_lr3           the forecaster's and the temporal module's rates × 3 (the two new modules);
- temporal_open     `temporal.init: copy_open`: the same exact start, the merge reduction's
                    context half random, so that the past frames reach F_t at first order;
- read_past         reading terms Δ = −2, −1 besides Δ ∈ {0, 1} (`data.horizons` [-2, -1, 0, 1]):
                    the past frames t−2, t−1 decoded from their own features, so that PDCast is
                    supervised on four frames of each sample, as the Oracle is;
- read_past_share   read_past with horizon weights 0.25, 0.25, 0.5, 1: the three read frames
                    share half the loss and the forecast keeps the other half, as in the base
                    (a test of the loss-share reading of read_past's forecast drop);
- temporal_gate     `temporal.init: copy_gate`: the context on at scale 0.1, gated by the merge
                    reduction's zero context half (CoDEPS(+)'s zero last convolution, which does
                    learn motion in this budget), F_t within about 2 % at the start;
- current_encoder_gate  `forecast.current_frame: encoder` with `copy_gate`: Δ = 0 read from frame
                    t's own encoder features, so that the spatio-temporal module is trained by
                    the forecast alone (the Δ = 0 loss asks it to ignore the past);
- forecast_only     `forecast.reading_grad: 0`: the forecast terms (Δ > 0) train the forecaster
                    (and PoseNet) alone; the encoder, spatio-temporal module, adapter and
                    decoders learn from the reading of frame t only;
- forecast_half     `forecast.reading_grad: 0.5`: half of the forecast terms' gradient for those;
- forecast_paper_width  the paper's forecaster width: embed 96, heads 3 / 6 / 12 / 24 (the
                    benchmark's: 24, 1 / 2 / 4 / 8, as its narrow encoder);
- dpc_all_gate      `temporal.dpc_frames: all` with `temporal.init: copy_gate`: the DPC reads the
                    k frames, F_t among them (a departure from the paper's module), behind the
                    gate, so that the context can hold frame t's motion.
`--variants none` trains nothing and scores the reference rows alone.

Each is scored beside the benchmark's Oracle of the same seed on three held-out splits: the
pretraining tree's validation sequences (never trained on by any stage: the split to choose a
recipe on) and the held-out sequences the benchmark reports (the benchmark tree's validation
sequences, all of the second tree's). `--seed N` runs the
variants with training seed N beside the benchmark's seed-N PDCast and Oracle, into
WORK/study-seedN. Resumable:
finished runs and scored runs are skipped, runs not started from the current stage-0 files or
with another recipe (an edited variant, config or `--set`; the run's stamp) are trained again,
and every variant's keys are checked (`pdcast check-data`) before anything trains. Writes WORK/study/table.md and table.json after each variant; the rows of variants run
by earlier calls stay in them while they hold (trained from the current stage-0 files, scored
after their checkpoint).

Usage: python tools/protocol_study.py [--work DIR] [--variants a,b] [--seed N] [--limit N] [--tiny]
       [--steps-base N]
"""
import argparse
import datetime
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import benchmark  # noqa: E402

PRETRAINED = ["encoder.", "adapter.", "depth_head.", "semantic_head.", "instance_head.", "pose."]
PAPER_HORIZONS = "data.horizons=[0,1,3,5]"
VARIANTS = {
    "paper_ce": ["loss.hard_pixel_mining.top_k_ratio=0.2"],
    "paper_ce_current": ["loss.hard_pixel_mining.top_k_ratio=0.2",
                         "loss.hard_pixel_mining.horizons=current"],
    "temporal_default": ["model.temporal.init=default"],
    "forecast_default": ["model.forecast.init=default"],
    "pretrained_lr0.1": ["optim.groups=[" + ",".join(f"{{prefix: {p}, lr_mult: 0.1}}" for p in PRETRAINED) + "]"],
    "forecast_lr0.1": ["optim.groups=[{prefix: forecast., lr_mult: 0.1}]"],
    "paper_horizons": [PAPER_HORIZONS],
    "t0_weight2": [PAPER_HORIZONS, "loss.horizon_weights=[2,1,1,1]"],
    "far_weight0.25": [PAPER_HORIZONS, "loss.horizon_weights=[1,1,0.25,0.25]"],
    "panoptic_01": [PAPER_HORIZONS, "loss.panoptic_horizon_weights=[1,1,0,0]"],
    "photo2": ["loss.weights.photo=2", "loss.weights.smooth=0.002"],
    "p01_depth_t0w2": [PAPER_HORIZONS, "loss.horizon_weights=[2,1,1,1]",
                       "loss.panoptic_horizon_weights=[1,1,0,0]"],
    "depth_t0w2": ["loss.horizon_weights=[2,1]", "loss.panoptic_horizon_weights=[1,1]"],
    "t0_weight2_01": ["loss.horizon_weights=[2,1]"],
    "panoptic_t0w2": ["loss.panoptic_horizon_weights=[2,1]"],
    "forecast_lr3": ["optim.groups=[{prefix: forecast., lr_mult: 3}]"],
    "new_lr3": ["optim.groups=[{prefix: forecast., lr_mult: 3}, {prefix: temporal., lr_mult: 3}]"],
    "depth_lr2": ["optim.groups=[{prefix: depth_head., lr_mult: 2}]"],
    "temporal_open": ["model.temporal.init=copy_open"],
    "read_past": ["data.horizons=[-2,-1,0,1]"],
    "read_past_share": ["data.horizons=[-2,-1,0,1]", "loss.horizon_weights=[0.25,0.25,0.5,1]"],
    "temporal_gate": ["model.temporal.init=copy_gate"],
    "current_encoder_gate": ["model.forecast.current_frame=encoder", "model.temporal.init=copy_gate"],
    "forecast_only": ["model.forecast.reading_grad=0"],
    "forecast_half": ["model.forecast.reading_grad=0.5"],
    "forecast_paper_width": ["model.forecast.embed_dim=96", "model.forecast.num_heads=[3,6,12,24]"],
    "dpc_all_gate": ["model.temporal.dpc_frames=all", "model.temporal.init=copy_gate"],
}
HS = ["t+0", "t+1", "t+3", "t+5"]
TREES = {"pretrain": "pretraining tree (the selection split)", "bench": "benchmark tree",
         "seed2": "second tree"}


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--work", default="checkpoints/benchmark", help="the benchmark's work folder")
    p.add_argument("--bin", default="target/release/pdcast")
    p.add_argument("--variants", default=",".join(VARIANTS))
    p.add_argument("--seed", type=int, default=0,
                   help="training seed, one of the benchmark's (it trains PDCast and the Oracle with "
                        "0..BENCH_SEEDS-1)")
    p.add_argument("--limit", type=int, default=0, help="score at most N anchors per tree (0 = all)")
    p.add_argument("--tiny", action="store_true", help="the benchmark's --tiny scale (for tests)")
    p.add_argument("--steps-base", type=int, default=None,
                   help="the benchmark's --steps-base of that work folder (default: the benchmark's)")
    a = p.parse_args()
    names = [] if a.variants in ("", "none") else a.variants.split(",")  # none: the reference rows only
    for v in names:
        if v not in VARIANTS:
            benchmark.die(f"--variants: unknown variant `{v}` (known: {', '.join(VARIANTS)})")
    args = ["--work", a.work, "--bin", a.bin, "--limit", str(a.limit)] + (["--tiny"] if a.tiny else [])
    args += [] if a.steps_base is None else ["--steps-base", str(a.steps_base)]
    b = benchmark.Bench(benchmark.checked(benchmark.parser().parse_args(args)))
    study = b.work / ("study" if a.seed == 0 else f"study-seed{a.seed}")
    study.mkdir(exist_ok=True)
    b.timings_path, b.timings = study / "timings.json", {}  # not the benchmark's own timings
    oracle, reference = b.ckpt("oracle", b.steps, seed=a.seed), b.ckpt("pdcast", b.steps, seed=a.seed)
    for need in [oracle, reference, *(b.pretrained / f for f in benchmark.pretrained_files.FILES)]:
        if not need.is_file():
            benchmark.die(f"{need}: missing; run `make benchmark` (or tools/benchmark.py with the same "
                          "--work) first")
    b.gen_data()  # the trees are the benchmark's; this writes the lists they are scored on
    for v in names:  # every variant's keys checked before anything trains
        b.run(f"check {v}", ["check-data", "--config", b.config("pdcast"), *b.sets("bench"), *sets(v)],
              log=study / "check.log")
    table = {tree: {} for tree in TREES}
    for tree in TREES:  # the benchmark's own PDCast of this seed, as the reference row
        mj = b.work / "eval" / tree / benchmark.final_name(a.seed) / "metrics.json"
        # the benchmark does not score the pretraining tree; an eval of it on another list is stale
        j = benchmark.metrics(mj)
        if tree == "pretrain" or j is None or not b.is_scored(tree, mj, benchmark.checkpoints_of(j)):
            j = b.score(tree, "benchmark config", [reference, oracle], study / "eval" / tree / "benchmark_config")
        table[tree]["benchmark config"] = j["horizons"]
        table[tree][benchmark.LAST_SEEN] = j["last_seen"]["horizons"]  # the Oracle's frame t
    done = earlier(b, study, oracle, [v for v in VARIANTS if v not in names], table, a.seed)
    save(b, study, table, done, a.seed)  # the reference rows and the earlier variants
    for v in names:
        final = variant_ckpt(b, study, v)
        b.fine_tune(f"train {v}", "pdcast", final, variant_args(v, a.seed), study / "runs" / f"{v}.log")
        for tree in TREES:
            j = b.score(tree, v, [final, oracle], study / "eval" / tree / v)
            table[tree][v] = j["horizons"]
            table[tree][benchmark.LAST_SEEN] = j["last_seen"]["horizons"]
        done.append(v)  # the tables after every variant, so a stopped study still shows its runs
        save(b, study, table, done, a.seed)
    print(f"protocol-study: wrote {study / 'table.md'}")


def earlier(b, study, oracle, candidates, table, seed):
    """The variants of earlier calls whose rows still hold: trained with the current recipe from
    the current pretrained files (the run's stamp), and scored on every split after their
    checkpoint and the Oracle's. Their rows join `table`; returns their names."""
    kept = []
    for v in candidates:
        final = variant_ckpt(b, study, v)
        args = b.fine_tune_args("pdcast", final.parent, variant_args(v, seed))
        if not (final.is_file() and b.stamped_current(final.parent, args)):
            continue
        evals = [study / "eval" / tree / v / "metrics.json" for tree in TREES]
        if all(b.is_scored(tree, e, [final, oracle]) for tree, e in zip(TREES, evals)):
            for tree, e in zip(TREES, evals):
                table[tree][v] = json.loads(e.read_text())["horizons"]
            kept.append(v)
    return kept


def variant_ckpt(b, study, v):
    """A variant's fine-tuned checkpoint (the benchmark's step count)."""
    return study / "runs" / v / f"step-{b.steps:08d}.safetensors"


def save(b, study, table, done, seed):
    """table.json, and table.md headed by when, at which commit and on which machine."""
    write(study / "table.json", json.dumps(table, indent=1) + "\n")
    made = (f"Written {datetime.date.today().isoformat()} at commit `{b.commit()}` on "
            f"{benchmark.machine()}.")
    write(study / "table.md", "\n".join([made, ""] + lines(table, done, b.steps, seed)) + "\n")


def write(path, text):
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def sets(variant):
    return [x for kv in VARIANTS[variant] for x in ("--set", kv)]


def variant_args(variant, seed):
    """The `--set`s of a variant's fine-tuning run on top of the benchmark's."""
    return [*sets(variant), "--set", f"seed={seed}"]


def lines(table, names, steps, seed):
    L = []
    for tree, label in TREES.items():
        rows = table[tree]
        order = [n for n in ["benchmark config", *names, benchmark.LAST_SEEN] if n in rows]
        L += [f"PDCast after {steps} fine-tuning steps (seed {seed}), validation sequences of the {label}:", "",
              "| run | PQ t+0 | PQ t+1 | PQ t+3 | PQ t+5 | PDC-Q t+1 | PDC-Q t+3 | PDC-Q t+5 | "
              "PQ t+1 − last seen | RMSE t+1 (m) |", "|---|" + "---:|" * 9]
        last = rows[benchmark.LAST_SEEN]
        for n in order:
            r = rows[n]
            cells = [f"{r[h]['pq']:.2f}" for h in HS] + [f"{r[h]['pdcq']:.2f}" for h in HS[1:]]
            cells.append("" if n == benchmark.LAST_SEEN else f"{r['t+1']['pq'] - last['t+1']['pq']:+.2f}")
            cells.append(f"{r['t+1']['depth']['rmse']:.2f}")
            L.append(f"| {n} | " + " | ".join(cells) + " |")
        L.append("")
    return L


if __name__ == "__main__":
    main()
