#!/usr/bin/env python3
"""Certified fraction of ground-truth poses by wrong-mask-pixel bin, from a certify run on GT rows."""
import json, sys
ds, run = sys.argv[1], sys.argv[2]
info = {(i['scene_id'], i['im_id'], i['gt_index']): i for i in json.load(open(f"{ds}/synth_info.json"))['instances']}
recs = [json.loads(l) for l in open(f"{run}/certificates.jsonl")]
bins = [(0, 0.1), (0.1, 0.15), (0.15, 0.25), (0.25, 1.0), (0, 9)]
for lo, hi in bins:
    sel = [r for r in recs if r['skipped'] is None and r['gt_index'] is not None and lo <= info[(r['scene_id'], r['im_id'], r['gt_index'])]['wrong_fract'] < hi and info[(r['scene_id'], r['im_id'], r['gt_index'])]['predicted']]
    if sel:
        print(f"  wrong {lo:.2f}-{hi:.2f}: n={len(sel):4d} certified {100*sum(r['oc'] for r in sel)/len(sel):5.1f}%  (3D/depth {100*sum(r['oc3d'] for r in sel)/len(sel):5.1f}%, 2D/mask {100*sum(r['oc2d'] for r in sel)/len(sel):5.1f}%)")
