#!/usr/bin/env bash
# The one test command (README "Tests", .ci/run): the Rust suite, then the Python package
# built from this checkout and its pytest suite. Exits non-zero on any failure.
#
#   bash tests/run.sh
#
# CERTIPOSE_REQUIRE_GPU is passed through as given (CI sets it to 1: the GPU tests, Rust and
# Python, must then find an adapter). PYTHON picks the interpreter (default: python3).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3}"

# (a) Python tools, each installed only when not importable already (ray: the optional
# dependency python/tests/test_ray.py needs; without it that test is skipped).
missing=()
for pkg in maturin pytest numpy torch hypothesis ray; do
  "$PYTHON" -c "import $pkg" >/dev/null 2>&1 || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "tests/run.sh: pip install ${missing[*]}"
  "$PYTHON" -m pip install --quiet "${missing[@]}"
fi

# (b) The Rust suite (root crate only; the bindings crate has no Rust tests).
echo "tests/run.sh: cargo test --release (CERTIPOSE_REQUIRE_GPU=${CERTIPOSE_REQUIRE_GPU:-unset})"
cargo test --release

# (c) The package, built from this checkout into the current interpreter.
cargo build --release --bin certipose
echo "tests/run.sh: pip install ./python"
"$PYTHON" -m pip install --quiet --no-build-isolation --force-reinstall --no-deps ./python

# (d) pytest; exit 5 (no tests collected) is a failure too.
export CERTIPOSE_BIN="${CARGO_TARGET_DIR:-$PWD/target}/release/certipose"
echo "tests/run.sh: pytest python/tests"
status=0
"$PYTHON" -m pytest python/tests -q -rs || status=$?
if [ "$status" -eq 5 ]; then
  echo "tests/run.sh: pytest collected no tests" >&2
fi
exit "$status"
