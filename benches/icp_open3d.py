"""certipose's Naive + ICP against Open3D's `registration_icp` on the same estimates.

Every annotated instance of a BOP set with a keypoint estimate (the `*.keypoints.json` that
`certipose synth` writes next to its predictions) is corrected by the Naive baseline (Kabsch of
the estimated keypoints), then refined from that pose by
- certipose `icp` (the engine's `Engine.correct(method="icp")`, settings from `--icp`), and
- Open3D's `registration_icp` point-to-point and point-to-plane, the observed points
  registered onto the model (source = observed points, target = the model's surface sampled
  uniformly, normals from the mesh), max correspondence distance a fraction of D, Open3D's
  default convergence criteria (30 iterations, relative fitness / RMSE 1e-6).
The script also runs Open3D in the other direction (model onto the observed points), since that
is how `registration_icp` is often called. Prints accuracy (ADD-S < 0.05·D), AUC@0.1·D (VOCap)
and seconds per method as a markdown table (`--json FILE` for the numbers).

    python benches/icp_open3d.py DATASET --keypoints PRED.keypoints.json [--masks mask_detected]

Open3D is an optional dependency (`pip install open3d`); without it only certipose's rows are
printed. Instances whose (scene, image, object) has more than one annotation are left out (the
keypoint file does not say which instance an estimate belongs to).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import certipose as cp


def load(args):
    obs = cp.bop.load_observations(args.dataset, args.split, masks=args.masks, max_points=args.max_points,
                                   with_gt=True)
    estimates = {}
    for e in json.loads(Path(args.keypoints).read_text()):
        key = (int(e["scene_id"]), int(e["im_id"]), int(e["obj_id"]))
        estimates.setdefault(key, []).append(np.asarray(e["keypoints"], np.float32))
    count = {}
    for (s, i, _), o in zip(obs.keys, obs.obj_ids):
        count[(s, i, int(o))] = count.get((s, i, int(o)), 0) + 1
    keep, kps = [], []
    for j, ((s, i, _), o) in enumerate(zip(obs.keys, obs.obj_ids)):
        k = (s, i, int(o))
        if count[k] == 1 and len(estimates.get(k, [])) == 1:
            keep.append(j)
            kps.append(estimates[k][0])
    return obs.subset(keep), kps


def score(engine, obs, R, t):
    d = np.array([engine.diameter(int(o)) for o in obs.obj_ids])
    adds = engine.adds(np.asarray(R, np.float32), np.asarray(t, np.float32), obs.gt_R, obs.gt_t, obs.obj_ids)
    acc = float(np.mean(adds < 0.05 * d))
    auc = float(cp.auc(adds / d, 0.1))
    return acc, auc


def open3d_icp(o3d, models, obs, R0, t0, fraction, plane, model_to_scene):
    reg = o3d.pipelines.registration
    est = reg.TransformationEstimationPointToPlane() if plane else reg.TransformationEstimationPointToPoint()
    R, t = [], []
    for j in range(len(obs)):
        cloud, dia = models[int(obs.obj_ids[j])]
        scene = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(obs.points[j].astype(np.float64)))
        init = np.eye(4)
        init[:3, :3], init[:3, 3] = R0[j], t0[j]
        if model_to_scene:
            if plane:
                scene.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(20))
                scene.orient_normals_towards_camera_location(np.zeros(3))
            res = reg.registration_icp(cloud, scene, fraction * dia, init, est)
            T = res.transformation
        else:
            res = reg.registration_icp(scene, cloud, fraction * dia, np.linalg.inv(init), est)
            T = np.linalg.inv(res.transformation)
        R.append(T[:3, :3])
        t.append(T[:3, 3])
    return np.array(R), np.array(t)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("dataset")
    p.add_argument("--keypoints", required=True, help="keypoint estimates (JSON list: scene_id, im_id, obj_id, keypoints)")
    p.add_argument("--split", default="test")
    p.add_argument("--masks", default="mask_detected")
    p.add_argument("--max-points", type=int, default=None, help="observed points per instance (default: all)")
    p.add_argument("--fractions", default="0.05,0.1,0.3", help="max correspondence distances for Open3D, fractions of D")
    p.add_argument("--icp", action="append", default=[], metavar="JSON",
                   help="certipose icp settings to run, e.g. '{\"max_correspondence\": 0.3}' (repeatable; default: the engine's defaults)")
    p.add_argument("--samples", type=int, default=10000, help="points sampled on each model's surface for Open3D")
    p.add_argument("--directions", default="points,model",
                   help="Open3D's pairing directions to run: points (observed → model), model (model → observed), none")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()

    engine = cp.Engine(f"{args.dataset}/models", backend="cpu")
    obs, kps = load(args)
    rows = []

    def row(name, R, t, seconds):
        acc, auc = score(engine, obs, R, t)
        rows.append({"method": name, "accuracy": acc, "auc": auc, "seconds": seconds})
        print(f"| {name} | {100 * acc:.1f}% | {100 * auc:.1f} | {seconds:.2f} |", flush=True)

    print(f"{len(obs)} estimates from {args.keypoints} ({args.masks})\n")
    print("| method | accuracy (ADD-S < 0.05·D) | AUC@0.1·D | seconds |")
    print("|---|---|---|---|")
    t0 = time.perf_counter()
    naive = engine.correct(obs.points, kps, obs.obj_ids, method="naive")
    row("Naive", naive["R"], naive["t"], time.perf_counter() - t0)
    for settings in args.icp or ["{}"]:
        params = json.loads(settings)
        t0 = time.perf_counter()
        r = engine.correct(obs.points, kps, obs.obj_ids, method="icp", params=params or None)
        row(f"certipose icp {settings}", r["R"], r["t"], time.perf_counter() - t0)
    directions = [d for d in args.directions.split(",") if d in ("points", "model")]
    try:
        import open3d as o3d
        if not directions:
            raise ImportError
    except ImportError:
        print("\nno Open3D rows (not installed: pip install open3d; or --directions none)")
    else:
        models = {}
        for o in np.unique(obs.obj_ids):
            mesh = o3d.io.read_triangle_mesh(str(Path(args.dataset) / "models" / f"obj_{int(o):06d}.ply"))
            mesh.compute_triangle_normals()
            mesh.compute_vertex_normals()
            models[int(o)] = (mesh.sample_points_uniformly(args.samples), engine.diameter(int(o)))
        for fraction in [float(f) for f in args.fractions.split(",")]:
            for plane in (False, True):
                for m2s in [d == "model" for d in directions]:
                    t0 = time.perf_counter()
                    R, t = open3d_icp(o3d, models, obs, naive["R"], naive["t"], fraction, plane, m2s)
                    kind = "point-to-plane" if plane else "point-to-point"
                    way = "model → points" if m2s else "points → model"
                    row(f"Open3D {kind} {fraction}·D, {way}", R, t, time.perf_counter() - t0)
    if args.json:
        args.json.write_text(json.dumps({"estimates": len(obs), "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
