#!/usr/bin/env python3
"""Per-stage CPU timing of the PyTorch BEVHeight reference (scripts/torch_ref/bevheight.py).

Needs PyTorch and torchvision (`pip install torch torchvision safetensors pyyaml`); run by hand,
not in CI. The counterpart of `bevheight bench model` (same presets, same `P[@HxW]` cases, same
stage split), so the two tables give the burn/torch ratio when run on the same machine:

    python3 scripts/bench_torch.py --threads 2 --iterations 5
    RAYON_NUM_THREADS=2 target/debug/bevheight bench model --iterations 5

Random weights (PyTorch default init, BN running stats 0/1), batch 1, random normal input,
eval mode, `torch.inference_mode()`. The camera is the golden's (same K and pose as the crate's
bench calibration); the image transform is the official test-time resize/crop for the case's
input size. The lift geometry (voxel index per frustum point) is computed once per case, as the
crate's lift table is built once per calibration, and is not part of the timed stages.
"""

import argparse
import os
import statistics
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from torch_ref.bevheight import (  # noqa: E402
    BEVHeight, GOLDEN, decode, golden_mats, load_preset, mlp_input_of)

DEFAULT_CASES = [
    "bevheight_golden_small",
    "bevheight_r50_dair_102_128x128@448x768",
    "bevheight_r50_dair_102_128x128",
]
STAGES = ["backbone", "neck", "height net", "lift+pool", "BEV trunk+head", "decode", "total"]


def case(spec):
    name, _, size = spec.partition("@")
    cfg = load_preset(name)
    if size:
        h, w = (int(v) for v in size.split("x"))
        cfg["input"]["height"], cfg["input"]["width"] = h, w
    return name, cfg


def official_test_ida(cfg):
    """ImageTransform::official_test of the crate: resize to cover, bottom/centre crop."""
    inp = cfg["input"]
    W0, H0, W, H = inp["source_width"], inp["source_height"], inp["width"], inp["height"]
    s = max(H / H0, W / W0)
    rw, rh = int(W0 * s), int(H0 * s)
    crop_h, crop_w = rh - H, max(rw - W, 0) // 2
    ida = torch.eye(4)
    ida[0, 0], ida[1, 1], ida[0, 3], ida[1, 3] = s, s, -crop_w, -crop_h
    return ida.view(1, 1, 4, 4)


def timed(model, cfg, img, mlp, idx, keep):
    bb, D = model.backbone, model.backbone.height_net.bins
    t = [time.perf_counter()]
    feats = bb.img_backbone(img)
    t.append(time.perf_counter())
    x = bb.img_neck(feats)
    t.append(time.perf_counter())
    x = bb.height_net(x, mlp)
    t.append(time.perf_counter())
    bev = bb.voxel_pool(x[:, :D].softmax(1), x[:, D:D + bb.output_channels], idx, keep)
    t.append(time.perf_counter())
    tasks = model.head(bev)
    t.append(time.perf_counter())
    decode(tasks, cfg["decode"])
    t.append(time.perf_counter())
    ms = [(b - a) * 1e3 for a, b in zip(t, t[1:])]
    return ms + [(t[-1] - t[0]) * 1e3]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", action="append", help="P[@HxW], repeatable (default: "
                    + ", ".join(DEFAULT_CASES) + ")")
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--golden", default=GOLDEN, help="folder with the golden mats (camera)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    (sensor2ego, intrin, _, bda, s2v, ref_h), _ = golden_mats(args.golden)
    print(f"bench torch: PyTorch {torch.__version__} CPU, {torch.get_num_threads()} threads, "
          f"batch 1, random weights")
    print(f"{args.warmup} warm-up + {args.iterations} timed runs per case; median ms\n")
    print("| case | " + " | ".join(STAGES) + " |")
    print("|---|" + "---:|" * len(STAGES))
    notes = []
    for spec in args.preset or DEFAULT_CASES:
        name, cfg = case(spec)
        with torch.inference_mode():
            model = BEVHeight(cfg).eval()
            ida = official_test_ida(cfg)
            t0 = time.perf_counter()
            geom = model.backbone.get_geometry(sensor2ego, intrin, ida, bda, s2v, ref_h)
            idx, keep = model.backbone.voxel_index(geom)
            geo_ms = (time.perf_counter() - t0) * 1e3
            mlp = mlp_input_of(intrin, ida, bda, sensor2ego)
            inp = cfg["input"]
            img = torch.randn(1, 3, inp["height"], inp["width"])
            for _ in range(args.warmup):
                timed(model, cfg, img, mlp, idx, keep)
            runs = [timed(model, cfg, img, mlp, idx, keep) for _ in range(args.iterations)]
        g = cfg["grid"]
        ny, nx = (int((a[1] - a[0]) / a[2] + 1e-6) for a in (g["y"], g["x"]))
        label = (f"{name} {inp['height']}x{inp['width']} R{cfg['img_backbone']['depth']} "
                 f"BEV {ny}x{nx}")
        med = [statistics.median(r[i] for r in runs) for i in range(len(STAGES))]
        print(f"| {label} | " + " | ".join(f"{m:.1f}" for m in med) + " |")
        notes.append(f"{label}: {int(keep.sum())} kept lift points; geometry + voxel index "
                     f"(once per calibration, untimed above) {geo_ms:.1f} ms")
    print()
    for n in notes:
        print(n)


if __name__ == "__main__":
    main()
