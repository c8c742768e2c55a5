#!/usr/bin/env bash
# End-to-end time of the main job (issue "batch correction at the machine's speed", item 3):
# `certipose correct` on one dataset per method, for one or more binaries side by side.
# Usage:
#
#   bash benches/end_to_end.sh DATASET PREDICTIONS.csv KEYPOINTS.json BIN [BIN...]
#
# The set of the issue is 192 images of 640x480 with about 910 estimates from noisy keypoints,
# e.g. `certipose synth --out e2e --scenes 12 --images 16 --objects 5 --width 640 --height 480
# --focal 600 --sensor structured-light --detector leaky --sigmas 0.8 --seed 3` with
# e2e/predictions/kp_s0.80.csv. Methods: multistart with the depth certificate (default noise:
# auto), robust and icp with the paper's certificate, all on the CPU backend, masks from
# mask_detected. Prints, per binary and method, the wall seconds (/usr/bin/time) and, where
# summary.json has them, the split read (on the reader thread) / wait (reading not overlapped)
# / correct / certify / write, and the certified count. Run with nothing else on
# the machine; each run is done REPS times (default 2) and the fastest reported (the first
# warms the page cache). METHODS overrides the list, e.g. METHODS="robust:paper icp:paper".
set -euo pipefail
DATA="$1"; PRED="$2"; KP="$3"; shift 3
WORK="$(mktemp -d)"
printf '%-28s %-22s %8s %8s %8s %8s %8s %8s %10s\n' binary method wall_s read_s wait_s correct_s certify_s write_s certified
for bin in "$@"; do
  for m in ${METHODS:-multistart:depth robust:paper icp:paper}; do
    method=${m%%:*} cert=${m##*:}
    best=""
    for rep in $(seq "${REPS:-2}"); do
      out="$WORK/out"
      rm -rf "$out"
      /usr/bin/time -f %e -o "$WORK/wall" "$bin" correct --dataset "$DATA" --masks mask_detected \
        --predictions "$PRED" --keypoints "$KP" --method "$method" --certificate "$cert" \
        --backend cpu --quiet --out "$out" >/dev/null
      wall=$(cat "$WORK/wall")
      if [ -z "$best" ] || python3 -c "import sys; sys.exit(0 if $wall < $best else 1)"; then
        best=$wall
        split=$(python3 - "$out/summary.json" <<'EOF'
import json, sys
s = json.load(open(sys.argv[1]))
f = lambda k: f"{s[k]:.2f}" if k in s else "-"
print(f("read_s"), f("wait_s"), f("correct_s"), f("certify_s"), f("write_s"), s["certified"])
EOF
)
      fi
    done
    # shellcheck disable=SC2086
    printf '%-28s %-22s %8s %8s %8s %8s %8s %8s %10s\n' "$(basename "$bin")" "$method+$cert" "$best" $split
  done
done
rm -rf "$WORK"
