#!/usr/bin/env python3
"""`make gpu-check` (tools/gpu_check.sh runs this): one pass over everything pdcast does on a GPU,
each part timed and under its own hard time limit, one Markdown table (docs/benchmarks.md,
"gpu-check"). Runs a built `pdcast` binary (PDCAST_BIN) and the Python with torch it was given;
needs neither cargo nor the build's venv.

    GPU_CHECK_DEVICE=cuda|cpu python3 tools/gpu_check.py [--out out/gpu-check] [--write-reference]

`cpu` is the dry run of `make test`: the same parts at a tiny size, the CUDA runs being the CPU
runs themselves (run once, read twice), gloo for NCCL. `--write-reference` writes the stored CPU
reference, tools/gpu_check_reference.json, and nothing else.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import gpu_check_common as common  # noqa: E402  sizes, runs, the reference
import gpu_check_parts as parts  # noqa: E402  the parts, one function each

REFERENCE = os.path.join(HERE, "gpu_check_reference.json")
# seconds each part may take at most (sum 470 s: the 8-minute budget with room for the start)
LIMITS = {"doctor": 20, "data": 45, "correctness": 90, "bf16": 60, "speed": 150, "export": 45,
          "nccl": 60}


class Runner:
    """Runs pdcast and Python under the current part's deadline; samples the peak memory of the
    process (GPU: nvidia-smi's used_memory of its pid; CPU: its peak RSS from wait4)."""

    def __init__(self, args, out):
        self.bin = os.environ.get("PDCAST_BIN", "target/release/pdcast")
        self.python = os.environ.get("PDCAST_PYTHON", sys.executable)
        self.gpu = args.device == "cuda"
        self.out = out
        self.deadline = None
        self.log = open(os.path.join(out, "commands.log"), "w")

    def run(self, argv, env=None, timeout=None):
        """(exit code, stdout + stderr, peak MiB); exit code None when the limit killed it."""
        left = self.deadline - time.monotonic() if self.deadline else 600
        limit = min(timeout or left, left)
        if limit <= 1:
            return None, "no time left in this part", 0.0
        self.log.write(" ".join(argv) + "\n")
        self.log.flush()
        full_env = dict(os.environ, **(env or {}))
        p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=full_env,
                             preexec_fn=os.setsid)  # its own process group, killed whole
        text, peak, t0, last_smi, cpu = [], 0.0, time.monotonic(), 0.0, float("nan")
        os.set_blocking(p.stdout.fileno(), False)
        while True:
            chunk = p.stdout.read()
            if chunk:
                text.append(chunk)
            pid, status, ru = os.wait4(p.pid, os.WNOHANG)
            if pid:
                code = os.waitstatus_to_exitcode(status)
                cpu = ru.ru_utime + ru.ru_stime
                if not self.gpu:
                    peak = ru.ru_maxrss / 1024.0
                break
            if time.monotonic() - t0 > limit:
                os.killpg(p.pid, signal.SIGKILL)
                os.wait4(p.pid, 0)
                code = None
                break
            if self.gpu and time.monotonic() - last_smi > 0.5:
                peak, last_smi = max(peak, gpu_mem(p.pid)), time.monotonic()
            time.sleep(0.05)
        rest = p.stdout.read()
        if rest:
            text.append(rest)
        out = b"".join(text).decode(errors="replace")
        self.log.write(out[-4000:] + f"\n[exit {code}, {time.monotonic() - t0:.1f} s, CPU {cpu:.1f} s]\n")
        return code, out, peak

    def pdcast(self, *argv, **kw):
        return self.run([self.bin, *argv], **kw)


def gpu_mem(pid):
    """MiB that nvidia-smi lists for `pid` (0 when it lists none yet)."""
    try:
        o = subprocess.run(["nvidia-smi", "--query-compute-apps=pid,used_memory",
                            "--format=csv,noheader,nounits"], capture_output=True, text=True,
                           timeout=5).stdout
    except (OSError, subprocess.TimeoutExpired):
        return 0.0
    for line in o.splitlines():
        f = [x.strip() for x in line.split(",")]
        if len(f) == 2 and f[0] == str(pid) and f[1].isdigit():
            return float(f[1])
    return 0.0


def table(rows):
    head = "| part | check | result | measured | bound | s |\n|---|---|---|---|---|---:|\n"
    def secs(r):
        return "" if r["s"] is None else f"{r['s']:.1f}"

    return head + "".join(f"| {r['part']} | {r['check']} | {r['result']} | {r['measured']} | "
                          f"{r['bound']} | {secs(r)} |\n" for r in rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="out/gpu-check")
    ap.add_argument("--write-reference", action="store_true")
    a = ap.parse_args()
    a.device = os.environ.get("GPU_CHECK_DEVICE", "cuda")
    if a.device not in ("cuda", "cpu"):
        print(f"error: GPU_CHECK_DEVICE={a.device}: cuda or cpu", file=sys.stderr)
        return 2
    os.makedirs(a.out, exist_ok=True)
    r = Runner(a, a.out)
    sizes = common.sizes(a.device)
    if a.write_reference:
        r.deadline = time.monotonic() + 1800
        # the smoke size the GPU run compares against, and the dry run's tiny one
        want = {"tiny": sizes["tiny"], "smoke": common.sizes("cuda")["smoke"]}
        ref = {name: common.reference_runs(r, s, a.out) for name, s in want.items()}
        with open(REFERENCE + ".tmp", "w") as f:
            json.dump(ref, f, indent=1)
        os.replace(REFERENCE + ".tmp", REFERENCE)
        print(json.dumps(ref, indent=1))
        return 0
    with open(REFERENCE) as f:
        reference = json.load(f)
    ctx = common.Context(r, a.device, sizes, reference, a.out)
    rows, raw, t_all = [], {}, time.monotonic()
    for name, fn in parts.PARTS:
        t0 = time.monotonic()
        r.deadline = t0 + LIMITS[name]
        got = []
        try:
            fn(ctx, got)
        except common.Stop as e:  # the part could not go on (a command failed or timed out)
            got.append(common.row(str(e.check), "FAIL", e.measured, ""))
        dt = time.monotonic() - t0
        for g in got:
            g.update(part=name, s=g.get("s"))
        rows += got
        raw[name] = {"seconds": dt, "limit_s": LIMITS[name], "rows": got}
        print(f"gpu-check: {name}: {dt:.1f} s", file=sys.stderr)
        # after every part, so that an outer time limit still leaves the parts done so far
        raw["runs"], raw["total_s"] = ctx.raw, time.monotonic() - t_all
        md = write(a, ctx, rows, raw)
    print(md)
    return 1 if any(x["result"] == "FAIL" for x in rows) else 0


def write(a, ctx, rows, raw):
    """table.md and results.json under --out (each through a temporary name); the table text."""
    times = ", ".join(f"{n} {raw[n]['seconds']:.0f} s" for n, _ in parts.PARTS if n in raw)
    md = (f"gpu-check on {ctx.device_name} ({a.device}), {raw['total_s']:.0f} s in all ({times})\n\n"
          + table(rows))
    for fname, text in (("table.md", md), ("results.json", json.dumps(raw, indent=1))):
        with open(os.path.join(a.out, fname + ".tmp"), "w") as f:
            f.write(text)
        os.replace(os.path.join(a.out, fname + ".tmp"), os.path.join(a.out, fname))
    return md

if __name__ == "__main__":
    sys.exit(main())
