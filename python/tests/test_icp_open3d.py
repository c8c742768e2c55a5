"""certipose's Naive + ICP against Open3D's `registration_icp` (an optional test dependency:
skipped unless `open3d` is importable; `benches/icp_open3d.py` is the full comparison).

From the same Naive poses (noisy keypoints of every observation of the session's set), both
refine point-to-point with the observed points as the source and a 0.05·D correspondence
distance; certipose's mean ADD-S / D must be within 0.005 of Open3D's (onto 10,000 samples of
the mesh) and its accuracy within one instance."""

import numpy as np
import pytest

import certipose as cp
from conftest import posed_keypoints

o3d = pytest.importorskip("open3d")


def test_icp_matches_open3d_point_to_point(dataset, engine, obs, gt):
    rng = np.random.default_rng(5)
    R, t = gt
    kps = []
    for i, o in enumerate(obs.obj_ids):
        kp = posed_keypoints(engine, int(o), R[i], t[i])
        kps.append((kp + rng.normal(scale=0.1 * engine.diameter(int(o)), size=kp.shape)).astype(np.float32))
    naive = engine.correct(obs.points, kps, obs.obj_ids, method="naive")
    ours = engine.correct(obs.points, kps, obs.obj_ids, method="icp")
    reg = o3d.pipelines.registration
    o3d.utility.random.seed(1)
    theirs_R, theirs_t = [], []
    models = {}
    for o in np.unique(obs.obj_ids):
        mesh = o3d.io.read_triangle_mesh(str(dataset / "models" / f"obj_{int(o):06d}.ply"))
        models[int(o)] = mesh.sample_points_uniformly(10000)
    for i, o in enumerate(obs.obj_ids):
        model = models[int(o)]
        scene = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(obs.points[i].astype(np.float64)))
        init = np.eye(4)
        init[:3, :3], init[:3, 3] = naive["R"][i], naive["t"][i]
        res = reg.registration_icp(scene, model, 0.05 * engine.diameter(int(o)), np.linalg.inv(init),
                                   reg.TransformationEstimationPointToPoint())
        T = np.linalg.inv(res.transformation)
        theirs_R.append(T[:3, :3])
        theirs_t.append(T[:3, 3])
    d = np.array([engine.diameter(int(o)) for o in obs.obj_ids])

    def adds(Rs, ts):
        return engine.adds(np.asarray(Rs, np.float32), np.asarray(ts, np.float32), R, t, obs.obj_ids) / d

    a_ours, a_theirs, a_naive = adds(ours["R"], ours["t"]), adds(theirs_R, theirs_t), adds(naive["R"], naive["t"])
    assert a_ours.mean() < a_naive.mean()
    assert a_ours.mean() <= a_theirs.mean() + 0.005, (a_ours.mean(), a_theirs.mean())
    assert np.sum(a_ours < 0.05) >= np.sum(a_theirs < 0.05) - 1, (a_ours, a_theirs)
