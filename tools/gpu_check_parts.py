"""The parts of `make gpu-check` (tools/gpu_check.py), one function each, in the order they run.
Each appends its table rows; a failed command raises Stop, which becomes the part's FAIL row."""
from __future__ import annotations

import array
import json
import math
import os
import socket
import statistics
import subprocess
import time

from gpu_check_common import (EVAL_BOUND, EXACT, EXPORT_BOUND, FACTOR, REPO, STEPS, COMMON, Stop,
                              ckpt, drop_checkpoints, exact_runs, gen_data, last_error, make_init,
                              metrics, rel, row, train, tree, values)


def dev_sets(ctx):
    """The device runs: CUDA, or in the dry run the CPU runs themselves."""
    return ["device=cuda"] if ctx.dev == "cuda" else ["device=cpu", "threads=1"]


def doctor(ctx, rows):
    code, text, _ = ctx.r.pdcast("doctor")
    ctx.raw["doctor"] = text
    facts = {}
    for line in text.splitlines():
        if ":" in line:
            k, v = line.split(":", 1)
            facts[k.strip()] = v.strip()
    bf16 = facts.get("CPU bf16", "?")
    if ctx.dev == "cuda":
        q = subprocess.run(["nvidia-smi", "--query-gpu=name,compute_cap,driver_version",
                            "--format=csv,noheader"], capture_output=True, text=True).stdout
        name, cap, driver = ([x.strip() for x in q.splitlines()[0].split(",")] + ["?"] * 3)[:3]
        ctx.device_name = name
        has = cap.replace(".", "", 1).isdigit() and float(cap) >= 8.0  # bf16 from Ampere on
        bf16 = f"GPU compute capability {cap} ({'bf16' if has else 'no bf16'}), driver {driver}"
    else:
        ctx.device_name = "CPU (dry run)"
    ok = code == 0 and (ctx.dev == "cpu" or facts.get("CUDA available") == "true")
    got = (f"libtorch {facts.get('libtorch version', '?')}; libtorch_cuda.so "
           f"{facts.get('libtorch_cuda.so', '?')}; CUDA {facts.get('CUDA available', '?')}, "
           f"{facts.get('CUDA devices', '?')} device(s); cuDNN {facts.get('cuDNN', '?')}; {bf16}")
    rows.append(row("pdcast doctor: device, CUDA, cuDNN, bf16", "ok" if ok else "FAIL", got, "exit 0"))


def data(ctx, rows):
    made = []
    for size in {s["name"]: s for s in ctx.sizes.values() if s["name"] != "tiny" or ctx.dev == "cpu"}.values():
        gen_data(ctx.r, ctx.out, size)
        made.append(f"{size['name']} ({size['tree'][-5]}×{size['tree'][-3]})")
    rows.append(row("synthetic trees (pdcast gen-data kitti360)", "ok", ", ".join(made), ""))


def correctness(ctx, rows):
    size = ctx.sizes["smoke"]
    r, out = ctx.r, ctx.out
    ctx.init = init = make_init(r, out, size)
    cpu_rows, _, _ = train(r, out, size, "cpu", [*EXACT, f"train.steps={STEPS}", "device=cpu",
                                                 "threads=1"], ["--resume", init])
    cpu = values(cpu_rows)
    tf = ["cudnn.tf32=false"]
    det, bench = exact_runs(r, out, size, init, "floor", [*dev_sets(ctx), "cudnn.mode=deterministic", *tf],
                            [*dev_sets(ctx), "cudnn.mode=benchmark", *tf])
    ctx.trained = ckpt(ctx.run_dir("cpu"), STEPS)
    ref = ctx.ref[size["ref"]]
    floor_dev, floor_cpu = rel(bench, det), ref["floor_threads"]
    tol = FACTOR * max(floor_dev, floor_cpu, 1e-7)
    d_dev, d_ref = rel(cpu, det), rel(cpu, ref["steps"])
    ctx.raw["correctness"] = {"cpu": cpu, "deterministic": det, "benchmark": bench,
                              "reference": ref["steps"]}
    bound = f"{FACTOR:g} × max(floors) = {tol:.1e}"
    rows += [row(f"floor: {ctx.dev} cuDNN deterministic vs benchmark, TF32 off, {STEPS} steps "
                f"(CPU floor, 2 vs 1 threads, stored: {floor_cpu:.1e})", "ok", f"{floor_dev:.1e}", "—"),
            row(f"fp32 CPU vs {ctx.dev}: losses and gradient norm, {STEPS} steps, same init and batches",
                "ok" if d_dev <= tol else "FAIL", f"{d_dev:.1e}", bound),
            row(f"CPU vs stored CPU reference ({size['ref']})", "ok" if d_ref <= tol else "FAIL",
                f"{d_ref:.1e}", bound)]
    rows.append(eval_row(ctx, size))


def flat(v, prefix=""):
    if isinstance(v, dict):
        return {k2: x for k, w in v.items() if k != "frames" for k2, x in flat(w, f"{prefix}{k}.").items()}
    return {prefix[:-1]: float(v)} if isinstance(v, (int, float)) and not isinstance(v, bool) else {}


def eval_row(ctx, size):
    scores = []
    for dev in dict.fromkeys(("cpu", ctx.dev)):  # once in the dry run
        o = ctx.run_dir(f"eval-{dev}-{len(scores)}")
        code, text, _ = ctx.r.pdcast("eval", "--config", os.path.join(REPO, size["config"]),
                                     "--checkpoint", ctx.trained, "--device", dev, "--out", o,
                                     "--limit", str(size["eval_limit"]),
                                     *sum((["--set", s] for s in [f"data.root={tree(ctx.out, size)}",
                                                                   *size["sets"]]), []))
        if code != 0:
            raise Stop(f"eval on {dev}", f"exit {code}: {last_error(text)}")
        with open(os.path.join(o, "metrics.json")) as f:
            scores.append(flat(json.load(f)))
    a, b = scores[0], scores[-1]
    keys = [k for k in a if k in b and "horizons" in k]
    worst = max(keys, key=lambda k: abs(a[k] - b[k])) if keys else None
    d = abs(a[worst] - b[worst]) if worst else math.inf
    return row(f"eval scores of one checkpoint, CPU vs {ctx.dev} ({len(keys)} numbers)",
               "ok" if d <= EVAL_BOUND else "FAIL", f"{d:.3f} pp ({worst})", f"{EVAL_BOUND} pp")


def bf16(ctx, rows):
    size = ctx.sizes["smoke"]
    init = ctx.init or make_init(ctx.r, ctx.out, size)
    n = size["bf16_steps"]
    runs = {}
    for prec in ("fp32", "bf16"):
        got, _, _ = train(ctx.r, ctx.out, size, f"sbn-{prec}",
                          [*dev_sets(ctx), f"precision={prec}", "train.sync_batchnorm=true",
                           f"train.steps={n}"], ["--resume", init], keep=prec == "bf16")
        runs[prec] = [m["loss"] for m in got]
    ctx.raw["bf16"] = runs
    lo, hi = runs["fp32"][n // 2:], runs["bf16"][n // 2:]
    finite = sum(math.isfinite(x) for x in runs["bf16"])
    band = max(runs["fp32"]) - min(runs["fp32"])  # how far fp32 itself moves over the run
    d = abs(statistics.mean(hi) - statistics.mean(lo)) if hi and lo else math.inf
    stats = sbn_buffers(ckpt(ctx.run_dir("sbn-bf16"), n))
    rows += [row(f"bf16 autocast {n} steps: finite losses", "ok" if finite == n else "FAIL",
                f"{finite}/{n}", f"{n}/{n}"),
            row(f"bf16 loss vs fp32, mean of steps {n // 2 + 1}-{n}", "ok" if d <= band else "FAIL",
                f"{d:.4f}", f"fp32's own range over the {n} steps, {band:.4f}"),
            row("SyncBatchNorm running statistics after bf16 steps: fp32 and finite",
                "ok" if stats[0] == stats[1] > 0 else "FAIL", f"{stats[0]}/{stats[1]}", "all")]


def sbn_buffers(path):
    """(fp32 and finite, all) BatchNorm running statistics in a checkpoint, read from the
    safetensors header (u64 length, JSON) and the raw little-endian data."""
    with open(path, "rb") as f:
        n = int.from_bytes(f.read(8), "little")
        header = json.loads(f.read(n))
        good = total = 0
        for k, v in header.items():
            if not k.endswith(("running_mean", "running_var")):
                continue
            total += 1
            a, b = v["data_offsets"]
            f.seek(8 + n + a)
            vals = array.array("f", f.read(b - a)) if v["dtype"] == "F32" else None
            good += vals is not None and all(map(math.isfinite, vals))
    return good, total


def speed(ctx, rows):
    paper = ctx.sizes["paper"]
    # the dry run: the probe's row alone, at bf16 (the other rows are the same commands)
    plan = [(ctx.sizes["smoke"], ctx.sizes["smoke"]["batch"]), (paper, 1)] if ctx.r.gpu else []
    for size, b in plan:
        for p in size["precisions"]:
            rows.append(speed_or_fail(ctx, size, b, p))
    first, *rest = paper["precisions"]
    for b in paper["probe"]:  # the largest power of two that fits, up to 8
        r = speed_or_fail(ctx, paper, b, first)
        if "out of memory" in r["measured"].lower():
            continue  # passed over; the next smaller batch is tried
        rows += [r, *(speed_or_fail(ctx, paper, b, p) for p in rest)]
        break


def speed_or_fail(ctx, size, b, prec):
    try:
        return speed_row(ctx, size, b, prec)
    except Stop as e:
        return row(f"speed {size['name']} batch {b} {prec}", "FAIL", e.measured, "")


def speed_row(ctx, size, b, prec):
    t0 = time.monotonic()
    name = f"speed-{size['name']}-b{b}-{prec}"
    d = ctx.run_dir(name)
    n = size["speed_steps"]
    rows, peak, _ = train(ctx.r, ctx.out, size, name,
                          [f"device={ctx.dev}",
                           f"precision={prec}", f"data.batch_size={b}", f"train.steps={n}"],
                          ["--dump-batch", os.path.join(ctx.out, "runs", name + ".batch.safetensors")])
    sps = statistics.median(m["samples_per_s"] for m in rows[1:] or rows)
    os.replace(os.path.join(ctx.out, "runs", name + ".batch.safetensors"),
               os.path.join(d, "batch.safetensors"))
    argv = [ctx.r.python, os.path.join(REPO, "tools/reference/pdcast.py"), "bench", "--dir", d,
            "--device", ctx.dev, "--steps", str(size["peer_steps"]), "--warmup", str(size["peer_warmup"]),
            *([] if ctx.r.gpu else ["--no-flops"])]
    code, text, ppeak = ctx.r.run(argv + (["--bf16"] if prec == "bf16" else []) +
                                  ([] if ctx.dev == "cuda" else ["--threads", "1"]))
    drop_checkpoints(d)
    line = next((x for x in reversed(text.splitlines()) if x.startswith("{")), None)
    ctx.raw[name] = {"pdcast_samples_per_s": sps, "pdcast_peak_mib": peak, "peer": line}
    unit = "GPU MiB (nvidia-smi)" if ctx.dev == "cuda" else "RSS MiB"
    got = f"pdcast {sps:.2f} samples/s, {peak:.0f} {unit}"
    if code != 0 or line is None:
        return row(f"speed {size['name']} batch {b} {prec}", "FAIL",
                   got + f"; peer failed: {last_error(text)}", "", time.monotonic() - t0)
    p = json.loads(line)
    alloc = p.get("max_memory_allocated")
    got += (f"; peer {p['samples_per_s']:.2f} samples/s, {ppeak:.0f} {unit}"
            + (f" (allocated {alloc / 2**20:.0f} MiB)" if alloc else "")
            + f"; pdcast/peer: speed {sps / p['samples_per_s']:.2f}×, memory "
            + (f"{peak / ppeak:.2f}×" if ppeak else "?"))
    return row(f"speed {size['name']} batch {b} {prec}", "ok", got, "", time.monotonic() - t0)


def export(ctx, rows):
    if ctx.trained is None:
        raise Stop("export TorchScript", "no checkpoint: the correctness part did not train one")
    d = ctx.run_dir("export")
    os.makedirs(d, exist_ok=True)
    model, example = os.path.join(d, "model.pt"), os.path.join(d, "example.pt")
    code, text, _ = ctx.r.pdcast("export", "--checkpoint", ctx.trained, "--format", "torchscript",
                                 "--out", model, "--example", example, "--set", f"device={ctx.dev}")
    if code != 0:
        raise Stop("export TorchScript", f"exit {code}: {last_error(text)}")
    # the dry run without TorchScript's optimising executor (its fusion passes are most of the
    # check's CPU time); on the GPU with it, as a user runs the module
    mode = "optimized" if ctx.r.gpu else "plain"
    code, text, _ = ctx.r.run([ctx.r.python, "-c", JIT_CHECK, model, example, ctx.dev, mode])
    if code != 0:
        raise Stop("torch.jit.load", f"exit {code}: {text.strip()[-300:]}")
    d_max = float(text.split()[-1])
    rows.append(row(f"TorchScript traced on {ctx.dev}, torch.jit.load there, vs the eager Rust forward",
                    "ok" if d_max <= EXPORT_BOUND else "FAIL", f"{d_max:.1e}", f"{EXPORT_BOUND:g}"))


# the module's output on the example input against the eager Rust output: the largest |Δ|
JIT_CHECK = """
import sys, torch
model, example, dev, mode = sys.argv[1:]
if mode == "plain":
    torch.set_num_threads(1)
ex = dict(torch.jit.load(example, map_location="cpu").named_parameters())
m = torch.jit.load(model, map_location=dev)
with torch.no_grad(), torch.jit.optimized_execution(mode == "optimized"):
    y = m(ex["input"].to(dev)).cpu()
print("max_abs_diff", float((y - ex["output"]).abs().max()))
"""


def nccl(ctx, rows):
    rows.append(one_rank(ctx))
    rows.append(dead_rank(ctx))


def rank_argv(ctx, name, steps, extra_sets):
    size = ctx.sizes["smoke"]
    d = ctx.run_dir(name)
    subprocess.run(["rm", "-rf", d], check=True)
    argv = [ctx.r.bin, "train", "--config", os.path.join(REPO, size["config"]), "--run-dir", d]
    for s in [f"data.root={tree(ctx.out, size)}", *COMMON, *size["sets"], f"device={ctx.dev}",
              f"train.steps={steps}", "train.sync_batchnorm=true",
              "train.distributed.timeout_s=20", *extra_sets]:
        argv += ["--set", s]
    return argv, d


def one_rank(ctx):
    argv, _ = rank_argv(ctx, "torchrun-1", 2, ["train.distributed.single_rank=true"])
    t0 = time.monotonic()
    code, text, _ = ctx.r.run([ctx.r.python, "-m", "torch.distributed.run", "--standalone",
                               "--nproc-per-node", "1", "--no-python", *argv])
    backend = next((x.split("backend")[-1].strip() for x in text.splitlines()
                    if x.startswith("process group:")), None)
    want = "nccl" if ctx.dev == "cuda" else "gloo"
    result = "ok" if code == 0 and backend == want else ("limit" if code == 0 and backend else "FAIL")
    got = (f"exit {code}, backend {backend}" + ("" if code == 0 else f": {last_error(text)}")
           + (" (this binary was built without NCCL: gloo carried the CUDA tensors)"
              if result == "limit" else ""))
    return row("torchrun --nproc-per-node 1: a one-process group, SyncBatchNorm steps", result,
               got, f"exit 0, backend {want}", time.monotonic() - t0)


def dead_rank(ctx):
    """Two ranks on one device; rank 1 is killed after rank 0's first step."""
    t0 = time.monotonic()
    argv, d0 = rank_argv(ctx, "dead-rank", 200, [])
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    procs = []
    for rank in (0, 1):
        env = dict(os.environ, RANK=str(rank), LOCAL_RANK="0", WORLD_SIZE="2",
                   LOCAL_WORLD_SIZE="2", MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
        log = open(os.path.join(ctx.out, "runs", f"dead-rank-{rank}.log"), "w+")
        procs.append((subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT), log))
    deadline = min(ctx.r.deadline, time.monotonic() + 50)
    while time.monotonic() < deadline and not metrics(d0) and all(p.poll() is None for p, _ in procs):
        time.sleep(0.1)
    killed = procs[1][0].poll() is None and bool(metrics(d0))
    procs[1][0].kill()
    try:
        code = procs[0][0].wait(timeout=max(deadline - time.monotonic(), 1))
    except subprocess.TimeoutExpired:
        procs[0][0].kill()
        code = None
    for p, log in procs:
        p.wait()
        log.seek(0)
    text = procs[0][1].read()
    err = last_error(text)
    if killed and code == 2 and "rank 1" in err:
        result = "ok"
    elif not killed and ctx.dev == "cuda":
        result = "limit"  # NCCL may refuse two ranks on one GPU: said in `measured`
    else:
        result = "FAIL"
    got = f"rank 1 {'killed after step 1' if killed else 'never reached step 1'}; rank 0 exit {code}: {err}"
    return row("a rank dies (2 processes on one device): rank 0 stops with an error naming it",
               result, got, "exit 2, `rank 1` named", time.monotonic() - t0)


PARTS = [("doctor", doctor), ("data", data), ("correctness", correctness), ("bf16", bf16),
         ("speed", speed), ("export", export), ("nccl", nccl)]
