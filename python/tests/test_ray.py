"""`certipose.ray` (python -m certipose.ray correct): shards as Ray tasks on a local cluster of
2 workers, one task's worker killed on purpose mid-way and retried from its journal, the merged
files byte-identical to one `certipose correct` run; clear errors for a missing binary, bad
inputs, a non-empty output folder, a shard that fails after its retries, and Ray missing.
Skipped when Ray is not installed (`pip install ./python[ray]`)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

import certipose.ray as cpray  # noqa: E402
from conftest import REPO, synth_command  # noqa: E402

SHARDS = 3
KILLED = 0  # the shard whose first attempt is killed (3 of the set's 8 images)


@pytest.fixture(scope="module")
def binary():
    cmd = synth_command()
    if len(cmd) != 1:
        pytest.skip("certipose.ray needs a built certipose binary (set CERTIPOSE_BIN)")
    return cmd[0]


@pytest.fixture(scope="module")
def small(binary, tmp_path_factory):
    """8 images (2 scenes x 4) at 160x120, two estimators."""
    out = tmp_path_factory.mktemp("raysynth") / "data"
    subprocess.run([binary, "synth", "--models", str(REPO / "assets" / "models"), "--out", str(out),
                    "--scenes", "2", "--images", "4", "--objects", "3", "--width", "160", "--height", "120",
                    "--focal", "150", "--seed", "0"], check=True, capture_output=True, text=True)
    return out


def inputs(ds):
    preds = [ds / "predictions" / "kp_s0.30.csv", ds / "predictions" / "pose_s0.30.csv"]
    # One image per batch, so that a killed shard leaves a journal of some of its images.
    options = ["--keypoints", str(ds / "predictions" / "kp_s0.30.keypoints.json"), "--backend", "cpu",
               "--certificate", "depth", "--batch-images", "1"]
    return preds, options


@pytest.fixture(scope="module")
def cluster():
    """A local Ray cluster of 2 workers (CPUs), shared by this module's tests."""
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def tree(root, skip=()):
    """{relative path: bytes} of every file under root, except the top-level names in skip."""
    files = {}
    for p in sorted(Path(root).rglob("*")):
        rel = p.relative_to(root)
        if p.is_file() and rel.parts[0] not in skip:
            files[str(rel)] = p.read_bytes()
    return files


def test_a_killed_shard_is_retried_and_the_merge_equals_one_run(cluster, binary, small, tmp_path, monkeypatch):
    preds, options = inputs(small)
    single = tmp_path / "single"
    cmd = [binary, "correct", "--dataset", str(small)] + sum((["--predictions", str(p)] for p in preds), [])
    subprocess.run(cmd + options + ["--quiet", "--out", str(single)], check=True, capture_output=True)

    monkeypatch.setenv(cpray.TEST_KILL_ENV, str(KILLED))
    out = tmp_path / "ray"
    run = cpray.correct(small, preds, out, shards=SHARDS, options=options, max_retries=2, bin=binary)

    # The killed shard ran twice, the second time from its journal; the others once.
    assert [s.attempts for s in run.shards] == [2 if i == KILLED else 1 for i in range(SHARDS)]
    killed = run.shards[KILLED]
    assert killed.resumed_images is not None and 1 <= killed.resumed_images < killed.images, killed
    assert all(s.resumed_images is None for s in run.shards if s.index != KILLED)
    log = (out / "shards" / f"shard_{KILLED}.log").read_text()
    assert log.count(cpray.ATTEMPT_HEADER) == 2 and "test hook: killing attempt 1" in log, log
    assert not list(out.rglob(cpray.JOURNAL))

    # Byte-identical to the single run: every file but summary.json (timings), which merge
    # does not write; certipose.ray adds shards/ and ray_summary.json.
    want = tree(single)
    want.pop("summary.json")
    got = tree(out, skip=("shards", "ray_summary.json"))
    assert sorted(got) == sorted(want)
    for name in want:
        assert got[name] == want[name], f"{name} differs from the single run's"
    assert sorted(map(str, run.outputs)) == sorted(str(out / n) for n in want)

    counts = json.loads((single / "summary.json").read_text())
    totals = json.loads((out / "ray_summary.json").read_text())["totals"]
    for key in ("images", "estimates", "certified", "ensemble", "ensemble_certified", "skipped"):
        assert totals[key] == counts[key], key
    assert sum(s.images for s in run.shards) == counts["images"]


def test_a_shard_failing_after_its_retries_shows_its_output(cluster, binary, small, tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("not,a,results,file\n")
    out = tmp_path / "out"
    with pytest.raises(cpray.RayCorrectError) as e:
        cpray.correct(small, [bad], out, shards=2, options=["--backend", "cpu"], max_retries=1, bin=binary,
                      quiet=True)
    msg = str(e.value)
    assert "failed after 1 retries" in msg and "exit status 1" in msg, msg
    assert "expected 7 columns" in msg and str(bad) in msg, msg  # the binary's own error, in the tail
    failed = int(msg.split("shard ", 1)[1].split("/", 1)[0])
    log = (out / "shards" / f"shard_{failed}.log").read_text()
    assert log.count(cpray.ATTEMPT_HEADER) == 2, log  # retried once (retry_exceptions)
    assert not (out / "certificates.jsonl").exists()


def test_inputs_are_checked_before_ray_starts(binary, small, tmp_path, monkeypatch):
    monkeypatch.setattr(cpray, "_import_ray", lambda: pytest.fail("Ray reached despite bad inputs"))
    preds, options = inputs(small)
    out = tmp_path / "out"
    missing = tmp_path / "no" / "certipose"
    with pytest.raises(cpray.RayCorrectError, match="certipose binary not found") as e:
        cpray.correct(small, preds, out, shards=2, bin=missing)
    assert str(missing) in str(e.value)
    with pytest.raises(cpray.RayCorrectError, match="no 'certipose-nonexistent' on PATH"):
        cpray.correct(small, preds, out, shards=2, bin="certipose-nonexistent")
    with pytest.raises(cpray.RayCorrectError, match="dataset not found") as e:
        cpray.correct(tmp_path / "nodata", preds, out, shards=2, bin=binary)
    assert str(tmp_path / "nodata") in str(e.value)
    with pytest.raises(cpray.RayCorrectError, match="has no models/ folder"):
        cpray.correct(small / "predictions", preds, out, shards=2, bin=binary)
    with pytest.raises(cpray.RayCorrectError, match="predictions file not found") as e:
        cpray.correct(small, [small / "nope.csv"], out, shards=2, bin=binary)
    assert "nope.csv" in str(e.value)
    with pytest.raises(cpray.RayCorrectError, match="--shard is set by certipose.ray"):
        cpray.correct(small, preds, out, shards=2, options=["--shard", "0/2"], bin=binary)
    out.mkdir()
    (out / "old.txt").write_text("x")
    with pytest.raises(cpray.RayCorrectError, match="is not empty"):
        cpray.correct(small, preds, out, shards=2, options=options, bin=binary)
    with pytest.raises(cpray.RayCorrectError, match="no shards/ folder"):
        cpray.correct(small, preds, out, shards=2, options=options, bin=binary, resume=True)


def _module(args, **env):
    return subprocess.run([sys.executable, "-c", "import sys; " + args], capture_output=True, text=True,
                          env={**os.environ, **env})


def test_the_command_line_reports_errors(binary, small, tmp_path):
    preds, _ = inputs(small)
    base = ["correct", "--dataset", str(small), "--predictions", str(preds[0]), "--out", str(tmp_path / "o"),
            "--shards", "2"]
    missing = str(tmp_path / "missing-certipose")
    res = subprocess.run([sys.executable, "-m", "certipose.ray", *base, "--bin", missing],
                         capture_output=True, text=True)
    assert res.returncode == 2 and "certipose binary not found" in res.stderr and missing in res.stderr, res.stderr
    # Ray missing: the message says how to install it.
    res = _module(f"sys.modules['ray'] = None; from certipose.ray import main; sys.exit(main({base!r}))",
                  CERTIPOSE_BIN=binary)
    assert res.returncode == 2 and "pip install 'certipose[ray]'" in res.stderr, res.stderr
    assert not (tmp_path / "o").exists()
