#!/usr/bin/env python3
"""Reference tensors for tests/parity_heads.rs: the decoders, written here in PyTorch from the
upstream module definitions listed below (names and shapes: docs/decoders.md), independently of
the Rust code and not copied from upstream:

  Monodepth2 ``DepthDecoder`` (nianticlabs/monodepth2 @ b676244 ``networks/depth_decoder.py``),
  CoDEPS ``DepthHead`` / ``SemanticHead`` / ``InstanceHead`` / ``PoseHead``
  (robot-learning-freiburg/CoDEPS @ 555c306 ``models/*.py``), Monodepth2 ``PoseDecoder`` +
  ``transformation_from_parameters`` and a full PoseNet (torchvision ResNet-18 with a 6-channel
  conv1 + ``PoseDecoder``, Monodepth2 ``trainer.predict_poses`` order and inversion).

    python tools/reference/heads.py --out DIR [--seed 0]

For each NAME in depth_md2, depth_codeps, semantic, instance, pose_decoder, posenet:
  NAME_weights.safetensors  the module's state dict (num_batches_tracked dropped), BN affine and
                            running statistics randomised
  NAME_io.safetensors       inputs and outputs (eval mode; the BN heads also in train mode)
Encoder features are random tensors with the ResNet channels (R101 [64,256,512,1024,2048] for
CoDEPS heads, R18 [64,64,128,256,512] for Monodepth2's) at strides 2..32 of a 64x96 image.
"""
from __future__ import annotations

import argparse
import os

import torch
import torch.nn as nn
import torch.nn.functional as F
import torchvision
from safetensors.torch import save_file

DEC = [16, 32, 64, 128, 256]
R18 = [64, 64, 128, 256, 512]
R101 = [64, 256, 512, 1024, 2048]


# ---------------------------------------------------------------------------------------------
# Monodepth2 depth decoder: ModuleList positions decoder.0..13
# ---------------------------------------------------------------------------------------------

class Conv3x3(nn.Module):
    """ReflectionPad2d(1) + Conv2d(3x3, no padding): keys conv.weight / conv.bias."""

    def __init__(self, cin, cout):
        super().__init__()
        self.pad = nn.ReflectionPad2d(1)
        self.conv = nn.Conv2d(cin, cout, 3)

    def forward(self, x):
        return self.conv(self.pad(x))


class ConvBlock(nn.Module):
    def __init__(self, cin, cout):
        super().__init__()
        self.conv = Conv3x3(cin, cout)
        self.nonlin = nn.ELU(inplace=True)

    def forward(self, x):
        return self.nonlin(self.conv(x))


class MD2DepthDecoder(nn.Module):
    def __init__(self, enc):
        super().__init__()
        mods = []
        self.pos = {}
        for i in range(4, -1, -1):
            cin0 = enc[-1] if i == 4 else DEC[i + 1]
            self.pos[(i, 0)] = len(mods)
            mods.append(ConvBlock(cin0, DEC[i]))
            cin1 = DEC[i] + (enc[i - 1] if i > 0 else 0)
            self.pos[(i, 1)] = len(mods)
            mods.append(ConvBlock(cin1, DEC[i]))
        for s in range(4):
            self.pos[("disp", s)] = len(mods)
            mods.append(Conv3x3(DEC[s], 1))
        self.decoder = nn.ModuleList(mods)

    def forward(self, feats):
        x = feats[-1]
        disps = {}
        for i in range(4, -1, -1):
            x = self.decoder[self.pos[(i, 0)]](x)
            x = F.interpolate(x, scale_factor=2, mode="nearest")
            if i > 0:
                x = torch.cat([x, feats[i - 1]], 1)
            x = self.decoder[self.pos[(i, 1)]](x)
            if i < 4:
                disps[i] = torch.sigmoid(self.decoder[self.pos[("disp", i)]](x))
        return [disps[s] for s in range(4)]


# ---------------------------------------------------------------------------------------------
# CoDEPS heads
# ---------------------------------------------------------------------------------------------

class CodepsTrunk(nn.Module):
    """upconvs_0 / upconvs_1: Sequential(Conv2d 3x3 zero pad, ELU) indexed by level."""

    def __init__(self, enc):
        super().__init__()
        self.upconvs_0 = nn.ModuleList(
            nn.Sequential(nn.Conv2d(enc[-1] if i == 4 else DEC[i + 1], DEC[i], 3, padding=1), nn.ELU())
            for i in range(5))
        self.upconvs_1 = nn.ModuleList(
            nn.Sequential(nn.Conv2d(DEC[i] + (enc[i - 1] if i > 0 else 0), DEC[i], 3, padding=1), nn.ELU())
            for i in range(5))

    def forward(self, feats):
        x = feats[-1]
        outs = {}
        for i in range(4, -1, -1):
            x = F.interpolate(self.upconvs_0[i](x), scale_factor=2, mode="nearest")
            if i > 0:
                x = torch.cat([x, feats[i - 1]], 1)
            x = self.upconvs_1[i](x)
            outs[i] = x
        return outs


class CodepsDepthHead(CodepsTrunk):
    def __init__(self, enc):
        super().__init__(enc)
        self.dispconvs = nn.ModuleList(
            nn.Sequential(nn.ReflectionPad2d(1), nn.Conv2d(DEC[s], 1, 3)) for s in range(4))

    def forward(self, feats):
        outs = super().forward(feats)
        return [torch.sigmoid(self.dispconvs[s](outs[s])) for s in range(4)]


class CodepsSemanticHead(CodepsTrunk):
    def __init__(self, enc, num_classes):
        super().__init__(enc)
        self.semconv_guda = nn.Conv2d(sum(DEC[:4]), num_classes, 3, padding=1)

    def forward(self, feats):
        outs = super().forward(feats)
        size = outs[0].shape[-2:]
        x = torch.cat([F.interpolate(outs[i], size=size, mode="bilinear", align_corners=False)
                       for i in (3, 2, 1, 0)], 1)
        return self.semconv_guda(x)  # logits (CoDEPS applies a softmax after this)


def separable(cin, cout):
    return nn.Sequential(
        nn.Conv2d(cin, cin, 5, padding=2, groups=cin, bias=False), nn.BatchNorm2d(cin), nn.ReLU(),
        nn.Conv2d(cin, cout, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU())


class InstanceDecoderNet(nn.Module):
    def __init__(self, enc):
        super().__init__()
        self.conv = nn.Sequential(nn.Conv2d(enc[4], 256, 1, bias=False))
        proj, outs, c = [64, 32, 16], [256, 128, 128], 256
        for i in range(3):
            setattr(self, f"project_{i}", nn.Sequential(
                nn.Conv2d(enc[3 - i], proj[i], 1, bias=False), nn.BatchNorm2d(proj[i]), nn.ReLU()))
            setattr(self, f"fuse_{i}", separable(c + proj[i], outs[i]))
            c = outs[i]

    def forward(self, feats):
        x = self.conv(feats[4])
        for i in range(3):
            skip = getattr(self, f"project_{i}")(feats[3 - i])
            x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=True)
            x = getattr(self, f"fuse_{i}")(torch.cat([x, skip], 1))
        return x


class Wrap(nn.Module):
    """A module whose only child is ``net`` (CoDEPS ``decoder.net``, ``center_head.net``)."""

    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, x):
        return self.net(x)


class SubHeadNet(nn.Module):
    def __init__(self, cout):
        super().__init__()
        self.depth_conv = separable(128, 32)
        self.conv = nn.Conv2d(32, cout, 1)

    def forward(self, x):
        up = lambda t: F.interpolate(t, scale_factor=2, mode="bilinear", align_corners=True)  # noqa: E731
        return self.conv(up(self.depth_conv(up(x))))


class CodepsInstanceHead(nn.Module):
    def __init__(self, enc, thing_mask):
        super().__init__()
        self.decoder = Wrap(InstanceDecoderNet(enc))
        self.center_head = Wrap(SubHeadNet(1))
        self.offset_head = Wrap(SubHeadNet(2))
        if thing_mask:
            self.thing_mask_head = nn.Sequential(Wrap(SubHeadNet(2)))  # CoDEPS adds a Softmax at 1

    def forward(self, feats):
        x = self.decoder(feats)
        out = [self.center_head(x), self.offset_head(x)]
        if hasattr(self, "thing_mask_head"):
            out.append(self.thing_mask_head(x))
        return out


# ---------------------------------------------------------------------------------------------
# pose
# ---------------------------------------------------------------------------------------------

class PoseDecoder(nn.Module):
    """net.0 squeeze 1x1, net.1/net.2 3x3 pad 1, net.3 1x1 -> 6 * frames."""

    def __init__(self, c_enc, n_feat=1, frames=2):
        super().__init__()
        self.frames = frames
        self.net = nn.ModuleList([nn.Conv2d(c_enc, 256, 1), nn.Conv2d(256 * n_feat, 256, 3, padding=1),
                                  nn.Conv2d(256, 256, 3, padding=1), nn.Conv2d(256, 6 * frames, 1)])

    def forward(self, last_feats):
        x = torch.cat([F.relu(self.net[0](f)) for f in last_feats], 1)
        x = F.relu(self.net[1](x))
        x = F.relu(self.net[2](x))
        x = self.net[3](x).mean(3).mean(2)
        x = 0.01 * x.view(-1, self.frames, 1, 6)
        return x[..., :3], x[..., 3:]


def rot_from_axisangle(v):
    """Rodrigues, v [B,1,3] -> [B,4,4] (Monodepth2 ``layers.rot_from_axisangle``)."""
    angle = torch.norm(v, 2, 2, True)
    axis = v / (angle + 1e-7)
    ca, sa = torch.cos(angle), torch.sin(angle)
    c = 1 - ca
    x, y, z = axis[..., 0:1], axis[..., 1:2], axis[..., 2:3]
    r = torch.zeros(v.shape[0], 4, 4)
    r[:, 0, 0:1] = (x * x * c + ca)[:, 0]
    r[:, 0, 1:2] = (x * y * c - z * sa)[:, 0]
    r[:, 0, 2:3] = (z * x * c + y * sa)[:, 0]
    r[:, 1, 0:1] = (x * y * c + z * sa)[:, 0]
    r[:, 1, 1:2] = (y * y * c + ca)[:, 0]
    r[:, 1, 2:3] = (y * z * c - x * sa)[:, 0]
    r[:, 2, 0:1] = (z * x * c - y * sa)[:, 0]
    r[:, 2, 1:2] = (y * z * c + x * sa)[:, 0]
    r[:, 2, 2:3] = (z * z * c + ca)[:, 0]
    r[:, 3, 3] = 1
    return r


def translation_matrix(t):
    m = torch.eye(4).repeat(t.shape[0], 1, 1)
    m[:, :3, 3] = t.reshape(-1, 3)
    return m


def transformation_from_parameters(aa, t, invert):
    r = rot_from_axisangle(aa)
    if invert:
        return r.transpose(1, 2) @ translation_matrix(-t)
    return translation_matrix(t) @ r


class PoseNet(nn.Module):
    def __init__(self):
        super().__init__()
        enc = torchvision.models.resnet18(weights=None)
        enc.conv1 = nn.Conv2d(6, 64, 7, stride=2, padding=3, bias=False)
        del enc.fc
        self.encoder = enc
        self.decoder = PoseDecoder(512)

    def last_feature(self, x):
        e = self.encoder
        x = e.maxpool(e.relu(e.bn1(e.conv1(x))))
        return e.layer4(e.layer3(e.layer2(e.layer1(x))))

    def predict(self, target, source, source_is_past):
        pair = torch.cat([source, target] if source_is_past else [target, source], 1)
        aa, t = self.decoder([self.last_feature(pair)])
        return transformation_from_parameters(aa[:, 0], t[:, 0], source_is_past)


# ---------------------------------------------------------------------------------------------
# fixtures
# ---------------------------------------------------------------------------------------------

def randomise(model, g):
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, nn.BatchNorm2d):
                c = m.num_features
                m.weight.copy_(torch.rand(c, generator=g) + 0.5)
                m.bias.copy_(torch.randn(c, generator=g) * 0.1)
                m.running_mean.copy_(torch.randn(c, generator=g) * 0.1)
                m.running_var.copy_(torch.rand(c, generator=g) + 0.5)


def weights(model):
    return {k: v.detach().clone().contiguous() for k, v in model.state_dict().items()
            if not k.endswith("num_batches_tracked")}


def feats(enc, g, b=2, h=64, w=96):
    return [torch.randn(b, c, -(-h // 2 ** (i + 1)), -(-w // 2 ** (i + 1)), generator=g)
            for i, c in enumerate(enc)]


def save(out, name, model, io, meta):
    save_file(weights(model), os.path.join(out, f"{name}_weights.safetensors"), meta)
    save_file({k: v.detach().contiguous() for k, v in io.items()},
              os.path.join(out, f"{name}_io.safetensors"), meta)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    torch.set_num_threads(2)
    meta = {"torch": torch.__version__, "seed": str(a.seed)}
    torch.manual_seed(a.seed)
    g = torch.Generator().manual_seed(a.seed + 1)
    counts = {}

    with torch.no_grad():
        for name, model, enc in (("depth_md2", MD2DepthDecoder(R18), R18),
                                 ("depth_codeps", CodepsDepthHead(R101), R101)):
            f = feats(enc, g)
            io = {f"f{i}": t for i, t in enumerate(f)}
            io.update({f"disp{s}": d for s, d in enumerate(model(f))})
            save(a.out, name, model, io, meta)
            counts[name] = sum(p.numel() for p in model.parameters())

        sem = CodepsSemanticHead(R101, 14)
        f = feats(R101, g)
        io = {f"f{i}": t for i, t in enumerate(f)}
        io["semantic"] = sem(f)
        save(a.out, "semantic", sem, io, meta)
        counts["semantic"] = sum(p.numel() for p in sem.parameters())

        inst = CodepsInstanceHead(R101, thing_mask=True)
        randomise(inst, g)
        f = feats(R101, g)
        io = {f"f{i}": t for i, t in enumerate(f)}
        inst.eval()
        io["eval_center"], io["eval_offset"], io["eval_thing_mask"] = inst(f)
        w_inst = weights(inst)  # before train mode updates the running statistics
        inst.train()
        io["train_center"], io["train_offset"], io["train_thing_mask"] = inst(f)
        io["after_train.decoder.net.fuse_0.1.running_mean"] = inst.decoder.net.fuse_0[1].running_mean
        save_file(w_inst, os.path.join(a.out, "instance_weights.safetensors"), meta)
        save_file({k: v.contiguous() for k, v in io.items()},
                  os.path.join(a.out, "instance_io.safetensors"), meta)
        counts["instance(thing mask)"] = sum(p.numel() for p in inst.parameters())

        pd = PoseDecoder(512)
        last = torch.randn(2, 512, 2, 3, generator=g) * 3
        aa, t = pd([last])
        aa_big = torch.randn(2, 1, 3, generator=g)  # larger angles than the 0.01-scaled output
        t_big = torch.randn(2, 1, 3, generator=g)
        io = {"last": last, "axisangle": aa, "translation": t, "aa_big": aa_big, "t_big": t_big,
              "m_big": transformation_from_parameters(aa_big, t_big, False),
              "m_big_inv": transformation_from_parameters(aa_big, t_big, True),
              "rot_big": rot_from_axisangle(aa_big), "trans_big": translation_matrix(t_big)}
        save(a.out, "pose_decoder", pd, io, meta)
        counts["pose_decoder"] = sum(p.numel() for p in pd.parameters())

        pn = PoseNet()
        randomise(pn, g)
        with torch.no_grad():  # larger decoder weights so that the poses are not ~0
            for p in pn.decoder.parameters():
                p.mul_(5)
        pn.eval()
        tgt = torch.randn(2, 3, 64, 96, generator=g)
        src = torch.randn(2, 3, 64, 96, generator=g)
        io = {"target": tgt, "source": src, "past": pn.predict(tgt, src, True),
              "future": pn.predict(tgt, src, False)}
        save(a.out, "posenet", pn, io, meta)
        counts["posenet"] = sum(p.numel() for p in pn.parameters())
    print("parameter counts:", counts)


if __name__ == "__main__":
    main()
