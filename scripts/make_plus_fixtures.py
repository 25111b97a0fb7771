#!/usr/bin/env python3
"""Fixtures of the BEVHeight++ / BEVDepth parity test (`tests/it/plus_torch.rs`), from the
PyTorch reference `scripts/torch_ref/bevheight_plus.py` (written from the spec).

Run by hand (CI never needs PyTorch): `python3 scripts/make_plus_fixtures.py`. Writes under
`tests/fixtures/plus/`, each file well under 1 MB:

- `input.safetensors`: `input.img` `[1, 3, 128, 224]` (a fixed normalised network input),
  the calibration matrices of `calib/roadside_example_matrix.yaml` (`mats.*`) and the reference's
  27-value MLP input `mlp_input`;
- `{preset}_state.safetensors`: seeded random weights under the official [BHP] state-dict keys
  (BatchNorm running statistics non-trivial, DCN offsets and DHFusion sampling offsets non-zero,
  no `frustum*` keys);
- `{preset}_ref.safetensors`: the reference intermediates: `img_feats`, `logits` (the
  `height_layer` output), `depth_prob`, `context`, `lift.{depth,height}.cells` (i32 BEV cell
  `y·nx + x` per frustum point, -1 when dropped), then `height_prob`, `bev_d`, `bev_h`,
  `bev_fused` (BEVHeight++) or `bev_feat` (BEVDepth), `head.task{t}.{reg,…,heatmap}`,
  `prenms.task{t}.{bboxes,scores,labels}` and `boxes.{bboxes,scores,labels}` (golden naming).

Presets: `config/models/bevheight_plus_tiny_ref.yaml`, `bevdepth_tiny_ref.yaml`.
"""

import os
import sys
from pathlib import Path

import torch
import torch.nn as nn
from safetensors.torch import save_file

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from torch_ref import bevheight_plus as bhp  # noqa: E402
from torch_ref.bevheight import DCN, HEAD_NAMES, decode  # noqa: E402

REPO = Path(HERE).parent
OUT = REPO / "tests" / "fixtures" / "plus"
CALIB = REPO / "calib" / "roadside_example_matrix.yaml"
PRESETS = ("bevheight_plus_tiny_ref", "bevdepth_tiny_ref")


def seed_weights(model, mlp, seed):
    """Random weights: default inits, then non-trivial BN statistics, DCN offsets, DHFusion
    sampling offsets."""
    g = torch.Generator().manual_seed(seed)

    def u(shape, lo, hi):
        return torch.rand(shape, generator=g) * (hi - lo) + lo

    def n(shape, std):
        return torch.randn(shape, generator=g) * std

    torch.manual_seed(seed)
    for name, m in model.named_modules():
        if isinstance(m, (nn.BatchNorm1d, nn.BatchNorm2d)):
            c = m.num_features
            m.weight.copy_(u(c, 0.7, 1.3))
            m.bias.copy_(n(c, 0.1))
            m.running_mean.copy_(n(c, 0.1))
            m.running_var.copy_(u(c, 0.5, 1.5))
        if isinstance(m, DCN):
            m.conv_offset.weight.copy_(n(m.conv_offset.weight.shape, 0.05))
            m.conv_offset.bias.copy_(u(m.conv_offset.bias.shape, -1.0, 1.0))
        if name.endswith("cross_attn"):
            m.sampling_offsets.weight.copy_(n(m.sampling_offsets.weight.shape, 0.3))
            m.sampling_offsets.bias.copy_(u(m.sampling_offsets.bias.shape, -3.0, 3.0))
        if isinstance(m, nn.LayerNorm):
            m.weight.copy_(u(m.weight.shape, 0.5, 1.5))
            m.bias.copy_(n(m.bias.shape, 0.1))
    # The camera-aware BN sees raw values (fx ≈ 2180, translations of metres): centre and scale
    # its running statistics near this calibration, so the MLPs see O(1) inputs.
    bn = model.backbone.height_net.bn
    x = mlp[0]
    bn.running_var.copy_((0.05 * x.abs() + 0.1) ** 2 * u(27, 0.5, 1.5))
    bn.running_mean.copy_(x + n(27, 1.0) * bn.running_var.sqrt())


def calibrate_heatmaps(model, img, mlp, lifts):
    """Random heads give near-constant heatmaps: rescale each final heatmap conv so its
    logits on this input are ~N(-1.5, 1) (a few dozen boxes above the 0.5 score threshold)."""
    for task, maps in zip(model.head.task_heads, model(img, mlp, lifts, {})):
        conv = task.heatmap[-1]
        wx = maps["heatmap"] - conv.bias.view(1, -1, 1, 1)
        m, s = wx.mean((0, 2, 3)), wx.std((0, 2, 3))
        conv.weight.div_(s.view(-1, 1, 1, 1))
        conv.bias.copy_(-1.5 - m / s)


def state_dict_of(model):
    return {k: v.contiguous() for k, v in model.state_dict().items()
            if not k.endswith("num_batches_tracked")}


def cells_of(idx, keep, nx):
    """Flat BEV cell per frustum point (`[D·fH·fW]`, i32, -1 when dropped)."""
    cells = (idx[0, 0, ..., 1] * nx + idx[0, 0, ..., 0]).reshape(-1)
    return torch.where(keep[0, 0].reshape(-1), cells, torch.full_like(cells, -1)).int()


def boxes_tensors(tasks, dcfg):
    boxes, scores, labels, prenms = decode(tasks, dcfg)
    t = {"boxes.bboxes": boxes, "boxes.scores": scores, "boxes.labels": labels.int()}
    for i, (b, s, lab) in enumerate(prenms):
        t.update({f"prenms.task{i}.bboxes": b, f"prenms.task{i}.scores": s,
                  f"prenms.task{i}.labels": lab.int()})
    return t, len(boxes), [len(p[0]) for p in prenms]


def main():
    torch.set_grad_enabled(False)
    OUT.mkdir(parents=True, exist_ok=True)
    cfg0 = bhp.load_preset(PRESETS[0])
    mats = bhp.calibration_mats(CALIB, cfg0)
    mlp = bhp.mlp_input(mats)
    torch.manual_seed(7)
    inp = cfg0["input"]
    img = torch.randn(1, 3, inp["height"], inp["width"])
    names = ("sensor2ego", "intrin", "ida", "bda", "sensor2virtual", "reference_height")
    inputs = {"input.img": img, "mlp_input": mlp}
    inputs.update({f"mats.{k}": v.contiguous() for k, v in zip(names, mats)})
    save_file(inputs, str(OUT / "input.safetensors"))
    for seed, preset in enumerate(PRESETS):
        cfg = bhp.load_preset(preset)
        assert cfg["input"] == inp, "both presets share the input"
        model = bhp.BEVHeightPlus(cfg).eval()
        seed_weights(model, mlp, 100 + seed)
        bb = model.backbone
        lifts = bb.lifts(mats)
        calibrate_heatmaps(model, img, mlp, lifts)
        state = state_dict_of(model)
        assert not any("frustum" in k for k in state)
        save_file(state, str(OUT / f"{preset}_state.safetensors"))
        out = {}
        tasks = model(img, mlp, lifts, out)
        nx = int(bb.voxel_num[0])
        ref = {k: v.contiguous() for k, v in out.items()}
        for name, (idx, keep) in zip(("depth", "height"), lifts):
            ref[f"lift.{name}.cells"] = cells_of(idx, keep, nx)
        for t, maps in enumerate(tasks):
            for k in (*HEAD_NAMES, "heatmap"):
                ref[f"head.task{t}.{k}"] = maps[k].contiguous()
        boxes, n_final, n_pre = boxes_tensors(tasks, cfg["decode"])
        ref.update(boxes)
        save_file(ref, str(OUT / f"{preset}_ref.safetensors"))
        kept = {f"lift.{k}": int((ref[f"lift.{k}.cells"] >= 0).sum()) for k in ("depth", "height")
                if f"lift.{k}.cells" in ref}
        bev = ref.get("bev_fused", ref.get("bev_feat"))
        print(f"{preset}: {len(state)} keys, kept points {kept}, |bev| max "
              f"{bev.abs().max():.3f}, boxes {n_final} (pre-NMS {n_pre})")
        # Conditioning: how far the head maps move when the input moves by ~1e-6.
        out2 = {}
        tasks2 = model(img + 1e-6 * torch.randn_like(img), mlp, lifts, out2)
        worst = max(((a[k] - b[k]).abs() / b[k].abs().clamp(min=1)).max().item()
                    for a, b in zip(tasks2, tasks) for k in a)
        print(f"  head maps move by {worst:.2e} (scaled) under a 1e-6 input perturbation")
    for f in sorted(OUT.iterdir()):
        print(f"{f.relative_to(REPO)}: {f.stat().st_size} bytes")


if __name__ == "__main__":
    main()
