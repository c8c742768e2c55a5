"""Expected BOP19 values for `tests/bop19.rs`, computed by bop_toolkit itself.

bop_toolkit is not a dependency of certipose: mirror https://github.com/thodan/bop_toolkit
and point `--bop-toolkit` at the checkout. This script imports its `bop_toolkit_lib`
(`pose_error.vsd/mssd/mspd`, `misc.get_symmetry_transformations`,
`misc.overlapping_sphere_projections`, `pose_matching.match_poses_scene`,
`score.calc_localization_scores`) and follows `scripts/eval_calc_errors.py` and
`scripts/eval_calc_scores.py` of the BOP19 evaluation (`eval_bop19_pose.py`: n_top = -1,
VSD δ = 15 mm, τ = 0.05..0.5, step cost, MSSD 0.05..0.5·D, MSPD 5..50 px × 640 / width,
visib_gt_min = -1, max_sym_disc_step = 0.01). The VSD renderer behind `pose_error.vsd` is
Open3D's ray caster (a ray through each pixel centre, at integer pixel coordinates as BOP's
cameras define them), a different renderer from certipose's rasteriser on purpose.

1. the dataset: `certipose synth --out DATA --scenes 8 --images 12 --objects 6 --seed 7`
   (the bundled models, with the can's and the box's symmetries in `models_info.json`);
2. the estimates (`results.csv`, written here): two per ground-truth instance, perturbed by a
   rotation of up to 25° and a translation of up to 0.15·D, plus for every can one turned by a
   random angle about its axis of revolution and for every box one turned by 180° about z
   (both correct under their symmetries), and one estimate per image of an object the image
   does not show (never matched); scores uniform in (0, 1). Numbers are printed as the
   shortest text of an f32 (certipose reads f32); bop_toolkit gets that text read as f64, as
   its `load_bop_results` would;
3. the targets: `test_targets_bop19.json`, every instance with visib_fract >= 0.1 (how BOP
   made its targets), written into DATA and next to this script; certipose reads the same file.

Writes `results.csv`, `test_targets_bop19.json` and `expected.json` (per estimate and ground truth: VSD per τ, MSSD,
MSPD; AR_VSD, AR_MSSD, AR_MSPD, AR overall and per object) next to this script.

    pip install numpy scipy open3d
    python tests/bop19/make_expected.py --bop-toolkit /path/to/bop_toolkit \\
        --certipose target/release/certipose
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SYNTH = ["--scenes", "8", "--images", "12", "--objects", "6", "--seed", "7"]


def rot(axis, angle) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


class RaycastRenderer:
    """bop_toolkit's renderer interface (`render_object(obj_id, R, t, fx, fy, cx, cy)["depth"]`)
    over Open3D's RaycastingScene."""

    def __init__(self, o3d, width, height):
        self.o3d, self.w, self.h, self.meshes = o3d, width, height, {}

    def add_object(self, obj_id, path):
        self.meshes[obj_id] = self.o3d.io.read_triangle_mesh(str(path))

    def render_object(self, obj_id, R, t, fx, fy, cx, cy):
        o3d = self.o3d
        m = self.meshes[obj_id]
        v = np.asarray(m.vertices) @ np.asarray(R).T + np.asarray(t).reshape(1, 3)
        mesh = o3d.t.geometry.TriangleMesh()
        mesh.vertex.positions = o3d.core.Tensor(v.astype(np.float32))
        mesh.triangle.indices = o3d.core.Tensor(np.asarray(m.triangles).astype(np.int32))
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(mesh)
        u, w = np.meshgrid(np.arange(self.w), np.arange(self.h))
        d = np.stack([(u - cx) / fx, (w - cy) / fy, np.ones_like(u, float)], axis=-1)
        rays = np.concatenate([np.zeros_like(d), d], axis=-1).reshape(-1, 6).astype(np.float32)
        hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().reshape(self.h, self.w)
        depth = np.where(np.isfinite(hit), hit, 0.0)  # t along (x/z, y/z, 1) is the depth z
        return {"depth": depth.astype(np.float32)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--bop-toolkit", required=True, type=Path, help="a checkout of thodan/bop_toolkit")
    p.add_argument("--certipose", required=True, type=Path, help="the certipose binary (for synth)")
    p.add_argument("--data", type=Path, default=None, help="dataset folder to (re)create (default: a temporary one)")
    p.add_argument("--seed", type=int, default=19)
    args = p.parse_args()
    sys.path.insert(0, str(args.bop_toolkit))
    import open3d as o3d
    from bop_toolkit_lib import inout, misc, pose_error, pose_matching, score

    tmp = tempfile.TemporaryDirectory()
    data = args.data or Path(tmp.name) / "data"
    subprocess.run([str(args.certipose), "synth", "--out", str(data), *SYNTH], check=True, stdout=subprocess.DEVNULL)
    models_info = inout.load_json(data / "models" / "models_info.json", keys_to_int=True)
    obj_ids = sorted(models_info)
    models = {o: inout.load_ply(str(data / "models" / f"obj_{o:06d}.ply")) for o in obj_ids}
    syms = {o: misc.get_symmetry_transformations(models_info[o], 0.01) for o in obj_ids}
    rng = np.random.default_rng(args.seed)

    # Scenes, targets, estimates.
    split = data / "test"
    scenes = sorted(int(s.name) for s in split.iterdir() if s.is_dir())
    targets, rows = [], []
    gt_all, info_all, cam_all = {}, {}, {}
    for s in scenes:
        d = split / f"{s:06d}"
        gt_all[s] = inout.load_scene_gt(str(d / "scene_gt.json"))
        info_all[s] = inout.load_json(str(d / "scene_gt_info.json"), keys_to_int=True)
        cam_all[s] = inout.load_scene_camera(str(d / "scene_camera.json"))
        for im, gts in gt_all[s].items():
            counts = {}
            for g, gt in enumerate(gts):
                if info_all[s][im][g]["visib_fract"] >= 0.1:
                    counts[gt["obj_id"]] = counts.get(gt["obj_id"], 0) + 1
            targets += [{"scene_id": s, "im_id": im, "obj_id": o, "inst_count": n} for o, n in sorted(counts.items())]
            for gt in gts:
                o, R, t = gt["obj_id"], gt["cam_R_m2c"], gt["cam_t_m2c"].reshape(3)
                dia = models_info[o]["diameter"]
                poses = []
                for _ in range(2):
                    dR = rot(rng.normal(size=3), np.radians(rng.uniform(0, 25)))
                    dt = rng.normal(size=3)
                    poses.append((R @ dR, t + rng.uniform(0, 0.15) * dia * dt / np.linalg.norm(dt)))
                if o == 1:
                    poses.append((R @ rot([0, 0, 1], rng.uniform(0, 2 * np.pi)), t + rng.normal(size=3)))
                if o == 2:
                    poses.append((R @ rot([0, 0, 1], np.pi), t + rng.normal(size=3)))
                rows += [(s, im, o, R_, t_) for R_, t_ in poses]
            absent = [o for o in obj_ids if o not in {g["obj_id"] for g in gts}]
            if absent:
                g0 = gts[0]
                rows.append((s, im, absent[0], g0["cam_R_m2c"], g0["cam_t_m2c"].reshape(3)))
    for folder in (data, HERE):
        with open(folder / "test_targets_bop19.json", "w") as fh:
            json.dump(targets, fh)

    lines = ["scene_id,im_id,obj_id,score,R,t,time"]
    ests = []
    for i, (s, im, o, R, t) in enumerate(rows):
        text = [str(np.float32(x)) for x in (rng.uniform(0.01, 1.0), *np.ravel(R), *np.ravel(t))]
        lines.append(f"{s},{im},{o},{text[0]},{' '.join(text[1:10])},{' '.join(text[10:])},-1")
        v = np.array([float(x) for x in text])
        ests.append({"row": i, "scene_id": s, "im_id": im, "obj_id": o, "score": v[0],
                     "R": v[1:10].reshape(3, 3), "t": v[10:].reshape(3, 1)})
    (HERE / "results.csv").write_text("\n".join(lines) + "\n")

    # Errors, as eval_calc_errors.py (n_top = -1: the inst_count best-scoring per target).
    width = None
    ren = None
    taus = list(np.arange(0.05, 0.51, 0.05))
    by_key = {}
    for e in ests:
        by_key.setdefault((e["scene_id"], e["im_id"], e["obj_id"]), []).append(e)
    errors_out, scene_errs = [], {s: [] for s in scenes}
    for tg in targets:
        s, im, o, n = tg["scene_id"], tg["im_id"], tg["obj_id"], tg["inst_count"]
        cam = cam_all[s][im]
        K = cam["cam_K"]
        depth = inout.load_depth(str(split / f"{s:06d}" / "depth" / f"{im:06d}.png")) * cam["depth_scale"]
        if ren is None:
            width = depth.shape[1]
            ren = RaycastRenderer(o3d, depth.shape[1], depth.shape[0])
            for oo in obj_ids:
                ren.add_object(oo, data / "models" / f"obj_{oo:06d}.ply")
        chosen = sorted(enumerate(by_key.get((s, im, o), [])), key=lambda x: x[1]["score"], reverse=True)[:n]
        for _, e in chosen:
            errs = {}
            for g, gt in enumerate(gt_all[s][im]):
                if gt["obj_id"] != o:
                    continue
                Rg, tg_ = gt["cam_R_m2c"], gt["cam_t_m2c"]
                dia = models_info[o]["diameter"]
                if misc.overlapping_sphere_projections(0.5 * dia, e["t"].squeeze(), tg_.squeeze()):
                    v = pose_error.vsd(e["R"], e["t"], Rg, tg_, depth, K, 15, taus, True, dia, ren, o, "step")
                else:
                    v = [1.0] * len(taus)
                if np.linalg.norm(e["t"] - tg_) < dia:
                    ms = pose_error.mssd(e["R"], e["t"], Rg, tg_, models[o]["pts"], syms[o])
                else:
                    ms = float("inf")
                mp = pose_error.mspd(e["R"], e["t"], Rg, tg_, K, models[o]["pts"], syms[o])
                errs[g] = (list(map(float, v)), float(ms), float(mp))
                errors_out.append([e["row"], g, None if not np.isfinite(ms) else float(ms), float(mp), *errs[g][0]])
            scene_errs[s].append({"im_id": im, "obj_id": o, "est_id": e["row"], "score": e["score"], "errors": errs})

    # Scores, as eval_calc_scores.py per threshold, AR as eval_bop19_pose.py.
    def recalls(kind, th, tau_index=None):
        matches = []
        for s in scenes:
            ims = {t["im_id"] for t in targets if t["scene_id"] == s}
            sg = {im: gt_all[s][im] for im in ims}
            si = {im: info_all[s][im] for im in ims}
            valid = {}
            for im in ims:
                order = sorted(range(len(sg[im])), key=lambda g: si[im][g]["visib_fract"], reverse=True)
                to_add = {t["obj_id"]: t["inst_count"] for t in targets if t["scene_id"] == s and t["im_id"] == im}
                valid[im] = [False] * len(sg[im])
                for g in order:
                    oo = sg[im][g]["obj_id"]
                    if to_add.get(oo, 0) > 0:
                        valid[im][g] = True
                        to_add[oo] -= 1
            errs = []
            for e in scene_errs[s]:
                ee = {}
                for g, (v, ms, mp) in e["errors"].items():
                    if kind == "vsd":
                        ee[g] = [v[tau_index]]
                    elif kind == "mssd":
                        ee[g] = [ms / models_info[e["obj_id"]]["diameter"]]
                    else:
                        ee[g] = [mp * 640.0 / width]
                errs.append({**e, "errors": ee, "gt_visib_fracts": {g: si[e["im_id"]][g]["visib_fract"] for g in ee}})
            matches += pose_matching.match_poses_scene(s, sg, si, valid, errs, [th], -1)
        res = score.calc_localization_scores(scenes, obj_ids, matches, -1, do_print=False)
        return res["recall"], res["obj_recalls"]

    fr = list(np.arange(0.05, 0.51, 0.05))
    px = list(np.arange(5, 51, 5))
    ar = {}
    per = {o: {} for o in obj_ids}
    for kind, ths, tau_ix in [("vsd", fr, range(len(taus))), ("mssd", fr, [None]), ("mspd", px, [None])]:
        rs, objs = [], {o: [] for o in obj_ids}
        for ti in tau_ix:
            for th in ths:
                r, ob = recalls(kind, th, ti)
                rs.append(r)
                for o in obj_ids:
                    objs[o].append(ob[o])
        ar[f"ar_{kind}"] = float(np.mean(rs))
        for o in obj_ids:
            per[o][f"ar_{kind}"] = float(np.mean(objs[o]))
    ar["ar"] = (ar["ar_vsd"] + ar["ar_mssd"] + ar["ar_mspd"]) / 3
    for o in obj_ids:
        per[o]["ar"] = (per[o]["ar_vsd"] + per[o]["ar_mssd"] + per[o]["ar_mspd"]) / 3
    out = {
        "made_by": "tests/bop19/make_expected.py with bop_toolkit_lib (thodan/bop_toolkit) and Open3D ray casting",
        "synth": SYNTH,
        "estimates_evaluated": sum(len(v) for v in scene_errs.values()),
        "overall": ar,
        "per_object": {str(o): per[o] for o in obj_ids},
        "errors_columns": ["row", "gt_id", "mssd_mm (null: inf)", "mspd_px", "vsd per tau 0.05..0.5"],
        "errors": errors_out,
    }
    (HERE / "expected.json").write_text(json.dumps(out, separators=(",", ":")) + "\n")
    print(json.dumps({k: out[k] for k in ("estimates_evaluated", "overall", "per_object")}, indent=1))


if __name__ == "__main__":
    main()
