#!/usr/bin/env python3
"""PyTorch reference fixtures for the Bottleneck ResNet (tests/it/resnet_bottleneck.rs).

Needs PyTorch, torchvision and safetensors on the machine that runs it:

    pip install torch torchvision safetensors      # PyPI; the CUDA build also runs on CPU

It is run by hand, NOT in CI: its outputs under tests/fixtures/resnet/ are committed, so the
Rust test needs no PyTorch. Re-running it with the same seed and torch version reproduces the
files (up to torch's own kernel changes).

The networks are mmdet `ResNet` (style "pytorch": the stride on the 3x3 conv2 of a Bottleneck,
no deep stem, no avg-down) assembled from torchvision's own `Bottleneck` blocks
(`scripts/torch_ref/resnet.py`, also used by the BEVHeight reference), so the state
dict keys are exactly torchvision's `resnet50` / `resnet101` names (checked below against
`torchvision.models.resnet50()` / `resnet101()` minus `fc`), which are also mmdet's. The widths
are reduced (`base_channels`) so the files stay small. Every conv weight is random, and every
BatchNorm has random affine parameters and running statistics calibrated on a random batch and
then perturbed, in eval mode, so each stage's output is O(1) and depends on every tensor.

The reference forward runs in float64 on the float32-rounded weights and input, so the stored
outputs carry no float32 summation error of their own.

Output per fixture NAME (all little-endian safetensors):
  NAME.weights.safetensors  the state dict (float32; num_batches_tracked int64)
  NAME.outputs.safetensors  `input` and `stem` (after ReLU and the max-pool, if any),
                            `layer1`..`layer4` (float32)
and manifest.json with each fixture's ResNetConfig in the crate's serde field names.
"""

import argparse
import json
import os
import sys

import torch
import torch.nn as nn
import torchvision
from safetensors.torch import save_file

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from torch_ref.resnet import MMDetResNet  # noqa: E402  (the same builder as the BEVHeight ref)


def check_key_names():
    """Our builder at full width has exactly torchvision's resnet50/101 keys and shapes."""
    for depth, ctor in [(50, torchvision.models.resnet50), (101, torchvision.models.resnet101)]:
        ours = {k: tuple(v.shape) for k, v in MMDetResNet(depth, 64).state_dict().items()}
        ref = {k: tuple(v.shape) for k, v in ctor(weights=None).state_dict().items()
               if not k.startswith("fc.")}
        if ours != ref:
            only = sorted(set(ours) ^ set(ref))[:10]
            shapes = [k for k in ours if k in ref and ours[k] != ref[k]][:10]
            sys.exit(f"resnet{depth}: key mismatch vs torchvision: {only} shapes {shapes}")


@torch.no_grad()
def randomise(model, in_channels, gen, calib_hw):
    """Random convs, BN affine random, BN running stats calibrated then perturbed."""
    for m in model.modules():
        if isinstance(m, nn.Conv2d):
            fan_in = m.weight[0].numel()
            m.weight.copy_(torch.randn(m.weight.shape, generator=gen) * (2.0 / fan_in) ** 0.5)
        elif isinstance(m, nn.BatchNorm2d):
            m.weight.copy_(0.5 + torch.rand(m.weight.shape, generator=gen))
            m.bias.copy_(0.2 * torch.randn(m.bias.shape, generator=gen))
            m.momentum = 1.0  # one train-mode pass sets running stats = batch stats
    model.train()
    model(torch.randn(4, in_channels, *calib_hw, generator=gen))
    for m in model.modules():
        if isinstance(m, nn.BatchNorm2d):
            std = m.running_var.sqrt()
            m.running_mean.add_(0.1 * std * torch.randn(std.shape, generator=gen))
            m.running_var.mul_(0.7 + 0.6 * torch.rand(std.shape, generator=gen))
            m.momentum = 0.1
            m.num_batches_tracked.fill_(1000)
    model.eval()


FIXTURES = [
    # name, ResNetConfig (crate field names), input [c, h, w]
    ("r50_w8", dict(depth=50, in_channels=3, stem_channels=None, base_channels=8, num_stages=4,
                    strides=[1, 2, 2, 2], dilations=[1, 1, 1, 1], out_indices=[0, 1, 2, 3],
                    maxpool=True), [3, 64, 96]),
    ("r101_w4", dict(depth=101, in_channels=3, stem_channels=None, base_channels=4,
                     num_stages=4, strides=[1, 2, 2, 2], dilations=[1, 1, 1, 1],
                     out_indices=[0, 1, 2, 3], maxpool=True), [3, 64, 96]),
    # Every other knob at once (width 2 keeps the files small): 5 input channels, stem width ≠
    # base, no max-pool,
    # output stride 4·2 = 8 with dilations 2 and 4 in the last two stages (DeepLab style).
    ("r50_w2_dilated", dict(depth=50, in_channels=5, stem_channels=6, base_channels=2,
                            num_stages=4, strides=[1, 2, 1, 1], dilations=[1, 1, 2, 4],
                            out_indices=[0, 1, 2, 3], maxpool=False), [5, 32, 48]),
]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "tests",
                                                  "fixtures", "resnet"))
    ap.add_argument("--seed", type=int, default=20261214)
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    check_key_names()
    manifest = {
        "generator": "scripts/make_resnet_fixtures.py",
        "torch": torch.__version__,
        "torchvision": torchvision.__version__,
        "seed": args.seed,
        "reference": "float64 forward of the float32 weights and input, stored as float32",
        "fixtures": [],
    }
    for k, (name, cfg, chw) in enumerate(FIXTURES):
        gen = torch.Generator().manual_seed(args.seed + k)
        model = MMDetResNet(cfg["depth"], cfg["base_channels"], cfg["in_channels"],
                            cfg["stem_channels"], cfg["strides"], cfg["dilations"],
                            cfg["num_stages"], cfg["maxpool"])
        randomise(model, cfg["in_channels"], gen, chw[1:])
        x = torch.randn(1, *chw, generator=gen)
        state = {k: v.contiguous() for k, v in model.state_dict().items()}
        with torch.no_grad():
            outs = model.double().stages(x.double())
        tensors = {"input": x.float().contiguous()}
        tensors.update({k: v.float().contiguous() for k, v in outs.items()})
        wpath = f"{name}.weights.safetensors"
        opath = f"{name}.outputs.safetensors"
        save_file(state, os.path.join(args.out, wpath))
        save_file(tensors, os.path.join(args.out, opath))
        stats = {k: [list(v.shape), float(v.abs().max())] for k, v in tensors.items()}
        manifest["fixtures"].append({"name": name, "config": cfg, "weights": wpath,
                                     "outputs": opath, "output_stats": stats})
        size = sum(os.path.getsize(os.path.join(args.out, p)) for p in (wpath, opath))
        print(f"{name}: {len(state)} keys, {size / 1e6:.2f} MB, "
              + ", ".join(f"{k} {s[0]} max {s[1]:.2f}" for k, s in stats.items()))
    with open(os.path.join(args.out, "manifest.json"), "w") as f:
        json.dump(manifest, f, indent=1)
        f.write("\n")


if __name__ == "__main__":
    main()
