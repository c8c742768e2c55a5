"""Fixtures: one synthetic BOP dataset written by `certipose synth` per test session, the
engine on the CPU, and the observations with their ground truth read from scene_gt.json."""

import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest

# Mesa (lavapipe) warns when XDG_RUNTIME_DIR is unset or not private; set it before any engine.
if not os.environ.get("XDG_RUNTIME_DIR"):
    _xdg = Path(tempfile.gettempdir()) / f"certipose-xdg-{os.getuid()}"
    _xdg.mkdir(mode=0o700, exist_ok=True)
    _xdg.chmod(0o700)
    os.environ["XDG_RUNTIME_DIR"] = str(_xdg)

import certipose as cp  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
REQUIRE_GPU = os.environ.get("CERTIPOSE_REQUIRE_GPU") == "1"


def synth_command():
    """The certipose binary: $CERTIPOSE_BIN, the release build, or `cargo run --release`."""
    exe = os.environ.get("CERTIPOSE_BIN")
    if exe:
        return [exe]
    built = REPO / "target" / "release" / "certipose"
    if built.exists():
        return [str(built)]
    if shutil.which("cargo"):
        return ["cargo", "run", "--quiet", "--release", "--manifest-path", str(REPO / "Cargo.toml"), "--"]
    pytest.skip("no certipose binary (set CERTIPOSE_BIN or build with `cargo build --release`)")


@pytest.fixture(scope="session")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "data"
    cmd = synth_command() + ["synth", "--models", str(REPO / "assets" / "models"), "--out", str(out),
                             "--scenes", "2", "--images", "2", "--seed", "7"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return out


@pytest.fixture(scope="session")
def engine(dataset):
    return cp.Engine(dataset / "models", backend="cpu")


@pytest.fixture(scope="session")
def obs(dataset):
    return cp.bop.load_observations(dataset, split="test", masks="mask_visib")


@pytest.fixture(scope="session")
def gt(dataset, obs):
    """Ground-truth (R (B,3,3), t (B,3)) of `obs`, read from scene_gt.json here."""
    cache = {}
    rs, ts = [], []
    for scene_id, im_id, g in obs.keys:
        if scene_id not in cache:
            path = dataset / "test" / f"{scene_id:06d}" / "scene_gt.json"
            cache[scene_id] = json.loads(path.read_text())
        inst = cache[scene_id][str(im_id)][g]
        rs.append(np.asarray(inst["cam_R_m2c"], dtype=np.float64).reshape(3, 3))
        ts.append(np.asarray(inst["cam_t_m2c"], dtype=np.float64))
    return np.stack(rs), np.stack(ts)


def posed_keypoints(engine, obj_id, R, t):
    """R b + t for the model's keypoints b: (N, 3)."""
    return engine.keypoints(obj_id).astype(np.float64) @ R.T + t


@pytest.fixture(scope="session")
def by_object(obs):
    """The object id with the most observations, and their indices."""
    ids, counts = np.unique(obs.obj_ids, return_counts=True)
    obj = int(ids[np.argmax(counts)])
    return obj, np.flatnonzero(obs.obj_ids == obj)
