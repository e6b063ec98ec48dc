"""What the parts of `make gpu-check` share (tools/gpu_check_parts.py): the sizes, running
`pdcast train` into a run folder, reading its metrics, the stored CPU reference's runs."""
from __future__ import annotations

import json
import math
import os
import subprocess

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# every training run: no pictures, no progress bar, a checkpoint only at the end
COMMON = ["train.image_every=0", "train.log_every=1", "train.checkpoint_every=1000",
          "train.progress=false", "data.workers=2"]
# the correctness runs: nothing drawn from the device's own generator (stochastic depth,
# auto-masking noise); Adam's eps at 1e-3 so that a gradient that is zero up to rounding does
# not move its weight by ±lr with a sign the rounding picks (tests/distributed.rs); lr 1e-5 so
# that steps 2-3 check the update without its rounding being amplified (at the smoke config's
# 3e-4 two thread counts part by 5e-3 in the third gradient norm, through train-mode BatchNorm)
EXACT = ["model.encoder.drop_path_rate=0", "loss.photometric.automask=false", "optim.eps=1e-3",
         "optim.lr=1e-5"]
STEPS = 3  # correctness steps
FACTOR = 10.0  # tolerance = FACTOR × the larger measured floor
EXPORT_BOUND = 1e-3  # tests/smoke_train.rs: TorchScript fuses and reorders the same fp32 ops
EVAL_BOUND = 0.1  # percentage points: rounding flips a few pixels; a wrong device moves whole segments


class Stop(Exception):
    def __init__(self, check, measured):
        super().__init__(check)
        self.check, self.measured = check, measured


def row(check, result, measured, bound, s=None):
    r = {"check": check, "result": result, "measured": measured, "bound": bound}
    if s is not None:
        r["s"] = s
    return r


def sizes(device):
    """The trees and configs: the smoke config and the paper's 192×704 on a GPU; one tiny tree
    for every size in the CPU dry run (`tiny` is also the stored reference's second entry)."""
    tiny = {"name": "tiny", "tree": ["--sequences", "1", "--frames", "24", "--height", "32",
                                     "--width", "96", "--seed", "1"],
            "config": "configs/smoke.yaml", "ref": "tiny", "batch": 1, "probe": [2],
            "sets": ["data.resize=[32,96]", "data.past_frames=2", "data.horizons=[0,1]",
                     "data.batch_size=1", "data.workers=1", "threads=1",
                     # narrow decoder inputs: 22 M parameters instead of 39 M, for time
                     "model.decoder_channels=[16,16,16,16,16]"],
            "precisions": ["bf16"],
            "speed_steps": 3, "peer_steps": 1, "peer_warmup": 0, "bf16_steps": 4, "eval_limit": 2}
    if device == "cpu":
        return {"smoke": tiny, "paper": tiny, "tiny": tiny}
    smoke = {"name": "smoke", "tree": ["--sequences", "2", "--frames", "40", "--height", "64",
                                       "--width", "192", "--seed", "1"],
             "config": "configs/smoke.yaml", "ref": "smoke", "batch": 2, "sets": [],
             "precisions": ["fp32", "bf16"],
             "speed_steps": 10, "peer_steps": 5, "peer_warmup": 1, "bf16_steps": 20, "eval_limit": 4}
    paper = {"name": "paper", "tree": ["--sequences", "1", "--frames", "20", "--height", "192",
                                       "--width", "704", "--seed", "3"],
             "config": "configs/pdcast_kitti360.yaml", "batch": 1, "probe": [8, 4, 2],
             "sets": ["model.init=[]", "data.workers=4"], "speed_steps": 6, "peer_steps": 4,
             "precisions": ["fp32", "bf16"],
             "peer_warmup": 1}
    return {"smoke": smoke, "paper": paper, "tiny": tiny}


class Context:
    def __init__(self, runner, device, sizes_, reference, out):
        self.r, self.dev, self.sizes, self.ref, self.out = runner, device, sizes_, reference, out
        self.raw, self.device_name, self.init, self.trained = {}, device, None, None

    def run_dir(self, name):
        return os.path.join(self.out, "runs", name)


def tree(out, size):
    return os.path.join(out, "data", size["name"])


MEMO = {}  # (tree, sets, extra) -> (run dir, peak): a run asked for again is not made again


def train(r, out, size, name, sets, extra=(), keep=True):
    """`pdcast train` of `size` into runs/NAME (cleared first); its metrics.jsonl rows. Without
    `keep` its checkpoint (hundreds of MB with the Adam moments) is removed. The same command
    asked for again (the dry run's CPU "device" runs are the CPU runs) reads the first one's."""
    if not r.gpu:  # cuDNN's flags do nothing on the CPU
        sets = [x for x in sets if not x.startswith("cudnn.")]
    key = (tree(out, size), tuple(sets), tuple(extra))
    if key in MEMO:
        d, peak = MEMO[key]
        return metrics(d), peak, ""
    d = os.path.join(out, "runs", name)
    subprocess.run(["rm", "-rf", d], check=True)
    allsets = [f"data.root={tree(out, size)}", *COMMON, *size["sets"], *sets]
    argv = ["train", "--config", os.path.join(REPO, size["config"]), "--run-dir", d, *extra]
    for s in allsets:
        argv += ["--set", s]
    code, text, peak = r.pdcast(*argv)
    if code != 0:
        raise Stop(f"train {name}", f"exit {code}: {last_error(text)}")
    if keep:
        MEMO[key] = (d, peak)
    else:
        drop_checkpoints(d)
    return metrics(d), peak, text


def drop_checkpoints(d):
    for f in os.listdir(d):
        if f.startswith("step-") and f.endswith(".safetensors"):
            os.remove(os.path.join(d, f))


def metrics(d):
    p = os.path.join(d, "metrics.jsonl")
    if not os.path.isfile(p):
        return []
    with open(p) as f:
        return [json.loads(line) for line in f if line.strip()]


def last_error(text):
    lines = [x for x in text.splitlines() if x.startswith("error:")]
    return (lines[-1] if lines else text.strip()[-300:]).replace("|", "/")


def ckpt(d, step):
    return os.path.join(d, f"step-{step:08d}.safetensors")


def values(rows):
    return [[m["loss"], m["grad_norm"]] for m in rows]


def rel(a, b):
    """Largest relative difference between two [[loss, grad_norm], ...] lists."""
    if len(a) != len(b) or not a:
        return math.inf
    return max(abs(x - y) / max(abs(y), 1e-12) for p, q in zip(a, b) for x, y in zip(p, q))


def exact_runs(r, out, size, init, tag, sets_a, sets_b):
    """Two 3-step runs from `init` with different sets: (values a, values b)."""
    res = []
    for suffix, sets in (("a", sets_a), ("b", sets_b)):
        rows, _, _ = train(r, out, size, f"{tag}-{suffix}", [*EXACT, f"train.steps={STEPS}", *sets],
                           ["--resume", init], keep=False)
        res.append(values(rows))
    return res


def make_init(r, out, size, tag="init"):
    train(r, out, size, tag, [*EXACT, "device=cpu"], ["--stop-at-step", "0"])
    return ckpt(os.path.join(out, "runs", tag), 0)


def gen_data(r, out, size):
    """The synthetic tree of `size`, written anew (gen-data refuses a non-empty folder)."""
    subprocess.run(["rm", "-rf", tree(out, size)], check=True)
    code, text, _ = r.pdcast("gen-data", "kitti360", "--out", tree(out, size), *size["tree"])
    if code != 0:
        raise Stop(f"gen-data {size['name']}", f"exit {code}: {last_error(text)}")


def reference_runs(r, size, out):
    """The stored CPU reference: 3 steps at 1 thread, and the floor of 2 threads against it."""
    gen_data(r, out, size)
    init = make_init(r, out, size, f"ref-{size['name']}-init")
    one, two = exact_runs(r, out, size, init, f"ref-{size['name']}", ["device=cpu", "threads=1"],
                          ["device=cpu", "threads=2"])
    return {"steps": one, "floor_threads": rel(two, one),
            "made_by": "bash tools/gpu_check.sh --write-reference (GPU_CHECK_DEVICE=cpu)"}
