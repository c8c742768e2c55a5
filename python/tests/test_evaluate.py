"""`certipose.evaluate`: the `certipose eval` report from Python, BOP19 recalls included."""

import json
import subprocess

import pytest

import certipose as cp

from conftest import synth_command


def test_evaluate_matches_the_cli_and_reports_bop19(dataset, tmp_path):
    results = dataset / "predictions" / "pose_s0.30.csv"
    out = tmp_path / "eval.json"
    subprocess.run(synth_command() + ["eval", "--dataset", str(dataset), "--results", str(results),
                                      "--bop19", "--json", str(out)], check=True, capture_output=True)
    cli = json.loads(out.read_text())
    py = cp.evaluate(dataset, results, bop19=True)
    assert py["overall"] == pytest.approx(cli["overall"])
    b = py["bop19"]
    assert b["overall"] == pytest.approx(cli["bop19"]["overall"])
    assert 0.0 <= b["overall"]["ar"] <= 1.0 and b["overall"]["targets"] > 0
    # One entry per evaluated estimate and ground truth of its object, VSD per τ.
    assert len(b["errors"]) >= b["estimates"] > 0
    assert all(len(e["vsd"]) == 10 and e["mspd"] >= 0 for e in b["errors"])
    assert cp.evaluate(dataset, results)["overall"] == pytest.approx(cli["overall"])
    assert "bop19" not in cp.evaluate(dataset, results)


def test_evaluate_names_a_missing_file(dataset, tmp_path):
    with pytest.raises(ValueError, match="nope.csv"):
        cp.evaluate(dataset, tmp_path / "nope.csv")
    with pytest.raises(ValueError, match="targets.json"):
        cp.evaluate(dataset, dataset / "predictions" / "pose_s0.30.csv", bop19=True, targets=tmp_path / "targets.json")
