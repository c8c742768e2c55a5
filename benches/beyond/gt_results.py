#!/usr/bin/env python3
import json, sys, os, glob
ds = sys.argv[1]; out = sys.argv[2]
rows = ["scene_id,im_id,obj_id,score,R,t,time"]
for sdir in sorted(glob.glob(f"{ds}/test/*/")):
    s = int(os.path.basename(sdir.rstrip('/')))
    gt = json.load(open(f"{sdir}/scene_gt.json"))
    for im in sorted(gt, key=int):
        for g in gt[im]:
            rows.append(f"{s},{im},{g['obj_id']},1,{' '.join(map(str, g['cam_R_m2c']))},{' '.join(map(str, g['cam_t_m2c']))},-1")
open(out, 'w').write("\n".join(rows) + "\n")
