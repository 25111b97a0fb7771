#!/usr/bin/env python3
"""Where a model fails on a synthetic set: for each ground-truth car, the nearest car detection
(score > 0.45) by range, and the yaw error of those within 1 m. Usage:
  bevheight eval model --data DIR --split all --weights W.bpk --predictions P.json
  scripts/detection_analysis.py P.json DIR
"""
import json, math, sys, os, statistics as st
pred=json.load(open(sys.argv[1])); root=sys.argv[2]
dists=[]; yaw=[]; matched=0; total=0; fp=0; npred=0
rng=[]
for fid, boxes in pred.items():
    gt=[g for g in json.load(open(f'{root}/label/virtuallidar/{fid}.json')) if g['type'] in ('Car','Van','Truck','Bus')]
    cars=[b for b in boxes if b['class']=='car' and b['score']>0.45]
    npred+=len(cars)
    used=set()
    for g in gt:
        if g['type']!='Car': continue
        total+=1
        gx,gy=g['3d_location']['x'],g['3d_location']['y']
        best=None
        for i,b in enumerate(cars):
            d=math.hypot(b['x']-gx,b['y']-gy)
            if best is None or d<best[0]: best=(d,i)
        if best:
            dists.append(best[0]); rng.append((math.hypot(gx,gy),best[0]))
            if best[0]<1.0:
                matched+=1
                b=cars[best[1]]; dy=(b['yaw']-g['rotation'])%math.pi; yaw.append(min(dy,math.pi-dy))
print('gt cars',total,'pred cars',npred,'within 1 m',matched, 'frac',matched/total)
q=sorted(dists); print('nearest-pred distance quartiles', [round(q[int(len(q)*f)],2) for f in (0.1,0.25,0.5,0.75)])
for lo,hi in ((0,20),(20,40),(40,60),(60,100)):
    s=[d for r,d in rng if lo<=r<hi]
    if s: print(f'range {lo}-{hi}: n={len(s)} median nearest {st.median(s):.2f} within1m {sum(d<1 for d in s)/len(s):.2f}')
print('yaw err (mod pi) of matches: median', round(st.median(yaw),3), 'frac<0.2', sum(y<0.2 for y in yaw)/len(yaw))
import collections
h=collections.Counter(min(int(y/(math.pi/2)*6),5) for y in yaw)
print('yaw err hist (6 bins over 0..90deg):', [h[i] for i in range(6)])
# signed analysis: pred yaw vs gt rotation and vs -rotation and pi/2-rotation
cands={'same':lambda r:r,'neg':lambda r:-r,'half_minus':lambda r:math.pi/2-r,'half_plus':lambda r:r+math.pi/2}
for name,f in cands.items():
    errs=[]
    for fid, boxes in pred.items():
        gt=[g for g in json.load(open(f'{root}/label/virtuallidar/{fid}.json')) if g['type']=='Car']
        cars=[b for b in boxes if b['class']=='car' and b['score']>0.45]
        for g in gt:
            gx,gy=g['3d_location']['x'],g['3d_location']['y']
            c=[b for b in cars if math.hypot(b['x']-gx,b['y']-gy)<1.0]
            if c:
                d=(c[0]['yaw']-f(g['rotation']))%(2*math.pi); errs.append(min(d,2*math.pi-d))
    print(name,'median full-circle err',round(st.median(errs),3),'frac<0.3',round(sum(e<0.3 for e in errs)/len(errs),3))
