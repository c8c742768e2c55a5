#!/usr/bin/env bash
# Peak memory of `certipose correct` against the number of images: with records streamed to the
# journal, memory should be the estimates plus one batch in flight, not grow with the images
# computed so far. Usage:
#
#   bash benches/rss.sh BIN [WORK_DIR] [IMAGES...]      # default IMAGES: 100 10000
#
# Per size, one synth set of 160x120 images (100 images per scene, 5 objects each, two
# estimators: about 10 estimates per image; made once and kept in WORK_DIR), then
# `correct --method robust --backend cpu` under /usr/bin/time -v. Prints one line per size:
# images, estimates, peak RSS (MiB), wall seconds, and the size of the estimates files.
set -euo pipefail
BIN="$(realpath "$1")"
WORK="${2:-$(mktemp -d)}"
shift $(( $# >= 2 ? 2 : 1 ))
if [ $# -gt 0 ]; then SIZES=("$@"); else SIZES=(100 10000); fi
mkdir -p "$WORK"
cd "$WORK"
printf '%8s %10s %10s %8s %14s\n' images estimates rss_MiB wall_s estimates_MiB
for n in "${SIZES[@]}"; do
  scenes=$(( (n + 99) / 100 ))
  per=$(( n < 100 ? n : 100 ))
  data="set_$n"
  if [ ! -f "$data/synth_info.json" ]; then
    "$BIN" synth --out "$data" --scenes "$scenes" --images "$per" --width 160 --height 120 \
      --focal 150 >/dev/null
  fi
  out="out_$n"
  rm -rf "$out"
  /usr/bin/time -v -o "time_$n.txt" "$BIN" correct --dataset "$data" \
    --predictions "$data/predictions/kp_s0.30.csv" --predictions "$data/predictions/pose_s0.30.csv" \
    --keypoints "$data/predictions/kp_s0.30.keypoints.json" --method robust --backend cpu \
    --quiet --out "$out" >/dev/null
  rss_kb=$(awk -F': ' '/Maximum resident set size/ {print $2}' "time_$n.txt")
  wall=$(python3 -c "import json;print(round(json.load(open('$out/summary.json'))['total_s'],1))")
  est=$(python3 -c "import json;print(json.load(open('$out/summary.json'))['estimates'])")
  inputs=$(du -cb "$data"/predictions/kp_s0.30.csv "$data"/predictions/pose_s0.30.csv \
    "$data"/predictions/kp_s0.30.keypoints.json | awk 'END {printf "%.1f", $1 / 1048576}')
  printf '%8s %10s %10.1f %8s %14s\n' "$n" "$est" "$(echo "$rss_kb / 1024" | bc -l)" "$wall" "$inputs"
done
