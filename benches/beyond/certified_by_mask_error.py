#!/usr/bin/env python3
"""Certified fraction of ground-truth poses by wrong-mask-pixel bin, from a certify run on GT rows
(either certificate: the depth kind's records name its tests oc_depth / oc_mask).
    python3 certified_by_mask_error.py DATASET RUN [per-object]
`per-object` prints instead, per object, `obj_id n certified% (depth/3D%, mask/2D%)` over every
ground-truth instance with a mask (as the self-training experiment's real-test set holds them),
not only those `synth` made predictions for."""
import json, sys
ds, run = sys.argv[1], sys.argv[2]
per_object = len(sys.argv) > 3 and sys.argv[3] == "per-object"
info = {(i['scene_id'], i['im_id'], i['gt_index']): i for i in json.load(open(f"{ds}/synth_info.json"))['instances']}
recs = [json.loads(l) for l in open(f"{run}/certificates.jsonl")]
first = lambda r: r.get('oc3d', r.get('oc_depth'))
second = lambda r: r.get('oc2d', r.get('oc_mask'))
kept = [r for r in recs if r['skipped'] is None and r['gt_index'] is not None
        and (per_object or info[(r['scene_id'], r['im_id'], r['gt_index'])]['predicted'])]


def line(name, sel):
    n = len(sel)
    print(f"  {name}: n={n:4d} certified {100*sum(r['oc'] for r in sel)/n:5.1f}%  "
          f"(3D/depth {100*sum(first(r) for r in sel)/n:5.1f}%, 2D/mask {100*sum(second(r) for r in sel)/n:5.1f}%)")


if per_object:
    for o in sorted({r['obj_id'] for r in kept}):
        line(f"obj {o}", [r for r in kept if r['obj_id'] == o])
    line("all", kept)
else:
    for lo, hi in [(0, 0.1), (0.1, 0.15), (0.15, 0.25), (0.25, 1.0), (0, 9)]:
        sel = [r for r in kept if lo <= info[(r['scene_id'], r['im_id'], r['gt_index'])]['wrong_fract'] < hi]
        if sel:
            line(f"wrong {lo:.2f}-{hi:.2f}", sel)
