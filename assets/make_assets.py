#!/usr/bin/env python3
"""Makes the bundled CAD models (BOP layout, mm, centred near the origin).

obj_000001 can          cylinder with caps (YCB soup-can size)
obj_000002 box_handle   a box with an arched handle on top
obj_000003 mug          a mug made by revolution, with a torus handle (> 5,000 triangles)
obj_000004 bracket      an asymmetric L bracket with a round boss (T-LESS-like)

Writes binary little-endian PLY, models_info.json (diameter = max vertex distance, as BOP) and
obj_XXXXXX.keypoints.json with hand-picked semantic keypoints. Deterministic; rerun with
`python3 assets/make_assets.py` from the repository root.
"""
import json, math, os, struct

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "models")


class Mesh:
    def __init__(self):
        self.v, self.f = [], []

    def add(self, other):
        base = len(self.v)
        self.v += other.v
        self.f += [(a + base, b + base, c + base) for a, b, c in other.f]
        return self

    def quad(self, a, b, c, d):
        self.f += [(a, b, c), (a, c, d)]


def box(cx, cy, cz, sx, sy, sz):
    m = Mesh()
    for i in range(8):
        m.v.append((cx + (sx / 2 if i & 1 else -sx / 2), cy + (sy / 2 if i & 2 else -sy / 2), cz + (sz / 2 if i & 4 else -sz / 2)))
    for q in [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]:
        m.quad(*q)
    return m


def revolve(profile, segments, closed_bottom=True, closed_top=True):
    """Revolves (r, z) points about the z axis."""
    m = Mesh()
    n = len(profile)
    for s in range(segments):
        a = 2 * math.pi * s / segments
        for r, z in profile:
            m.v.append((r * math.cos(a), r * math.sin(a), z))
    for s in range(segments):
        s2 = (s + 1) % segments
        for k in range(n - 1):
            m.quad(s * n + k, s2 * n + k, s2 * n + k + 1, s * n + k + 1)
    for closed, k in [(closed_bottom, 0), (closed_top, n - 1)]:
        if closed and profile[k][0] > 0:
            c = len(m.v)
            m.v.append((0.0, 0.0, profile[k][1]))
            for s in range(segments):
                s2 = (s + 1) % segments
                m.f.append((c, s2 * n + k, s * n + k) if k == 0 else (c, s * n + k, s2 * n + k))
    return m


def torus_arc(center, big_r, small_r, a0, a1, nu, nv, plane="xz"):
    """A torus section; the arc runs in `plane` around `center`."""
    m = Mesh()
    for i in range(nu + 1):
        a = a0 + (a1 - a0) * i / nu
        for j in range(nv):
            b = 2 * math.pi * j / nv
            r = big_r + small_r * math.cos(b)
            h = small_r * math.sin(b)
            if plane == "xz":
                p = (center[0] + r * math.cos(a), center[1] + h, center[2] + r * math.sin(a))
            else:
                p = (center[0] + r * math.cos(a), center[1] + r * math.sin(a), center[2] + h)
            m.v.append(p)
    for i in range(nu):
        for j in range(nv):
            j2 = (j + 1) % nv
            m.quad(i * nv + j, (i + 1) * nv + j, (i + 1) * nv + j2, i * nv + j2)
    return m


def write_ply(path, m):
    with open(path, "wb") as fh:
        fh.write(("ply\nformat binary_little_endian 1.0\ncomment certipose bundled model\n"
                  f"element vertex {len(m.v)}\nproperty float x\nproperty float y\nproperty float z\n"
                  f"element face {len(m.f)}\nproperty list uchar int vertex_indices\nend_header\n").encode())
        for v in m.v:
            fh.write(struct.pack("<3f", *v))
        for f in m.f:
            fh.write(struct.pack("<B3i", 3, *f))


def diameter(m):
    v = m.v
    best = 0.0
    for i in range(len(v)):
        xi, yi, zi = v[i]
        for j in range(i + 1, len(v)):
            d = (xi - v[j][0]) ** 2 + (yi - v[j][1]) ** 2 + (zi - v[j][2]) ** 2
            best = max(best, d)
    return math.sqrt(best)


def can():
    r, h = 33.5, 102.0
    prof = [(r, -h / 2), (r, h / 2)]
    m = revolve(prof, 48)
    kp = [(r, 0, -h / 2), (-r, 0, -h / 2), (0, r, -h / 2), (0, -r, -h / 2),
          (r, 0, h / 2), (-r, 0, h / 2), (0, r, h / 2), (0, -r, h / 2), (0, 0, h / 2), (0, 0, -h / 2)]
    return m, kp


def box_handle():
    m = box(0, 0, 0, 90, 55, 120)
    m.add(torus_arc((0, 0, 60), 30, 6, 0.0, math.pi, 16, 10, plane="xz"))
    kp = [(sx * 45, sy * 27.5, sz * 60) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    kp += [(0, 0, 96)]
    return m, kp


def mug():
    # Outer wall up, rim, inner wall down, inner bottom: one closed revolved profile.
    prof = [(0.0, -48.0)]
    prof += [(40.0 * (1 - (1 - t / 4) ** 2) + 0.5, -48.0 + 2.5 * t / 4) for t in range(1, 5)]
    prof += [(40.5 + 2.0 * k / 40, -45.5 + 93.5 * k / 40) for k in range(41)]
    prof += [(41.0 - 3.0 * k / 8, 48.0 + 1.5 * math.sin(math.pi * k / 8)) for k in range(1, 9)]
    prof += [(37.5 - 1.5 * k / 40, 48.0 - 90.0 * k / 40) for k in range(1, 41)]
    prof += [(0.0, -42.0)]
    m = revolve(prof, 64, closed_bottom=False, closed_top=False)
    m.add(torus_arc((41.0, 0, 2.0), 27, 5.5, -math.pi / 2 * 0.95, math.pi / 2 * 0.95, 40, 16, plane="xz"))
    kp = [(42.5, 0, 48), (-42.5, 0, 48), (0, 42.5, 48), (0, -42.5, 48),
          (40.5, 0, -48), (-40.5, 0, -48), (0, 40.5, -48), (0, -40.5, -48),
          (68.0 + 5.5, 0, 2.0), (41.0 + 19.0, 0, 21.0), (41.0 + 19.0, 0, -17.0)]
    return m, kp


def bracket():
    m = box(0, 0, -30, 110, 40, 12)          # base plate
    m.add(box(-49, 0, 5, 12, 40, 58))        # upright at one end
    boss = revolve([(12.0, -24.0), (12.0, -6.0)], 32)  # round boss on the plate
    boss.v = [(x + 25.0, y, z) for x, y, z in boss.v]
    m.add(boss)
    kp = [(55, 20, -36), (55, -20, -36), (55, 20, -24), (55, -20, -24),
          (-55, 20, -36), (-55, -20, -36), (-55, 20, 34), (-55, -20, 34), (-43, 20, 34), (-43, -20, 34),
          (25, 0, -6), (37, 0, -15)]
    return m, kp


# BOP symmetries (models_info.json), checked on the vertices: the can turns freely about z and
# flips end over end (x by 180°); the box with its handle turns by 180° about z. The mug's
# handle and the bracket break every symmetry.
SYMMETRIES = {
    1: {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}],
        "symmetries_discrete": [[1, 0, 0, 0, 0, -1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1]]},
    2: {"symmetries_discrete": [[-1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]]},
}


def main():
    os.makedirs(OUT, exist_ok=True)
    info = {}
    for obj_id, name, fn in [(1, "can", can), (2, "box_handle", box_handle), (3, "mug", mug), (4, "bracket", bracket)]:
        m, kp = fn()
        write_ply(os.path.join(OUT, f"obj_{obj_id:06d}.ply"), m)
        with open(os.path.join(OUT, f"obj_{obj_id:06d}.keypoints.json"), "w") as fh:
            json.dump({"keypoints": [[round(c, 4) for c in k] for k in kp]}, fh, indent=1)
        xs, ys, zs = zip(*m.v)
        info[str(obj_id)] = {
            "diameter": round(diameter(m), 4), "min_x": min(xs), "min_y": min(ys), "min_z": min(zs),
            "size_x": max(xs) - min(xs), "size_y": max(ys) - min(ys), "size_z": max(zs) - min(zs), "name": name,
        }
        info[str(obj_id)].update(SYMMETRIES.get(obj_id, {}))
        print(f"obj_{obj_id:06d} {name}: {len(m.v)} vertices, {len(m.f)} triangles, D = {info[str(obj_id)]['diameter']:.1f} mm")
    with open(os.path.join(OUT, "models_info.json"), "w") as fh:
        json.dump(info, fh, indent=1)


if __name__ == "__main__":
    main()
