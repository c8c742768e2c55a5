"""A BOP test set made without certipose: its own meshes, renderer, sensor and detector.

``certipose synth`` makes every other data set in this repository, so a default tuned on
them could pass for good while it only fits synth. This script writes a set the engine never
made (numpy only; no certipose code or binary is used):

- meshes: a torus (continuous symmetry about its axis), a hexagonal nut (hole, flat faces)
  and a "drill" of three overlapping boxes and a cylinder (internal faces, as CAD exports
  often have); ASCII PLY in millimetres, ``models_info.json`` with diameters from the
  vertices;
- scenes: a table plane seen from above at 35–70° elevation, 550–1100 mm away, 3–5 objects
  resting on it upright, 848×480 pixels, a principal point off the centre and a focal length
  that differs per scene;
- a stereo-like sensor: disparity d = f·B/z with Gaussian noise of 0.06 px, quantised to
  1/16 px (so σ_z = z²·σ_d/(f·B) grows with z², and the depth steps grow with it too), an
  occlusion check against a second camera B = 55 mm to the right (pixels it cannot see are
  0), 1% random dropouts, flying pixels (a fifth of the pixels on depth edges take a mix of
  the two depths), stored at ``depth_scale`` 0.1 (tenths of a millimetre);
- a detector: each visible mask dilated by 0–3 px, a random disc of it removed, and a random
  band of its surroundings added (bleeding), written as COCO run-length JSON (column-major,
  uncompressed counts) with a score, and as BOP mask files (``mask_detected/``, beside the true
  ``mask_visib/``; an instance under 200 visible pixels is not detected: an empty file);
- estimates: the true pose turned about a random axis by 5–40° and moved by N(0, 0.08·D)
  per axis for 80% of the instances, a random rotation and N(0, 0.2·D) for the rest.

Also written: the true poses as a BOP results CSV (``gt.csv``, to ask which true poses the
certificates pass) and ``truth.json`` with the sensor's σ_z at 500…1300 mm. Usage:

    python benches/foreign/make_set.py --out /tmp/foreign [--scenes 6 --images 8 --seed 0 --disparity-noise 0.06]

``benches/foreign/run.sh`` makes the set and runs certipose on it with defaults.
"""

import argparse
import json
from pathlib import Path

import numpy as np

W, H = 848, 480
BASELINE = 55.0  # mm
SIGMA_DISP = 0.06  # px
SUBPIXEL = 16  # disparity steps per pixel
DEPTH_SCALE = 0.1  # mm per depth unit


# ----------------------------------------------------------------------------- meshes
def torus(R=45.0, r=15.0, nu=48, nv=24):
    u, v = np.meshgrid(np.arange(nu) * 2 * np.pi / nu, np.arange(nv) * 2 * np.pi / nv, indexing="ij")
    verts = np.stack([(R + r * np.cos(v)) * np.cos(u), (R + r * np.cos(v)) * np.sin(u), r * np.sin(v)], -1).reshape(-1, 3)
    idx = lambda i, j: (i % nu) * nv + (j % nv)
    faces = []
    for i in range(nu):
        for j in range(nv):
            a, b, c, d = idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)
            faces += [(a, b, c), (a, c, d)]
    return verts, np.array(faces)


def nut(outer=30.0, inner=14.0, height=25.0):
    ang = np.arange(6) * np.pi / 3
    o = np.stack([outer * np.cos(ang), outer * np.sin(ang)], -1)
    i = np.stack([inner * np.cos(ang), inner * np.sin(ang)], -1)
    z0, z1 = -height / 2, height / 2
    # vertices: outer bottom 0-5, outer top 6-11, inner bottom 12-17, inner top 18-23
    verts = np.concatenate([np.c_[o, np.full(6, z0)], np.c_[o, np.full(6, z1)], np.c_[i, np.full(6, z0)], np.c_[i, np.full(6, z1)]])
    faces = []
    for k in range(6):
        n = (k + 1) % 6
        faces += [(k, n, 6 + n), (k, 6 + n, 6 + k)]  # outer wall
        faces += [(12 + k, 18 + n, 12 + n), (12 + k, 18 + k, 18 + n)]  # inner wall (facing in)
        faces += [(6 + k, 6 + n, 18 + n), (6 + k, 18 + n, 18 + k)]  # top annulus
        faces += [(k, 12 + n, n), (k, 12 + k, 12 + n)]  # bottom annulus
    return verts, np.array(faces)


def box(lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    verts = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    faces = [f for a, b, c, d in quads for f in ((a, b, c), (a, c, d))]
    return verts, np.array(faces)


def cylinder(r, z0, z1, n=32):
    ang = np.arange(n) * 2 * np.pi / n
    ring = np.stack([r * np.cos(ang), r * np.sin(ang)], -1)
    verts = np.concatenate([np.c_[ring, np.full(n, z0)], np.c_[ring, np.full(n, z1)], [[0, 0, z0], [0, 0, z1]]])
    faces = []
    for k in range(n):
        m = (k + 1) % n
        faces += [(k, m, n + m), (k, n + m, n + k), (2 * n, m, k), (2 * n + 1, n + k, n + m)]
    return verts, np.array(faces)


def merge(*parts):
    verts, faces, off = [], [], 0
    for v, f in parts:
        verts.append(v)
        faces.append(f + off)
        off += len(v)
    return np.concatenate(verts), np.concatenate(faces)


def drill():
    body = box([-20, -30, -75], [20, 30, 40])
    head = box([-25, -30, 40], [25, 90, 75])
    grip = box([-18, -28, -95], [18, 28, -70])
    v, f = cylinder(9.0, 0.0, 45.0)
    # the nozzle along +y out of the head
    v = v[:, [0, 2, 1]] + [0.0, 90.0, 57.5]
    f = f[:, [0, 2, 1]]
    return merge(body, head, grip, (v, f))


MESHES = {1: torus, 2: nut, 3: drill}


def write_ply(path, verts, faces):
    lines = ["ply", "format ascii 1.0", "comment made by benches/foreign/make_set.py", f"element vertex {len(verts)}",
             "property float x", "property float y", "property float z", f"element face {len(faces)}",
             "property list uchar int vertex_indices", "end_header"]
    lines += [f"{x:.5f} {y:.5f} {z:.5f}" for x, y, z in verts]
    lines += [f"3 {a} {b} {c}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")


def diameter(verts):
    d = np.linalg.norm(verts[:, None, :] - verts[None, :, :], axis=-1)
    return float(d.max())


# ----------------------------------------------------------------------------- geometry
def rot_about(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def look_at(eye, target):
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z])  # rows: world → camera


# ----------------------------------------------------------------------------- rendering
def rasterize(verts_cam, faces, K, zbuf, ids, label):
    """Z-buffers the triangles of one posed mesh (camera frame) into ``zbuf``/``ids``."""
    p = verts_cam @ K.T
    uv = p[:, :2] / p[:, 2:3]
    z = verts_cam[:, 2]
    for a, b, c in faces:
        if min(z[a], z[b], z[c]) <= 1.0:
            continue
        tri = uv[[a, b, c]]
        u0, v0 = np.floor(tri.min(0)).astype(int)
        u1, v1 = np.ceil(tri.max(0)).astype(int)
        u0, v0, u1, v1 = max(u0, 0), max(v0, 0), min(u1, W - 1), min(v1, H - 1)
        if u0 > u1 or v0 > v1:
            continue
        uu, vv = np.meshgrid(np.arange(u0, u1 + 1), np.arange(v0, v1 + 1))
        (xa, ya), (xb, yb), (xc, yc) = tri
        den = (yb - yc) * (xa - xc) + (xc - xb) * (ya - yc)
        if abs(den) < 1e-12:
            continue
        l0 = ((yb - yc) * (uu - xc) + (xc - xb) * (vv - yc)) / den
        l1 = ((yc - ya) * (uu - xc) + (xa - xc) * (vv - yc)) / den
        l2 = 1 - l0 - l1
        inside = (l0 >= 0) & (l1 >= 0) & (l2 >= 0)
        if not inside.any():
            continue
        inv_z = l0 / z[a] + l1 / z[b] + l2 / z[c]  # 1/z is affine in the image
        depth = np.where(inside, 1.0 / np.maximum(inv_z, 1e-9), np.inf)
        sub = zbuf[v0:v1 + 1, u0:u1 + 1]
        nearer = depth < sub
        sub[nearer] = depth[nearer]
        ids[v0:v1 + 1, u0:u1 + 1][nearer] = label


def table_depth(R_w2c, eye, K):
    """Depth of the plane z_world = 0 at every pixel (inf where not hit)."""
    uu, vv = np.meshgrid(np.arange(W), np.arange(H))
    rays_cam = np.stack([(uu - K[0, 2]) / K[0, 0], (vv - K[1, 2]) / K[1, 1], np.ones_like(uu, float)], -1)
    rays_w = rays_cam @ R_w2c  # R_w2c.T applied to each ray
    s = -eye[2] / rays_w[..., 2]
    return np.where(s > 0, s, np.inf)  # ray's z_cam is 1 per unit s


# ----------------------------------------------------------------------------- sensor
def stereo_depth(z_true, f, rng):
    """Disparity-noise, quantisation, a second camera's occlusion, dropouts, flying pixels."""
    valid = np.isfinite(z_true)
    z = np.where(valid, z_true, 0.0)
    fb = f * BASELINE
    disp = np.where(valid, fb / np.maximum(z, 1e-6), 0.0)
    # The right camera sees pixel (u, v) at u − d: a pixel is hidden there when a nearer one
    # (larger disparity) lands on the same column of the right image.
    u = np.arange(W)[None, :].repeat(H, 0)
    col = np.round(u - disp).astype(int)
    hidden = np.zeros_like(valid)
    for v in range(H):
        ok = valid[v] & (col[v] >= 0)
        best = np.full(W, -1.0)
        np.maximum.at(best, col[v][ok], disp[v][ok])
        hidden[v][ok] = disp[v][ok] < best[col[v][ok]] - 0.5
    noisy = disp + rng.normal(0.0, SIGMA_DISP, disp.shape)
    noisy = np.round(noisy * SUBPIXEL) / SUBPIXEL
    out = np.where(valid & ~hidden & (noisy > 0), fb / np.maximum(noisy, 1e-6), 0.0)
    # Flying pixels: a fifth of the pixels on a depth edge (3×3 range above 25 mm) mix the two.
    pad = np.pad(z_true, 1, mode="edge")
    stack = np.stack([pad[dy:dy + H, dx:dx + W] for dy in range(3) for dx in range(3)])
    stack = np.where(np.isfinite(stack), stack, np.nan)
    with np.errstate(all="ignore"):
        lo, hi = np.nanmin(stack, 0), np.nanmax(stack, 0)
    edge = (hi - lo > 25.0) & (out > 0)
    fly = edge & (rng.random(out.shape) < 0.2)
    mix = rng.random(out.shape)
    out = np.where(fly, lo + mix * (hi - lo), out)
    out[rng.random(out.shape) < 0.01] = 0.0
    return np.round(out / DEPTH_SCALE).clip(0, 65535).astype(np.uint16)


def sigma_z(z, f):
    """The depth noise of the disparity noise alone, and with the disparity steps' rounding
    (a uniform error of one step, step²/12) added: what a noise estimate should find."""
    fb = f * BASELINE
    noise = z * z * SIGMA_DISP / fb
    step = z * z / (fb * SUBPIXEL)
    return noise, float(np.sqrt(noise**2 + step**2 / 12))


# ----------------------------------------------------------------------------- detector
def dilate(mask, r):
    """Grows ``mask`` by a disc of radius ``r`` (no wrap-around at the image border)."""
    pad = np.pad(mask, r)
    out = mask.copy()
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            if dx * dx + dy * dy <= r * r:
                out |= pad[r + dy:r + dy + H, r + dx:r + dx + W]
    return out


def detect(mask, rng):
    m = dilate(mask, int(rng.integers(0, 4)))
    ys, xs = np.nonzero(mask)
    # a disc of the mask missed
    k = rng.integers(len(ys))
    rad = np.sqrt(len(ys)) * rng.uniform(0.0, 0.25)
    yy, xx = np.ogrid[:H, :W]
    m &= (yy - ys[k]) ** 2 + (xx - xs[k]) ** 2 > rad * rad
    # a band of the surroundings added on one side (bleeding)
    if rng.random() < 0.5:
        ring = dilate(mask, 8) & ~mask
        side = rng.normal(size=2)
        cy, cx = ys.mean(), xs.mean()
        m |= ring & ((yy - cy) * side[0] + (xx - cx) * side[1] > 0)
    return m


def rle(mask):
    """COCO's uncompressed RLE: run lengths of the column-major flattening, zeros first."""
    flat = mask.T.reshape(-1).astype(np.uint8)
    change = np.flatnonzero(np.diff(flat)) + 1
    bounds = np.concatenate([[0], change, [flat.size]])
    runs = np.diff(bounds).tolist()
    if flat[0] == 1:
        runs = [0] + runs
    return {"size": [H, W], "counts": runs}


def write_png(path, img):
    """A minimal greyscale PNG writer (zlib only: the set needs no imaging library); uint16
    images as 16-bit, anything else as 8-bit."""
    import struct
    import zlib

    bits = 16 if img.dtype == np.uint16 else 8
    rows = img.astype(">u2") if bits == 16 else img.astype(np.uint8)
    raw = b"".join(b"\x00" + row.tobytes() for row in rows)
    chunk = lambda t, d: struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)
    ihdr = struct.pack(">IIBBBBB", img.shape[1], img.shape[0], bits, 0, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))


# ----------------------------------------------------------------------------- the set
def main():
    global SIGMA_DISP
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--scenes", type=int, default=6)
    ap.add_argument("--images", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--split", default="test", help="split folder (default test); predictions, gt and detections get its name")
    ap.add_argument("--disparity-noise", type=float, default=SIGMA_DISP, help="σ of the disparity in px (default 0.06)")
    args = ap.parse_args()
    SIGMA_DISP = args.disparity_noise
    rng = np.random.default_rng(args.seed)
    out = args.out
    (out / "models").mkdir(parents=True, exist_ok=True)
    meshes, info = {}, {}
    for oid, make in MESHES.items():
        v, f = make()
        meshes[oid] = (v, f)
        write_ply(out / "models" / f"obj_{oid:06d}.ply", v, f)
        lo, hi = v.min(0), v.max(0)
        info[str(oid)] = {"diameter": diameter(v), "min_x": lo[0], "min_y": lo[1], "min_z": lo[2],
                          "size_x": hi[0] - lo[0], "size_y": hi[1] - lo[1], "size_z": hi[2] - lo[2]}
    (out / "models" / "models_info.json").write_text(json.dumps(info, indent=1))
    preds, gts, dets = [], [], []
    focal = []
    for scene in range(1, args.scenes + 1):
        sdir = out / args.split / f"{scene:06d}"
        for sub in ("depth", "mask_visib", "mask_detected"):
            (sdir / sub).mkdir(parents=True, exist_ok=True)
        f = rng.uniform(590.0, 640.0)
        K = np.array([[f, 0, W / 2 + rng.uniform(-12, 12)], [0, f, H / 2 + rng.uniform(-8, 8)], [0, 0, 1]])
        focal.append(f)
        # objects resting upright on the table, spaced apart
        n_obj = int(rng.integers(3, 6))
        ids = rng.choice(list(MESHES), n_obj)
        slots = rng.permutation([(x, y) for x in (-200, 0, 200) for y in (-160, 40, 240)])[:n_obj]
        placed = []
        for oid, (sx, sy) in zip(ids, slots):
            v, _ = meshes[oid]
            upright = np.eye(3) if oid != 3 else rot_about([1, 0, 0], np.pi / 2) @ rot_about([0, 0, 1], 0.0)
            if oid == 3 and rng.random() < 0.5:
                upright = rot_about([0, 1, 0], np.pi / 2)  # the drill on its side
            R = rot_about([0, 0, 1], rng.uniform(0, 2 * np.pi)) @ upright
            zmin = (v @ R.T)[:, 2].min()
            t = np.array([sx + rng.uniform(-25, 25), sy + rng.uniform(-25, 25), -zmin])
            placed.append((int(oid), R, t))
        cams, gt_scene, info_scene = {}, {}, {}
        for im in range(args.images):
            az, el = rng.uniform(0, 2 * np.pi), np.radians(rng.uniform(35, 70))
            dist = rng.uniform(550, 1100)
            target = np.array([0.0, 40.0, 0.0]) + rng.normal(0, 30, 3) * [1, 1, 0]
            eye = target + dist * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
            Rw = look_at(eye, target)
            zbuf = table_depth(Rw, eye, K)
            labels = np.zeros((H, W), np.int32)
            poses, full = [], []
            for k, (oid, R, t) in enumerate(placed):
                Rc, tc = Rw @ R, Rw @ (t - eye)
                poses.append((oid, Rc, tc))
                v, fcs = meshes[oid]
                vc = v @ Rc.T + tc
                rasterize(vc, fcs, K, zbuf, labels, k + 1)
                alone = np.full((H, W), np.inf)
                lab = np.zeros((H, W), np.int32)
                rasterize(vc, fcs, K, alone, lab, 1)
                full.append(int((lab > 0).sum()))
            depth = stereo_depth(zbuf, f, rng)
            write_png(sdir / "depth" / f"{im:06d}.png", depth)
            cams[str(im)] = {"cam_K": K.reshape(-1).tolist(), "depth_scale": DEPTH_SCALE}
            gt_scene[str(im)], info_scene[str(im)] = [], []
            for k, (oid, Rc, tc) in enumerate(poses):
                vis = labels == k + 1
                gt_scene[str(im)].append({"cam_R_m2c": Rc.reshape(-1).tolist(), "cam_t_m2c": tc.tolist(), "obj_id": oid})
                info_scene[str(im)].append({"px_count_all": full[k], "px_count_visib": int(vis.sum()),
                                            "visib_fract": float(vis.sum() / max(full[k], 1))})
                gts.append((scene, im, oid, Rc, tc))
                write_png(sdir / "mask_visib" / f"{im:06d}_{k:06d}.png", vis.astype(np.uint8) * 255)
                if vis.sum() < 200:
                    # the detector misses what it barely sees (an empty mask_detected file)
                    write_png(sdir / "mask_detected" / f"{im:06d}_{k:06d}.png", np.zeros((H, W), np.uint8))
                    continue
                m = detect(vis, rng)
                write_png(sdir / "mask_detected" / f"{im:06d}_{k:06d}.png", m.astype(np.uint8) * 255)
                ys, xs = np.nonzero(m)
                dets.append({"scene_id": scene, "image_id": im, "category_id": oid, "score": float(rng.uniform(0.5, 1.0)),
                             "bbox": [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)],
                             "segmentation": rle(m)})
                D = info[str(oid)]["diameter"]
                if rng.random() < 0.8:
                    Rp = rot_about(rng.normal(size=3), np.radians(rng.uniform(5, 40))) @ Rc
                    tp = tc + rng.normal(0, 0.08 * D, 3)
                else:
                    Rp, tp = random_rotation(rng), tc + rng.normal(0, 0.2 * D, 3)
                preds.append((scene, im, oid, Rp, tp))
        (sdir / "scene_camera.json").write_text(json.dumps(cams, indent=1))
        (sdir / "scene_gt.json").write_text(json.dumps(gt_scene, indent=1))
        (sdir / "scene_gt_info.json").write_text(json.dumps(info_scene, indent=1))
        print(f"scene {scene}: {n_obj} objects, {args.images} images", flush=True)

    def csv(rows, path):
        lines = ["scene_id,im_id,obj_id,score,R,t,time"]
        for s, i, o, R, t in rows:
            lines.append(f"{s},{i},{o},1.0,{' '.join(f'{x:.9f}' for x in R.reshape(-1))},{' '.join(f'{x:.6f}' for x in t)},-1")
        path.write_text("\n".join(lines) + "\n")

    suffix = "" if args.split == "test" else f"_{args.split}"
    csv(preds, out / f"predictions{suffix}.csv")
    csv(gts, out / f"gt{suffix}.csv")
    (out / f"detections{suffix}.json").write_text(json.dumps(dets))
    zs = [500, 700, 900, 1100, 1300]
    fm = float(np.mean(focal))
    (out / f"truth{suffix}.json").write_text(json.dumps({
        "sensor": f"stereo: disparity noise {SIGMA_DISP} px, 1/{SUBPIXEL} px steps, baseline {BASELINE} mm, depth_scale {DEPTH_SCALE}",
        "sigma_z_mm": {str(z): sigma_z(z, fm)[0] for z in zs},
        "sigma_z_with_steps_mm": {str(z): sigma_z(z, fm)[1] for z in zs}, "focal_mean": fm,
        "instances": len(gts), "detections": len(dets), "estimates": len(preds)}, indent=1))
    print(f"{len(gts)} instances, {len(dets)} detections, {len(preds)} estimates in {out}")


if __name__ == "__main__":
    main()
