"""The defaults on a set certipose did not make (benches/foreign/make_set.py: its own meshes,
z-buffer, stereo-like sensor stored at depth_scale 0.1 and a bleeding detector as COCO RLE),
run through the CLI as a user would: the `auto` noise finds the sensor's σ_z, and the depth
certificate passes the true poses."""

import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import REPO, synth_command

MAKE_SET = REPO / "benches" / "foreign" / "make_set.py"


@pytest.fixture(scope="module")
def foreign(tmp_path_factory):
    out = tmp_path_factory.mktemp("foreign")
    subprocess.run([sys.executable, str(MAKE_SET), "--out", str(out), "--scenes", "1", "--images", "3", "--seed", "4"],
                   check=True, capture_output=True)
    return out


def test_the_auto_noise_finds_a_stereo_sensors_noise_on_a_foreign_set(foreign):
    exe = synth_command()
    subprocess.run(exe + ["noise", "--dataset", str(foreign), "--json", str(foreign / "noise.json")], check=True, capture_output=True)
    noise = json.loads((foreign / "noise.json").read_text())
    truth = json.loads((foreign / "truth.json").read_text())
    assert noise["source"] == "auto" and noise["estimate"]["depth_unit_mm"] == pytest.approx(0.1)
    m = noise["model"]
    # The sensor's σ_z (disparity noise and its 1/16 px steps) at each depth bin the estimate saw.
    sys.path.insert(0, str(MAKE_SET.parent))
    import make_set

    assert len(noise["estimate"]["bins"]) >= 3
    for b in noise["estimate"]["bins"]:
        z = b["z_mm"]
        true = make_set.sigma_z(z, truth["focal_mean"])[1]
        est = m["c"] + m["b"] * z + m["a"] * z * z
        assert abs(est / true - 1) <= 0.25, (z, est, true)


def test_the_depth_certificate_passes_the_true_poses_of_a_foreign_set(foreign):
    exe = synth_command()
    out = foreign / "gt_run"
    subprocess.run(exe + ["certify", "--dataset", str(foreign), "--detections", str(foreign / "detections.json"),
                          "--predictions", str(foreign / "gt.csv"), "--certificate", "depth", "--backend", "cpu", "--quiet",
                          "--out", str(out)], check=True, capture_output=True)
    records = [json.loads(line) for line in (out / "certificates.jsonl").read_text().splitlines()]
    detections = json.loads((foreign / "detections.json").read_text())
    detected = {(d["scene_id"], d["image_id"], d["category_id"]) for d in detections}
    # Instances the detector saw, each with its own mask (an undetected twin of the same
    # object borrows a detected one's mask and rightly fails).
    own = [r for r in records if (r["scene_id"], r["im_id"], r["obj_id"]) in detected and r["mask_agreement"] > 0]
    assert len(own) >= 10
    certified = np.mean([r["oc"] for r in own])
    assert certified >= 0.9, certified
