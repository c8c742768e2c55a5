#!/usr/bin/env python3
"""Per-object certificate precision and recall of one run against scene_gt (estimator 0):
prints `obj_id certified% precision% recall% n` per object.
    python3 per_object.py DATASET RUN"""
import json, sys
import numpy as np
import certipose as cp
ds, run = sys.argv[1], sys.argv[2]
eng = cp.Engine(f"{ds}/models", backend="cpu")
recs = [json.loads(l) for l in open(f"{run}/certificates.jsonl")]
recs = [r for r in recs if r['estimator'] == 0 and r['skipped'] is None]
gts, R, t, gR, gt, ids, oc = {}, [], [], [], [], [], []
for r in recs:
    s = r['scene_id']
    if s not in gts:
        gts[s] = json.load(open(f"{ds}/test/{s:06d}/scene_gt.json"))
    g = gts[s][str(r['im_id'])][r['gt_index']]
    R.append(np.array(r['R']).reshape(3, 3)); t.append(r['t'])
    gR.append(np.array(g['cam_R_m2c']).reshape(3, 3)); gt.append(g['cam_t_m2c'])
    ids.append(r['obj_id']); oc.append(r['oc'])
ids, oc = np.array(ids), np.array(oc)
e = eng.adds(np.array(R), np.array(t), np.array(gR), np.array(gt), ids)
acc = e / np.array([eng.diameter(int(i)) for i in ids]) < 0.05
for o in sorted(set(ids.tolist())):
    m = ids == o
    c, a = oc[m], acc[m]
    prec = (a & c).sum() / c.sum() if c.sum() else float('nan')
    rec = (a & c).sum() / a.sum() if a.sum() else float('nan')
    print(f"{o} {100*c.mean():.1f} {100*prec:.1f} {100*rec:.1f} {m.sum()}")
