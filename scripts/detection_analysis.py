#!/usr/bin/env python3
"""Where a model fails on a synthetic set. Usage:
  bevheight eval model --data DIR --split all --weights W.bpk --predictions P.json
  scripts/detection_analysis.py P.json DIR

Three reports over the ground-truth cars:
1. nearest car detection (score > 0.45) by range, and the yaw error of those within 1 m;
2. best 3D IoU car detection (score > 0.3, centre within 4 m; cars occluded 0-1) by range from
   the camera: the share at IoU >= 0.5, and the share if one error were removed (yaw, radial
   error along the camera ray, the whole centre, z, dimensions), with the median errors;
3. the yaw error of those detections (mod pi, signed) by the angle the camera sees the car
   from (its heading relative to the camera ray): a bias there would be a frame mistake, a
   spread at +-90 deg (side-on cars) a limit of the image evidence.
"""
import collections
import json
import math
import statistics as st
import sys

import numpy as np

pred = json.load(open(sys.argv[1]))
root = sys.argv[2]


def labels(fid):
    return json.load(open(f"{root}/label/virtuallidar/{fid}.json"))


def cars_of(boxes, score):
    return [b for b in boxes if b["class"] == "car" and b["score"] > score]


# --- 1. nearest detection -------------------------------------------------------------------
dists, yaw, rng = [], [], []
matched = total = npred = 0
for fid, boxes in pred.items():
    cars = cars_of(boxes, 0.45)
    npred += len(cars)
    for g in labels(fid):
        if g["type"] != "Car":
            continue
        total += 1
        gx, gy = g["3d_location"]["x"], g["3d_location"]["y"]
        best = min(((math.hypot(b["x"] - gx, b["y"] - gy), i) for i, b in enumerate(cars)), default=None)
        if best:
            dists.append(best[0])
            rng.append((math.hypot(gx, gy), best[0]))
            if best[0] < 1.0:
                matched += 1
                dy = (cars[best[1]]["yaw"] - g["rotation"]) % math.pi
                yaw.append(min(dy, math.pi - dy))
print("gt cars", total, "pred cars", npred, "within 1 m", matched, "frac", matched / total)
q = sorted(dists)
print("nearest-pred distance quartiles", [round(q[int(len(q) * f)], 2) for f in (0.1, 0.25, 0.5, 0.75)])
for lo, hi in ((0, 20), (20, 40), (40, 60), (60, 100)):
    s = [d for r, d in rng if lo <= r < hi]
    if s:
        print(f"range {lo}-{hi}: n={len(s)} median nearest {st.median(s):.2f} "
              f"within1m {sum(d < 1 for d in s) / len(s):.2f}")
print("yaw err (mod pi) of matches: median", round(st.median(yaw), 3),
      "frac<0.2", sum(y < 0.2 for y in yaw) / len(yaw))
h = collections.Counter(min(int(y / (math.pi / 2) * 6), 5) for y in yaw)
print("yaw err hist (6 bins over 0..90deg):", [h[i] for i in range(6)])


# --- 2. best-IoU detection and single-error oracles -------------------------------------------
def corners(x, y, l, w, yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    return [(x + c * dx - s * dy, y + s * dx + c * dy)
            for dx, dy in ((l / 2, w / 2), (-l / 2, w / 2), (-l / 2, -w / 2), (l / 2, -w / 2))]


def clip(subject, clipper):
    """Sutherland-Hodgman: the part of convex polygon `subject` inside convex `clipper` (CCW)."""
    out = subject
    for i in range(len(clipper)):
        a, b = clipper[i], clipper[(i + 1) % len(clipper)]
        inp, out = out, []
        if not inp:
            break

        def inside(p):
            return (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) >= 0

        def cross(p, q):
            d = (p[0] - q[0]) * (a[1] - b[1]) - (p[1] - q[1]) * (a[0] - b[0])
            if abs(d) < 1e-12:
                return q
            t = ((p[0] - a[0]) * (a[1] - b[1]) - (p[1] - a[1]) * (a[0] - b[0])) / d
            return (p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1]))

        for j in range(len(inp)):
            p, q = inp[j], inp[(j + 1) % len(inp)]
            if inside(q):
                if not inside(p):
                    out.append(cross(p, q))
                out.append(q)
            elif inside(p):
                out.append(cross(p, q))
    return out


def area(poly):
    n = len(poly)
    return abs(sum(poly[i][0] * poly[(i + 1) % n][1] - poly[(i + 1) % n][0] * poly[i][1]
                   for i in range(n))) / 2


def iou3d(a, b):
    """3D IoU of (x, y, z_bottom, l, w, h, yaw) boxes."""
    inter = clip(corners(a[0], a[1], a[3], a[4], a[6]), corners(b[0], b[1], b[3], b[4], b[6]))
    overlap_z = max(0.0, min(a[2] + a[5], b[2] + b[5]) - max(a[2], b[2]))
    common = (area(inter) if len(inter) > 2 else 0.0) * overlap_z
    return common / (a[3] * a[4] * a[5] + b[3] * b[4] * b[5] - common)


def camera_xy(fid):
    e = json.load(open(f"{root}/calib/virtuallidar_to_camera/{fid}.json"))
    r, t = np.array(e["rotation"]), np.array(e["translation"]).reshape(3)
    return (-r.T @ t)[:2]


rows = []
for fid, boxes in pred.items():
    cars = cars_of(boxes, 0.3)
    cam = camera_xy(fid)
    for g in labels(fid):
        if g["type"] != "Car" or g["occluded_state"] > 1:
            continue
        d, loc = g["3d_dimensions"], g["3d_location"]
        gt = (loc["x"], loc["y"], loc["z"] - d["h"] / 2, d["l"], d["w"], d["h"], g["rotation"])
        near = [(b["x"], b["y"], b["z"], b["l"], b["w"], b["h"], b["yaw"]) for b in cars
                if math.hypot(b["x"] - gt[0], b["y"] - gt[1]) <= 4]
        ray = np.array(gt[:2]) - cam
        dist = float(np.linalg.norm(ray))
        if not near:
            rows.append((dist, None))
            continue
        p = max(near, key=lambda b: iou3d(gt, b))
        ray /= dist
        off = np.array(p[:2]) - np.array(gt[:2])
        radial = float(off @ ray)
        dyaw = (p[6] - gt[6]) % math.pi
        azimuth = math.atan2(ray[1], ray[0])
        rows.append((dist, {
            "iou": iou3d(gt, p),
            "yaw": iou3d(gt, p[:6] + gt[6:]),
            "radial": iou3d(gt, (p[0] - radial * ray[0], p[1] - radial * ray[1]) + p[2:]),
            "centre": iou3d(gt, gt[:2] + p[2:]),
            "z": iou3d(gt, p[:2] + gt[2:3] + p[3:]),
            "dims": iou3d(gt, p[:3] + gt[3:6] + p[6:]),
            "e_radial": radial,
            "e_tangential": float(off @ np.array([-ray[1], ray[0]])),
            "e_yaw": min(dyaw, math.pi - dyaw),
            "e_yaw_signed": dyaw if dyaw <= math.pi / 2 else dyaw - math.pi,
            "observed": (gt[6] - azimuth + math.pi / 2) % math.pi - math.pi / 2,
        }))
print("\nbest-IoU car detection (score > 0.3) per ground-truth car (occluded 0-1), "
      "share at IoU >= 0.5 as is and with one error removed:")
for lo, hi in ((0, 20), (20, 40), (40, 60), (60, 200)):
    s = [m for r, m in rows if lo <= r < hi]
    found = [m for m in s if m]
    if not found:
        continue

    def share(k):
        return sum(m[k] >= 0.5 for m in found) / len(s)

    def med(k, f=abs):
        return st.median(f(m[k]) for m in found)

    print(f"range {lo}-{hi} m: n={len(s)} found {len(found)} | as is {share('iou'):.2f}, "
          + ", ".join(f"{k} {share(k):.2f}" for k in ("yaw", "radial", "centre", "z", "dims")))
    print(f"   median |radial| {med('e_radial'):.2f} m (bias {med('e_radial', float):+.2f}), "
          f"|tangential| {med('e_tangential'):.2f} m, yaw {med('e_yaw'):.3f} rad")

print("\nyaw error (mod pi) of those detections by the car's heading relative to the camera ray:")
found = [m for _, m in rows if m]
for lo in range(-90, 90, 30):
    s = [m for m in found if lo <= math.degrees(m["observed"]) < lo + 30]
    if s:
        print(f"heading {lo:+4d}..{lo + 30:+3d} deg: n={len(s):5d} "
              f"median |yaw| {st.median(m['e_yaw'] for m in s):.3f} rad, "
              f"signed {st.median(m['e_yaw_signed'] for m in s):+.3f}, "
              f"IoU >= 0.5 {sum(m['iou'] >= 0.5 for m in s) / len(s):.2f}")
