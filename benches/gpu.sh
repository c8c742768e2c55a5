#!/usr/bin/env bash
# The full benchmark on a machine with a GPU, written as the tables of docs/GPU.md: S1
# corrector and certificates at batch 1, 64 and 1024 and training steps, GPU against CPU in the
# same run, with the device's own time per kernel (timestamp queries, where the adapter has
# them) beside the host's wall time. Usage:
#
#   bash benches/gpu.sh [BIN] [OUT_DIR]
#
# BIN defaults to target/release/certipose (built if missing), OUT_DIR to docs/results/gpu.
# Writes OUT_DIR/bench.json (the rows) and OUT_DIR/bench.md (machine, command, tables), and
# prints the markdown. WGPU_ADAPTER_NAME / WGPU_BACKEND pick the adapter as for every command.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
BIN="${1:-$ROOT/target/release/certipose}"
OUT="${2:-$ROOT/docs/results/gpu}"
if [ ! -x "$BIN" ]; then
  (cd "$ROOT" && cargo build --release --bin certipose)
fi
mkdir -p "$OUT"
cd "$ROOT"
CMD=(bench --backend gpu,cpu --batches 1,64,1024 --training-batches 20,1024 --json "$OUT/bench.json")
"$BIN" "${CMD[@]}" > "$OUT/bench.txt"
python3 - "$OUT" "${CMD[*]}" <<'EOF'
import json, platform, subprocess, sys, datetime
out, cmd = sys.argv[1], sys.argv[2]
rows = json.load(open(f"{out}/bench.json"))
cpu = next((r["adapter"] for r in rows if r["backend"] == "cpu"), "?")
gpu = next((r["adapter"] for r in rows if r["backend"] == "gpu"), "none")
lines = [
    f"Measured {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC on {platform.node()}: "
    f"GPU {gpu}, CPU {cpu}.",
    "",
    f"Command: `certipose {cmd}`.",
    "",
    "| backend | kernel | batch | instances/s | ms/batch | kernel ms (device) | GPU/CPU | nn |",
    "|---|---|---|---|---|---|---|---|",
]
f = lambda x, p: "–" if x is None else f"{x:.{p}f}"
for r in rows:
    lines.append(
        f"| {r['backend']} | {r['kernel']} | {r['batch']} | {r['instances_per_s']:.1f} | "
        f"{r['ms_per_batch']:.3f} | {f(r.get('gpu_kernel_ms'), 3)} | {f(r.get('gpu_cpu_ratio'), 2)} | {r['nn']} |"
    )
kernels = [(r, k) for r in rows for k in (r.get("gpu_kernels") or [])]
if kernels:
    lines += ["", "Device time per kernel (one batch, timestamp queries):", "",
              "| row | batch | kernel | passes | ms |", "|---|---|---|---|---|"]
    lines += [f"| {r['kernel']} | {r['batch']} | {k['kernel']} | {k['passes']} | {k['ms']:.3f} |"
              for r, k in kernels]
roof = [r for r in rows if r.get("roofline")]
if roof:
    lines += ["", "CPU roofline (docs/PERFORMANCE.md):", "",
              "| kernel | batch | evaluations/s | GFLOP/s | bound | fraction |", "|---|---|---|---|---|---|"]
    lines += [f"| {r['kernel']} | {r['batch']} | {r['roofline']['evals_per_s']:.3e} | "
              f"{r['roofline']['gflops']:.2f} | {r['roofline']['bound']} | {100 * r['roofline']['fraction']:.1f}% |"
              for r in roof]
open(f"{out}/bench.md", "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
EOF
