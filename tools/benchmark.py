#!/usr/bin/env python3
"""`make benchmark`: the paper's Table I on synthetic KITTI-360, end to end and resumable.

Stages (each skipped when its output is already there, so an interrupted run resumes where it
stopped; training itself resumes from its newest checkpoint with `--resume auto`). A training
run's folder keeps a stamp of what made it (`stamp.json`: its config file's settings, its other
arguments and, for the fine-tuning runs, the pretrained files it started from); a folder whose
stamp differs from the current recipe, or that has none, is removed and trained again, so an
edited configs/bench/*.yaml or another `--set` never leaves an old run in the report. Every pdcast
command runs in the work folder, so the `checkpoints/pretrained/*.safetensors` paths of the
configs' `model.init` blocks (the same as configs/*_kitti360.yaml) name the files of stage 0:

1. three synthetic trees (`pdcast gen-data kitti360`, default scene statistics): the benchmark
   tree (train split = its first sequences, validation = its last max(1, N/5) sequences, never
   trained on), a second tree from another seed, trained on by nothing and scored on all its
   sequences (the list `all`, its train list then its val list, written here), and the
   pretraining tree (a third seed), of which stage 0 trains on the train split;
2. stage 0, the paper's initialisation (§IV-A: Swin-T and CoDEPS weights, which do not exist
   here): the single-frame Swin model (configs/bench/pretrain_swin.yaml) and the single-frame
   CoDEPS model (configs/bench/pretrain_codeps.yaml) trained on the pretraining tree, then
   exported by tools/pretrained_files.py through tools/convert_weights.py into the files the
   real weights convert to (cached like a download). `--decoders-from` picks the model behind the
   decoder and PoseNet files: `swin` (default, the simpler reading: the Swin model's adapter,
   decoders and PoseNet, so no model starts behind a random adapter) or `codeps` (the paper's
   reading: the CoDEPS model's, a new adapter in front); docs/results.md, variant `decoders_from_swin`, says why;
3. per model of configs/bench/*.yaml (PDCast, CoDEPS(+), [Depth + PS](+), Oracle): its step-0
   initialisation (`pdcast train --stop-at-step 0`: the pretrained files loaded) and its
   fine-tuning run (`train.steps` × BENCH_SCALE steps, the same for every model); PDCast and the
   Oracle (the single-frame model behind the Last-seen row) with every seed of `--seeds` (3:
   seeds 0, 1 and 2), the baselines with the first `--baseline-seeds` of them (2: seeds 0 and 1);
4. `pdcast eval` of every model on the held-out sequences of both trees, PDCast first; the Last-seen-frame row
   is the Oracle's prediction of frame t copied to every horizon (the paper's row: a single-frame
   model applied to the last observed frame), beside each model's own t+0 copy; the same at step 0;
5. the report: five lines on what it shows and how sure it is (the seeds, their spread, the
   cells where the seeds disagree on PDCast against the Last seen frame), tables (every model as
   the mean of its seeds, each seed listed), checks, plots (PNG) and timings, written between the
   markers of the results page (docs/results.md by default), figures beside it; it names commits,
   dates and machines, and no line of it passes 400 characters.

While a stage runs, its progress lines are shown (tools/stage_progress.py): redrawn on one line on
a terminal, otherwise each printed, so the log gets about ten lines a stage.

Usage: python tools/benchmark.py [--scale S] [--work DIR] [--results FILE] [--tiny]
"""
import argparse
import datetime
import functools
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
import pretrained_files  # noqa: E402
import stage_progress  # noqa: E402

MODELS = [  # (config stem = model name, name in the paper's tables)
    ("pdcast", "PDCast"),
    ("codeps_plus", "CoDEPS(+)"),
    ("depth_ps_plus", "[Depth + PS](+)"),
    ("oracle", "Oracle"),
]
FORECASTERS = ["pdcast", "codeps_plus", "depth_ps_plus"]
SCORED = "[0,1,3,5]"  # the horizons every model is scored at (the paper's Δ)
SEEDED = ["pdcast", "oracle"]  # trained with every seed of --seeds: PDCast and the Last-seen model
# (the baselines CoDEPS(+) and [Depth + PS](+) with the first --baseline-seeds of them)
PRETRAIN = [  # (config stem, what its files stand in for, base steps at scale 1)
    ("pretrain_swin", "Swin-T's ImageNet weights: the encoder", 500),
    ("pretrain_codeps", "the CoDEPS checkpoint: ResNet-101, decoders, PoseNet", 500),
]
READING = {  # --decoders-from: where the Swin models' adapters, decoders and PoseNet come from
    "swin": "the Swin models' adapters, decoders and PoseNet from the Swin model too (the simpler reading)",
    "codeps": "the decoders and PoseNet from the CoDEPS model (the paper's reading), the Swin models' "
              "adapters new, so their decoders start behind a random map",
}
PAPER_SHARE = {"t+1": 92, "t+3": 81, "t+5": 72}  # PDCast PQ / Oracle PQ, KITTI-360, Tab. I
LAST_SEEN = "Last seen frame"
BEGIN, END = "<!-- benchmark:begin -->", "<!-- benchmark:end -->"
THRESHOLDS = ["0.1", "0.25", "0.5"]


def die(msg):
    print(f"error: {msg}", file=sys.stderr)
    sys.exit(2)


class Bench:
    def __init__(self, a):
        self.a = a
        self.root = Path(__file__).resolve().parent.parent
        self.bin = Path(a.bin).resolve()
        if not self.bin.is_file():
            die(f"{self.bin}: no pdcast binary (run `make build`)")
        self.work = Path(a.work).resolve()
        self.work.mkdir(parents=True, exist_ok=True)
        self.timings_path = self.work / "timings.json"
        self.timings = json.loads(self.timings_path.read_text()) if self.timings_path.is_file() else {}
        self.steps = max(1, round(a.steps_base * a.scale))
        self.trees = {  # split: the list each tree is scored on (`all`: every sequence)
            "bench": dict(seed=a.seed, dir=self.work / "data" / "bench_kitti360", split="val"),
            "seed2": dict(seed=a.seed + 1, dir=self.work / "data" / "second_kitti360", split="all"),
            "pretrain": dict(seed=a.seed + 10, dir=self.work / "data" / "pretrain_kitti360", split="val"),
        }
        self.pre_steps = {m: max(1, round((2 if a.tiny else base) * a.scale)) for m, _, base in PRETRAIN}
        self.pretrained = self.work / "checkpoints" / "pretrained"

    # ---- running things -------------------------------------------------------------------
    def run(self, stage, args, log=None):
        cmd = [str(self.bin)] + [str(x) for x in args]
        # a training run resumed from its checkpoints adds to the stage's time; anything else
        # (an eval, a run from step 0) makes the stage anew, and its time replaces the old one
        run_dir = Path(cmd[cmd.index("--run-dir") + 1]) if "--run-dir" in cmd else None
        anew = run_dir is None or not any(run_dir.glob("step-*.safetensors"))
        print(f"benchmark: {stage}: {' '.join(cmd)}", flush=True)
        t0 = time.time()
        if log:  # its progress lines shown as it runs (tools/stage_progress.py)
            code = stage_progress.run_logged(cmd, log, self.work, f"benchmark: {stage}")
        else:
            code = subprocess.run(cmd, cwd=self.work).returncode
        self.record(stage, time.time() - t0, anew)
        if code != 0:
            tail = ""
            if log and Path(log).is_file():
                tail = "\n" + "".join(Path(log).read_text().splitlines(True)[-15:])
            die(f"{stage} failed (exit {code}): {' '.join(cmd)}{tail}")

    def record(self, stage, seconds, anew=True):
        """A stage's wall time (and the commit it ran at) into timings.json: added to its earlier
        invocations where it resumed them, in their place where it made the stage `anew`."""
        if anew:
            self.timings[stage] = []
        self.timings.setdefault(stage, []).append(round(seconds, 2))
        self.timings.setdefault("_commit", {})[stage] = self.commit()
        self.timings_path.write_text(json.dumps(self.timings, indent=1))

    def rel(self, path):
        """A path as the listed commands write it: relative to the work folder they run in."""
        return os.path.relpath(path, self.work)

    def commit(self):
        c = git(self.root, "rev-parse", "--short", "HEAD")
        dirty = git(self.root, "status", "--porcelain", "--untracked-files=no")
        return c + ("+local changes" if dirty else "")

    def config(self, model):
        return self.root / "configs" / "bench" / f"{model}.yaml"

    def eval_sets(self, tree):
        """An eval's own `--set`s: the paper's horizons, whatever trained, and the tree's list."""
        return ["--set", f"data.horizons={SCORED}", "--set", f"data.val_split={self.trees[tree]['split']}"]

    def sets(self, tree):
        s = ["--set", f"data.root={self.trees[tree]['dir']}"]
        for kv in self.a.set:
            s += ["--set", kv]
        return s

    # ---- stages ---------------------------------------------------------------------------
    def gen_data(self):
        for name, t in self.trees.items():
            if (t["dir"] / "synthetic_manifest.json").is_file():
                continue
            t["dir"].parent.mkdir(parents=True, exist_ok=True)
            self.run(f"gen-data {name}", ["gen-data", "kitti360", "--out", t["dir"],
                                          "--sequences", self.a.sequences, "--frames", self.a.frames,
                                          "--height", 64, "--width", 192, "--seed", t["seed"]])
        for name, t in self.trees.items():  # `all`: the train list, then the val list
            if t["split"] == "all":
                text = "".join(self.split_list(name, s).read_text() for s in ("train", "val"))
                path = self.split_list(name)
                if not path.is_file() or path.read_text() != text:
                    tmp = path.with_suffix(".tmp")
                    tmp.write_text(text)
                    tmp.replace(path)

    def split_list(self, tree, split=None):
        """A tree's split list: `split`, or by default the one it is scored on."""
        name = split or self.trees[tree]["split"]
        return self.trees[tree]["dir"] / "data_2d_semantics" / "train" / f"2013_05_28_drive_{name}_frames.txt"

    def is_scored(self, tree, metrics_json, ckpts):
        """`scored`, and on the tree's whole split list (an eval of another list is stale)."""
        listed = sum(1 for line in self.split_list(tree).read_text().splitlines() if line.strip())
        return scored(metrics_json, ckpts, listed)

    def ckpt(self, model, step, init=False, seed=0):
        name = f"{model}-init" if init else (model if seed == 0 else f"{model}-seed{seed}")
        return self.work / "runs" / name / f"step-{step:08d}.safetensors"

    def pretrain(self):
        """Stage 0: the single-frame models, then their files (redone when a model is newer)."""
        (self.work / "runs").mkdir(parents=True, exist_ok=True)
        for model, _, _ in PRETRAIN:
            final = self.ckpt(model, self.pre_steps[model])
            args = ["train", "--config", self.config(model), "--run-dir", final.parent, "--resume",
                    "auto", *self.sets("pretrain"), "--set", f"train.steps={self.pre_steps[model]}"]
            self.fresh(final.parent, args, files=False)
            if not final.is_file():
                self.run(f"pretrain {model}", args, log=self.work / "runs" / f"{model}.log")
                self.expect(final)
        ckpts = [self.ckpt(m, self.pre_steps[m]) for m, _, _ in PRETRAIN]
        files = [self.pretrained / f for f in pretrained_files.FILES]
        newest = max(c.stat().st_mtime for c in ckpts)
        if (all(f.is_file() and f.stat().st_mtime > newest for f in files)
                and pretrained_files.decoders_from(self.pretrained) == self.a.decoders_from):
            return
        print(f"benchmark: pretrained files: {' '.join(self.commands_pretrained()[-1:])}", flush=True)
        t0 = time.time()
        try:
            pretrained_files.write_all(ckpts[0], ckpts[1], self.pretrained, self.a.decoders_from)
        except pretrained_files.Bad as e:
            die(f"pretrained files: {e}")
        self.record("pretrained files", time.time() - t0)

    def expect(self, ckpt):
        """A training stage must leave the checkpoint of its step count (a run folder trained
        past it, e.g. by a larger BENCH_SCALE, resumes beyond it and writes none)."""
        if not ckpt.is_file():
            die(f"{ckpt.parent}: no {ckpt.name} after training (the folder holds a run of another "
                "length, from another BENCH_SCALE?): remove the folder or use another --work")

    def files_state(self):
        """The current pretrained files' sizes and times."""
        files = [self.pretrained / f for f in pretrained_files.FILES]
        return {f.name: [f.stat().st_size, f.stat().st_mtime] for f in files}

    def recipe(self, args):
        """What a training command makes: its config file's settings (parsed, so that a comment
        does not count) and its other arguments, with paths relative to the work folder; the run
        folder and `--resume` are not part of it."""
        args = [str(a) for a in args]
        rest, skip = [], False
        for a in args:
            if skip:
                skip = False
            elif a in ("--config", "--run-dir", "--resume"):
                skip = True
            else:
                rest.append(a.replace(str(self.work) + os.sep, ""))
        return {"config": bench_config(args[args.index("--config") + 1]), "args": rest}

    def stamp(self, args, files=True):
        """A run folder's stamp: the recipe of its training command `args` and, with `files`,
        the pretrained files it starts from."""
        s = {"recipe": self.recipe(args)}
        if files:
            s["pretrained"] = self.files_state()
        return json.dumps(s, sort_keys=True)

    def fresh(self, run_dir, args, files=True):
        """Keeps a run folder only if its stamp is the current one (`stamp`): the same recipe
        and, with `files`, the same pretrained files. Otherwise it is removed and trained again,
        and the new folder gets the current stamp."""
        path = run_dir / "stamp.json"
        if run_dir.is_dir() and not self.stamped_current(run_dir, args, files):
            if not path.is_file():
                why = "has no stamp of what trained it"
            elif json.loads(path.read_text()).get("recipe") != self.recipe(args):
                why = "was trained with another recipe (its config file's settings or the --set)"
            else:
                why = "was not started from the current pretrained files"
            print(f"benchmark: {self.rel(run_dir)}: {why}; trained again", flush=True)
            shutil.rmtree(run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        path.write_text(self.stamp(args, files))

    def stamped_current(self, run_dir, args, files=True):
        """Whether a run folder's stamp is the current one for training command `args`."""
        path = run_dir / "stamp.json"
        return path.is_file() and path.read_text() == self.stamp(args, files)

    def train(self):
        for model, _ in MODELS:
            init = self.ckpt(model, 0, init=True)
            args = ["train", "--config", self.config(model), "--run-dir", init.parent,
                    "--stop-at-step", 0, "--resume", "auto", *self.sets("bench"),
                    "--set", f"train.steps={self.steps}"]
            self.fresh(init.parent, args)
            if not init.is_file():
                self.run(f"init {model}", args, log=self.work / "runs" / f"{model}-init.log")
            for seed in self.seeds_of(model):
                final = self.ckpt(model, self.steps, seed=seed)
                tag = "" if seed == 0 else f" seed{seed}"
                self.fine_tune(f"train {model}{tag}", model, final, ["--set", f"seed={seed}"],
                               self.work / "runs" / f"{final.parent.name}.log")

    def fine_tune(self, stage, model, final, extra, log):
        """One fine-tuning run on the benchmark tree from the pretrained files, `extra` set on
        top of configs/bench/MODEL.yaml; skipped when `final` is there and started from them."""
        args = self.fine_tune_args(model, final.parent, extra)
        self.fresh(final.parent, args)
        if final.is_file():
            return
        self.run(stage, args, log=log)
        self.expect(final)

    def fine_tune_args(self, model, run_dir, extra):
        """The `pdcast train` arguments of a fine-tuning run of `model` into `run_dir`."""
        return ["train", "--config", self.config(model), "--run-dir", run_dir, "--resume", "auto",
                *self.sets("bench"), "--set", f"train.steps={self.steps}", *extra]

    def seeds_of(self, model):
        """The training seeds of a model: every seed of --seeds for PDCast and the Oracle, the
        first --baseline-seeds for the baselines."""
        return range(self.a.seeds) if model in SEEDED else range(self.a.baseline_seeds)

    def eval_plan(self):
        """(tree, when, checkpoints): PDCast first; each further seed's models apart (those
        trained with that seed), so that its Oracle makes its Last-seen row."""
        plan = [("bench", "init", [self.ckpt(m, 0, init=True) for m, _ in MODELS])]
        for tree in ("bench", "seed2"):
            plan += [(tree, final_name(s), [self.ckpt(m, self.steps, seed=s) for m, _ in MODELS
                                            if s in self.seeds_of(m)]) for s in range(self.a.seeds)]
        return plan

    def evaluate(self):
        for tree, when, ckpts in self.eval_plan():
            self.score(tree, when, ckpts, self.work / "eval" / tree / when)

    def score(self, tree, when, ckpts, out):
        """`pdcast eval` of ckpts (PDCast's first) on a tree's scored list (`split_list`) into
        out, unless `is_scored` finds it done; returns that metrics.json, parsed."""
        mj = out / "metrics.json"
        if not self.is_scored(tree, mj, ckpts):
            args = ["eval", "--config", self.config("pdcast"), "--out", out, *self.sets(tree),
                    *self.eval_sets(tree)]
            for c in ckpts:
                args += ["--checkpoint", c]
            if self.a.limit:
                args += ["--limit", self.a.limit]
            out.mkdir(parents=True, exist_ok=True)
            self.run(f"eval {tree} {when}", args, log=out.parent / f"{when}.log")
        return json.loads(mj.read_text())

    # ---- the report -----------------------------------------------------------------------
    def rows(self, tree, when):
        """{table name: per-horizon report} of one eval, paper names, Last seen frame included."""
        j = json.loads((self.work / "eval" / tree / when / "metrics.json").read_text())
        evals = [j] + j.get("rows", [])
        names = dict(MODELS)
        out = {}
        for e in evals:
            out[names[e["model"]]] = e["horizons"]
        ls = j.get("last_seen", j["last_seen_frame"])
        if ls.get("source", "Oracle").split(" (")[0].lower() != "oracle":
            die(f"eval {tree} {when}: the last-seen row comes from {ls.get('source')}, not the Oracle")
        out[LAST_SEEN] = ls["horizons"]
        return out, j

    def final_rows(self, tree):
        """The final rows of a tree: every model (and the Last seen frame) as the mean of the
        seeds it was trained with, each seed as its own row where it has more than one; and the
        evals' metrics.json, by seed."""
        rs, js = zip(*(self.rows(tree, final_name(s)) for s in range(self.a.seeds)))
        out = {}
        for name in rs[0]:
            per = [(s, r[name]) for s, r in enumerate(rs) if name in r]
            if len(per) > 1:
                out.update({f"{name} seed {s}": r for s, r in per})
            out[name] = mean_tree([r for _, r in per])
        return out, js

    def report(self):
        res = Path(self.a.results).resolve()
        fig_dir = res.parent / (res.stem)
        fig_dir.mkdir(parents=True, exist_ok=True)
        order = ["Oracle", LAST_SEEN, "CoDEPS(+)", "[Depth + PS](+)", "PDCast"]
        # the per-seed rows final_rows made (models with more than one seed), in this order
        seeds = [f"{n} seed {s}" for n in ("PDCast", LAST_SEEN, "Oracle", "CoDEPS(+)", "[Depth + PS](+)")
                 for s in range(self.a.seeds)]
        hs = None
        finals = {tree: self.final_rows(tree) for tree in ("bench", "seed2")}
        L = [BEGIN, "", "## The benchmark (`make benchmark`)", ""]
        L += self.sureness_lines({t: rows for t, (rows, _) in finals.items()}) + [""]
        L += ["Generated by `tools/benchmark.py`; every number below is what this run measured."]
        L += [""] + self.setup_lines() + [""]
        checks = []
        for tree, label in [("bench", "held-out sequences of the benchmark tree"),
                            ("seed2", f"held-out sequences of a second tree (seed {self.trees['seed2']['seed']})")]:
            rows, js = finals[tree]
            hs = sorted(rows["PDCast"].keys(), key=lambda h: int(h[2:]))
            n = js[0]["horizons"][hs[0]]["frames"]
            L += [f"### After {self.steps} fine-tuning steps, {label} ({n} anchors)", ""]
            L += [f"PDCast, the Oracle and the Last seen frame: the mean of {self.seed_words()}"
                  + ("" if self.a.baseline_seeds == 1 else
                     f"; CoDEPS(+) and [Depth + PS](+): the mean of {self.seed_words(baselines=True)}")
                  + ("; the rows after the first five are the seeds apart." if self.a.seeds > 1 else "."), ""]
            L += self.main_table(rows, order + [n for n in seeds if n in rows], hs)
            L += ["", "PDCast's PQ as a share of the Oracle's (the paper, KITTI-360 Tab. I: "
                  + " / ".join(f"{v} %" for v in PAPER_SHARE.values()) + " at t+1 / t+3 / t+5): "
                  + " / ".join(f"{100 * rows['PDCast'][h]['pq'] / max(rows['Oracle'][h]['pq'], 1e-9):.0f} %"
                               for h in hs if h in PAPER_SHARE) + "."]
            L += ["", "PDC-Q per depth threshold u (PDC-Q is their mean):", ""]
            L += self.threshold_table(rows, order, hs)
            L += ["", "PQ of things and stuff:", ""]
            L += self.things_stuff_table(rows, order, hs)
            L += ["", "Each model against its own t+0 copied to the horizon (its own last-seen frame):", ""]
            for s, j in enumerate(js):
                L += self.own_copy_lines(j, hs, s)[0 if s == 0 else 2:]
            L += [""]
            checks += self.checks(rows, hs, label, js)
            self.plot_horizons(rows, order, hs, fig_dir / f"horizons_{tree}.png",
                               f"after {self.steps} steps, {label}")
            L += [f"![PDC-Q and PQ against the horizon]({fig_dir.name}/horizons_{tree}.png)", ""]
        rows0, _ = self.rows("bench", "init")
        L += ["### At initialisation (step 0, the pretrained files loaded), benchmark tree", ""]
        L += ["Every model starts from the stage-0 files. CoDEPS(+) starts as a copy of its own t+0 "
              "(its forecasting block ends in a zero-initialised convolution); PDCast's and "
              "[Depth + PS](+)'s temporal modules pass frame t on (`temporal.init: copy`) and their",
              "forecasters return it (`forecast.init: copy`), so they too start as their own t+0 "
              f"copy; {READING[self.a.decoders_from]}.", ""]
        L += self.main_table(rows0, order, hs) + [""]
        L += ["### Checks (as measured)", ""] + [f"- {c}" for c in checks] + [""]
        self.plot_losses(fig_dir / "train_loss.png")
        L += ["### Training", "", f"![training losses]({fig_dir.name}/train_loss.png)", ""]
        L += self.timing_lines() + [""]
        L += ["### Commands", "", "```sh"] + self.command_lines() + ["```", "", END]
        text = res.read_text() if res.is_file() else "# Results\n\n"
        if BEGIN in text and END in text:
            pre, rest = text.split(BEGIN, 1)
            post = rest.split(END, 1)[1]
            text = pre + "\n".join(L) + post
        else:
            text = text.rstrip("\n") + "\n\n" + "\n".join(L) + "\n"
        tmp = res.with_suffix(res.suffix + ".tmp")
        tmp.write_text(text)
        tmp.replace(res)
        print(f"benchmark: results in {res}")

    def main_table(self, rows, order, hs):
        head = ["Network"] + [f"{m} {h}" for h in hs for m in ("PDC-Q", "PQ", "RMSE")] + ["PDC-Q mean"]
        L = table_head(head)
        for name in order:
            r = rows[name]
            cells = []
            for h in hs:
                cells += [f"{r[h]['pdcq']:.2f}", f"{r[h]['pq']:.2f}", f"{r[h]['depth']['rmse']:.2f}"]
            mean = sum(r[h]["pdcq"] for h in hs) / len(hs)
            L.append(f"| {name} | " + " | ".join(cells) + f" | {mean:.2f} |")
        return L

    def threshold_table(self, rows, order, hs):
        head = ["Network"] + [f"{h} u={u}" for h in hs for u in THRESHOLDS]
        L = table_head(head)
        for name in order:
            r = rows[name]
            L.append(f"| {name} | " + " | ".join(f"{r[h]['pdcq_u'][u]:.2f}" for h in hs for u in THRESHOLDS) + " |")
        return L

    def things_stuff_table(self, rows, order, hs):
        head = ["Network"] + [f"{h} {k}" for h in hs for k in ("PQ", "PQ things", "PQ stuff")]
        L = table_head(head)
        for name in order:
            r = rows[name]
            L.append(f"| {name} | " + " | ".join(num(r[h][k]) for h in hs
                                                 for k in ("pq", "pq_things", "pq_stuff")) + " |")
        return L

    def own_copy_lines(self, j, hs, seed):
        """Each model against its own t+0 copied (the eval's `last_seen_frame` of every row); the
        rows of models trained with more than one seed named with their seed."""
        names = {m: n + (f" seed {seed}" if len(self.seeds_of(m)) > 1 else "") for m, n in MODELS}
        fut = [h for h in hs if h != "t+0"]
        head = ["Network"] + [f"{k} {h}" for h in fut for k in ("PQ", "PQ own copy", "PDC-Q", "PDC-Q own copy")]
        L = table_head(head)
        for e in [j] + j.get("rows", []):
            h, c = e["horizons"], e["last_seen_frame"]["horizons"]
            L.append(f"| {names[e['model']]} | " + " | ".join(
                f"{h[k]['pq']:.2f} | {c[k]['pq']:.2f} | {h[k]['pdcq']:.2f} | {c[k]['pdcq']:.2f}" for k in fut) + " |")
        return L

    def checks(self, rows, hs, label, evals):
        fut = [h for h in hs if h != "t+0"]
        out = []
        p = rows["PDCast"]
        # PDCast is each eval's first row; its own copy, as its rows, the mean of the seeds
        own = mean_tree([j["last_seen_frame"]["horizons"] for j in evals])
        for l, against in [(rows[LAST_SEEN], "the last seen frame (the Oracle's frame t)"),
                           (own, "its own t+0 copied")]:
            for k, what in [("pdcq", "PDC-Q"), ("pq", "PQ")]:
                wins = [h for h in fut if p[h][k] > l[h][k]]
                out.append(f"{label}: PDCast (mean of {len(evals)} seeds) above {against} in {what} at "
                           f"{len(wins)}/{len(fut)} future horizons ({', '.join(wins) or 'none'}): "
                           + ", ".join(f"{h} {p[h][k]:.2f} vs {l[h][k]:.2f}" for h in fut))
        o = rows["Oracle"]
        names = {"pdcast": "PDCast", "codeps_plus": "CoDEPS(+)", "depth_ps_plus": "[Depth + PS](+)"}
        beaten = [f"{names[m]} {h}" for m in FORECASTERS for h in fut
                  if rows[names[m]][h]["pdcq"] >= o[h]["pdcq"]]
        out.append(f"{label}: Oracle above every forecaster in PDC-Q at every future horizon: "
                   + ("yes" if not beaten else "no (not above " + ", ".join(beaten) + ")"))
        mean = {n: sum(rows[n][h]["pdcq"] for h in fut) / len(fut) for n in names.values()}
        rank = sorted(mean, key=lambda n: -mean[n])
        out.append(f"{label}: forecasters by PDC-Q mean over {', '.join(fut)}: "
                   + " > ".join(f"{n} ({mean[n]:.2f})" for n in rank)
                   + " (the paper: PDCast > [Depth + PS](+) > CoDEPS(+))")
        return out

    def sureness_lines(self, finals):
        """The five lines that head the report: what it shows, the seeds, their spread, and which
        of PDCast's cells against the Last seen frame are within the seed noise (the seeds
        disagree on the sign). Read from the cells as printed (two decimals), so a reader can redo
        them from the seed rows. `finals`: tree -> `final_rows`."""
        seeds, names = self.a.seeds, {"bench": "benchmark tree", "seed2": "second tree"}
        L = [f"- What it shows: the four models fine-tuned {self.steps} steps from the same stage-0 files "
             "and scored on held-out sequences of two synthetic trees at 64×192, beside the paper's Last "
             "seen frame row; not the paper's data, resolution or budget (docs/results.md, \"The paper's "
             "Table I beside ours\").",
             f"- Seeds: PDCast and the Oracle (whose frame t is the Last seen frame) trained with "
             f"{self.seed_words(short=True)}, CoDEPS(+) and [Depth + PS](+) with "
             f"{self.seed_words(short=True, baselines=True)}; each row is the mean of its seeds, and the "
             "seeds are listed apart."]
        if seeds == 1:
            return L + ["- Spread between seeds: not measured (one training seed).",
                        "- Within the seed noise: not known with one seed; every difference below is one "
                        "run's.",
                        "- How sure: one run a model; a difference of a few tenths is not a finding."]
        cell = lambda r, h, k: float(f"{r[h][k]:.2f}")  # noqa: E731  (as the table prints it)
        spread, noisy, above, below, n, count = [], [], 0, 0, 0, 0
        for tree, rows in finals.items():
            fut = [h for h in sorted(rows["PDCast"], key=lambda h: int(h[2:])) if h != "t+0"]
            ps = [rows[f"PDCast seed {s}"] for s in range(seeds)]
            ls = [rows[f"{LAST_SEEN} seed {s}"] for s in range(seeds)]
            width = {k: max(max(cell(r, h, k) for r in ps) - min(cell(r, h, k) for r in ps) for h in fut)
                     for k in ("pq", "pdcq")}
            spread.append(f"PQ {width['pq']:.2f} and PDC-Q {width['pdcq']:.2f} on the {names[tree]}")
            here = []  # this tree's noisy cells, as `PQ t+1, t+3, PDC-Q t+1`
            for k, what in [("pq", "PQ"), ("pdcq", "PDC-Q")]:
                hs = []
                for h in fut:
                    d = [cell(p, h, k) - cell(q, h, k) for p, q in zip(ps, ls)]
                    n += 1
                    if all(x > 0 for x in d):
                        above += 1
                    elif all(x < 0 for x in d):
                        below += 1
                    else:
                        hs.append(h)
                if hs:
                    here.append(f"{what} {', '.join(hs)}")
            if here:
                noisy.append(f"{names[tree]}: {', '.join(here)}")
                count += sum(len(x.split(", ")) for x in here)
        return L + [
            "- Spread between seeds (the largest max − min of PDCast's seed rows over the future "
            "horizons): " + ", ".join(spread) + ".",
            "- Within the seed noise (the seeds disagree on the sign of PDCast minus the Last seen frame "
            f"of the same seed): {'; '.join(noisy) or 'none'}; in the other {n - count} of {n} "
            f"future cells every seed agrees, above the Last seen frame in {above} and below in {below}.",
            "- How sure: the checks below compare means; only a cell where every seed agrees is a "
            "finding, and a gap between means smaller than the spread is not."]

    def setup_lines(self):
        ran = sorted(set(self.timings.get("_commit", {}).values())) or ["unknown"]
        ran = [f"`{c}`" for c in ran[:3]] + ([f"{len(ran) - 3} more commits"] if len(ran) > 3 else [])
        t = self.trees
        pre = [f"configs/bench/{m}.yaml {self.pre_steps[m]} steps of batch 4 at Δ = 0 (standing in for {what})"
               for m, what, _ in PRETRAIN]
        return [
            f"- Report written {datetime.date.today().isoformat()} at commit `{self.commit()}`; the stages "
            f"ran at {', '.join(ran)}; BENCH_SCALE {self.a.scale:g}.",
            f"- Machine: {machine()}; the device each run trained on is in its log (`training … on Cpu|Cuda`).",
            f"- Data: `pdcast gen-data kitti360` at 64×192, {self.a.sequences} sequences × {self.a.frames} "
            f"frames, seed {t['bench']['seed']} (benchmark tree: train split = the first sequences, "
            f"validation = the last max(1, N/5), never trained on) and seed {t['seed2']['seed']} "
            f"(second tree, trained on by no model, all {self.a.sequences} of its sequences scored), seed "
            f"{t['pretrain']['seed']} (pretraining tree, only its train split used); default scene statistics.",
            "- Stage 0, the paper's initialisation (§IV-A), on the pretraining tree: " + ", ".join(pre) + ";",
            "  written by tools/pretrained_files.py through tools/convert_weights.py as swin_tiny, codeps, "
            "codeps_decoders, codeps_pose, codeps_depth_head and codeps_panoptic.safetensors "
            f"(`--decoders-from {self.a.decoders_from}`).",
            "  Every model loads them through the `model.init` blocks of its configs/*_kitti360.yaml: the "
            f"Swin encoders from the Swin model, {READING[self.a.decoders_from]}, CoDEPS(+) the whole "
            "CoDEPS model; every temporal and forecasting module is new.",
            f"- Fine-tuning budget, the same for every model (configs/bench/*.yaml): {self.steps} optimiser "
            f"steps of batch 2, k = 4 past frames, {optimiser(self.config('pdcast'))}; trained on Δ ∈ "
            + ", ".join("{" + ", ".join(map(str, horizons(m))) + "} (" + name + ")" for m, name in MODELS)
            + " (docs/results.md, variant `horizons_01`), every model scored at Δ ∈ {0, 1, 3, 5};",
            "  CoDEPS decoders and PoseNet at full width in every model; `temporal.init: copy` and "
            "`forecast.init: copy` for PDCast and [Depth + PS](+). PDCast and the Oracle (whose frame-t "
            f"prediction is the Last seen frame) trained with {self.seed_words(short=True)}, CoDEPS(+) and "
            f"[Depth + PS](+) with {self.seed_words(short=True, baselines=True)}.",
            "- Loss: every model trains on the same loss, " + self.loss_line() + ".",
            "- Last seen frame: the Oracle's prediction of frame t (the last observed frame) copied to every "
            "horizon, the paper's row (a single-frame model on the last seen frame); each model's own t+0 "
            "copy is in the table \"Each model against its own t+0\". RMSE: median-scaled "
            "depth error in metres (self-supervised depth); PDC-Q and PQ in %.",
        ]

    def seed_words(self, short=False, baselines=False):
        """`three training seeds (0, 1 and 2)`, or with short=True `seeds 0, 1 and 2`; with
        baselines=True those of the baselines (--baseline-seeds)."""
        ids = [str(s) for s in range(self.a.baseline_seeds if baselines else self.a.seeds)]
        listed = ids[0] if len(ids) == 1 else ", ".join(ids[:-1]) + " and " + ids[-1]
        if short:
            return ("seed " if len(ids) == 1 else "seeds ") + listed
        count = {1: "one", 2: "two", 3: "three", 4: "four", 5: "five"}.get(len(ids), str(len(ids)))
        return f"{count} training seed{'s' if len(ids) > 1 else ''} ({listed})"

    def loss_line(self):
        """The loss section shared by configs/bench/*.yaml, in words (they must agree)."""
        texts = {m: loss_section(self.config(m)) for m, _ in MODELS}
        if len(set(texts.values())) != 1:
            die("configs/bench/*.yaml: the `loss:` sections differ; the budget needs one loss for every model")
        return "`loss` " + ", ".join(f"`{kv}`" for kv in texts["pdcast"].split(", "))

    def timing_lines(self):
        def total(stage):
            return sum(self.timings.get(stage, []))
        L = ["Wall time of each part (seconds; a resumed training adds up its invocations, a stage made "
             "again counts its last making):", "",
             "| part | seconds | per step |", "|---|---:|---:|"]
        for name in self.trees:
            L.append(f"| gen-data {name} | {total('gen-data ' + name):.0f} | |")
        for m, _, _ in PRETRAIN:
            tt = total(f"pretrain {m}")
            L.append(f"| stage 0: pretrain {m} | {tt:.0f} | {tt / self.pre_steps[m]:.2f} |")
        L.append(f"| stage 0: pretrained files | {total('pretrained files'):.0f} | |")
        pre = sum(total(f"pretrain {m}") for m, _, _ in PRETRAIN) + total("pretrained files")
        L.append(f"| **stage 0 (pretraining) in all** | **{pre:.0f}** ({pre / 60:.1f} min) | |")
        for m, name in MODELS:
            for seed in self.seeds_of(m):
                tt = total(f"train {m}" + ("" if seed == 0 else f" seed{seed}"))
                L.append(f"| train {name}{'' if seed == 0 else f' seed {seed}'} | {tt:.0f} | {tt / self.steps:.2f} |")
        for tree, when, ck in self.eval_plan():
            L.append(f"| eval {tree} {when} ({len(ck)} models) | {total(f'eval {tree} {when}'):.0f} | |")
        inits = sum(total(f"init {m}") for m, _ in MODELS)
        L.append(f"| step-0 checkpoints (4 models) | {inits:.0f} | |")
        allt = sum(sum(v) for k, v in self.timings.items() if not k.startswith("_"))
        L.append(f"| **all** | **{allt:.0f}** ({allt / 60:.1f} min) | |")
        return L

    def command_lines(self):
        L = [f"make benchmark BENCH_SCALE={self.a.scale:g}   # = python tools/benchmark.py --scale {self.a.scale:g}",
             f"cd {os.path.relpath(self.work, self.root)}   # what it runs, each in the work folder:"]
        seen = set()
        for c in self.commands_planned():
            if c not in seen:
                seen.add(c)
                # a long eval's checkpoints on a line of their own: no line passes 400 characters
                at = c.find(" --checkpoint ") if len(c) > 400 else -1
                L += [c] if at < 0 else [c[:at] + " \\", "   " + c[at:]]
        return L

    def commands_planned(self):
        w = self.rel
        cfg = lambda m: w(self.config(m))  # noqa: E731
        out = []
        for name, t in self.trees.items():
            out.append(f"pdcast gen-data kitti360 --out {w(t['dir'])} --sequences {self.a.sequences} "
                       f"--frames {self.a.frames} --height 64 --width 192 --seed {t['seed']}")
        out += self.commands_pretrained()
        root = f"data.root={w(self.trees['bench']['dir'])}"
        for m, _ in MODELS:
            out.append(f"pdcast train --config {cfg(m)} --run-dir runs/{m}-init --stop-at-step 0 "
                       f"--set {root} --set train.steps={self.steps}")
            for seed in self.seeds_of(m):
                rd = w(self.ckpt(m, self.steps, seed=seed).parent)
                out.append(f"pdcast train --config {cfg(m)} --run-dir {rd} --resume auto "
                           f"--set {root} --set train.steps={self.steps} --set seed={seed}")
        for tree, when, ckpts in self.eval_plan():
            ck = " ".join(f"--checkpoint {w(c)}" for c in ckpts)
            out.append(f"pdcast eval --config {cfg('pdcast')} --set data.root={w(self.trees[tree]['dir'])} "
                       f"{' '.join(self.eval_sets(tree))} --out eval/{tree}/{when} {ck}")
        return out

    def commands_pretrained(self):
        """Stage 0's commands, relative to the work folder (the last one writes the files)."""
        w = self.rel
        out = []
        for m, _, _ in PRETRAIN:
            out.append(f"pdcast train --config {w(self.config(m))} --run-dir {w(self.ckpt(m, 0).parent)} --resume auto "
                       f"--set data.root={w(self.trees['pretrain']['dir'])} --set train.steps={self.pre_steps[m]}")
        ck = [w(self.ckpt(m, self.pre_steps[m])) for m, _, _ in PRETRAIN]
        tool = w(self.root / "tools" / "pretrained_files.py")
        out.append(f"python {tool} --swin {ck[0]} --codeps {ck[1]} --out {w(self.pretrained)} "
                   f"--decoders-from {self.a.decoders_from}")
        return out

    # ---- plots ----------------------------------------------------------------------------
    def plot_horizons(self, rows, order, hs, path, title):
        plt = pyplot()
        x = [int(h[2:]) for h in hs]
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
        for ax, key, label in [(axes[0], "pdcq", "PDC-Q (%)"), (axes[1], "pq", "PQ (%)")]:
            for name in order:
                style = "--" if name in ("Oracle", LAST_SEEN) else "-"
                ax.plot(x, [rows[name][h][key] for h in hs], style, marker="o", label=name)
            ax.set_xlabel("horizon Δ (frames)")
            ax.set_ylabel(label)
            ax.set_xticks(x)
            ax.grid(alpha=0.3)
        axes[1].legend(fontsize=8)
        fig.suptitle(title, fontsize=10)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)

    def plot_losses(self, path):
        plt = pyplot()
        keys = ["loss", "loss_photo", "loss_sem", "loss_center", "loss_offset", "loss_smooth"]
        fig, axes = plt.subplots(2, 3, figsize=(12, 6))
        for m, name in MODELS:
            recs = []
            p = self.work / "runs" / m / "metrics.jsonl"
            if p.is_file():
                recs = [json.loads(x) for x in p.read_text().splitlines() if x.strip()]
            for ax, k in zip(axes.flat, keys):
                pts = [(r["step"], r[k]) for r in recs if r.get(k) is not None]
                if pts:
                    s, v = zip(*pts)
                    ax.plot(s, smooth(v), label=name)
        for ax, k in zip(axes.flat, keys):
            ax.set_title(k + " (summed over horizons)", fontsize=9)
            ax.set_xlabel("step")
            ax.grid(alpha=0.3)
        axes[0][0].legend(fontsize=8)
        fig.suptitle("training losses (unweighted terms; moving mean over 10 steps)", fontsize=10)
        fig.tight_layout()
        fig.savefig(path, dpi=100)
        plt.close(fig)


def scored(metrics_json, ckpts, listed=None):
    """Whether an eval's metrics.json exists, scored exactly `ckpts` (in that order), is newer
    than each of them and, where `listed` is given, read a split list of that many entries."""
    if not (metrics_json.is_file()
            and all(c.is_file() and metrics_json.stat().st_mtime > c.stat().st_mtime for c in ckpts)):
        return False
    j = metrics(metrics_json)
    if j is None or (listed is not None and sum(e.get("listed", 0) for e in j.get("entries", [])) != listed):
        return False
    return [c.resolve() for c in checkpoints_of(j)] == [Path(c).resolve() for c in ckpts]


def metrics(metrics_json):
    """An eval's metrics.json, parsed; None when it is missing or cut off (score again)."""
    try:
        return json.loads(metrics_json.read_text())
    except (OSError, ValueError):
        return None


def checkpoints_of(j):
    """The checkpoints a parsed metrics.json scored, PDCast's first."""
    return [Path(c) for c in [j.get("checkpoint")] + [r.get("checkpoint") for r in j.get("rows", [])] if c]


def final_name(seed):
    """The eval folder of a seed's fine-tuned models: `final` (seed 0, every model), `final-seedN`."""
    return "final" if seed == 0 else f"final-seed{seed}"


def mean_tree(trees):
    """The element-wise mean of equally shaped nested dicts of numbers (eval horizon reports);
    a null (a class group with no segment) is left out, all-null stays null."""
    first = trees[0]
    if isinstance(first, dict):
        return {k: mean_tree([t[k] for t in trees]) for k in first if all(k in t for t in trees)}
    nums = [v for v in trees if isinstance(v, (int, float)) and not isinstance(v, bool)]
    if nums:
        return sum(nums) / len(nums)
    return first


def machine():
    """This machine in words: CPU model, logical cores, OS and kernel (the report and the
    protocol study's tables name it)."""
    cpu = "unknown CPU"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} logical cores, {platform.system()} {platform.release()}"


def num(v):
    return "–" if v is None else f"{v:.2f}"


@functools.lru_cache(maxsize=None)
def bench_config(path):
    """A config file as parsed YAML, read once per run (the report asks it several things)."""
    return yaml.safe_load(Path(path).read_text()) or {}


def horizons(model):
    """`data.horizons` of configs/bench/MODEL.yaml: the Δ it trains on."""
    path = Path(__file__).resolve().parent.parent / "configs" / "bench" / f"{model}.yaml"
    h = (bench_config(path).get("data") or {}).get("horizons")
    if not h:
        die(f"{path}: no data.horizons")
    return h


def optimiser(path):
    """The optimiser and schedule of a bench config, in words: `Adam 3e-4, cosine decay to 0`."""
    y = bench_config(path)
    o, s = y.get("optim") or {}, y.get("schedule") or {}
    lr = f"{float(o.get('lr', 1e-4)):.0e}".replace("e-0", "e-")
    kind = s.get("kind", "constant")
    if kind != "constant":
        kind = f"{kind} decay to {s.get('min_lr', 0):g} over the steps"
        if s.get("warmup_steps"):
            kind += f" after {s['warmup_steps']} warm-up steps"
    return f"{str(o.get('kind', 'adam')).capitalize()} {lr}, {kind}"


def loss_section(path):
    """The `loss:` block of a bench config as dotted `key: value` pairs, in the file's order."""
    def scalar(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, list):
            return "[" + ", ".join(scalar(x) for x in v) + "]"
        return str(v)

    def pairs(d, prefix):
        for k, v in d.items():
            if isinstance(v, dict):
                yield from pairs(v, f"{prefix}{k}.")
            else:
                yield f"{prefix}{k}: {scalar(v)}"
    return ", ".join(pairs(bench_config(path).get("loss") or {}, ""))


def table_head(head):
    """Markdown header and separator of a table whose first column is text, the others numbers."""
    return ["| " + " | ".join(head) + " |", "|---" + "|---:" * (len(head) - 1) + "|"]


def smooth(v, n=10):
    out, acc = [], []
    for x in v:
        acc.append(x)
        if len(acc) > n:
            acc.pop(0)
        out.append(sum(acc) / len(acc))
    return out


def pyplot():
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        die("matplotlib is missing: run `make setup` (or pip install matplotlib into the venv)")
    return plt


def git(root, *args):
    try:
        return subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def parser():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scale", default=os.environ.get("BENCH_SCALE", "1"),
                   help="multiplies the training steps, pretraining included (BENCH_SCALE; default 1 = the "
                        "100-minute CPU run)")
    p.add_argument("--steps-base", type=int, default=250, help="fine-tuning steps at scale 1")
    p.add_argument("--sequences", type=int, default=10)
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--seed", type=int, default=11, help="benchmark tree seed (the second tree: +1)")
    p.add_argument("--work", default="checkpoints/benchmark", help="trees, runs, evals, timings")
    p.add_argument("--results", default="docs/results.md", help="page the report is written into")
    p.add_argument("--bin", default="target/release/pdcast")
    p.add_argument("--decoders-from", choices=["swin", "codeps"], default="swin",
                   help="stage-0 model behind the decoder and PoseNet files (default swin, the simpler "
                        "reading; codeps = the paper's, with a new adapter)")
    p.add_argument("--limit", type=int, default=0, help="evaluate at most N anchors per tree (0 = all)")
    p.add_argument("--seeds", default=os.environ.get("BENCH_SEEDS", "3"),
                   help="training seeds of PDCast and the Oracle, 0..N-1 (BENCH_SEEDS; default 3)")
    p.add_argument("--baseline-seeds", default=os.environ.get("BENCH_BASELINE_SEEDS") or None,
                   help="training seeds of CoDEPS(+) and [Depth + PS](+), 0..N-1, at most --seeds "
                        "(BENCH_BASELINE_SEEDS; default 2, or --seeds if that is 1)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="extra config override for every train and eval (e.g. device=cpu)")
    p.add_argument("--tiny", action="store_true",
                   help="a few steps on tiny trees: the pipeline check of `make test`")
    return p


def whole(text):
    """`text` as a whole number; 0 (refused by every caller) when it is none."""
    try:
        return int(text)
    except ValueError:
        return 0


def checked(a):
    """The parsed arguments, validated, with --tiny applied."""
    scale = a.scale
    try:
        a.scale = float(a.scale)
    except ValueError:
        a.scale = math.nan
    if not (a.scale > 0 and math.isfinite(a.scale)):
        die(f"BENCH_SCALE {scale}: must be a positive number")
    seeds, a.seeds = a.seeds, whole(a.seeds)
    if a.seeds < 1:
        die(f"BENCH_SEEDS {seeds}: must be a whole number, at least 1")
    bseeds = min(2, a.seeds) if a.baseline_seeds is None else a.baseline_seeds
    a.baseline_seeds = whole(bseeds)
    if not 1 <= a.baseline_seeds <= a.seeds:
        die(f"BENCH_BASELINE_SEEDS {bseeds}: must be a whole number from 1 to BENCH_SEEDS ({a.seeds})")
    if a.tiny:  # 14 frames: frames t−3..t+8 per sample (k = 4, Δ ≤ 5, sources ±3) leave 3 anchors
        a.steps_base, a.scale, a.sequences, a.frames = 2, 1.0, 2, 14
    return a


def main():
    b = Bench(checked(parser().parse_args()))
    b.gen_data()
    b.pretrain()
    b.train()
    b.evaluate()
    b.report()


if __name__ == "__main__":
    main()
