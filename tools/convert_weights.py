#!/usr/bin/env python3
"""Convert PyTorch checkpoints to safetensors files with pdcast's variable names.

    python tools/convert_weights.py swin --input swin_tiny_patch4_window7_224.pth --output swin_t.safetensors

Subcommands are registered in CONVERTERS (name -> Converter); each one turns a flat state dict
into pdcast's names and reports what it renamed, dropped and could not find. Shared here: loading
(``torch.load(weights_only=True)``, or a ``.safetensors`` input), unwrapping (``model`` /
``state_dict``, ``module.`` prefixes), the report, and the atomic safetensors write.

swin: the official microsoft/Swin-Transformer @ f82860bf ``.pth`` (``{"model": ...}``, OFF layout:
``layers.{i}.downsample`` at the end of stage i, ``head.weight``, persistent
``relative_position_index`` / ``attn_mask`` buffers) and timm >= 0.9 state dicts
(``layers.{i+1}.downsample`` at the start of stage i+1, ``head.fc.*``; ``features_only`` models
use ``layers_N``), with the rename rules of timm ``checkpoint_filter_fn``
(``timm/models/swin_transformer.py``) in reverse. Written names follow OFF, which is pdcast's
layout.

resnet: a torchvision ResNet state dict (pytorch/vision ``torchvision/models/resnet.py``), or a
Monodepth2 / CoDEPS ``ResnetEncoder`` one (``encoder.`` prefix stripped); drops ``fc.*`` and
``num_batches_tracked``; ``--num-input-images 2`` adapts conv1 for PoseNet as Monodepth2 does
(``cat([w] * 2, 1) / 2``); ``--prefix`` prepends a name prefix (docs/decoders.md).

codeps: a CoDEPS checkpoint (robot-learning-freiburg/CoDEPS @ 555c306 ``io_utils/io_utils.py``
``save_checkpoint``: a dict with ``config`` and ``state_dict`` = {module: state dict}):
``backbone_po_depth`` -> ``encoder.*`` (CoDEPS(+)), ``backbone_pose_sflow`` / ``pose_head`` ->
``pose.encoder.*`` / ``pose.decoder.*``, ``depth_head`` / ``semantic_head`` / ``instance_head``
unchanged; ``--only decoders`` writes the decoders alone (PDCast's and [Depth + PS](+)'s init).

Errors print ``error: ...`` on stderr and exit with code 2; nothing is written then.
"""
from __future__ import annotations

import argparse
import os
import re
import sys
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Tuple


class ConvertError(Exception):
    """Bad input: reported as ``error: ...`` with exit code 2."""


@dataclass
class Conversion:
    """The result of one converter: tensors to write and what happened to every input key."""

    tensors: Dict[str, "torch.Tensor"] = field(default_factory=dict)
    renamed: List[Tuple[str, str]] = field(default_factory=list)
    dropped: List[Tuple[str, str]] = field(default_factory=list)  # (key, reason)
    missing: List[Tuple[str, str]] = field(default_factory=list)  # (pdcast name, what happens)
    notes: List[str] = field(default_factory=list)
    metadata: Dict[str, str] = field(default_factory=dict)


@dataclass
class Converter:
    help: str
    convert: Callable[[Dict[str, "torch.Tensor"], argparse.Namespace], Conversion]
    add_args: Optional[Callable[[argparse.ArgumentParser], None]] = None
    # reads the input file (path, trust_pickle) -> (flat tensor dict, notes); default load_checkpoint
    load: Optional[Callable[[str, bool], Tuple[Dict[str, "torch.Tensor"], List[str]]]] = None


# ---------------------------------------------------------------------------------------------
# loading
# ---------------------------------------------------------------------------------------------

def load_checkpoint(path: str, trust_pickle: bool) -> Tuple[Dict[str, "torch.Tensor"], List[str]]:
    """Returns (flat tensor dict, notes). Accepts .safetensors and torch.save files."""
    import torch

    if not os.path.isfile(path):
        raise ConvertError(f"{path}: no such file")
    notes: List[str] = []
    if path.endswith(".safetensors"):
        from safetensors.torch import load_file

        try:
            return load_file(path), notes
        except Exception as e:  # noqa: BLE001 - any parse failure is bad input
            raise ConvertError(f"{path}: not a valid safetensors file: {e}") from e
    try:
        obj = torch.load(path, map_location="cpu", weights_only=not trust_pickle)
    except Exception as e:  # noqa: BLE001
        hint = "" if trust_pickle else (
            " (if it is a trusted pickle with non-tensor objects, pass --trust-pickle)")
        raise ConvertError(f"{path}: cannot be read by torch.load: {str(e).splitlines()[0]}{hint}") from e
    if not isinstance(obj, dict):
        raise ConvertError(f"{path}: expected a dict (state dict or {{'model': ...}}), got {type(obj).__name__}")
    for wrapper in ("model", "state_dict"):
        if isinstance(obj.get(wrapper), dict):
            others = sorted(k for k in obj if k != wrapper)
            notes.append(f"weights taken from the '{wrapper}' entry"
                         + (f"; ignored top-level entries: {', '.join(others)}" if others else ""))
            obj = obj[wrapper]
            break
    tensors = {}
    skipped = []
    for k, v in obj.items():
        if isinstance(v, torch.Tensor):
            tensors[str(k)] = v
        else:
            skipped.append(str(k))
    if skipped:
        notes.append(f"ignored {len(skipped)} non-tensor entries: {', '.join(skipped[:8])}"
                     + (" ..." if len(skipped) > 8 else ""))
    if not tensors:
        raise ConvertError(f"{path}: contains no tensors")
    return tensors, notes


def strip_prefixes(sd: Dict[str, "torch.Tensor"], conv: "Conversion") -> Dict[str, "torch.Tensor"]:
    """Strips ``module.`` (DataParallel) when every key has it, and keeps only the ``backbone.``
    part of a segmentation checkpoint (mmseg), dropping its heads."""
    if sd and all(k.startswith("module.") for k in sd):
        conv.notes.append("stripped prefix 'module.' from every key")
        sd = {k[len("module."):]: v for k, v in sd.items()}
    if any(k.startswith("backbone.") for k in sd):
        conv.notes.append("kept the 'backbone.' entries, prefix stripped")
        for k in sd:
            if not k.startswith("backbone."):
                conv.dropped.append((k, "not part of the backbone"))
        sd = {k[len("backbone."):]: v for k, v in sd.items() if k.startswith("backbone.")}
    return sd


# ---------------------------------------------------------------------------------------------
# swin
# ---------------------------------------------------------------------------------------------

SWIN_BUFFERS = ("relative_position_index", "attn_mask", "num_batches_tracked")


def swin_expected(sd: Dict[str, "torch.Tensor"]) -> Tuple[Dict[str, Tuple[int, ...]], str]:
    """pdcast (official-layout) names and shapes for the architecture found in ``sd``
    (already renamed), and a one-line description of that architecture."""
    if "patch_embed.proj.weight" not in sd:
        raise ConvertError("not a Swin checkpoint: no patch_embed.proj.weight")
    embed, in_chans, patch, _ = tuple(sd["patch_embed.proj.weight"].shape)
    blocks: Dict[int, set] = {}
    for k in sd:
        m = re.match(r"layers\.(\d+)\.blocks\.(\d+)\.", k)
        if m:
            blocks.setdefault(int(m.group(1)), set()).add(int(m.group(2)))
    if not blocks or sorted(blocks) != list(range(len(blocks))):
        raise ConvertError(f"not a Swin checkpoint: stages found {sorted(blocks)}")
    depths = [max(blocks[i]) + 1 for i in range(len(blocks))]
    heads, windows = [], []
    for i in range(len(depths)):
        t = sd.get(f"layers.{i}.blocks.0.attn.relative_position_bias_table")
        if t is None:
            raise ConvertError(f"missing layers.{i}.blocks.0.attn.relative_position_bias_table")
        heads.append(int(t.shape[1]))
        windows.append((int(round(t.shape[0] ** 0.5)) + 1) // 2)
    exp: Dict[str, Tuple[int, ...]] = {
        "patch_embed.proj.weight": (embed, in_chans, patch, patch),
        "patch_embed.proj.bias": (embed,),
    }
    if "patch_embed.norm.weight" in sd:
        exp["patch_embed.norm.weight"] = (embed,)
        exp["patch_embed.norm.bias"] = (embed,)
    for i, d in enumerate(depths):
        c = embed * 2 ** i
        fc1 = sd.get(f"layers.{i}.blocks.0.mlp.fc1.weight")
        hid = int(fc1.shape[0]) if fc1 is not None else 4 * c
        ws = windows[i]
        for j in range(d):
            b = f"layers.{i}.blocks.{j}."
            for n in ("norm1", "norm2"):
                exp[b + n + ".weight"] = (c,)
                exp[b + n + ".bias"] = (c,)
            exp[b + "attn.relative_position_bias_table"] = ((2 * ws - 1) ** 2, heads[i])
            exp[b + "attn.qkv.weight"] = (3 * c, c)
            if b + "attn.qkv.bias" in sd:
                exp[b + "attn.qkv.bias"] = (3 * c,)
            exp[b + "attn.proj.weight"] = (c, c)
            exp[b + "attn.proj.bias"] = (c,)
            exp[b + "mlp.fc1.weight"] = (hid, c)
            exp[b + "mlp.fc1.bias"] = (hid,)
            exp[b + "mlp.fc2.weight"] = (c, hid)
            exp[b + "mlp.fc2.bias"] = (c,)
        if i + 1 < len(depths):
            exp[f"layers.{i}.downsample.norm.weight"] = (4 * c,)
            exp[f"layers.{i}.downsample.norm.bias"] = (4 * c,)
            exp[f"layers.{i}.downsample.reduction.weight"] = (2 * c, 4 * c)
    arch = (f"embed_dim {embed}, depths {depths}, num_heads {heads}, window {windows[0]}, "
            f"patch {patch}, in_chans {in_chans}")
    return exp, arch


def swin_layout(sd: Dict[str, "torch.Tensor"]) -> str:
    """'official' (downsample at the end of stage i) or 'timm' (at the start of stage i+1)."""
    if "layers.0.downsample.reduction.weight" in sd:
        return "official"  # the test timm 1.0.31 checkpoint_filter_fn uses
    if any(re.match(r"layers\.\d+\.downsample\.", k) for k in sd) or "head.fc.weight" in sd:
        return "timm"
    raise ConvertError("cannot tell the Swin key layout: no layers.N.downsample keys")


def convert_swin(sd: Dict[str, "torch.Tensor"], args: argparse.Namespace) -> Conversion:
    out = Conversion()
    sd = strip_prefixes(sd, out)
    if any(k.startswith("layers_") for k in sd):  # timm features_only: layers_N -> layers.N
        sd2 = {}
        for k, v in sd.items():
            k2 = re.sub(r"^layers_(\d+)\.", r"layers.\1.", k)
            if k2 != k:
                out.renamed.append((k, k2))
            sd2[k2] = v
        sd = sd2
        out.notes.append("timm features_only names (layers_N) mapped to layers.N")
    layout = swin_layout(sd)
    out.metadata["source_layout"] = layout
    out.notes.append(f"key layout: {layout}")

    kept: Dict[str, "torch.Tensor"] = {}
    for k, v in sd.items():
        if any(k.endswith(b) or f".{b}" in k for b in SWIN_BUFFERS):
            out.dropped.append((k, "buffer, computed by pdcast"))
            continue
        if k.startswith("head."):
            out.dropped.append((k, "classifier head"))
            continue
        if k in ("norm.weight", "norm.bias"):
            out.dropped.append((k, "final classification norm (pdcast uses per-stage norm0..3)"))
            continue
        new = k
        if layout == "timm":
            m = re.match(r"layers\.(\d+)\.downsample\.(.*)$", k)
            if m:
                i = int(m.group(1))
                if i == 0:
                    raise ConvertError(f"timm layout but found {k} (stage 0 has no downsample)")
                new = f"layers.{i - 1}.downsample.{m.group(2)}"
        if new != k:
            out.renamed.append((k, new))
        kept[new] = v

    exp, arch = swin_expected(kept)
    out.notes.append(f"architecture: {arch}")
    stage_norms = {f"norm{i}.{p}" for i in range(4) for p in ("weight", "bias")}
    problems = []
    for k, v in kept.items():
        if k in exp:
            if tuple(v.shape) != exp[k]:
                problems.append(f"{k}: shape {tuple(v.shape)}, expected {exp[k]}")
        elif k not in stage_norms:
            problems.append(f"{k}: no pdcast variable of that name")
    missing = [k for k in exp if k not in kept]
    for k in missing:
        problems.append(f"{k}: missing")
    if problems:
        more = f" ... ({len(problems) - 8} more)" if len(problems) > 8 else ""
        raise ConvertError("checkpoint does not match Swin: " + "; ".join(problems[:8]) + more)
    present_norms = sorted(stage_norms & set(kept))
    num_stages = sum(1 for k in exp if k.endswith(".blocks.0.norm1.weight"))
    if present_norms:
        out.notes.append(f"per-stage output norms present and written: {', '.join(present_norms)}")
    else:
        for i in range(num_stages):
            for p, v in (("weight", 1), ("bias", 0)):
                out.missing.append((
                    f"norm{i}.{p}",
                    f"dense-mode stage norm, not written: pdcast keeps its init value {v} "
                    f"(allowed-missing prefix norm{i}., as SEG's strict=False load)"))
    order = list(exp) + present_norms
    out.tensors = {k: kept[k].detach().contiguous() for k in order}
    return out


# ---------------------------------------------------------------------------------------------
# resnet
# ---------------------------------------------------------------------------------------------

def resnet_expected(sd: Dict[str, "torch.Tensor"]) -> Tuple[Dict[str, Tuple[int, ...]], str]:
    """torchvision ResNet names and shapes (without fc and num_batches_tracked) for the
    architecture found in ``sd``: blocks per stage from the ``layer{L}.{b}.`` keys, Bottleneck
    when ``layer1.0.conv3.weight`` exists (pytorch/vision ``torchvision/models/resnet.py``)."""
    if "conv1.weight" not in sd or "layer1.0.conv1.weight" not in sd:
        raise ConvertError("not a torchvision ResNet checkpoint: no conv1.weight / layer1.0.conv1.weight")
    blocks: Dict[int, set] = {}
    for k in sd:
        m = re.match(r"layer(\d)\.(\d+)\.", k)
        if m:
            blocks.setdefault(int(m.group(1)), set()).add(int(m.group(2)))
    if sorted(blocks) != [1, 2, 3, 4]:
        raise ConvertError(f"not a torchvision ResNet checkpoint: stages found {sorted(blocks)}")
    depths = [max(blocks[i]) + 1 for i in (1, 2, 3, 4)]
    bottleneck = "layer1.0.conv3.weight" in sd
    e = 4 if bottleneck else 1
    c_in_img = int(sd["conv1.weight"].shape[1])
    exp: Dict[str, Tuple[int, ...]] = {"conv1.weight": (64, c_in_img, 7, 7)}

    def bn(name: str, c: int) -> None:
        for p in ("weight", "bias", "running_mean", "running_var"):
            exp[f"{name}.{p}"] = (c,)

    bn("bn1", 64)
    c_in = 64
    for s, (n, planes) in enumerate(zip(depths, (64, 128, 256, 512))):
        for b in range(n):
            pre = f"layer{s + 1}.{b}."
            stride = 2 if (b == 0 and s > 0) else 1
            if bottleneck:
                exp[pre + "conv1.weight"] = (planes, c_in, 1, 1)
                exp[pre + "conv2.weight"] = (planes, planes, 3, 3)
                exp[pre + "conv3.weight"] = (planes * e, planes, 1, 1)
                bn(pre + "bn1", planes)
                bn(pre + "bn2", planes)
                bn(pre + "bn3", planes * e)
            else:
                exp[pre + "conv1.weight"] = (planes, c_in, 3, 3)
                exp[pre + "conv2.weight"] = (planes, planes, 3, 3)
                bn(pre + "bn1", planes)
                bn(pre + "bn2", planes)
            if stride != 1 or c_in != planes * e:
                exp[pre + "downsample.0.weight"] = (planes * e, c_in, 1, 1)
                bn(pre + "downsample.1", planes * e)
            c_in = planes * e
    layers = sum(depths) * (3 if bottleneck else 2) + 2
    arch = (f"ResNet-{layers} ({'Bottleneck' if bottleneck else 'BasicBlock'} {depths}), "
            f"conv1 input channels {c_in_img}")
    return exp, arch


def convert_resnet(sd: Dict[str, "torch.Tensor"], args: argparse.Namespace) -> Conversion:
    """torchvision ResNet ``.pth`` (or Monodepth2/CoDEPS ``encoder.*`` state dict) -> pdcast
    names (= torchvision names, ``--prefix`` prepended), dropping ``fc.*`` and
    ``num_batches_tracked``. ``--num-input-images N`` adapts a 3-channel conv1 for PoseNet as
    Monodepth2's ``resnet_multiimage_input`` does: ``cat([w] * N, 1) / N``."""
    out = Conversion()
    sd = strip_prefixes(sd, out)
    if sd and all(k.startswith("encoder.") for k in sd):  # Monodepth2 / CoDEPS ResnetEncoder
        out.notes.append("stripped prefix 'encoder.' from every key (Monodepth2/CoDEPS ResnetEncoder)")
        sd = {k[len("encoder."):]: v for k, v in sd.items()}
    kept: Dict[str, "torch.Tensor"] = {}
    for k, v in sd.items():
        if k.endswith("num_batches_tracked"):
            out.dropped.append((k, "BatchNorm counter, not kept by tch"))
        elif k.startswith("fc."):
            out.dropped.append((k, "classifier, unused by the encoders"))
        else:
            kept[k] = v
    n_img = args.num_input_images
    if n_img < 1:
        raise ConvertError(f"--num-input-images must be >= 1, got {n_img}")
    w = kept.get("conv1.weight")
    if w is not None and n_img > 1:
        if w.shape[1] == 3:
            import torch

            kept["conv1.weight"] = torch.cat([w] * n_img, 1) / n_img
            out.notes.append(f"conv1.weight {tuple(w.shape)} -> {tuple(kept['conv1.weight'].shape)}: "
                             f"repeated {n_img}x on input channels and divided by {n_img} (Monodepth2)")
        elif w.shape[1] != 3 * n_img:
            raise ConvertError(f"conv1.weight has {w.shape[1]} input channels: cannot serve "
                               f"{n_img} images (needs 3 or {3 * n_img})")
    exp, arch = resnet_expected(kept)
    out.notes.append(f"architecture: {arch}")
    problems = [f"{k}: shape {tuple(v.shape)}, expected {exp[k]}"
                for k, v in kept.items() if k in exp and tuple(v.shape) != exp[k]]
    problems += [f"{k}: no pdcast variable of that name" for k in kept if k not in exp]
    problems += [f"{k}: missing" for k in exp if k not in kept]
    if problems:
        more = f" ... ({len(problems) - 8} more)" if len(problems) > 8 else ""
        raise ConvertError("checkpoint does not match a torchvision ResNet: "
                           + "; ".join(problems[:8]) + more)
    prefix = args.prefix
    if prefix and not prefix.endswith("."):
        prefix += "."
    for k in exp:
        if prefix:
            out.renamed.append((k, prefix + k))
    out.tensors = {prefix + k: kept[k].detach().float().contiguous() for k in exp}
    out.metadata["architecture"] = arch
    return out


def resnet_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--prefix", default="",
                   help="prepended to every name, e.g. 'encoder.' (Monodepth2/CoDEPS layout)")
    p.add_argument("--num-input-images", type=int, default=1,
                   help="frames concatenated on channels (2 for PoseNet): adapts a 3-channel conv1")


# ---------------------------------------------------------------------------------------------
# codeps
# ---------------------------------------------------------------------------------------------

# CoDEPS modules (CodepsNet attributes = checkpoint keys, robot-learning-freiburg/CoDEPS @ 555c306
# codeps/online_adap.py ``CodepsNet``, io_utils/io_utils.py) -> (prefix
# stripped from the module's keys, pdcast prefix, --only group). pdcast names: CoDEPS(+)
# (src/model/codeps_plus.rs) builds ResNet-101 at `encoder.` (torchvision names) and the decoders
# under CoDEPS's own names; PoseNet (src/model/pose.rs) is `pose.encoder.` + `pose.decoder.net.`.
CODEPS_MODULES: Dict[str, Tuple[str, str, str]] = {
    "backbone_po_depth": ("encoder.", "encoder.", "backbone"),
    "backbone_pose_sflow": ("encoder.", "pose.encoder.", "pose"),
    "pose_head": ("", "pose.decoder.", "pose"),
    "depth_head": ("", "depth_head.", "depth_head"),
    "semantic_head": ("", "semantic_head.", "semantic_head"),
    "instance_head": ("", "instance_head.", "instance_head"),
}
CODEPS_GROUPS = ("backbone", "pose", "depth_head", "semantic_head", "instance_head")
CODEPS_ALIASES = {"all": CODEPS_GROUPS, "decoders": ("depth_head", "semantic_head", "instance_head")}
CODEPS_R101 = (64, 256, 512, 1024, 2048)  # num_ch_enc of ResNet-101 (CoDEPS models/resnet_encoder.py)
CODEPS_DEC = (16, 32, 64, 128, 256)  # num_ch_dec (CoDEPS models/depth_head.py)


class Notes(list):
    """Notes of a loader, plus metadata it wants written into the output file."""

    def __init__(self):
        super().__init__()
        self.metadata: Dict[str, str] = {}


def load_codeps(path: str, trust_pickle: bool) -> Tuple[Dict[str, "torch.Tensor"], List[str]]:
    """A CoDEPS checkpoint as ``save_checkpoint`` writes it (io_utils.py: ``{"config", "state_dict":
    {module: state dict | None, extras...}, "training_meta"}``), or a flat tensor file whose keys
    already start with the module names -> flat ``{module}.{key}`` dict and notes."""
    import torch

    if not os.path.isfile(path):
        raise ConvertError(f"{path}: no such file")
    if path.endswith(".safetensors"):
        return load_checkpoint(path, trust_pickle)
    try:
        obj = torch.load(path, map_location="cpu", weights_only=not trust_pickle)
    except Exception as e:  # noqa: BLE001 - any unpickling failure is bad input
        hint = "" if trust_pickle else (
            " (CoDEPS checkpoints hold optimizer / numpy RNG state: if the file is trusted, "
            "pass --trust-pickle)")
        raise ConvertError(f"{path}: cannot be read by torch.load: {str(e).splitlines()[0]}{hint}") from e
    if not isinstance(obj, dict):
        raise ConvertError(f"{path}: expected a CoDEPS checkpoint dict, got {type(obj).__name__}")
    notes = Notes()
    if isinstance(obj.get("config"), str):
        notes.append(f"CoDEPS config present ({len(obj['config'].splitlines())} lines of YAML), "
                     "kept as metadata `codeps_config`")
        notes.metadata["codeps_config"] = obj["config"]
    meta = obj.get("training_meta")
    if isinstance(meta, dict):
        notes.append("training_meta: " + ", ".join(f"{k}={v}" for k, v in sorted(meta.items())))
    sd = obj.get("state_dict", obj)
    if not isinstance(sd, dict):
        raise ConvertError(f"{path}: 'state_dict' is a {type(sd).__name__}, expected a dict of modules")
    flat: Dict[str, "torch.Tensor"] = {}
    ignored = []
    for name, v in sd.items():
        if isinstance(v, torch.Tensor) and "." in str(name):
            flat[str(name)] = v  # already flat: module.key
        elif str(name) in CODEPS_MODULES and isinstance(v, dict):
            for k, t in v.items():
                if not isinstance(t, torch.Tensor):
                    raise ConvertError(f"{path}: state_dict['{name}']['{k}'] is a {type(t).__name__}, not a tensor")
                flat[f"{name}.{k}"] = t
        elif v is None:
            notes.append(f"module '{name}' is None (not built by that config)")
        else:
            ignored.append(str(name))
    if ignored:
        notes.append(f"ignored {len(ignored)} non-module entries of state_dict: {', '.join(sorted(ignored)[:10])}"
                     + (" ..." if len(ignored) > 10 else ""))
    if not flat:
        raise ConvertError(f"{path}: no CoDEPS module state dicts (expected state_dict entries "
                           f"{', '.join(CODEPS_MODULES)})")
    return flat, notes


def codeps_trunk_expected(enc) -> Dict[str, Tuple[int, ...]]:
    """``upconvs_{0,1}.{i}.0.{weight,bias}`` of DepthHead / SemanticHead (CoDEPS models/*_head.py)."""
    exp: Dict[str, Tuple[int, ...]] = {}
    for i in range(4, -1, -1):
        c0 = enc[4] if i == 4 else CODEPS_DEC[i + 1]
        c1 = CODEPS_DEC[i] + (enc[i - 1] if i > 0 else 0)
        for j, cin in ((0, c0), (1, c1)):
            exp[f"upconvs_{j}.{i}.0.weight"] = (CODEPS_DEC[i], cin, 3, 3)
            exp[f"upconvs_{j}.{i}.0.bias"] = (CODEPS_DEC[i],)
    return exp


def codeps_bn(exp: Dict[str, Tuple[int, ...]], name: str, c: int) -> None:
    for p in ("weight", "bias", "running_mean", "running_var"):
        exp[f"{name}.{p}"] = (c,)


def codeps_separable(exp: Dict[str, Tuple[int, ...]], name: str, cin: int, cout: int) -> None:
    """depthwise 5x5 (0) + BN (1) + ReLU + pointwise 1x1 (3) + BN (4) + ReLU, no biases."""
    exp[f"{name}.0.weight"] = (cin, 1, 5, 5)
    codeps_bn(exp, f"{name}.1", cin)
    exp[f"{name}.3.weight"] = (cout, cin, 1, 1)
    codeps_bn(exp, f"{name}.4", cout)


def codeps_instance_expected(enc, thing_mask: bool) -> Dict[str, Tuple[int, ...]]:
    """InstanceHead keys (CoDEPS models/instance_head.py): decoder.net.*, {center,offset}_head.net.*, thing mask."""
    exp: Dict[str, Tuple[int, ...]] = {"decoder.net.conv.0.weight": (256, enc[4], 1, 1)}
    c = 256
    for i, (proj, out) in enumerate(zip((64, 32, 16), (256, 128, 128))):
        exp[f"decoder.net.project_{i}.0.weight"] = (proj, enc[3 - i], 1, 1)
        codeps_bn(exp, f"decoder.net.project_{i}.1", proj)
        codeps_separable(exp, f"decoder.net.fuse_{i}", c + proj, out)
        c = out
    heads = [("center_head.net", 1), ("offset_head.net", 2)]
    if thing_mask:
        heads.append(("thing_mask_head.0.net", 2))
    for name, n in heads:
        codeps_separable(exp, f"{name}.depth_conv", 128, 32)
        exp[f"{name}.conv.weight"] = (n, 32, 1, 1)
        exp[f"{name}.conv.bias"] = (n,)
    return exp


def codeps_expected(module: str, keys: Dict[str, "torch.Tensor"], keep_thing_mask: bool):
    """(expected names -> shapes, description) of one CoDEPS module, keys without prefix."""
    if module in ("backbone_po_depth", "backbone_pose_sflow"):
        exp, arch = resnet_expected(keys)
        want = ("ResNet-101 (Bottleneck [3, 4, 23, 3]), conv1 input channels 3"
                if module == "backbone_po_depth" else
                "ResNet-18 (BasicBlock [2, 2, 2, 2]), conv1 input channels 6")
        if arch != want:
            raise ConvertError(f"{module} is {arch}; pdcast builds {want}")
        return exp, arch
    if module == "depth_head":
        exp = codeps_trunk_expected(CODEPS_R101)
        for s in range(4):
            exp[f"dispconvs.{s}.1.weight"] = (1, CODEPS_DEC[s], 3, 3)
            exp[f"dispconvs.{s}.1.bias"] = (1,)
        return exp, "DepthHead (R101 skips, 4 disparity scales)"
    if module == "semantic_head":
        b = keys.get("semconv_guda.bias")
        if b is None:
            raise ConvertError("semantic_head has no semconv_guda.bias (pdcast builds the GUDA-fusion head, "
                               "use_guda_fusion=True)")
        n = int(b.shape[0])
        exp = codeps_trunk_expected(CODEPS_R101)
        exp["semconv_guda.weight"] = (n, sum(CODEPS_DEC[:4]), 3, 3)
        exp["semconv_guda.bias"] = (n,)
        return exp, f"SemanticHead with GUDA fusion, {n} classes (data.label_set must have {n})"
    if module == "instance_head":
        has = any(k.startswith("thing_mask_head.") for k in keys)
        exp = codeps_instance_expected(CODEPS_R101, has and keep_thing_mask)
        return exp, "InstanceHead" + (" with thing-mask head" if has and keep_thing_mask else "")
    if module == "pose_head":
        exp = {"net.0.weight": (256, 512, 1, 1), "net.0.bias": (256,),
               "net.1.weight": (256, 256, 3, 3), "net.1.bias": (256,),
               "net.2.weight": (256, 256, 3, 3), "net.2.bias": (256,),
               "net.3.weight": (12, 256, 1, 1), "net.3.bias": (12,)}
        return exp, "PoseHead (2 frames)"
    raise ConvertError(f"no pdcast counterpart for module {module}")


def codeps_groups(spec: str) -> List[str]:
    groups: List[str] = []
    for part in (p.strip() for p in spec.split(",") if p.strip()):
        names = CODEPS_ALIASES.get(part, (part,))
        for g in names:
            if g not in CODEPS_GROUPS:
                raise ConvertError(f"--only: unknown part '{part}' (known: "
                                   f"{', '.join(list(CODEPS_ALIASES) + list(CODEPS_GROUPS))})")
            if g not in groups:
                groups.append(g)
    if not groups:
        raise ConvertError("--only: empty")
    return groups


def convert_codeps(sd: Dict[str, "torch.Tensor"], args: argparse.Namespace) -> Conversion:
    """CoDEPS checkpoint -> pdcast names: ``backbone_po_depth.encoder.*`` -> ``encoder.*``,
    ``backbone_pose_sflow.encoder.*`` -> ``pose.encoder.*``, ``pose_head.net.*`` ->
    ``pose.decoder.net.*``, ``{depth,semantic,instance}_head.*`` unchanged; drops ``fc.*``,
    ``num_batches_tracked``, ``flow_head`` and (unless --keep-thing-mask) the thing-mask head.
    Every key of a selected module must be expected and every expected key present, with its shape."""
    out = Conversion()
    groups = codeps_groups(args.only)
    by_module: Dict[str, Dict[str, "torch.Tensor"]] = {}
    for k, v in sd.items():
        module, _, rest = k.partition(".")
        if module in CODEPS_MODULES:
            by_module.setdefault(module, {})[rest] = v
        elif module == "flow_head":
            out.dropped.append((k, "flow head: disabled in CoDEPS's released configuration, not in pdcast"))
        else:
            out.dropped.append((k, "not a CoDEPS network module"))
    problems: List[str] = []
    tensors: Dict[str, "torch.Tensor"] = {}
    for module, (strip, prefix, group) in CODEPS_MODULES.items():
        keys = by_module.get(module)
        if group not in groups:
            if keys:
                out.dropped.append((f"{module}.*", f"{len(keys)} tensors, not selected by --only {args.only}"))
            out.missing.append((prefix + "*", "not written (--only): keeps its pdcast initialisation"))
            continue
        if not keys:
            problems.append(f"module {module} (needed for '{group}'): not in the checkpoint")
            continue
        kept: Dict[str, "torch.Tensor"] = {}
        for k, v in keys.items():
            full = f"{module}.{k}"
            if k.endswith("num_batches_tracked"):
                out.dropped.append((full, "BatchNorm counter, not kept by tch"))
            elif not k.startswith(strip):
                problems.append(f"{full}: expected every key of {module} to start with '{strip}'")
            elif k[len(strip):].startswith("fc."):
                out.dropped.append((full, "classifier of the ResNet encoder, unused"))
            elif k.startswith("thing_mask_head.") and not args.keep_thing_mask:
                out.dropped.append((full, "thing-mask head, unused by the panoptic fusion; --keep-thing-mask keeps it"))
            else:
                kept[k[len(strip):]] = v
        try:
            exp, arch = codeps_expected(module, kept, args.keep_thing_mask)
        except ConvertError as e:
            problems.append(str(e))
            continue
        out.notes.append(f"{module}: {arch}")
        problems += [f"{module}.{strip}{k}: shape {tuple(v.shape)}, expected {exp[k]}"
                     for k, v in kept.items() if k in exp and tuple(v.shape) != exp[k]]
        problems += [f"{module}.{strip}{k}: no pdcast variable of that name" for k in kept if k not in exp]
        problems += [f"{module}.{strip}{k}: missing" for k in exp if k not in kept]
        for k in exp:
            if k in kept:
                out.renamed.append((f"{module}.{strip}{k}", prefix + k))
                tensors[prefix + k] = kept[k].detach().float().contiguous()
    if problems:
        more = f" ... ({len(problems) - 8} more)" if len(problems) > 8 else ""
        raise ConvertError("checkpoint does not match CoDEPS: " + "; ".join(problems[:8]) + more)
    if "backbone" in groups:
        out.missing.append(("forecast.*", "CoDEPS(+)'s forecasting block is not part of CoDEPS: "
                                          "load with allow_missing ['forecast.']"))
    out.tensors = tensors
    out.metadata["parts"] = ",".join(groups)
    return out


def codeps_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--only", default="all",
                   help="comma-separated parts to write: all (default), decoders (= depth_head, "
                        "semantic_head, instance_head: PDCast's init), backbone, pose, depth_head, "
                        "semantic_head, instance_head")
    p.add_argument("--keep-thing-mask", action="store_true",
                   help="keep instance_head.thing_mask_head.* (for model.panoptic_decoder.use_thing_mask)")


CONVERTERS: Dict[str, Converter] = {
    "swin": Converter(
        help="official Swin (.pth {'model': ...}) or timm Swin state dict -> pdcast swin names",
        convert=convert_swin,
    ),
    "resnet": Converter(
        help="torchvision ResNet (.pth) or Monodepth2/CoDEPS ResnetEncoder -> pdcast resnet names",
        convert=convert_resnet,
        add_args=resnet_args,
    ),
    "codeps": Converter(
        help="CoDEPS checkpoint ({'config', 'state_dict': {module: ...}}) -> pdcast CoDEPS(+) / "
             "decoder / PoseNet names",
        convert=convert_codeps,
        add_args=codeps_args,
        load=load_codeps,
    ),
}


# ---------------------------------------------------------------------------------------------
# driver
# ---------------------------------------------------------------------------------------------

def write_safetensors(tensors, path: str, metadata: Dict[str, str]) -> None:
    from safetensors.torch import save_file

    d = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(d):
        raise ConvertError(f"{path}: output directory {d} does not exist")
    tmp = os.path.join(d, f".{os.path.basename(path)}.tmp-{os.getpid()}")
    try:
        save_file(tensors, tmp, metadata=metadata)
        os.replace(tmp, path)
    except OSError as e:
        raise ConvertError(f"{path}: cannot write: {e}") from e
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def report(name: str, args, conv: Conversion, out=sys.stdout) -> None:
    print(f"convert {name}: {args.input} -> {args.output}", file=out)
    for n in conv.notes:
        print(f"  note: {n}", file=out)
    print(f"  renamed {len(conv.renamed)}:", file=out)
    for a, b in conv.renamed:
        print(f"    {a} -> {b}", file=out)
    print(f"  dropped {len(conv.dropped)}:", file=out)
    for k, why in conv.dropped:
        print(f"    {k} ({why})", file=out)
    print(f"  missing in file {len(conv.missing)}:", file=out)
    for k, what in conv.missing:
        print(f"    {k}: {what}", file=out)
    dtypes = sorted({str(t.dtype).replace('torch.', '') for t in conv.tensors.values()})
    n = sum(t.numel() for t in conv.tensors.values())
    print(f"  wrote {len(conv.tensors)} tensors ({n} values, {', '.join(dtypes)})", file=out)


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="kind", required=True, metavar="{" + ",".join(CONVERTERS) + "}")
    for name, c in CONVERTERS.items():
        p = sub.add_parser(name, help=c.help)
        p.add_argument("--input", required=True, help="checkpoint (.pth/.pt/.bin or .safetensors)")
        p.add_argument("--output", required=True, help="output .safetensors")
        p.add_argument("--trust-pickle", action="store_true",
                       help="torch.load with weights_only=False (only for trusted files)")
        if c.add_args:
            c.add_args(p)
    args = ap.parse_args(argv)
    try:
        if not args.output.endswith(".safetensors"):
            raise ConvertError(f"{args.output}: the output must end in .safetensors")
        sd, notes = (CONVERTERS[args.kind].load or load_checkpoint)(args.input, args.trust_pickle)
        try:
            conv = CONVERTERS[args.kind].convert(sd, args)
        except ConvertError as e:
            raise ConvertError(f"{args.input}: {e}") from e
        conv.notes[:0] = notes
        meta = {"pdcast_converter": args.kind, "source": os.path.basename(args.input),
                **getattr(notes, "metadata", {}), **conv.metadata}
        write_safetensors(conv.tensors, args.output, meta)
        report(args.kind, args, conv)
    except ConvertError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
