#!/usr/bin/env python3
"""Per-estimate ADD-S of a correct run against scene_gt (matched by gt_index), with the
instance's wrong-mask fraction: prints accuracy, mean ADD-S/D, certificate precision/recall.
    python3 adds_certified.py DATASET RUN [ESTIMATOR] [bad | per-object]
`bad` lists the inaccurate estimates; `per-object` prints instead, per object,
`obj_id certified% precision% recall% n`."""
import json, sys, csv
import numpy as np
import certipose as cp
ds, run = sys.argv[1], sys.argv[2]
est = int(sys.argv[3]) if len(sys.argv) > 3 else 0
eng = cp.Engine(f"{ds}/models", backend="cpu")
info = {(i['scene_id'], i['im_id'], i['gt_index']): i for i in json.load(open(f"{ds}/synth_info.json"))['instances']}
gts = {}
recs = [json.loads(l) for l in open(f"{run}/certificates.jsonl")]
recs = [r for r in recs if r['estimator'] == est and r['skipped'] is None]
R, t, gR, gt, ids, wrong, oc = [], [], [], [], [], [], []
for r in recs:
    s = r['scene_id']
    if s not in gts:
        gts[s] = json.load(open(f"{ds}/test/{s:06d}/scene_gt.json"))
    g = gts[s][str(r['im_id'])][r['gt_index']]
    R.append(np.array(r['R']).reshape(3, 3)); t.append(r['t'])
    gR.append(np.array(g['cam_R_m2c']).reshape(3, 3)); gt.append(g['cam_t_m2c'])
    ids.append(r['obj_id']); wrong.append(info[(s, r['im_id'], r['gt_index'])]['wrong_fract']); oc.append(r['oc'])
ids = np.array(ids); wrong = np.array(wrong); oc = np.array(oc)
e = eng.adds(np.array(R), np.array(t), np.array(gR), np.array(gt), ids)
D = np.array([eng.diameter(int(i)) for i in ids])
rel = e / D
mode = sys.argv[4] if len(sys.argv) > 4 else None
for name, sel in [("all", wrong >= 0), ("wrong<=0.1", wrong <= 0.1)] if mode != "per-object" else []:
    acc = rel[sel] < 0.05
    c = oc[sel]
    prec = (acc & c).sum() / max(1, c.sum()); rec = (acc & c).sum() / max(1, acc.sum())
    print(f"{name:11s} n={sel.sum():4d} acc@.05D={100*acc.mean():5.1f}%  mean ADD-S/D={rel[sel].mean():.4f}  median={np.median(rel[sel]):.4f}  cert={100*c.mean():5.1f}%  prec={100*prec:5.1f}%  recall={100*rec:5.1f}%")
if mode == "per-object":
    acc_all = rel < 0.05
    for o in sorted(set(ids.tolist())):
        m = ids == o
        c, a = oc[m], acc_all[m]
        prec = (a & c).sum() / c.sum() if c.sum() else float('nan')
        rec = (a & c).sum() / a.sum() if a.sum() else float('nan')
        print(f"{o} {100*c.mean():.1f} {100*prec:.1f} {100*rec:.1f} {m.sum()}")
    sys.exit(0)
if mode:
    bad = np.flatnonzero(rel >= 0.05)
    for i in bad:
        print(recs[i]['scene_id'], recs[i]['im_id'], recs[i]['gt_index'], ids[i], f"{rel[i]:.3f}", oc[i], f"{wrong[i]:.2f}", recs[i]['iterations'])
