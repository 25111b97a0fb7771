#!/usr/bin/env python3
"""Side by side, one run: `bevheight bench model` (the fused CPU rewrite) against
scripts/bench_torch.py (PyTorch eager), pinned to the same cores, for one and two threads.

Run by hand from the repository root (PyTorch needed: `pip install torch torchvision
safetensors pyyaml`; CI does not run it):

    python3 scripts/bench_vs_torch.py [--bin target/debug/bevheight] [--iterations 5]

Prints one markdown table per thread count: total and per-stage medians of both, the
burn/torch ratio per stage and in total, GFLOP/s of our total (convs, deconvs and linears,
counted on the PyTorch model by hooks) and its fraction of the machine's sgemm peak (the
best of PyTorch's `mm` and our gemm at that thread count, 2048³), then the peak RSS of one R50
864×1536 forward of each, in its own process. The two benchmarks alternate case by case so
drift of the machine hits both sides alike.
"""

import argparse
import os
import re
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
CASES = [
    "bevheight_synth_tiny_640",
    "bevheight_golden_small",
    "bevheight_r50_dair_102_128x128@448x768",
    "bevheight_r50_dair_102_128x128",
]
STAGES = ["backbone", "neck", "height net", "lift+pool", "BEV trunk+head", "decode", "total"]


def table_rows(text):
    """Data rows of the first markdown table in `text` as lists of cells."""
    rows = []
    for line in text.splitlines():
        if line.startswith("|") and not line.startswith("|---"):
            rows.append([c.strip() for c in line.strip().strip("|").split("|")])
    return rows[1:]


def pinned(cores, threads, cmd):
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads), OMP_NUM_THREADS=str(threads))
    return subprocess.run(["taskset", "-c", cores] + cmd, env=env, check=True,
                          capture_output=True, text=True).stdout


def ours(binary, cores, threads, case, iterations):
    out = pinned(cores, threads, [binary, "bench", "model", "--fused-only", "--preset", case,
                                  "--iterations", str(iterations)])
    row = table_rows(out)[0]
    return [float(v) for v in row[2:]]


def theirs(cores, threads, case, iterations):
    out = pinned(cores, threads, [sys.executable, os.path.join(HERE, "bench_torch.py"),
                                  "--threads", str(threads), "--preset", case,
                                  "--iterations", str(iterations)])
    row = table_rows(out)[0]
    return [float(v) for v in row[1:]]


def torch_flops(case):
    """Multiply-adds ×2 of every conv, deconv and linear module in one forward, via hooks
    (the DCN, a functional call, is not counted)."""
    code = f"""
import sys, torch
sys.path.insert(0, {HERE!r})
from bench_torch import case, official_test_ida
from torch_ref.bevheight import BEVHeight, GOLDEN, golden_mats, mlp_input_of
name, cfg = case({case!r})
m = BEVHeight(cfg).eval()
total = [0]
def conv_hook(mod, inp, out):
    taps = mod.weight[0, 0].numel()
    if isinstance(mod, torch.nn.ConvTranspose2d):
        total[0] += 2 * inp[0].numel() * mod.out_channels // mod.groups * taps
    else:
        total[0] += 2 * out.numel() * mod.in_channels // mod.groups * taps
def lin_hook(mod, inp, out):
    total[0] += 2 * out.numel() * mod.in_features
for mod in m.modules():
    if isinstance(mod, (torch.nn.Conv2d, torch.nn.ConvTranspose2d)):
        mod.register_forward_hook(conv_hook)
    elif isinstance(mod, torch.nn.Linear):
        mod.register_forward_hook(lin_hook)
(s2e, intrin, _, bda, s2v, ref_h), _ = golden_mats(GOLDEN)
ida = official_test_ida(cfg)
with torch.inference_mode():
    geom = m.backbone.get_geometry(s2e, intrin, ida, bda, s2v, ref_h)
    idx, keep = m.backbone.voxel_index(geom)
    mlp = mlp_input_of(intrin, ida, bda, s2e)
    inp = cfg["input"]
    img = torch.randn(1, 3, inp["height"], inp["width"])
    bb, D = m.backbone, m.backbone.height_net.bins
    x = bb.height_net(bb.img_neck(bb.img_backbone(img)), mlp)
    bev = bb.voxel_pool(x[:, :D].softmax(1), x[:, D:D + bb.output_channels], idx, keep)
    m.head(bev)
print(total[0])
"""
    return int(subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                              text=True).stdout.split()[-1])


def sgemm_peak(binary, cores, threads):
    """GFLOP/s of a 2048³ sgemm: PyTorch's mm and our gemm (`bench sgemm`), the better."""
    code = f"""
import time, torch
torch.set_num_threads({threads})
a, b = torch.randn(2048, 2048), torch.randn(2048, 2048)
for _ in range(2): a @ b
ts = []
for _ in range(7):
    t = time.perf_counter(); a @ b; ts.append(time.perf_counter() - t)
print(2 * 2048 ** 3 / min(ts) / 1e9)
"""
    torch_peak = float(pinned(cores, threads, [sys.executable, "-c", code]).split()[-1])
    out = pinned(cores, threads, [binary, "bench", "sgemm"])
    our_peak = float(re.search(r"([\d.]+) GFLOP/s", out).group(1))
    return torch_peak, our_peak


def peak_rss_mb(cores, cmd, threads):
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads), OMP_NUM_THREADS=str(threads))
    res = subprocess.run(["/usr/bin/time", "-f", "%M", "taskset", "-c", cores] + cmd, env=env,
                         check=True, capture_output=True, text=True)
    return int(res.stderr.strip().splitlines()[-1]) / 1024


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    target = os.environ.get("CARGO_TARGET_DIR", "target")
    ap.add_argument("--bin", default=os.environ.get("BEVHEIGHT_BIN", f"{target}/debug/bevheight"))
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--threads", default="1,2", help="thread counts, comma-separated")
    ap.add_argument("--preset", action="append", help="P[@HxW], repeatable")
    args = ap.parse_args()
    cases = args.preset or CASES
    print(f"bench vs torch: {time.strftime('%Y-%m-%d %H:%M')}, {os.cpu_count()} cores; "
          f"medians of {args.iterations} runs after a warm-up; random weights, batch 1")
    flops = {c: torch_flops(c) for c in cases}
    for threads in (int(t) for t in args.threads.split(",")):
        cores = ",".join(str(i) for i in range(threads))
        torch_peak, our_peak = sgemm_peak(args.bin, cores, threads)
        peak = max(torch_peak, our_peak)
        print(f"\n### {threads} thread(s), cores {cores}; sgemm 2048³: PyTorch {torch_peak:.0f}, "
              f"ours {our_peak:.0f} GFLOP/s (peak {peak:.0f})\n")
        head = ["case", "GFLOP"] + [f"{s} burn / torch" for s in STAGES] + [
            "ratio", "GFLOP/s", "of peak"]
        print("| " + " | ".join(head) + " |")
        print("|---|" + "---:|" * (len(head) - 1))
        for c in cases:
            b = ours(args.bin, cores, threads, c, args.iterations)
            t = theirs(cores, threads, c, args.iterations)
            gf = flops[c] / 1e9
            rate = gf / (b[-1] / 1e3)
            cells = [c, f"{gf:.1f}"] + [f"{x:.1f} / {y:.1f}" for x, y in zip(b, t)] + [
                f"**{b[-1] / t[-1]:.2f}**", f"{rate:.0f}", f"{rate / peak:.0%}"]
            print("| " + " | ".join(cells) + " |")
    big = "bevheight_r50_dair_102_128x128"
    ours_rss = peak_rss_mb("0", [args.bin, "bench", "model", "--fused-only", "--preset", big,
                                 "--iterations", "1", "--warmup", "0"], 1)
    torch_rss = peak_rss_mb("0", [sys.executable, os.path.join(HERE, "bench_torch.py"),
                                  "--threads", "1", "--preset", big, "--iterations", "1",
                                  "--warmup", "0"], 1)
    print(f"\npeak RSS of one {big} (864×1536) forward, whole process: ours {ours_rss:.0f} MB, "
          f"PyTorch {torch_rss:.0f} MB ({ours_rss / torch_rss:.2f}×)")


if __name__ == "__main__":
    main()
