#!/usr/bin/env python3
"""Goldens of BEVHeight++ (model_type 2) and BEVDepth (model_type 0) in the layout of the
official golden (`tests/fixtures/official_bevheight/`), for `bevheight parity`
(`tests/it/parity_plus.rs`).

No official BEVHeight_Plus golden exists on these machines, so these come from the PyTorch
reference written from the spec (`scripts/torch_ref/bevheight_plus.py`), dumped under the
tensor names the official BEVHeight_Plus golden uses, with the **official config JSON** in the
meta file (`bevheight parity` builds the network from that JSON alone, through
`ModelConfig::from_official`, so the JSON → network path is checked too).

Run by hand (CI never needs PyTorch): `python3 scripts/make_plus_goldens.py`. Writes
`tests/fixtures/plus_golden/{bevheight_plus,bevdepth}_{golden.safetensors,meta.json,
state_dict.safetensors}` (up to 1 MB each).

Per model: a fixture-size network (R18 base 4 on a 128×224 input, 30 depth bins
`arange(1, 61, 2)`, BEVHeight++ 8 height bins over [-2, 0), a 128×128 BEV grid of 0.8 m,
DHFusion with the official 8 heads × 4 points × 3 layers and FFN 256), seeded random weights
(`make_plus_fixtures.seed_weights`, heatmaps calibrated for a few dozen boxes). Tensors:

- inputs: `img_input` `[1,3,128,224]`, `mats.{sensor2ego_mats,intrin_mats,ida_mats,bda_mat,
  sensor2virtual_mats,reference_heights}`, `mlp_input_raw` `[1,27]`;
- geometry: `frustum` (BEVHeight++: `[Dh,fH,fW,4]`), `frustum_depth.d_column` `[Dd,4]`
  (`frustum_depth[:, 0, 0]`), `frustum_depth.plane0` `[fH,fW,4]` (`frustum_depth[0]`),
  `geom_xyz_height` `[1,1,Dh,fH,fW,3]` (BEVHeight++), `geom_xyz_depth.every7th_bin`
  (`geom_xyz_depth[:, :, ::7]`);
- network: `height_net_out` (the HeightNet output: `[Dd depth | Dh height | C context]`, or
  `[Dd depth | C context]` for BEVDepth), `bev_h`, `bev_d`, `bev_fused` (BEVHeight++) or
  `bev_feat` (BEVDepth), each as `.crop_y48_80_x0_32` (`[C,32,32]`, rows = y),
  `.sum_over_hw` (`[1,C]`) and `.sum_over_c` (`[1,H,W]`); `head.task{t}.heatmap`;
  `prenms.task{t}.{bboxes,scores,labels}` and `boxes.{bboxes,scores,labels}`.

The state dicts carry no `frustum*` keys (the released checkpoints strip them).
"""

import copy
import json
import os
import sys
from pathlib import Path

import torch
from safetensors.torch import save_file

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from make_plus_fixtures import (  # noqa: E402
    CALIB, boxes_tensors, calibrate_heatmaps, seed_weights, state_dict_of)
from torch_ref import bevheight_plus as bhp  # noqa: E402

REPO = Path(HERE).parent
OUT = REPO / "tests" / "fixtures" / "plus_golden"
MODELS = (("bevheight_plus", "bevheight_plus_tiny_ref", 2),
          ("bevdepth", "bevdepth_tiny_ref", 0))


def golden_preset(base):
    """The fixture preset on the golden's 128×128 grid with the official DHFusion sizes."""
    cfg = copy.deepcopy(bhp.load_preset(base))
    cfg["grid"]["x"] = [0.0, 102.4, 0.8]
    cfg["grid"]["y"] = [-51.2, 51.2, 0.8]
    plus = cfg["model_type"] == "bevheight_plus"
    lifted = cfg["height_net"]["context_channels"] + (cfg["bins"]["count"] if plus else 0)
    if plus:
        cfg["fusion"] = {"channels": lifted, "heads": 8, "points": 4, "layers": 3,
                         "ffn_channels": 256, "query": "roadside"}
    bb = cfg["bev_backbone"]
    bb["in_channels"], bb["base_channels"] = lifted, 8
    cfg["bev_neck"]["in_channels"] = [lifted, 8, 16, 32]
    cfg["bev_neck"]["out_channels"] = [8, 8, 8, 8]
    cfg["head"]["in_channels"] = 32
    d = cfg["decode"]
    d["out_size_factor"], d["voxel_size"] = 4, [0.2, 0.2]
    return cfg


def official_config(cfg, model_type):
    """The official [BHP] config dict of `cfg` (the keys `ModelConfig::from_official` reads,
    laid out as the official `exps/*` files)."""
    inp, hn, g, head, dec = (cfg["input"], cfg["height_net"], cfg["grid"], cfg["head"],
                             cfg["decode"])
    db = cfg["depth_bins"]

    def resnet(r, extra):
        out = {"type": "ResNet", "depth": r["depth"], "base_channels": r["base_channels"],
               "num_stages": r["num_stages"], "strides": r["strides"],
               "dilations": r["dilations"], "out_indices": r["out_indices"],
               "norm_eval": False}
        out.update(extra)
        return out

    def fpn(n):
        return {"type": "SECONDFPN", "in_channels": n["in_channels"],
                "upsample_strides": n["upsample_strides"], "out_channels": n["out_channels"]}

    backbone = {
        "x_bound": g["x"], "y_bound": g["y"], "z_bound": g["z"],
        "d_bound": [db["min_m"], db["max_m"], db["step_m"]],
        "final_dim": [inp["height"], inp["width"]],
        "output_channels": hn["context_channels"],
        "downsample_factor": inp["downsample_factor"],
        "model_type": model_type,
        "img_backbone_conf": resnet(cfg["img_backbone"], {"frozen_stages": 0}),
        "img_neck_conf": fpn(cfg["img_neck"]),
        "height_net_conf": {"in_channels": hn["in_channels"], "mid_channels": hn["mid_channels"]},
    }
    if model_type == 2:
        b = cfg["bins"]
        backbone["h_bound"] = [b["min_m"], b["max_m"], b["count"]]
        backbone["bev_dim"] = cfg["fusion"]["channels"]
    voxel = [dec["voxel_size"][0], dec["voxel_size"][1], g["z"][2]]
    pc_range = [dec["pc_range"][0], dec["pc_range"][1], g["z"][0], g["x"][1], g["y"][1], g["z"][1]]
    tasks = [{"num_class": len(t["class_names"]), "class_names": t["class_names"]}
             for t in head["tasks"]]
    common = {k: [v["channels"], v["num_conv"]] for k, v in head["common_heads"].items()}
    head_conf = {
        "bev_backbone_conf": resnet(cfg["bev_backbone"], {"in_channels": cfg["bev_backbone"]["in_channels"]}),
        "bev_neck_conf": fpn(cfg["bev_neck"]),
        "tasks": tasks,
        "common_heads": common,
        "bbox_coder": {"type": "CenterPointBBoxCoder", "post_center_range": dec["post_center_range"],
                       "max_num": dec["max_num"], "score_threshold": dec["score_threshold"],
                       "out_size_factor": dec["out_size_factor"], "voxel_size": voxel,
                       "pc_range": pc_range, "code_size": 9},
        "test_cfg": {"post_center_limit_range": dec["post_center_range"],
                     "max_per_img": dec["max_num"], "max_pool_nms": False,
                     "min_radius": dec["min_radius"], "score_threshold": dec["score_threshold"],
                     "out_size_factor": dec["out_size_factor"], "voxel_size": voxel,
                     "nms_type": "circle", "pre_max_size": 1000,
                     "post_max_size": dec["post_max_size"], "nms_thr": 0.2},
        "in_channels": head["in_channels"],
        "share_conv_channel": head["share_conv_channels"],
        "num_heatmap_convs": head["heatmap_num_conv"],
        "separate_head": {"type": "SeparateHead", "init_bias": -2.19,
                          "final_kernel": head["final_kernel"], "head_conv": head["head_conv"]},
    }
    return {
        "backbone_conf": backbone,
        "head_conf": head_conf,
        "ida_aug_conf": {"final_dim": [inp["height"], inp["width"]], "H": inp["source_height"],
                         "W": inp["source_width"], "bot_pct_lim": [0.0, 0.0],
                         "cams": ["CAM_FRONT"], "Ncams": 1},
        "img_conf": {"img_mean": inp["mean"], "img_std": inp["std"], "to_rgb": inp["bgr"]},
        "class_names": [n for t in head["tasks"] for n in t["class_names"]],
    }


def reduced(name, bev):
    """A BEV map `[1,C,H,W]` as the golden stores large maps."""
    return {f"{name}.crop_y48_80_x0_32": bev[0, :, 48:80, 0:32].contiguous(),
            f"{name}.sum_over_hw": bev.sum((2, 3)).contiguous(),
            f"{name}.sum_over_c": bev.sum(1).contiguous()}


def main():
    torch.set_grad_enabled(False)
    OUT.mkdir(parents=True, exist_ok=True)
    for seed, (name, base, model_type) in enumerate(MODELS):
        cfg = golden_preset(base)
        plus = model_type == 2
        mats = bhp.calibration_mats(CALIB, cfg)
        mlp = bhp.mlp_input(mats)
        torch.manual_seed(11)
        inp = cfg["input"]
        img = torch.randn(1, 3, inp["height"], inp["width"])
        model = bhp.BEVHeightPlus(cfg).eval()
        seed_weights(model, mlp, 200 + seed)
        bb = model.backbone
        lifts = bb.lifts(mats)
        calibrate_heatmaps(model, img, mlp, lifts)
        state = state_dict_of(model)
        assert not any("frustum" in k for k in state)
        save_file(state, str(OUT / f"{name}_state_dict.safetensors"))

        s2e, intrin, ida, bda, s2v, ref_h = mats
        g = {"img_input": img.contiguous(), "mlp_input_raw": mlp.contiguous(),
             "mats.sensor2ego_mats": s2e, "mats.intrin_mats": intrin, "mats.ida_mats": ida,
             "mats.bda_mat": bda, "mats.sensor2virtual_mats": s2v, "mats.reference_heights": ref_h}
        fd = bb.frustum_depth
        g["frustum_depth.d_column"] = fd[:, 0, 0].contiguous()
        g["frustum_depth.plane0"] = fd[0].contiguous()
        g["geom_xyz_depth.every7th_bin"] = bb.get_geometry_depth(s2e, intrin, ida, bda)[:, :, ::7].contiguous()
        if plus:
            g["frustum"] = bb.frustum.contiguous()
            g["geom_xyz_height"] = bb.get_geometry(s2e, intrin, ida, bda, s2v, ref_h).contiguous()
        feats = bb.img_neck(bb.img_backbone(img))
        g["height_net_out"] = bb.height_net(feats, mlp).contiguous()
        out = {}
        tasks = model(img, mlp, lifts, out)
        bev_names = ("bev_d", "bev_h", "bev_fused") if plus else ("bev_feat",)
        for b in bev_names:
            g.update(reduced(b, out[b]))
        for t, maps in enumerate(tasks):
            g[f"head.task{t}.heatmap"] = maps["heatmap"].contiguous()
        boxes, n_final, n_pre = boxes_tensors(tasks, cfg["decode"])
        g.update(boxes)
        save_file({k: v.contiguous() for k, v in g.items()}, str(OUT / f"{name}_golden.safetensors"))
        meta = {
            "source": "scripts/make_plus_goldens.py (PyTorch reference written from the spec; "
                      "not the official code)",
            "model_class": "BEVHeightPlus" if plus else "BEVDepth (BEVHeight_Plus model_type 0)",
            "config": official_config(cfg, model_type),
            "calibration": str(CALIB.relative_to(REPO)),
            "shapes": {k: list(v.shape) for k, v in g.items()},
            "n_boxes": n_final,
            "boxes_per_task_prenms": n_pre,
        }
        (OUT / f"{name}_meta.json").write_text(json.dumps(meta, indent=1) + "\n")
        print(f"{name}: {len(state)} keys, boxes {n_final} (pre-NMS {n_pre})")
    for f in sorted(OUT.iterdir()):
        print(f"{f.relative_to(REPO)}: {f.stat().st_size} bytes")


if __name__ == "__main__":
    main()
