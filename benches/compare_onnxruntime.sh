#!/usr/bin/env bash
# Time ONNX Runtime against `mosts bench` on the same machine in the same run (see
# compare_onnxruntime.py). Installs onnxruntime + numpy from PyPI into a venv under target/ on
# first use. Usage: benches/compare_onnxruntime.sh [--threads N] [--iters N] [--rounds N]
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
venv="$root/target/ort-venv"
if [[ ! -x "$venv/bin/python" ]]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet onnxruntime numpy
fi
shared="${MOSTS_SHARED:-}"
for cand in "$shared" "$root/../shared" /work/shared; do
    if [[ -n "$cand" && -f "$cand/reference/mosts_full.onnx" ]]; then shared="$cand"; break; fi
done
if [[ ! -f "$shared/reference/mosts_full.onnx" ]]; then
    echo "no shared/reference/mosts_full.onnx found (set MOSTS_SHARED)" >&2
    exit 1
fi
(cd "$root" && cargo build --release --bin mosts)
exec "$venv/bin/python" "$root/benches/compare_onnxruntime.py" --mosts "$root/target/release/mosts" \
    --shared "$shared" "$@"
