#!/usr/bin/env python3
"""`make soak`: a long `pdcast train` with its resident memory, open file descriptors and thread
count sampled every N optimiser steps, and a SIGTERM + `--resume auto` in the middle
(docs/benchmarks.md, "Soak").

Resumable: run it again after an interruption and it continues the run in OUT/run (the samples
are appended). OUT/samples.tsv holds one line per sample; OUT/summary.md (and OUT/soak_rss.png
when matplotlib is present) the curve and the growth of each process after its first 200 steps.
"""
import argparse
import fcntl
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

HEADER = "step\tpid\twall_s\trss_mb\thwm_mb\tfds\tthreads\n"
WARMUP = 200  # steps of a process before its memory is taken as the reference
BOUND = 0.02  # growth allowed after the warm-up


def proc_sample(pid):
    """(rss MB, peak rss MB, open fds, threads) of a live process, from /proc."""
    fields = {}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            k, _, v = line.partition(":")
            fields[k] = v.split()
    fds = len(os.listdir(f"/proc/{pid}/fd"))
    return (int(fields["VmRSS"][0]) / 1024, int(fields["VmHWM"][0]) / 1024, fds,
            int(fields["Threads"][0]))


def logged_steps(metrics, offset):
    """The steps of the complete lines of metrics.jsonl after byte `offset`, and the new offset."""
    try:
        with open(metrics, "rb") as f:
            f.seek(offset)
            data = f.read()
    except FileNotFoundError:
        return [], offset
    end = data.rfind(b"\n") + 1
    steps = [json.loads(l)["step"] for l in data[:end].splitlines() if l.strip()]
    return steps, offset + end


def read_samples(path):
    rows = []
    if path.exists():
        for line in path.read_text().splitlines()[1:]:
            s, pid, wall, rss, hwm, fds, thr = line.split("\t")
            rows.append((int(s), int(pid), float(wall), float(rss), float(hwm), int(fds), int(thr)))
    return rows


def segments(rows):
    """Samples grouped by process, in order: {pid: [rows]}."""
    seg = {}
    for r in rows:
        seg.setdefault(r[1], []).append(r)
    return seg


def growth(seg_rows):
    """(reference step, reference MB, max MB after it, growth) of one process: the reference is
    its first sample at least WARMUP steps after its first; None when it has not got that far."""
    start = seg_rows[0][0]
    after = [r for r in seg_rows if r[0] >= start + WARMUP]
    if not after:
        return None
    ref = after[0]
    top = max(r[3] for r in after)
    return ref[0], ref[3], top, top / ref[3] - 1


def summarize(out, steps):
    rows = read_samples(out / "samples.tsv")
    lines = [f"# Soak: {len(rows)} samples, last step {rows[-1][0] if rows else 0} of {steps}", ""]
    lines += ["| process | steps | reference (step, RSS MB) | max RSS after (MB) | growth | bound | fds | threads |",
              "|---|---|---|---:|---:|---|---|---|"]
    ok = None  # None: no process got past its warm-up, the bound is not evaluated
    for pid, seg in segments(rows).items():
        g = growth(seg)
        fds = f"{min(r[5] for r in seg)}–{max(r[5] for r in seg)}"
        thr = f"{min(r[6] for r in seg)}–{max(r[6] for r in seg)}"
        span = f"{seg[0][0]}–{seg[-1][0]}"
        if g is None:
            lines.append(f"| {pid} | {span} | (under {WARMUP} steps) | – | – | – | {fds} | {thr} |")
            continue
        within = g[3] <= BOUND
        ok = within and ok is not False
        lines.append(f"| {pid} | {span} | {g[0]}, {g[1]:.1f} | {g[2]:.1f} | {100 * g[3]:+.2f} % | "
                     f"{'within' if within else 'OVER'} {100 * BOUND:.0f} % | {fds} | {thr} |")
    lines += ["", "| step | RSS MB | peak RSS MB | fds | threads |", "|---:|---:|---:|---:|---:|"]
    by_step = {r[0]: r for r in rows}  # the latest process's sample of a step
    for s in sorted(by_step):
        if s % 100 == 0 or s == max(by_step):
            r = by_step[s]
            lines.append(f"| {s} | {r[3]:.1f} | {r[4]:.1f} | {r[5]} | {r[6]} |")
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    plot(out, rows)
    return ok


def plot(out, rows):
    if not rows:
        return
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    fig, ax = plt.subplots(figsize=(7, 3))
    for pid, seg in segments(rows).items():
        ax.plot([r[0] for r in seg], [r[3] for r in seg], marker=".", label=f"pid {pid}")
    ax.set_xlabel("optimiser step")
    ax.set_ylabel("resident memory (MB)")
    ax.legend(loc="lower right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "soak_rss.png.tmp", format="png", dpi=100)
    os.replace(out / "soak_rss.png.tmp", out / "soak_rss.png")


def train_once(a, out, run, samples, sigterm_at):
    """One `pdcast train --resume auto` process, sampled; returns (exit code, signalled)."""
    cmd = [str(out / "pdcast"), "train", "--config", a.config, "--run-dir", str(run), "--resume", "auto",
           "--set", f"train.steps={a.steps}", "--set", f"train.checkpoint_every={a.checkpoint_every}"]
    for s in a.set:
        cmd += ["--set", s]
    log = open(out / "train.log", "ab")
    child = subprocess.Popen(cmd, stdout=log, stderr=log)
    forward = lambda sig, _frame: child.send_signal(sig)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, forward)
    metrics, offset, t0, sent = run / "metrics.jsonl", 0, time.time(), False
    # a resumed run appends: sample only the steps this process logs
    if metrics.exists():
        offset = metrics.stat().st_size
    last = max([r[0] for r in read_samples(samples)] + [0])
    while child.poll() is None:
        new, offset = logged_steps(metrics, offset)
        for s in new:
            if s % a.every == 0 and s > last:
                try:
                    rss, hwm, fds, thr = proc_sample(child.pid)
                except (FileNotFoundError, ProcessLookupError, KeyError):
                    break
                with open(samples, "a") as f:
                    f.write(f"{s}\t{child.pid}\t{time.time() - t0:.1f}\t{rss:.1f}\t{hwm:.1f}\t{fds}\t{thr}\n")
                last = s
            if sigterm_at and not sent and s >= sigterm_at:
                child.send_signal(signal.SIGTERM)
                sent = True
        time.sleep(0.5)
    return child.returncode, sent


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--bin", required=True, help="the pdcast binary (copied into OUT)")
    p.add_argument("--out", required=True)
    p.add_argument("--config", default="configs/smoke.yaml")
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--every", type=int, default=50, help="sample every N steps (a multiple of train.log_every)")
    p.add_argument("--checkpoint-every", type=int, default=100)
    p.add_argument("--set", action="append", default=[], help="extra --set of the training run")
    p.add_argument("--summary-only", action="store_true", help="write the summary of the samples so far")
    a = p.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    lock = open(out / ".soak.lock", "a+")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        if a.summary_only:
            return 0 if summarize(out, a.steps) is not False else 1
        print(f"error: {out}: a soak is already running there", file=sys.stderr)
        return 2
    if a.summary_only:
        return 0 if summarize(out, a.steps) is not False else 1
    shutil.copy2(a.bin, out / "pdcast.tmp")
    os.replace(out / "pdcast.tmp", out / "pdcast")
    run, samples, marker = out / "run", out / "samples.tsv", out / "sigterm.done"
    if not samples.exists():
        samples.write_text(HEADER)
    while True:
        sigterm_at = 0 if marker.exists() else a.steps // 2
        code, sent = train_once(a, out, run, samples, sigterm_at)
        if sent and code == 143:
            marker.write_text("SIGTERM sent; the run resumed with --resume auto\n")
            print(f"SIGTERM at step {a.steps // 2}: exit 143; resuming", flush=True)
            continue
        break
    ok = summarize(out, a.steps)
    verdict = {True: "within", False: "OVER", None: "not yet evaluated against"}[ok]
    print(f"train exit {code}; summary {out / 'summary.md'}; memory {verdict} the bound", flush=True)
    return 0 if code == 0 and ok else 1


if __name__ == "__main__":
    sys.exit(main())
