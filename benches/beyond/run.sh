#!/usr/bin/env bash
# Regenerates the numbers of docs/RESULTS.md "Beyond the paper": synthetic 640×480 sets, the
# correctors and certificates on each, ADD-S per estimate against scene_gt.json, and the
# certified share of ground-truth poses by wrong-mask-pixel fraction. Needs the release binary
# and the Python package (`pip install ./python`). ~5 min on 2 cores.
#   bash benches/beyond/run.sh [OUT]
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
B="${CERTIPOSE_BIN:-$here/../../target/release/certipose}"
OUT="${1:-out/beyond}"
mkdir -p "$OUT" && cd "$OUT"
cam=(--width 640 --height 480 --focal 600 --images 4)
[ -d h ]  || "$B" synth --out h  "${cam[@]}" --scenes 8 --sigmas 1.2 --seed 11 >/dev/null           # default detector: ≤ 10% wrong pixels for most
[ -d p5 ] || "$B" synth --out p5 "${cam[@]}" --scenes 6 --sigmas 0.5,0.8 --seed 31 >/dev/null
[ -d mb ] || "$B" synth --out mb "${cam[@]}" --scenes 6 --detector bleeding --sigmas 0.6 --seed 21 >/dev/null  # mostly > 25% wrong pixels
[ -d sl ] || "$B" synth --out sl "${cam[@]}" --scenes 6 --sensor structured-light --detector perfect --sigmas 0.6 --seed 41 >/dev/null
echo '{"default":{"certificate":{"depth_noise_a":6e-6}}}' > noise_a.json
run() {  # dataset σ method certificate [config]
  local ds=$1 s=$2 m=$3 c=$4 cfg=${5:-}; local out="run_${ds}_${s}_${m}_${c}${cfg:+_a}"
  local extra=(--certificate "$c" --backend cpu --quiet --out "$out" --masks mask_detected)
  [ -n "$cfg" ] && extra+=(--config "$cfg")
  if [ "$m" = raw ]; then
    "$B" certify --dataset "$ds" --predictions "$ds/predictions/kp_s$s.csv" "${extra[@]}" > "$out.txt"
  else
    "$B" correct --dataset "$ds" --predictions "$ds/predictions/kp_s$s.csv" \
      --keypoints "$ds/predictions/kp_s$s.keypoints.json" --method "$m" "${extra[@]}" > "$out.txt"
  fi
  echo "$ds σ=$s $m, certificate $c${cfg:+ (a = 6e-6)}: $(grep -o '[0-9.]* s compute' "$out.txt")"
  python3 "$here/adds_certified.py" "$ds" "$out" 2>/dev/null
}
for m in naive icp robust multistart; do run h 1.20 "$m" paper; done
for c in paper depth; do
  for m in raw robust multistart; do run p5 0.50 $m $c; run p5 0.80 $m $c; run h 1.20 $m $c; run mb 0.60 $m $c; done
done
for m in raw multistart; do run sl 0.60 $m depth noise_a.json; done
for ds in h mb sl; do
  python3 "$here/gt_results.py" "$ds" "$ds/gt.csv"
  for c in paper depth; do
    "$B" certify --dataset "$ds" --masks mask_detected --predictions "$ds/gt.csv" --certificate $c --backend cpu --quiet --out "gt_${ds}_$c" >/dev/null
    echo "$ds ground truth, certificate $c:"; python3 "$here/certified_by_mask_error.py" "$ds" "gt_${ds}_$c"
  done
done
"$B" certify --dataset sl --masks mask_detected --predictions sl/gt.csv --certificate depth --config noise_a.json --backend cpu --quiet --out gt_sl_depth_a >/dev/null
echo "sl ground truth, certificate depth (a = 6e-6):"; python3 "$here/certified_by_mask_error.py" sl gt_sl_depth_a
# ε sweeps (paper Table 5: 4/6/8%) on the corrected poses: the paper's eps_3d, the depth
# certificate's depth_eps.
for ds_s in "p5 0.80" "h 1.20"; do
  set -- $ds_s; ds=$1; s=$2
  for m in robust multistart; do
    for e in 0.04 0.06 0.08; do
      echo "{\"default\":{\"certificate\":{\"eps_3d\":$e}}}" > eps.json
      "$B" certify --dataset "$ds" --masks mask_detected --predictions "run_${ds}_${s}_${m}_paper/corrected_0.csv" \
        --certificate paper --config eps.json --backend cpu --quiet --out "eps_${ds}_${m}_paper_$e" >/dev/null
      echo "$ds σ=$s $m, paper certificate, eps_3d = $e:"; python3 "$here/adds_certified.py" "$ds" "eps_${ds}_${m}_paper_$e" | sed -n 1p
    done
    for e in 0.02 0.03 0.04; do
      echo "{\"default\":{\"certificate\":{\"depth_eps\":$e}}}" > eps.json
      "$B" certify --dataset "$ds" --masks mask_detected --predictions "run_${ds}_${s}_${m}_paper/corrected_0.csv" \
        --certificate depth --config eps.json --backend cpu --quiet --out "eps_${ds}_${m}_depth_$e" >/dev/null
      echo "$ds σ=$s $m, depth certificate, depth_eps = $e:"; python3 "$here/adds_certified.py" "$ds" "eps_${ds}_${m}_depth_$e" | sed -n 1p
    done
  done
done
# Per object (the paper's Table 5 chooses ε per object): certified · precision · recall of the
# σ = 1.2 set's corrected poses at each ε.
for m in robust multistart; do
  for c in "paper 0.04" "paper 0.06" "paper 0.08" "depth 0.02" "depth 0.03" "depth 0.04"; do
    set -- $c
    echo "h σ=1.20 $m, $1 certificate, ε = $2, per object (obj_id certified% precision% recall% n):"
    python3 "$here/adds_certified.py" h "eps_h_${m}_$1_$2" 0 per-object
  done
done
