#!/usr/bin/env bash
# certipose at its defaults on a set it did not make (benches/foreign/make_set.py: own meshes,
# renderer, stereo-like sensor with depth_scale 0.1, a bleeding detector as COCO RLE, poor pose
# estimates), as a new user would run it:
#
#   bash benches/foreign/run.sh OUT [BIN]       # BIN: the certipose binary (default: PATH)
#
# SCENES, IMAGES, SEED and NOISE (disparity σ in px) set the generator's options (6, 8, 0, 0.06).
#
# Prints the sensor's true σ_z beside `certipose noise`'s estimate, the share of the true poses
# each certificate passes with defaults (detector masks), and per corrector the ADD-S accuracy
# at 0.05·D, the certified share and the precision (accurate among certified).
set -euo pipefail
OUT="$1"; BIN="${2:-certipose}"
HERE="$(cd "$(dirname "$0")" && pwd)"
[ -d "$OUT/test" ] || python3 "$HERE/make_set.py" --out "$OUT" --scenes "${SCENES:-6}" --images "${IMAGES:-8}" --seed "${SEED:-0}" --disparity-noise "${NOISE:-0.06}"
D="$OUT" DET="$OUT/detections.json"
"$BIN" noise --dataset "$D" --json "$OUT/noise.json" | tail -1
run() {  # NAME: certify or correct with the remaining arguments, then eval
  local name=$1; shift
  rm -rf "$OUT/runs/$name"
  /usr/bin/time -f %e -o "$OUT/runs.$name.time" "$BIN" "$@" --dataset "$D" --detections "$DET" --backend cpu --quiet --out "$OUT/runs/$name" >/dev/null
  local res="$OUT/runs/$name/ensemble.csv"
  [ -f "$res" ] || res="$OUT/gt.csv"
  "$BIN" eval --dataset "$D" --results "$res" --certificates "$OUT/runs/$name/certificates.jsonl" --json "$OUT/runs/$name/eval.json" >/dev/null
}
mkdir -p "$OUT/runs"
run gt_depth certify --predictions "$OUT/gt.csv" --certificate depth
run gt_paper certify --predictions "$OUT/gt.csv" --certificate paper
run multistart_depth correct --predictions "$OUT/predictions.csv" --keypoints none --method multistart --certificate depth
run multistart_paper correct --predictions "$OUT/predictions.csv" --keypoints none --method multistart --certificate paper
run robust_paper correct --predictions "$OUT/predictions.csv" --keypoints none --method robust --certificate paper
run icp_paper correct --predictions "$OUT/predictions.csv" --keypoints none --method icp --certificate paper
python3 - "$OUT" <<'PY'
import json, sys
from pathlib import Path
out = Path(sys.argv[1])
truth = json.loads((out / "truth.json").read_text())
noise = json.loads((out / "noise.json").read_text())
print(f"sensor: {truth['sensor']}; {truth['instances']} instances, {truth['detections']} detected, {truth['estimates']} estimates")
m = noise.get("model") or {}
est = lambda z: m.get("c", 0) + m.get("b", 0) * z + m.get("a", 0) * z * z
print("z (mm)   true σ_z   with steps   estimated")
for z, s in truth["sigma_z_mm"].items():
    print(f"{z:>6}   {s:8.3f}   {truth['sigma_z_with_steps_mm'][z]:10.3f}   {est(float(z)):9.3f}" if m else f"{z:>6}   {s:8.3f}   (no estimate)")
print(f"{'run':18} {'accurate':>9} {'certified':>10} {'precision':>10} {'skipped':>8} {'wall s':>7}")
for name in ["gt_depth", "gt_paper", "multistart_depth", "multistart_paper", "robust_paper", "icp_paper"]:
    o = json.loads((out / "runs" / name / "eval.json").read_text())["overall"]
    recs = [json.loads(l) for l in (out / "runs" / name / "certificates.jsonl").read_text().splitlines() if l.strip()]
    skipped = sum(1 for r in recs if r.get("skipped"))
    prec = o.get("adds_acc_005d_certified")
    wall = (out / f"runs.{name}.time").read_text().strip()
    print(f"{name:18} {100 * o['adds_acc_005d']:8.1f}% {100 * o['certified_fraction']:9.1f}% "
          f"{'–' if prec is None else f'{100 * prec:9.1f}%':>10} {skipped:8d} {wall:>7}")
PY
