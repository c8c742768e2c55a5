#!/usr/bin/env bash
# Checks that two certipose binaries give the same outputs: the safety net of a refactor that
# must change no result. Usage:
#
#   bash benches/same_outputs.sh OLD_BIN NEW_BIN [WORK_DIR]
#
# One small synth set (made by OLD_BIN), then with each binary: `correct` per method
# (naive, icp, robust, nonrobust, multistart with the depth check) and backend (cpu, and gpu
# where an adapter exists), `certify`, and a short `experiment corrector`. Compared byte for
# byte: certificates.jsonl, corrected_<k>.csv, ensemble.csv, pseudo_labels, and summary.json
# without its timing fields (compute_s, total_s and the split read_s … write_s); the experiment's CSVs. Prints one line per
# comparison and exits non-zero on the first difference.
set -euo pipefail
MODELS="$(cd "$(dirname "$0")/.." && pwd)/assets/models"
OLD="$(realpath "$1")"
NEW="$(realpath "$2")"
WORK="${3:-$(mktemp -d)}"
mkdir -p "$WORK"
cd "$WORK"

"$OLD" synth --out data --scenes 2 --images 3 --sigmas 0.6 --seed 7 >/dev/null
backends=(cpu)
if "$OLD" bench --help >/dev/null 2>&1 && "$OLD" correct --dataset data --masks mask_detected \
    --predictions data/predictions/kp_s0.60.csv --keypoints data/predictions/kp_s0.60.keypoints.json \
    --method naive --backend gpu --out probe_gpu >/dev/null 2>&1; then
  backends+=(gpu)
fi

strip_timings() {
  python3 - "$1" <<'EOF'
import json, sys
s = json.load(open(sys.argv[1]))
for k in ("compute_s", "total_s", "read_s", "wait_s", "correct_s", "certify_s", "write_s", "backend", "outputs"):
    s.pop(k, None)
print(json.dumps(s, sort_keys=True))
EOF
}

compare_dirs() {
  local a="$1" b="$2" what="$3"
  local fa fb
  fa="$(cd "$a" && find . -type f ! -name summary.json | sort)"
  fb="$(cd "$b" && find . -type f ! -name summary.json | sort)"
  if [ "$fa" != "$fb" ]; then
    echo "DIFFER $what: file lists"; diff <(echo "$fa") <(echo "$fb") || true; exit 1
  fi
  for f in $fa; do
    if ! cmp -s "$a/$f" "$b/$f"; then
      echo "DIFFER $what: $f"; diff "$a/$f" "$b/$f" | head -5 || true; exit 1
    fi
  done
  if [ -f "$a/summary.json" ]; then
    if [ "$(strip_timings "$a/summary.json")" != "$(strip_timings "$b/summary.json")" ]; then
      echo "DIFFER $what: summary.json"; exit 1
    fi
  fi
  echo "same   $what ($(echo "$fa" | wc -l) files)"
}

for backend in "${backends[@]}"; do
  for method in naive icp robust nonrobust multistart; do
    args=(--dataset data --masks mask_detected
          --predictions data/predictions/kp_s0.60.csv --keypoints data/predictions/kp_s0.60.keypoints.json
          --predictions data/predictions/pose_s0.60.csv --keypoints none
          --method "$method" --backend "$backend")
    cert=paper
    [ "$method" = multistart ] && cert=depth
    "$OLD" correct "${args[@]}" --certificate "$cert" --out "old_${method}_$backend" >/dev/null 2>&1
    "$NEW" correct "${args[@]}" --certificate "$cert" --out "new_${method}_$backend" >/dev/null 2>&1
    compare_dirs "old_${method}_$backend" "new_${method}_$backend" "correct --method $method --certificate $cert --backend $backend"
  done
  "$OLD" certify --dataset data --predictions data/predictions/pose_s0.60.csv --backend "$backend" --out "old_certify_$backend" >/dev/null 2>&1
  "$NEW" certify --dataset data --predictions data/predictions/pose_s0.60.csv --backend "$backend" --out "new_certify_$backend" >/dev/null 2>&1
  compare_dirs "old_certify_$backend" "new_certify_$backend" "certify --backend $backend"
done

"$OLD" experiment corrector --models "$MODELS" --instances 4 --overlays 0 --out old_exp >/dev/null
"$NEW" experiment corrector --models "$MODELS" --instances 4 --overlays 0 --out new_exp >/dev/null
for f in instances.csv sigma_sweep.csv outlier_sweep.csv; do
  cmp -s "old_exp/$f" "new_exp/$f" || { echo "DIFFER experiment corrector: $f"; exit 1; }
done
echo "same   experiment corrector --instances 4 (instances.csv, sigma_sweep.csv, outlier_sweep.csv)"
