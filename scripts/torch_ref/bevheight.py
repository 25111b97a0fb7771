#!/usr/bin/env python3
"""PyTorch reference of the whole BEVHeight network, written from shared/spec/BEVHEIGHT_SPEC.md.

Needs PyTorch and torchvision (`pip install torch torchvision safetensors pyyaml`); run by hand,
never by CI. It is an independent second implementation (not the official code, which needs
mmcv/mmdet/mmdet3d and a CUDA voxel-pooling op): mmdet ResNet from torchvision blocks,
SECONDFPN, HeightNet with the DCN through `torchvision.ops.deform_conv2d` (mmcv's offset layout
[dy0, dx0, ...] equals torchvision's, golden README), the height lift, voxel pooling as a sum by
`index_add_`, the BEV trunk and neck, CenterHead and CenterPoint decoding with circle NMS. Module
paths equal the official state-dict keys, so `load_state_dict(strict=True)` takes the official
weights as they are.

The network is built from one of the crate's presets (`config/models/*.yaml`, same field names
as `ModelConfig`), so the Rust and PyTorch benchmarks run the same configuration.

    python3 scripts/torch_ref/bevheight.py            # validate against the official golden

loads `bevheight_state_dict.safetensors`, feeds the golden `img_input` and `mats.*`, and prints
the max differences of the golden intermediates, end to end and stage by stage (each stage fed
the golden's own input), plus the box sets.
"""

import argparse
import json
import math
import os
import sys

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import yaml
from torchvision.models.resnet import BasicBlock
from torchvision.ops import deform_conv2d

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from torch_ref.resnet import MMDetResNet  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
GOLDEN = os.path.join(REPO, "tests", "fixtures", "official_bevheight")
HEAD_NAMES = ("reg", "height", "dim", "rot", "vel")


def load_preset(name_or_path):
    """A crate preset (`config/models/NAME.yaml`) or a YAML path, as a dict."""
    path = name_or_path
    if not os.path.isfile(path):
        path = os.path.join(REPO, "config", "models", f"{name_or_path}.yaml")
    with open(path) as f:
        return yaml.safe_load(f)


def resnet(cfg):
    return MMDetResNet(cfg["depth"], cfg["base_channels"], cfg["in_channels"],
                       cfg.get("stem_channels"), cfg["strides"], cfg["dilations"],
                       cfg["num_stages"], cfg["maxpool"], cfg["out_indices"])


class SECONDFPN(nn.Module):
    """mmdet3d SECONDFPN: per level ConvTranspose (stride >= 1) or Conv (< 1), BN 1e-3, ReLU."""

    def __init__(self, cfg):
        super().__init__()
        self.deblocks = nn.ModuleList()
        for cin, s, cout in zip(cfg["in_channels"], cfg["upsample_strides"], cfg["out_channels"]):
            if s >= 1:
                k = int(round(s))
                conv = nn.ConvTranspose2d(cin, cout, k, stride=k, bias=False)
            else:
                k = int(round(1 / s))
                conv = nn.Conv2d(cin, cout, k, stride=k, bias=False)
            self.deblocks.append(nn.Sequential(
                conv, nn.BatchNorm2d(cout, eps=cfg.get("bn_eps", 1e-3), momentum=0.01),
                nn.ReLU(inplace=True)))

    def forward(self, xs):
        return torch.cat([d(x) for d, x in zip(self.deblocks, xs)], dim=1)


class Mlp(nn.Module):
    def __init__(self, d_in, hidden, d_out):
        super().__init__()
        self.fc1 = nn.Linear(d_in, hidden)
        self.act = nn.ReLU()
        self.fc2 = nn.Linear(hidden, d_out)

    def forward(self, x):
        return self.fc2(self.act(self.fc1(x)))  # both dropouts are p = 0


class SELayer(nn.Module):
    def __init__(self, ch):
        super().__init__()
        self.conv_reduce = nn.Conv2d(ch, ch, 1, bias=True)
        self.act = nn.ReLU()
        self.conv_expand = nn.Conv2d(ch, ch, 1, bias=True)

    def forward(self, x, x_se):
        return x * torch.sigmoid(self.conv_expand(self.act(self.conv_reduce(x_se))))


class _ASPPModule(nn.Module):
    def __init__(self, cin, cout, k, padding, dilation):
        super().__init__()
        self.atrous_conv = nn.Conv2d(cin, cout, k, padding=padding, dilation=dilation, bias=False)
        self.bn = nn.BatchNorm2d(cout)
        self.relu = nn.ReLU()

    def forward(self, x):
        return self.relu(self.bn(self.atrous_conv(x)))


class ASPP(nn.Module):
    def __init__(self, inplanes, mid, dilations=(1, 6, 12, 18)):
        super().__init__()
        self.aspp1 = _ASPPModule(inplanes, mid, 1, 0, dilations[0])
        self.aspp2 = _ASPPModule(inplanes, mid, 3, dilations[1], dilations[1])
        self.aspp3 = _ASPPModule(inplanes, mid, 3, dilations[2], dilations[2])
        self.aspp4 = _ASPPModule(inplanes, mid, 3, dilations[3], dilations[3])
        self.global_avg_pool = nn.Sequential(
            nn.AdaptiveAvgPool2d((1, 1)), nn.Conv2d(inplanes, mid, 1, bias=False),
            nn.BatchNorm2d(mid), nn.ReLU())
        self.conv1 = nn.Conv2d(mid * 5, inplanes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(inplanes)
        self.relu = nn.ReLU()
        self.dropout = nn.Dropout(0.5)

    def forward(self, x):
        x1, x2, x3, x4 = self.aspp1(x), self.aspp2(x), self.aspp3(x), self.aspp4(x)
        x5 = F.interpolate(self.global_avg_pool(x), size=x4.shape[2:], mode="bilinear",
                           align_corners=True)
        x = torch.cat((x1, x2, x3, x4, x5), dim=1)
        return self.dropout(self.relu(self.bn1(self.conv1(x))))


class DCN(nn.Module):
    """mmcv DeformConv2dPack 3x3 p1, `groups` weight groups, `deform_groups` offset groups."""

    def __init__(self, ch, groups, deform_groups):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(ch, ch // groups, 3, 3))
        nn.init.kaiming_uniform_(self.weight, a=math.sqrt(5))
        self.conv_offset = nn.Conv2d(ch, 2 * deform_groups * 9, 3, padding=1, bias=True)
        nn.init.zeros_(self.conv_offset.weight)
        nn.init.zeros_(self.conv_offset.bias)
        self.last_offset = None

    def forward_with_offset(self, x, offset):
        return deform_conv2d(x, offset, self.weight, stride=1, padding=1, dilation=1)

    def forward(self, x):
        self.last_in = x
        self.last_offset = self.conv_offset(x)
        self.last_out = self.forward_with_offset(x, self.last_offset)
        return self.last_out


class HeightNet(nn.Module):
    def __init__(self, cfg, bins):
        super().__init__()
        cin, mid, ctx = cfg["in_channels"], cfg["mid_channels"], cfg["context_channels"]
        d_mlp = cfg.get("mlp_input_dim", 27)
        self.reduce_conv = nn.Sequential(nn.Conv2d(cin, mid, 3, padding=1), nn.BatchNorm2d(mid),
                                         nn.ReLU(inplace=True))
        self.context_conv = nn.Conv2d(mid, ctx, 1)
        self.bn = nn.BatchNorm1d(d_mlp)
        self.height_mlp = Mlp(d_mlp, mid, mid)
        self.height_se = SELayer(mid)
        self.context_mlp = Mlp(d_mlp, mid, mid)
        self.context_se = SELayer(mid)
        blocks = [BasicBlock(mid, mid) for _ in range(cfg.get("num_blocks", 3))]
        self.height_conv = nn.Sequential(
            *blocks, ASPP(mid, mid, cfg.get("aspp_dilations", (1, 6, 12, 18))),
            DCN(mid, cfg.get("dcn_groups", 4), cfg.get("dcn_offset_groups", 1)))
        self.height_layer = nn.Conv2d(mid, bins, 1)
        self.bins = bins

    def forward(self, x, mlp_input, keep=None):
        mlp_input = self.bn(mlp_input.reshape(-1, mlp_input.shape[-1]))
        x = self.reduce_conv(x)
        context = self.context_conv(self.context_se(x, self.context_mlp(mlp_input)[..., None, None]))
        height = self.height_se(x, self.height_mlp(mlp_input)[..., None, None])
        height = self.height_layer(self.height_conv(height))
        if keep is not None:
            keep["height_net.reduce_conv"] = x
            dcn = self.height_conv[-1]
            keep["height_net.dcn_in"] = dcn.last_in
            keep["height_net.dcn_offset"] = dcn.last_offset
            keep["height_net.dcn_out"] = dcn.last_out
        return torch.cat([height, context], dim=1)


class ConvModule(nn.Module):
    """mmcv ConvModule(conv, BN, ReLU); keys `conv`, `bn`."""

    def __init__(self, cin, cout, k, act=True):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, k, padding=k // 2, bias=False)
        self.bn = nn.BatchNorm2d(cout)
        self.activate = nn.ReLU(inplace=True) if act else nn.Identity()

    def forward(self, x):
        return self.activate(self.bn(self.conv(x)))


class SeparateHead(nn.Module):
    def __init__(self, cin, head_conv, k, heads):
        super().__init__()
        self.heads = list(heads)
        for name, (ch, num_conv) in heads.items():
            layers, c = [], cin
            for _ in range(num_conv - 1):
                layers.append(ConvModule(c, head_conv, k))
                c = head_conv
            layers.append(nn.Conv2d(c, ch, k, padding=k // 2, bias=True))
            self.add_module(name, nn.Sequential(*layers))

    def forward(self, x):
        return {name: getattr(self, name)(x) for name in self.heads}


def bin_values(bins):
    n = bins["count"]
    return bins["min_m"] + (np.arange(n) / n) ** bins["alpha"] * (bins["max_m"] - bins["min_m"])


class LSSFPN(nn.Module):
    """Official `backbone`: image ResNet, SECONDFPN, HeightNet, frustum and voxel buffers."""

    def __init__(self, cfg):
        super().__init__()
        self.img_backbone = resnet(cfg["img_backbone"])
        self.img_neck = SECONDFPN(cfg["img_neck"])
        self.height_net = HeightNet(cfg["height_net"], cfg["bins"]["count"])
        g = cfg["grid"]
        axes = [g["x"], g["y"], g["z"]]
        self.register_buffer("voxel_size", torch.tensor([a[2] for a in axes]))
        self.register_buffer("voxel_coord", torch.tensor([a[0] + a[2] / 2.0 for a in axes]))
        # Official: LongTensor((hi - lo) / step), truncating; 102.4 / 0.8 is 127.999... in
        # float64, so the epsilon (the crate's too) keeps 128. Checkpoints overwrite it anyway.
        self.register_buffer("voxel_num", torch.LongTensor(
            [int((a[1] - a[0]) / a[2] + 1e-6) for a in axes]))
        inp = cfg["input"]
        H, W, f = inp["height"], inp["width"], inp["downsample_factor"]
        fH, fW = H // f, W // f
        d = torch.tensor(bin_values(cfg["bins"]), dtype=torch.float).view(-1, 1, 1).expand(-1, fH, fW)
        D = d.shape[0]
        x = torch.linspace(0, W - 1, fW, dtype=torch.float).view(1, 1, fW).expand(D, fH, fW)
        y = torch.linspace(0, H - 1, fH, dtype=torch.float).view(1, fH, 1).expand(D, fH, fW)
        self.register_buffer("frustum", torch.stack((x, y, d, torch.ones_like(d)), -1))
        self.output_channels = cfg["height_net"]["context_channels"]

    def get_geometry(self, sensor2ego, intrin, ida, bda, sensor2virtual, reference_heights):
        """Ego-frame xyz of every frustum point, `[B, N, D, fH, fW, 3]` (spec §1.7 step C)."""
        B, N = sensor2ego.shape[:2]
        pts = self.frustum  # [D, fH, fW, 4]
        pts = torch.inverse(ida).view(B, N, 1, 1, 1, 4, 4).matmul(pts.unsqueeze(-1))
        height = reference_heights.view(B, N, 1, 1, 1, 1) - pts[..., 2, :]  # [B,N,D,fH,fW,1]
        q = pts.clone()
        q[..., 2, :] = 10
        q = torch.cat((q[..., :2, :] * q[..., 2:3, :], q[..., 2:, :]), dim=-2)
        virt = sensor2virtual.matmul(torch.inverse(intrin)).view(B, N, 1, 1, 1, 4, 4).matmul(q)
        ratio = (height[..., 0] / virt[..., 1, 0])[..., None, None]
        p = virt * ratio
        p[..., 3, :] = 1
        ego = sensor2ego.matmul(torch.inverse(sensor2virtual)).view(B, N, 1, 1, 1, 4, 4).matmul(p)
        ego = bda.view(B, 1, 1, 1, 1, 4, 4).matmul(ego)
        return ego[..., :3, 0]

    def voxel_index(self, geom):
        """Integer voxel coordinates (truncation toward zero) and the kept mask."""
        idx = ((geom - (self.voxel_coord - self.voxel_size / 2.0)) / self.voxel_size).int()
        n = self.voxel_num
        finite = torch.isfinite(geom).all(-1)
        keep = finite & (idx >= 0).all(-1) & (idx[..., 0] < n[0]) & (idx[..., 1] < n[1]) \
            & (idx[..., 2] < n[2])
        return idx, keep

    def voxel_pool(self, prob, context, idx, keep):
        """Sum of prob ⊗ context over each BEV cell by `index_add_`, `[B, C, ny, nx]`.

        `prob` `[B, D, fH, fW]`, `context` `[B, C, fH, fW]`, `idx`/`keep` of one camera.
        Materialises the lifted `[B, D, fH, fW, C]` tensor, as the official code does.
        """
        B, C = context.shape[:2]
        nx, ny = int(self.voxel_num[0]), int(self.voxel_num[1])
        feat = (prob.unsqueeze(1) * context.unsqueeze(2)).permute(0, 2, 3, 4, 1)
        out = prob.new_zeros(B, ny * nx, C)
        for b in range(B):
            k = keep[b, 0].reshape(-1)
            cells = (idx[b, 0, ..., 1] * nx + idx[b, 0, ..., 0]).reshape(-1)[k].long()
            out[b].index_add_(0, cells, feat[b].reshape(-1, C)[k])
        return out.view(B, ny, nx, C).permute(0, 3, 1, 2).contiguous()


class BEVHeightHead(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        h = cfg["head"]
        self.trunk = resnet(cfg["bev_backbone"])
        self.neck = SECONDFPN(cfg["bev_neck"])
        self.shared_conv = ConvModule(h["in_channels"], h["share_conv_channels"], 3)
        heads = {n: (h["common_heads"][n]["channels"], h["common_heads"][n]["num_conv"])
                 for n in HEAD_NAMES}
        self.task_heads = nn.ModuleList()
        for t in h["tasks"]:
            hs = dict(heads, heatmap=(len(t["class_names"]), h["heatmap_num_conv"]))
            self.task_heads.append(SeparateHead(h["share_conv_channels"], h["head_conv"],
                                                h["final_kernel"], hs))

    def forward(self, x):
        outs = [x]
        y = self.trunk.relu(self.trunk.bn1(self.trunk.conv1(x)))  # no max-pool
        for i in range(self.trunk.num_stages):
            y = getattr(self.trunk, f"layer{i + 1}")(y)
            if i in self.trunk.out_indices:
                outs.append(y)
        x = self.shared_conv(self.neck(outs))
        return [task(x) for task in self.task_heads]


def circle_nms(xy, scores, thresh, post_max_size):
    """mmdet3d circle_nms: greedy by score, suppress squared distance <= thresh."""
    order = np.argsort(-scores, kind="stable")
    suppressed = np.zeros(len(order), dtype=bool)
    keep = []
    for a, i in enumerate(order):
        if suppressed[i]:
            continue
        keep.append(i)
        rest = order[a + 1:]
        d2 = ((xy[rest] - xy[i]) ** 2).sum(-1)
        suppressed[rest[d2 <= thresh]] = True
    return np.array(keep[:post_max_size], dtype=np.int64)


def decode_task(maps, dcfg, b=0):
    """CenterPointBBoxCoder + score/range filter for one task of image b (before NMS)."""
    heat = maps["heatmap"][b:b + 1].sigmoid()
    _, C, H, W = heat.shape
    K = dcfg["max_num"]
    s, inds = torch.topk(heat.view(1, C, -1), K)
    score, ind = torch.topk(s.view(1, -1), K)
    cls = torch.div(ind, K, rounding_mode="floor")
    inds = inds.view(1, -1).gather(1, ind)[0]
    ys = torch.div(inds, W, rounding_mode="floor").float()
    xs = (inds % W).float()

    def at(name):
        m = maps[name][b]
        return m.reshape(m.shape[0], -1)[:, inds]

    reg = at("reg")
    xs, ys = xs + reg[0], ys + reg[1]
    f, vs, pc = dcfg["out_size_factor"], dcfg["voxel_size"], dcfg["pc_range"]
    x = xs * f * vs[0] + pc[0]
    y = ys * f * vs[1] + pc[1]
    rot = at("rot")
    boxes = torch.cat([x[:, None], y[:, None], at("height").T, at("dim").exp().T,
                       torch.atan2(rot[0], rot[1])[:, None], at("vel").T], dim=1)
    score, cls = score[0], cls[0]
    r = dcfg["post_center_range"]
    keep = (score > dcfg["score_threshold"]) & (boxes[:, :3] >= torch.tensor(r[:3])).all(1) \
        & (boxes[:, :3] <= torch.tensor(r[3:])).all(1)
    return boxes[keep], score[keep], cls[keep]


def decode(tasks, dcfg, b=0):
    """Every task: decode, circle NMS, merge with global labels, z to the bottom centre."""
    out_b, out_s, out_l, prenms = [], [], [], []
    offset = 0
    for t, maps in enumerate(tasks):
        boxes, scores, labels = decode_task(maps, dcfg, b)
        prenms.append((boxes, scores, labels))
        keep = circle_nms(boxes[:, :2].numpy(), scores.numpy(), dcfg["min_radius"][t],
                          dcfg["post_max_size"])
        keep = torch.from_numpy(keep)
        out_b.append(boxes[keep])
        out_s.append(scores[keep])
        out_l.append(labels[keep] + offset)
        offset += maps["heatmap"].shape[1]
    boxes = torch.cat(out_b)
    boxes[:, 2] -= boxes[:, 5] * 0.5
    return boxes, torch.cat(out_s), torch.cat(out_l), prenms


class BEVHeight(nn.Module):
    """Official `model`: `backbone` (LSSFPN) and `head` (BEVHeightHead)."""

    def __init__(self, cfg):
        super().__init__()
        self.cfg = cfg
        self.backbone = LSSFPN(cfg)
        self.head = BEVHeightHead(cfg)

    def forward(self, img, mlp_input, idx, keep, out=None):
        """img `[B, 3, H, W]`, mlp_input `[B, 27]`, voxel indices of the calibration; raw maps."""
        bb = self.backbone
        feats = bb.img_neck(bb.img_backbone(img))
        x = bb.height_net(feats, mlp_input, keep=out)
        D = bb.height_net.bins
        prob = x[:, :D].softmax(1)
        context = x[:, D:D + bb.output_channels]
        bev = bb.voxel_pool(prob, context, idx, keep)
        tasks = self.head(bev)
        if out is not None:
            out.update(img_feats=feats, height_logits=x[:, :D], height_prob=prob,
                       context=context, bev_feat=bev)
        return tasks


def mlp_input_of(intrin, ida, bda, sensor2ego):
    """The 27-value camera-aware MLP input (spec §1.5), one camera: `[B, 27]`."""
    k, a, s = intrin[:, 0], ida[:, 0], sensor2ego[:, 0]
    return torch.stack([
        k[:, 0, 0], k[:, 1, 1], k[:, 0, 2], k[:, 1, 2],
        a[:, 0, 0], a[:, 0, 1], a[:, 0, 3], a[:, 1, 0], a[:, 1, 1], a[:, 1, 3],
        bda[:, 0, 0], bda[:, 0, 1], bda[:, 1, 0], bda[:, 1, 1], bda[:, 2, 2],
    ] + [s[:, i, j] for i in range(3) for j in range(4)], dim=-1)


def golden_mats(golden_dir):
    """The golden's `mats.*` for one sweep: (sensor2ego, intrin, ida, bda, s2v, ref_h)."""
    from safetensors.torch import load_file
    g = load_file(os.path.join(golden_dir, "bevheight_golden.safetensors"))
    m = {k[5:]: v for k, v in g.items() if k.startswith("mats.")}
    return (m["sensor2ego_mats"][:, 0], m["intrin_mats"][:, 0], m["ida_mats"][:, 0],
            m["bda_mat"], m["sensor2virtual_mats"][:, 0], m["reference_heights"][:, 0]), g


# End-to-end bound downstream of the HeightNet height branch (as the crate's E2E_TOL): that
# branch of the golden's random weights is ill-conditioned -- from the golden's own
# `reduce_conv`, float32 and float64 runs of ASPP etc. differ from the golden `dcn_in` by ~1e-4
# (measured: 9.3e-5 f32, 9.7e-5 f64), so summation order alone moves the later maps past the
# README bounds. Stage rows (golden input -> stage) keep the README tolerances.
E2E_TOL = 2e-3


def _row(name, got, want, tol, bound=None):
    """Prints one comparison; True when within `bound` (default: the README `tol`)."""
    bound = tol if bound is None else max(bound, tol)
    got, want = got.detach().float(), want.float()
    assert tuple(got.shape) == tuple(want.shape), f"{name}: {tuple(got.shape)} vs {tuple(want.shape)}"
    d = (got - want).abs()
    scaled = (d / want.abs().clamp(min=1.0)).max().item()
    yn = lambda b: "yes" if b else "NO"  # noqa: E731
    print(f"{name:<36} {str(tuple(want.shape)):<22} {d.max().item():>10.3e} {scaled:>10.3e} "
          f"{tol:>7.0e} {bound:>7.0e} {yn(scaled <= tol):<6} {yn(scaled <= bound)}")
    return scaled <= bound


def _match_boxes(name, ours, want):
    """Set match by label and centre distance <= 1e-3 m; prints counts and worst diffs."""
    (ob, os_, ol), (wb, ws, wl) = ours, want
    used = np.zeros(len(ob), dtype=bool)
    matched, dmax, smax = 0, 0.0, 0.0
    for i in range(len(wb)):
        cand = np.where((ol.numpy() == wl[i].item()) & ~used)[0]
        if len(cand) == 0:
            continue
        dist = ((ob[cand, :2] - wb[i, :2]) ** 2).sum(1).sqrt()
        j = int(dist.argmin())
        if dist[j] <= 1e-3:
            used[cand[j]] = True
            matched += 1
            rel = (ob[cand[j], 2:6] - wb[i, 2:6]).abs() / wb[i, 2:6].abs().clamp(min=1.0)
            dmax = max(dmax, rel.max().item())
            smax = max(smax, abs(os_[cand[j]].item() - ws[i].item()))
    print(f"{name:<36} golden {len(wb):>3} ours {len(ob):>3} matched {matched:>3} | "
          f"max |Δ|/max(1,|ref|) z/dims {dmax:.1e} | max |Δ| score {smax:.1e}")
    return len(wb) - matched <= 2 and len(ob) - matched <= 2


def validate(golden_dir):
    from safetensors.torch import load_file
    torch.set_grad_enabled(False)
    cfg = load_preset("bevheight_golden_small")
    with open(os.path.join(golden_dir, "bevheight_meta.json")) as f:
        official = json.load(f)["config"]
    assert official["ida_aug_conf"]["final_dim"] == [cfg["input"]["height"], cfg["input"]["width"]]
    assert official["backbone_conf"]["img_backbone_conf"]["depth"] == cfg["img_backbone"]["depth"]
    model = BEVHeight(cfg).eval()
    ckpt = torch.load(os.path.join(golden_dir, "bevheight.ckpt"), map_location="cpu")
    state = {k.removeprefix("model."): v for k, v in ckpt["state_dict"].items()}
    missing, unexpected = model.load_state_dict(state, strict=True)
    print(f"state dict: {len(state)} keys loaded strictly (missing {missing}, unexpected {unexpected})")
    mats, g = golden_mats(golden_dir)
    img = load_file(os.path.join(golden_dir, "input_tensor_288x512.safetensors"))["img_input"]
    img = img[:, 0, 0]
    sensor2ego, intrin, ida, bda, s2v, ref_h = mats
    rows = []
    print(f"{'tensor':<36} {'shape':<22} {'max|Δ|':>10} {'|Δ|/ref':>10} {'tol':>7} "
          f"{'bound':>7} readme asserted")
    rows.append(_row("frustum (computed buffer)", LSSFPN(cfg).frustum, g["frustum"], 1e-5))
    mlp = mlp_input_of(intrin, ida, bda, sensor2ego)
    rows.append(_row("mlp_input_raw", mlp, g["mlp_input_raw"], 1e-6))
    bb = model.backbone
    geom = bb.get_geometry(sensor2ego, intrin, ida, bda, s2v, ref_h)
    gx = g["geom_xyz"]
    d = (geom - gx).abs()
    tol = torch.maximum(torch.full_like(gx, 1e-3), 2e-5 * gx.abs())
    fin = torch.isfinite(gx)
    print(f"{'geom_xyz':<36} {str(tuple(gx.shape)):<22} {d[fin].max().item():>10.3e} "
          f"{'':>10} {'rule 3':>7} {'ok' if bool((d[fin] <= tol[fin]).all()) else 'NO'}")
    idx, keep = bb.voxel_index(geom)
    gi = g["geom_voxel_int"]
    n = bb.voxel_num
    gkeep = (gi >= 0).all(-1) & (gi[..., 0] < n[0]) & (gi[..., 1] < n[1]) & (gi[..., 2] < n[2])
    diff_vox = int(((idx != gi).any(-1) & (keep | gkeep)).sum())
    print(f"{'geom_voxel_int':<36} kept {int(keep.sum())} (golden {int(gkeep.sum())}), "
          f"{diff_vox} kept points differ")
    rows.append(diff_vox <= 2)
    out = {}
    tasks = model(img, mlp, idx, keep, out=out)
    for name, tol in [("img_feats", 1e-4), ("height_net.reduce_conv", 1e-4),
                      ("height_net.dcn_in", 1e-4), ("height_net.dcn_offset", 1e-4),
                      ("height_net.dcn_out", 1e-4),
                      ("height_logits", 1e-4), ("height_prob", 1e-5), ("context", 1e-4),
                      ("bev_feat", 1e-4)]:
        e2e = E2E_TOL if name in ("height_net.dcn_out", "height_logits", "height_prob",
                                  "bev_feat") else None
        rows.append(_row(f"{name} (end to end)", out[name], g[name], tol, e2e))
    for t, maps in enumerate(tasks):
        for k in (*HEAD_NAMES, "heatmap"):
            rows.append(_row(f"head.task{t}.{k} (end to end)", maps[k], g[f"head.task{t}.{k}"],
                             2e-4, E2E_TOL))
    # Stage rows: each stage fed the golden's own input.
    hn = bb.height_net
    dcn = hn.height_conv[-1]
    m = hn.bn(mlp)
    x = hn.height_se(g["height_net.reduce_conv"], hn.height_mlp(m)[..., None, None])
    rows.append(_row("dcn_in <- golden reduce_conv", hn.height_conv[:-1](x),
                     g["height_net.dcn_in"], 1e-4))
    rows.append(_row("context <- golden reduce_conv", hn.context_conv(hn.context_se(
        g["height_net.reduce_conv"], hn.context_mlp(m)[..., None, None])), g["context"], 1e-4))
    rows.append(_row("dcn_offset <- golden dcn_in", dcn.conv_offset(g["height_net.dcn_in"]),
                     g["height_net.dcn_offset"], 1e-4))
    rows.append(_row("dcn_out <- golden dcn_in+offset",
                     dcn.forward_with_offset(g["height_net.dcn_in"], g["height_net.dcn_offset"]),
                     g["height_net.dcn_out"], 1e-5))
    rows.append(_row("height_logits <- golden dcn_out", hn.height_layer(g["height_net.dcn_out"]),
                     g["height_logits"], 1e-4))
    rows.append(_row("bev_feat <- golden prob+context",
                     bb.voxel_pool(g["height_prob"], g["context"], gi, gkeep), g["bev_feat"], 1e-4))
    head = model.head(g["bev_feat"])
    for t, maps in enumerate(head):
        for k in (*HEAD_NAMES, "heatmap"):
            rows.append(_row(f"head.task{t}.{k} <- golden bev", maps[k], g[f"head.task{t}.{k}"],
                             2e-4))
    golden_tasks = [{k: g[f"head.task{t}.{k}"] for k in (*HEAD_NAMES, "heatmap")}
                    for t in range(len(tasks))]
    for label, src in [("from golden head maps", golden_tasks), ("end to end", tasks)]:
        boxes, scores, labels, prenms = decode(src, cfg["decode"])
        for t, (b, s, lab) in enumerate(prenms):
            w = (g[f"prenms.task{t}.bboxes"], g[f"prenms.task{t}.scores"],
                 g[f"prenms.task{t}.labels"])
            rows.append(_match_boxes(f"prenms.task{t} ({label})", (b, s, lab), w))
        rows.append(_match_boxes(f"boxes ({label})", (boxes, scores, labels),
                                 (g["boxes.bboxes"], g["boxes.scores"], g["boxes.labels"])))
    bad = sum(1 for r in rows if not r)
    print(f"\n{len(rows)} checks, {bad} failed (stage rows: README tolerances; end-to-end rows "
          f"after the height branch: {E2E_TOL:.0e})")
    return bad


def main():
    ap = argparse.ArgumentParser(description="Validate the PyTorch BEVHeight reference "
                                             "against the official golden.")
    ap.add_argument("--golden", default=GOLDEN)
    args = ap.parse_args()
    torch.manual_seed(0)
    sys.exit(1 if validate(args.golden) else 0)


if __name__ == "__main__":
    main()
